"""Controller block of Fig. 2.

* :class:`FITSMC` - the paper's fast integral terminal sliding-mode controller (Eqs. 27-38,
  corrected; see :mod:`fitsmc.controller.fitsmc`);
* :class:`ComputedTorque` - computed-torque PD, the classical model-based baseline;
* :class:`PID` - PID with nominal gravity compensation (clamped integrator);
* :class:`SMC` - classical sliding-mode control with a linear surface and a boundary layer.

Every controller knows only a *nominal* arm (its own :class:`~fitsmc.arm.Arm`), never the plant.
"""

from .ctc import ComputedTorque
from .fitsmc import FITSMC, reaching_time_bound
from .pd import PD  # noqa: F401  (registers [controller] kind = "pd")
from .pid import PID
from .smc import SMC

__all__ = ["ComputedTorque", "FITSMC", "PID", "SMC", "reaching_time_bound"]
