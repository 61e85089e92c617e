"""Neural-network friction estimator of Fig. 3 / Sec. III-B (Eqs. 23-26, 56).

Per joint, a 3-10-1 feed-forward net estimates the LuGre friction torque ``T_F`` from the
inputs ``X = [z, zdot, v]`` (bristle state [rad], its rate [rad/s], joint velocity [rad/s]):

    P     = tansig(W1 xs + b1)               hidden layer, Eq. 23 (tan-sigmoid, MATLAB's formula)
    T_F^  = Q . P + c                        output layer, Eq. 23 (pure linear), physical units

Paper symbols -> names: Q^1_N, d^1_N -> ``coefs_hidden_``, ``intercepts_hidden_``;
Q^2_Jr (output weights) -> ``Q`` of :meth:`FrictionNN.physical_output_layer`; P_N -> ``P``.

One module per reason to change:

=====================  ==========================================================================
:mod:`.packed`         the flat vector the kernels read (layout, size, validation, input clamp)
:mod:`.forward`        the numba forward-pass kernels on that vector (Eq. 23)
:mod:`.training`       Levenberg-Marquardt with early stopping (MATLAB ``trainlm`` defaults)
:mod:`.estimator`      :class:`FrictionNN`, the scikit-learn style class (fit, predict, pack)
:mod:`.files`          the ``.npz`` weights file (save, bounded pickle-free load)
:mod:`.training_data`  LuGre excitation records and :func:`train_default`
=====================  ==========================================================================

Online adaptation (Eq. 56 with the sign corrected, ``dQ/dt = -zeta1 P w``) acts on the physical
output weights ``Q`` and bias ``c`` returned by :meth:`FrictionNN.physical_output_layer`; the
numba kernel :func:`nn_forward_with_weights` takes the adapted ``Q, c`` directly.
"""

from __future__ import annotations

from .estimator import FrictionNN, NotFittedError
from .files import FORMAT_NAME, FORMAT_VERSION, MAX_FILE_BYTES
from .forward import nn_forward_packed, nn_forward_with_weights, nn_hidden_packed, nn_output, nn_preactivation_packed, tansig_layer
from .packed import (INPUT_CLAMP, N_INPUTS, packed_layout, packed_output_layer, packed_size,
                     validate_packed)
from .training import lm_jacobian, lm_residuals
from .training_data import _integrate_bristle, lugre_training_data, train_default

__all__ = [
    "FrictionNN", "NotFittedError", "lugre_training_data", "train_default",
    "nn_hidden_packed", "nn_preactivation_packed", "tansig_layer", "nn_output", "nn_forward_packed", "nn_forward_with_weights",
    "packed_size", "packed_layout", "packed_output_layer", "validate_packed",
    "lm_residuals", "lm_jacobian", "N_INPUTS", "FORMAT_NAME", "FORMAT_VERSION",
]
