"""What every model-based controller shares: the nominal model inside its parameters.

Each controller declares its layouts (``PARAMS``, ``STATE``; :meth:`Block.layout` prints them);
all of them carry the packed nominal model as the params blob ``model``
(:func:`fitsmc.arm.dynamics.pack_model`), the state scalars ``t_prev`` and ``started`` and the
arm scratch memory as the state blob ``scratch`` (:func:`fitsmc.arm.dynamics.work_size`).
"""

from __future__ import annotations

import numpy as np

from .._jit import kernel
from ..arm import dynamics as dyn
from ..blocks import Block, per_joint  # noqa: F401  (re-exported for the controllers)

#: the largest torque a controller may command before its update counts as failed [N m]
TORQUE_LIMIT = 1e15


@kernel(inline="always", refcount=False)
def finish_update(st, layout, t, tau, tf_hat, fb):
    """Common end of a controller update without adaptation feedback.

    Adds the friction estimate to ``tau``, zeroes the feedback, stamps the state ``st`` (of
    the state ``layout``: fields ``t_prev`` and ``started``) with ``t`` and returns 1 if a
    torque is not finite (or beyond :data:`TORQUE_LIMIT`), else 0.
    """
    for i in range(tau.shape[0]):
        tau[i] += tf_hat[i]
        fb[i] = 0.0
        if not (abs(tau[i]) < TORQUE_LIMIT):
            return 1
    st[layout.t_prev] = t
    st[layout.started] = 1.0
    return 0


class ModelBasedController(Block):
    """Base of controllers that carry a nominal :class:`~fitsmc.arm.Arm`."""

    kind = "controller"

    def __init__(self, nominal_arm):
        from ..arm import Arm

        if not isinstance(nominal_arm, Arm):
            raise TypeError(f"controller nominal model must be an Arm, got {type(nominal_arm).__name__}")
        self.nominal = nominal_arm
        self.n = nominal_arm.n

    def _packed_model(self) -> np.ndarray:
        return dyn.pack_model(self.nominal.model)

    def _scratch(self) -> np.ndarray:
        return np.zeros(dyn.work_size(self.n))

    def error_message(self, code):
        """The message of a block error code (1: :func:`finish_update`'s non-finite torque)."""
        return "commanded torque is not finite" if code == 1 else f"code {code}"

    def describe(self):
        d = super().describe()
        d.update(nominal_arm=self.nominal.name, nominal_payload=self.nominal.payload)
        return d
