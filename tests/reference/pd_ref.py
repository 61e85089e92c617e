"""Slow NumPy reference of PD + gravity compensation (tests only), from the control law::

    e = q - q_d,  e_dot = qd_hat - qd_d,  tau = G(q) - Kp e - Kd e_dot + T_F_hat

using only the Python dynamics API of :class:`fitsmc.Arm` (``gravity``), not the packed kernels.
"""

from __future__ import annotations

import numpy as np

from .twins import twin


@twin("controller", "pd")
def pd_ref(arm, kp, kd, q, qd_hat, ref, tf_hat):
    """One PD update: (tau (n,), signals (2, n) = e, e_dot)."""
    e = np.asarray(q, dtype=float) - ref[0]
    ed = np.asarray(qd_hat, dtype=float) - ref[1]
    return arm.gravity(q) - kp * e - kd * ed + tf_hat, np.vstack([e, ed])
