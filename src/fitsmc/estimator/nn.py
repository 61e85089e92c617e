"""Neural-network friction estimator of Fig. 3 / Sec. III-B (Eqs. 23-26, 56).

Per joint, a 3-10-1 feed-forward net estimates the LuGre friction torque ``T_F`` from the
inputs ``X = [z, zdot, v]`` (bristle state [rad], its rate [rad/s], joint velocity [rad/s]):

    P     = tanh(W1 xs + b1)                 hidden layer, Eq. 23 (tan-sigmoid)
    T_F^  = Q . P + c                        output layer, Eq. 23 (pure linear), physical units

Paper symbols -> names: Q^1_N, d^1_N -> ``coefs_hidden_``, ``intercepts_hidden_``;
Q^2_Jr (output weights) -> ``Q`` of :meth:`FrictionNN.physical_output_layer`; P_N -> ``P``.

Offline training (what MATLAB's ``feedforwardnet(10)`` + ``train`` does by default, which is what
the paper's "tansig hidden, purelin output, N = 10" describes -- an inference, see the research
notes Sec. 1e):

* ``mapminmax`` pre/post-processing.  Each input column and the output are mapped affinely from
  their data range ``[min, max]`` (taken over *all* samples given to ``fit``) to ``[-1, 1]``:
  ``xs = 2 (x - x_min) / (x_max - x_min) - 1``.  A constant column gets unit gain: the stored
  ``x_max_`` is then ``x_min_ + 2`` (MATLAB also passes constant rows with gain 1).
  ``scaling="none"`` stores ``x_min_ = -1, x_max_ = 1`` (identity) instead.
* Nguyen-Widrow initialisation (the idea of MATLAB's ``initnw``): each hidden row of ``W1`` is a
  random direction (uniform in [-1, 1]^3, normalised) of length ``beta = 0.7 H^(1/n_in)``; the
  hidden biases are spread evenly over ``[-beta, beta]`` (sign matched to the row's first
  weight) so the tanh "active regions" tile the scaled input cube; the linear output layer is
  uniform in [-1, 1] (as MATLAB's ``rands`` for a ``purelin`` layer).  ``init="normal"`` is the
  documented alternative: ``W1 ~ N(0, 1/n_in)``, ``b1 ~ N(0, 1)``, ``w2 ~ N(0, 1/H)``, ``b2 = 0``.
* Levenberg-Marquardt (MATLAB's ``trainlm``) as MINPACK's ``lmder`` through
  ``scipy.optimize.least_squares(method="lm")`` with the analytic Jacobian of the residuals
  (:func:`lm_jacobian`).  The residuals are in *scaled* output units (same minimiser as the
  physical MSE -- one output, constant factor).  ``max_iter`` bounds the number of LM iterations
  (= Jacobian evaluations, MATLAB's epochs); ``tol`` is MINPACK's ``ftol = xtol = gtol``.
  MINPACK's trust-region LM (More 1978) differs from trainlm's mu-schedule in detail only.
* Early stopping like MATLAB's ``dividerand`` + ``max_fail``: ``validation_fraction`` of the
  samples (random, from ``random_state``) is held out; after every LM iteration the validation
  MSE is evaluated, and after ``max_fail`` consecutive iterations without improvement training
  stops.  In every case (early stop, ``max_iter``, convergence) the iterate with the best
  validation MSE is returned, as MATLAB does.  MATLAB also holds out a
  15 % *test* set; that is not done here (score on independent data instead, e.g. another seed
  of :func:`lugre_training_data`).  ``validation_fraction=0`` trains on everything.
* ``n_restarts`` independent initialisations (consecutive draws of one generator); the one with
  the lowest validation MSE (training MSE without validation) is kept.

Everything random comes from ``np.random.default_rng(random_state)``, and MINPACK is
deterministic, so two fits with the same ``random_state`` and data are bitwise identical.

Online adaptation (Eq. 56 with the sign corrected, ``dQ/dt = -zeta1 P w``) acts on the physical
output weights ``Q`` and bias ``c`` returned by :meth:`FrictionNN.physical_output_layer`; the
numba kernels :func:`nn_forward_with_weights` take the adapted ``Q, c`` directly.

Packed layout (:meth:`FrictionNN.pack`), one flat float64 vector, for kernels::

    [H, n_in, W1 (H*n_in, row-major: W1[j, i] at 2 + j*n_in + i), b1 (H), Q (H), c,
     x_min (n_in), x_max (n_in)]                                   length 2 + H (n_in + 2) + 1 + 2 n_in

``W1, b1`` act on the mapminmax-scaled input; ``Q, c`` are in physical output units, so the packed
forward pass never needs the output scaling.  59 entries for the 3-10-1 net.

Input saturation: the kernels and the NumPy forward pass clamp each *scaled* input to
``+-1e100`` before the hidden layer, so any finite or infinite input gives a finite, saturated
output (tanh); NaN inputs still propagate (the simulation detects divergence by NaN).

Files: :meth:`FrictionNN.save` writes an ``.npz`` of plain float arrays plus a 0-d unicode array
``meta`` holding JSON (format name, version, hyper-parameters); :meth:`FrictionNN.load` reads it
with ``allow_pickle=False`` and refuses anything else with a ``ValueError``.
"""

from __future__ import annotations

import inspect
import json
import math
import os
import errno
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from .._jit import kernel

MAX_FILE_BYTES = 64 << 20    # uncompressed bytes of a weights file (a 3-H-1 net is a few kB)
from ..friction import LuGre, lugre_step

__all__ = [
    "FrictionNN", "NotFittedError", "lugre_training_data", "train_default",
    "nn_hidden_packed", "nn_forward_packed", "nn_forward_with_weights",
    "packed_size", "packed_layout", "packed_output_layer", "validate_packed",
    "lm_residuals", "lm_jacobian", "N_INPUTS", "FORMAT_NAME", "FORMAT_VERSION",
]

N_INPUTS = 3                 # X = [z, zdot, v]
INPUT_CLAMP = 1e100          # scaled inputs are clamped to +-INPUT_CLAMP (see module docstring)
FORMAT_NAME = "fitsmc.FrictionNN"
FORMAT_VERSION = 1
_HEADER = 2                  # [H, n_in]


class NotFittedError(ValueError, AttributeError):
    """The estimator is used before :meth:`FrictionNN.fit` (as scikit-learn's NotFittedError)."""


# ============================================================================ packed vector
def packed_size(hidden_units: int, n_in: int = N_INPUTS) -> int:
    """Length of the packed vector of an ``n_in``-``hidden_units``-1 net."""
    return _HEADER + hidden_units * (n_in + 2) + 1 + 2 * n_in


def packed_layout(hidden_units: int, n_in: int = N_INPUTS) -> dict:
    """Slices of each block in the packed vector: keys W1, b1, Q, c, x_min, x_max."""
    H, n = int(hidden_units), int(n_in)
    o = _HEADER
    out = {"W1": slice(o, o + H * n)}
    o += H * n
    out["b1"] = slice(o, o + H)
    o += H
    out["Q"] = slice(o, o + H)
    o += H
    out["c"] = slice(o, o + 1)
    o += 1
    out["x_min"] = slice(o, o + n)
    o += n
    out["x_max"] = slice(o, o + n)
    return out


def validate_packed(p) -> np.ndarray:
    """Check a packed vector (header, length, finiteness, x_max > x_min); return it as float64."""
    a = np.asarray(p)
    if a.ndim != 1 or a.dtype.kind not in "fiu":
        raise ValueError(f"packed vector must be a 1-D float array, got dtype {a.dtype}, shape {a.shape}")
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.size < _HEADER:
        raise ValueError(f"packed vector too short ({a.size} entries) for the [H, n_in] header")
    H, n = a[0], a[1]
    if not (np.isfinite(H) and np.isfinite(n) and H == int(H) and n == int(n) and H >= 1 and n >= 1):
        raise ValueError(f"packed header [H, n_in] must be positive integers, got [{H}, {n}]")
    H, n = int(H), int(n)
    if a.size != packed_size(H, n):
        raise ValueError(f"packed vector for H={H}, n_in={n} must have {packed_size(H, n)} entries, got {a.size}")
    if not np.all(np.isfinite(a)):
        raise ValueError("packed vector must be finite")
    lay = packed_layout(H, n)
    if np.any(a[lay["x_max"]] <= a[lay["x_min"]]):
        raise ValueError("packed vector: x_max must be > x_min in every input")
    return a


def packed_output_layer(p):
    """``(Q, c)`` copied out of a packed vector: the initial state of the online adaptation."""
    a = validate_packed(p)
    lay = packed_layout(int(a[0]), int(a[1]))
    return a[lay["Q"]].copy(), float(a[lay["c"]][0])


# ============================================================================ kernels
@kernel(refcount=False)
def nn_hidden_packed(p, x, P_out):
    """Hidden-layer output P (Eq. 23) for one input ``x`` (n_in,) into ``P_out`` (H,).

    ``p`` is the packed vector (see module docstring).  No allocation, no validation.
    """
    H = int(p[0])
    n = int(p[1])
    ow = 2
    ob = ow + H * n
    oxmin = ob + 2 * H + 1
    oxmax = oxmin + n
    for j in range(H):
        P_out[j] = p[ob + j]
    # scale each input once (the same sums, in the same order, as a per-neuron loop)
    for i in range(n):
        lo = p[oxmin + i]
        xs = (x[i] - lo) * (2.0 / (p[oxmax + i] - lo)) - 1.0
        if xs > INPUT_CLAMP:
            xs = INPUT_CLAMP
        elif xs < -INPUT_CLAMP:
            xs = -INPUT_CLAMP
        for j in range(H):
            P_out[j] += p[ow + j * n + i] * xs
    for j in range(H):
        P_out[j] = math.tanh(P_out[j])


@kernel(refcount=False)
def nn_forward_with_weights(p, x, Q, c, P_out):
    """Estimated friction torque ``P . Q + c`` with externally supplied (adapted) ``Q`` (H,), ``c``.

    The hidden layer comes from the packed vector ``p``; ``P_out`` (H,) receives P.
    """
    nn_hidden_packed(p, x, P_out)
    acc = c
    for j in range(P_out.shape[0]):
        acc += Q[j] * P_out[j]
    return acc


@kernel(refcount=False)
def nn_forward_packed(p, x, P_out):
    """Estimated friction torque ``P . Q + c`` [N m] with the packed (offline) ``Q, c``."""
    nn_hidden_packed(p, x, P_out)
    H = int(p[0])
    n = int(p[1])
    oq = 2 + H * n + H
    acc = p[oq + H]
    for j in range(H):
        acc += p[oq + j] * P_out[j]
    return acc


# ============================================================================ LM residuals
def _split_theta(theta, H, n_in):
    """theta = [W1 (H*n_in row-major), b1 (H), w2 (H), b2] -> views."""
    W1 = theta[: H * n_in].reshape(H, n_in)
    o = H * n_in
    return W1, theta[o:o + H], theta[o + H:o + 2 * H], theta[o + 2 * H]


def _n_params(H, n_in=N_INPUTS):
    return H * (n_in + 2) + 1


def lm_residuals(theta, Xs, ys, hidden_units):
    """Residuals ``net(Xs; theta) - ys`` in scaled units (k,).

    ``theta = [W1 (H*n_in row-major), b1 (H), w2 (H), b2]``; ``Xs`` (k, n_in) and ``ys`` (k,) are
    the mapminmax-scaled inputs and target.
    """
    W1, b1, w2, b2 = _split_theta(theta, hidden_units, Xs.shape[1])
    P = np.tanh(Xs @ W1.T + b1)
    return P @ w2 + b2 - ys


def lm_jacobian(theta, Xs, hidden_units):
    """Analytic Jacobian (k, H (n_in + 2) + 1) of :func:`lm_residuals` w.r.t. ``theta``.

    With ``D = w2 (1 - P^2)``: d r / d W1[j, i] = D_j xs_i, d r / d b1_j = D_j,
    d r / d w2_j = P_j, d r / d b2 = 1.
    """
    k, n = Xs.shape
    H = hidden_units
    W1, b1, w2, _ = _split_theta(theta, H, n)
    P = np.tanh(Xs @ W1.T + b1)
    D = (1.0 - P * P) * w2
    J = np.empty((k, _n_params(H, n)))
    J[:, : H * n] = (D[:, :, None] * Xs[:, None, :]).reshape(k, H * n)
    o = H * n
    J[:, o:o + H] = D
    J[:, o + H:o + 2 * H] = P
    J[:, o + 2 * H] = 1.0
    return J


class _EarlyStop(Exception):
    pass


class _MaxIter(Exception):
    pass


# ============================================================================ estimator
def _short(v, n: int = 80) -> str:
    """``repr(v)`` cut to ``n`` characters (a hostile file must not be echoed whole)."""
    r = repr(v)
    return r if len(r) <= n else r[:n] + f"... ({len(r)} chars)"


def _check_int(name, value, lo):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ValueError(f"{name} must be an integer >= {lo}, got {value!r}")
    return int(value)


def _minmax(a):
    """(min, max) of a 1-D array with the constant-column rule (unit gain: max = min + 2)."""
    lo, hi = float(np.min(a)), float(np.max(a))
    if not hi > lo:
        hi = lo + 2.0
    return lo, hi


class FrictionNN:
    """3-H-1 tanh/linear net for the LuGre friction torque (scikit-learn estimator contract).

    Parameters
    ----------
    hidden_units : int
        Hidden neurons H (paper: 10).
    max_iter : int
        Maximum Levenberg-Marquardt iterations (Jacobian evaluations, MATLAB's epochs) per start.
    tol : float
        MINPACK ``ftol = xtol = gtol`` (>= machine epsilon).
    random_state : None, int, numpy.random.SeedSequence or numpy.random.Generator
        Seed of ``np.random.default_rng`` for the validation split and the initial weights.
    scaling : {"minmax", "none"}
        MATLAB ``mapminmax`` to [-1, 1] of inputs and output, or no scaling.
    init : {"nguyen-widrow", "normal"}
        Initial weights (see module docstring).
    n_restarts : int
        Independent initialisations; the best (validation MSE, else training MSE) is kept.
    validation_fraction : float in [0, 0.5)
        Held-out share for early stopping (MATLAB's dividerand uses 0.15); 0 disables it.
    max_fail : int
        Early stopping after this many LM iterations without validation improvement (MATLAB: 6).

    Attributes (after ``fit``)
    --------------------------
    coefs_hidden_ (H, 3), intercepts_hidden_ (H,) : hidden layer on the scaled input.
    coefs_out_ (H,), intercept_out_ (float) : output layer in *scaled* output units.
    x_min_, x_max_ (3,), y_min_, y_max_ (float) : mapminmax settings.
    n_iter_ : LM iterations of the kept start.  loss_ : training MSE [N^2 m^2] (physical units).
    validation_loss_ : validation MSE in physical units (nan without validation).
    stop_reason_ : why LM stopped ("converged (...)", "max_iter", "early_stopping").
    n_features_in_ : 3.
    """

    def __init__(self, hidden_units=10, max_iter=200, tol=1e-10, random_state=None,
                 scaling="minmax", init="nguyen-widrow", n_restarts=1,
                 validation_fraction=0.15, max_fail=6):
        self.hidden_units = hidden_units
        self.max_iter = max_iter
        self.tol = tol
        self.random_state = random_state
        self.scaling = scaling
        self.init = init
        self.n_restarts = n_restarts
        self.validation_fraction = validation_fraction
        self.max_fail = max_fail

    # ------------------------------------------------------------------ sklearn plumbing
    @classmethod
    def _get_param_names(cls):
        sig = inspect.signature(cls.__init__)
        return [p for p in sig.parameters if p != "self"]

    def get_params(self, deep=True):
        """Hyper-parameters as a dict (scikit-learn contract)."""
        return {k: getattr(self, k) for k in self._get_param_names()}

    def set_params(self, **params):
        """Set hyper-parameters (no validation until ``fit``); returns self."""
        valid = self._get_param_names()
        for k, v in params.items():
            if k not in valid:
                raise ValueError(f"invalid parameter {k!r} for FrictionNN; valid: {valid}")
            setattr(self, k, v)
        return self

    def __repr__(self):
        default = {k: p.default for k, p in inspect.signature(type(self).__init__).parameters.items()}
        items = [f"{k}={v!r}" for k, v in self.get_params().items() if not _same(v, default.get(k))]
        return f"FrictionNN({', '.join(items)})"

    def _validate_hyper(self):
        H = _check_int("hidden_units", self.hidden_units, 1)
        max_iter = _check_int("max_iter", self.max_iter, 1)
        tol = self.tol
        if isinstance(tol, bool) or not isinstance(tol, (int, float, np.floating)) or not (
                math.isfinite(tol) and tol >= np.finfo(np.float64).eps):
            raise ValueError(f"tol must be a finite float >= machine epsilon (2.2e-16), got {tol!r}")
        if self.scaling not in ("minmax", "none"):
            raise ValueError(f"scaling must be 'minmax' or 'none', got {self.scaling!r}")
        if self.init not in ("nguyen-widrow", "normal"):
            raise ValueError(f"init must be 'nguyen-widrow' or 'normal', got {self.init!r}")
        n_restarts = _check_int("n_restarts", self.n_restarts, 1)
        vf = self.validation_fraction
        if isinstance(vf, bool) or not isinstance(vf, (int, float, np.floating)) or not (0.0 <= vf < 0.5):
            raise ValueError(f"validation_fraction must be a float in [0, 0.5), got {vf!r}")
        max_fail = _check_int("max_fail", self.max_fail, 1)
        return H, max_iter, float(tol), n_restarts, float(vf), max_fail

    # ------------------------------------------------------------------ validation helpers
    @staticmethod
    def _check_X(X, name="X"):
        if np.iscomplexobj(X):
            raise ValueError(f"{name} must be real-valued, got complex values")
        try:
            a = np.asarray(X, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name} must be a numeric array of shape (k, {N_INPUTS}) = [z, zdot, v]: {exc}") from None
        if a.ndim != 2 or a.shape[1] != N_INPUTS:
            hint = " (use X.reshape(1, -1) for one sample)" if a.ndim == 1 and a.size == N_INPUTS else ""
            raise ValueError(f"{name} must have shape (k, {N_INPUTS}) = [z, zdot, v], got shape {a.shape}{hint}")
        if a.shape[0] < 1:
            raise ValueError(f"{name} must have at least one row, got shape {a.shape}")
        return a

    def _check_fitted(self):
        if not hasattr(self, "coefs_hidden_"):
            raise NotFittedError("this FrictionNN is not fitted yet; call fit(X, y) first")

    # ------------------------------------------------------------------ fit
    def fit(self, X, y):
        """Train on ``X`` (k, 3) = [z, zdot, v] and target torque ``y`` (k,) [N m]; returns self."""
        H, max_iter, tol, n_restarts, vf, max_fail = self._validate_hyper()
        X = self._check_X(X)
        if not np.all(np.isfinite(X)):
            raise ValueError("X must be finite (no NaN or inf)")
        if np.iscomplexobj(y):
            raise ValueError("y must be real-valued, got complex values")
        try:
            y = np.asarray(y, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"y must be a numeric array of shape (k,): {exc}") from None
        k = X.shape[0]
        if y.shape != (k,):
            raise ValueError(f"y must have shape (k,) = ({k},) matching X, got shape {y.shape}")
        if not np.all(np.isfinite(y)):
            raise ValueError("y must be finite (no NaN or inf)")
        n_par = _n_params(H)
        if k < 4 * n_par:
            raise ValueError(
                f"X needs at least 4 * n_params = {4 * n_par} samples for hidden_units={H} "
                f"(n_params = {n_par}), got {k}")

        # mapminmax settings over all samples (as MATLAB's configure step)
        if self.scaling == "minmax":
            mm = [_minmax(X[:, i]) for i in range(N_INPUTS)]
            x_min = np.array([m[0] for m in mm])
            x_max = np.array([m[1] for m in mm])
            y_min, y_max = _minmax(y)
        else:
            x_min, x_max = -np.ones(N_INPUTS), np.ones(N_INPUTS)
            y_min, y_max = -1.0, 1.0
        Xs = _scale_inputs(X, x_min, x_max)
        ys = (y - y_min) * (2.0 / (y_max - y_min)) - 1.0

        try:
            rng = np.random.default_rng(self.random_state)
        except (TypeError, ValueError):
            raise ValueError("random_state must be None, an integer >= 0, a numpy SeedSequence or Generator, "
                             f"got {self.random_state!r}") from None
        n_val = int(round(vf * k))
        if n_val > 0:
            perm = rng.permutation(k)
            val_idx = np.sort(perm[:n_val])
            tr_idx = np.sort(perm[n_val:])
        else:
            val_idx = np.empty(0, dtype=np.intp)
            tr_idx = np.arange(k)
        Xt, yt = np.ascontiguousarray(Xs[tr_idx]), np.ascontiguousarray(ys[tr_idx])
        Xv, yv = np.ascontiguousarray(Xs[val_idx]), np.ascontiguousarray(ys[val_idx])

        best = None
        for _ in range(n_restarts):
            theta0 = self._initial_theta(rng, H)
            theta, n_iter, reason = _train_lm(theta0, Xt, yt, Xv, yv, H, max_iter, tol, max_fail)
            mse_t = float(np.mean(lm_residuals(theta, Xt, yt, H) ** 2))
            mse_v = float(np.mean(lm_residuals(theta, Xv, yv, H) ** 2)) if n_val else math.nan
            crit = mse_v if n_val else mse_t
            if not math.isfinite(crit):
                crit = math.inf
            if best is None or crit < best[0]:
                best = (crit, theta, n_iter, reason, mse_t, mse_v)

        _, theta, n_iter, reason, mse_t, mse_v = best
        W1, b1, w2, b2 = _split_theta(theta, H, N_INPUTS)
        self.coefs_hidden_ = W1.copy()
        self.intercepts_hidden_ = b1.copy()
        self.coefs_out_ = w2.copy()
        self.intercept_out_ = float(b2)
        self.x_min_, self.x_max_ = x_min, x_max
        self.y_min_, self.y_max_ = float(y_min), float(y_max)
        half = 0.5 * (y_max - y_min)
        self.loss_ = mse_t * half * half
        self.validation_loss_ = mse_v * half * half
        self.n_iter_ = int(n_iter)
        self.stop_reason_ = reason
        self.n_features_in_ = N_INPUTS
        return self

    def _initial_theta(self, rng, H):
        n = N_INPUTS
        if self.init == "nguyen-widrow":
            beta = 0.7 * H ** (1.0 / n)
            W = rng.uniform(-1.0, 1.0, size=(H, n))
            norms = np.sqrt(np.sum(W * W, axis=1))
            norms[norms == 0.0] = 1.0
            W = beta * W / norms[:, None]
            spread = np.linspace(-1.0, 1.0, H) if H > 1 else np.zeros(1)
            b = beta * spread * np.where(W[:, 0] >= 0.0, 1.0, -1.0)
            w2 = rng.uniform(-1.0, 1.0, size=H)
            b2 = rng.uniform(-1.0, 1.0)
        else:
            W = rng.normal(0.0, 1.0 / math.sqrt(n), size=(H, n))
            b = rng.normal(0.0, 1.0, size=H)
            w2 = rng.normal(0.0, 1.0 / math.sqrt(H), size=H)
            b2 = 0.0
        return np.concatenate([W.ravel(), b, w2, [b2]])

    # ------------------------------------------------------------------ inference
    def hidden(self, X):
        """Hidden-layer outputs P (k, H) (Eq. 23): tanh of the scaled input."""
        self._check_fitted()
        X = self._check_X(X)
        Xs = _scale_inputs(X, self.x_min_, self.x_max_)
        return np.tanh(Xs @ self.coefs_hidden_.T + self.intercepts_hidden_)

    def physical_output_layer(self):
        """``(Q, c)``: output weights (H,) and bias in physical units [N m].

        ``predict(X) == hidden(X) @ Q + c``; Eq. 56's adaptation acts on this Q.
        """
        self._check_fitted()
        gain = 0.5 * (self.y_max_ - self.y_min_)
        mid = 0.5 * (self.y_max_ + self.y_min_)
        Q = self.coefs_out_ * gain
        c = float(self.intercept_out_ * gain + mid)
        return Q, c

    def predict(self, X):
        """Estimated friction torque (k,) [N m]."""
        P = self.hidden(X)
        Q, c = self.physical_output_layer()
        return P @ Q + c

    def score(self, X, y):
        """Coefficient of determination R^2 of ``predict(X)`` against ``y``."""
        y = np.asarray(y, dtype=np.float64)
        yp = self.predict(X)
        if y.shape != yp.shape:
            raise ValueError(f"y must have shape (k,) = {yp.shape} matching X, got shape {y.shape}")
        ss_res = float(np.sum((y - yp) ** 2))
        ss_tot = float(np.sum((y - np.mean(y)) ** 2))
        if ss_tot == 0.0:
            return 1.0 if ss_res == 0.0 else 0.0
        return 1.0 - ss_res / ss_tot

    # ------------------------------------------------------------------ packed form
    def pack(self) -> np.ndarray:
        """Flat float64 vector (layout in the module docstring) for the numba kernels."""
        self._check_fitted()
        H = self.coefs_hidden_.shape[0]
        Q, c = self.physical_output_layer()
        p = np.concatenate([
            [float(H), float(N_INPUTS)], self.coefs_hidden_.ravel(), self.intercepts_hidden_,
            Q, [c], self.x_min_, self.x_max_]).astype(np.float64)
        return p

    @classmethod
    def from_packed(cls, p) -> "FrictionNN":
        """Fitted estimator from a packed vector (identity output scaling: y_min_=-1, y_max_=1).

        Its predictions equal the packed forward pass; ``n_iter_ = 0``, ``loss_ = nan``.
        """
        a = validate_packed(p)
        H, n = int(a[0]), int(a[1])
        if n != N_INPUTS:
            raise ValueError(f"packed vector has n_in = {n}, FrictionNN needs {N_INPUTS}")
        lay = packed_layout(H, n)
        est = cls(hidden_units=H)
        est.coefs_hidden_ = a[lay["W1"]].reshape(H, n).copy()
        est.intercepts_hidden_ = a[lay["b1"]].copy()
        est.coefs_out_ = a[lay["Q"]].copy()
        est.intercept_out_ = float(a[lay["c"]][0])
        est.x_min_ = a[lay["x_min"]].copy()
        est.x_max_ = a[lay["x_max"]].copy()
        est.y_min_, est.y_max_ = -1.0, 1.0
        est.n_iter_, est.loss_, est.validation_loss_ = 0, math.nan, math.nan
        est.stop_reason_ = "from_packed"
        est.n_features_in_ = N_INPUTS
        return est

    # ------------------------------------------------------------------ files
    _ARRAYS = {  # key -> shape builder from H
        "coefs_hidden": lambda H: (H, N_INPUTS),
        "intercepts_hidden": lambda H: (H,),
        "coefs_out": lambda H: (H,),
        "intercept_out": lambda H: (),
        "x_min": lambda H: (N_INPUTS,),
        "x_max": lambda H: (N_INPUTS,),
        "y_min": lambda H: (),
        "y_max": lambda H: (),
        "loss": lambda H: (),
        "validation_loss": lambda H: (),
    }

    def save(self, path) -> Path:
        """Write an ``.npz`` (plain float arrays + JSON ``meta``); returns the path written.

        Like ``np.savez``, ``.npz`` is appended when ``path`` does not end with it.
        """
        self._check_fitted()
        params = self.get_params()
        rs = params["random_state"]
        if not (rs is None or (isinstance(rs, (int, np.integer)) and not isinstance(rs, bool))):
            params["random_state"] = None   # generators are not serialisable; only recorded as None
        elif rs is not None:
            params["random_state"] = int(rs)
        meta = {
            "format": FORMAT_NAME, "version": FORMAT_VERSION, "params": params,
            "n_iter": int(self.n_iter_), "stop_reason": str(self.stop_reason_),
        }
        path = Path(os.fspath(path))
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        arrays = {
            "coefs_hidden": self.coefs_hidden_, "intercepts_hidden": self.intercepts_hidden_,
            "coefs_out": self.coefs_out_, "intercept_out": self.intercept_out_,
            "x_min": self.x_min_, "x_max": self.x_max_, "y_min": self.y_min_, "y_max": self.y_max_,
            "loss": self.loss_, "validation_loss": self.validation_loss_,
        }
        arrays = {k: np.asarray(v, dtype=np.float64) for k, v in arrays.items()}
        from ..io import atomic_open

        with atomic_open(path, "wb") as fh:
            np.savez(fh, meta=np.array(json.dumps(meta, sort_keys=True)), **arrays)
        return path

    @classmethod
    def load(cls, path) -> "FrictionNN":
        """Read a file written by :meth:`save` (``allow_pickle=False``); ValueError otherwise."""
        if not isinstance(path, (str, os.PathLike)):
            raise TypeError(f"FrictionNN.load: path must be a str or os.PathLike, got {type(path).__name__}")
        path = os.fspath(path)
        if not os.path.exists(path):
            raise FileNotFoundError(errno.ENOENT, "no such file", path)
        from ..io import load_npz_safe

        # bounded: sizes checked from the zip directory before inflating; a flipped byte, a bad CRC,
        # truncation or pickled content is a one-line ValueError
        try:
            arrays = load_npz_safe(path, max_bytes=MAX_FILE_BYTES, kind="FrictionNN .npz")
        except ValueError as exc:
            why = str(exc).removeprefix(f"{path}: ")
            raise ValueError(f"FrictionNN.load: {path!r} is not a FrictionNN .npz file ({why})") from None
        for key in ["meta", *cls._ARRAYS]:
            if key not in arrays:
                raise ValueError(f"FrictionNN.load: {path!r} lacks key {key!r}")
        meta_arr = arrays.pop("meta")
        if meta_arr.shape != () or meta_arr.dtype.kind != "U":
            raise ValueError(f"FrictionNN.load: key 'meta' must be a 0-d unicode array, got dtype {meta_arr.dtype}, shape {meta_arr.shape}")
        try:
            meta = json.loads(str(meta_arr))
        except (json.JSONDecodeError, RecursionError) as exc:
            raise ValueError(f"FrictionNN.load: key 'meta' is not valid JSON ({exc})") from None
        if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
            raise ValueError(f"FrictionNN.load: key 'meta' does not describe a {FORMAT_NAME} file")
        if meta.get("version") != FORMAT_VERSION:
            raise ValueError(f"FrictionNN.load: unsupported format version {_short(meta.get('version'))} "
                             f"(this code reads {FORMAT_VERSION})")
        params = meta.get("params")
        if not isinstance(params, dict) or set(params) - set(cls._get_param_names()):
            raise ValueError(f"FrictionNN.load: key 'meta' has invalid params {_short(params)}")
        n_iter = meta.get("n_iter", 0)
        if isinstance(n_iter, bool) or not isinstance(n_iter, int) or not 0 <= n_iter < 2**31:
            raise ValueError(f"FrictionNN.load: meta.n_iter must be an integer in [0, 2^31), got {_short(n_iter)}")
        rs = params.get("random_state")
        if not (rs is None or (isinstance(rs, int) and not isinstance(rs, bool) and 0 <= rs < 2**32)):
            raise ValueError(f"FrictionNN.load: meta.params.random_state must be null or an integer in [0, 2^32), "
                             f"got {_short(rs)}")
        for key in cls._ARRAYS:
            if arrays[key].dtype.kind not in "fiu":
                raise ValueError(f"FrictionNN.load: key {key!r} must be a float array, got dtype {arrays[key].dtype}")
        H = arrays["coefs_hidden"].shape[0] if arrays["coefs_hidden"].ndim == 2 else -1
        for key, shape in cls._ARRAYS.items():
            want = shape(H)
            if H < 1 or arrays[key].shape != want:
                raise ValueError(f"FrictionNN.load: key {key!r} must have shape {shape('H')}, got {arrays[key].shape}")
            arrays[key] = arrays[key].astype(np.float64)
            if key not in ("loss", "validation_loss") and not np.all(np.isfinite(arrays[key])):
                raise ValueError(f"FrictionNN.load: key {key!r} must be finite")
        if np.any(arrays["x_max"] <= arrays["x_min"]) or not arrays["y_max"] > arrays["y_min"]:
            raise ValueError("FrictionNN.load: keys 'x_max'/'y_max' must exceed 'x_min'/'y_min'")
        est = cls(**params)
        try:
            if est._validate_hyper()[0] != H:
                raise ValueError(f"hidden_units = {_short(est.hidden_units)} but the weights have {H} hidden units")
        except (ValueError, TypeError, OverflowError) as exc:
            raise ValueError(f"FrictionNN.load: meta.params: {str(exc)[:200]}") from None
        est.coefs_hidden_ = arrays["coefs_hidden"]
        est.intercepts_hidden_ = arrays["intercepts_hidden"]
        est.coefs_out_ = arrays["coefs_out"]
        est.intercept_out_ = float(arrays["intercept_out"])
        est.x_min_, est.x_max_ = arrays["x_min"], arrays["x_max"]
        est.y_min_, est.y_max_ = float(arrays["y_min"]), float(arrays["y_max"])
        est.loss_ = float(arrays["loss"])
        est.validation_loss_ = float(arrays["validation_loss"])
        est.n_iter_ = n_iter
        est.stop_reason_ = str(meta.get("stop_reason", ""))[:200]
        est.n_features_in_ = N_INPUTS
        return est


def _same(a, b):
    try:
        return bool(a == b) and type(a) is type(b)
    except Exception:   # arrays, generators
        return a is b


def _scale_inputs(X, x_min, x_max):
    """mapminmax to [-1, 1] with the clamp of the module docstring (same formula as the kernel)."""
    Xs = (X - x_min) * (2.0 / (x_max - x_min)) - 1.0
    return np.clip(Xs, -INPUT_CLAMP, INPUT_CLAMP)


def _train_lm(theta0, Xt, yt, Xv, yv, H, max_iter, tol, max_fail):
    """One LM run; returns (theta, n_iter, stop_reason)."""
    use_val = Xv.shape[0] > 0
    st = {"it": 0, "last": None, "J": None, "best": math.inf, "best_theta": theta0.copy(),
          "fails": 0, "cur": theta0.copy()}

    def fun(theta):
        return lm_residuals(theta, Xt, yt, H)

    def jac(theta):
        # MINPACK evaluates the Jacobian once per LM iteration, at the accepted iterate; scipy adds
        # one more call at the solution (same point: bookkeeping skipped).
        if st["last"] is not None and np.array_equal(theta, st["last"]):
            return st["J"]
        st["it"] += 1
        st["last"] = theta.copy()
        st["cur"] = st["last"]
        if st["it"] > max_iter + 1:    # +1: the first call is at theta0 (iteration 0)
            raise _MaxIter
        if use_val:
            mse = float(np.mean(lm_residuals(theta, Xv, yv, H) ** 2))
            if mse < st["best"]:
                st["best"], st["best_theta"], st["fails"] = mse, st["last"], 0
            else:
                st["fails"] += 1
                if st["fails"] >= max_fail:
                    raise _EarlyStop
        st["J"] = lm_jacobian(theta, Xt, H)
        return st["J"]

    try:
        res = least_squares(fun, theta0, jac=jac, method="lm", ftol=tol, xtol=tol, gtol=tol,
                            max_nfev=20 * (max_iter + 1))
        theta = res.x
        reason = f"converged ({res.message})" if res.status > 0 else "max_nfev"
    except _MaxIter:
        theta, reason = st["cur"], "max_iter"
    except _EarlyStop:
        theta, reason = st["best_theta"], "early_stopping"
    n_iter = max(st["it"] - 1, 0)
    if use_val and reason != "early_stopping":
        # return the best-validation weights, as MATLAB does
        mse = float(np.mean(lm_residuals(theta, Xv, yv, H) ** 2))
        if st["best"] < mse:
            theta = st["best_theta"]
    return np.array(theta, dtype=np.float64), min(n_iter, max_iter), reason


# ============================================================================ training data
@kernel
def _integrate_bristle(m, joint, v_seq, dt, z_mean_out, zdot_mean_out):
    """Exact LuGre bristle update (friction.lugre_step) along ``v_seq`` for one joint, z(0) = 0."""
    n = m.sigma0.shape[0]
    v = np.zeros(n)
    z = np.zeros(n)
    zn = np.zeros(n)
    zm = np.zeros(n)
    zd = np.zeros(n)
    for k in range(v_seq.shape[0]):
        v[joint] = v_seq[k]
        lugre_step(m, v, z, dt, zn, zm, zd)
        z_mean_out[k] = zm[joint]
        zdot_mean_out[k] = zd[joint]
        z[joint] = zn[joint]


def _first_order(x, dt, tau):
    """Causal first-order low-pass (exact discretisation), y(0) = x(0)."""
    from scipy.signal import lfilter
    a = math.exp(-dt / tau)
    y, _ = lfilter([1.0 - a], [1.0, -a], x, zi=[a * x[0]])
    return y


def _excitation(rng, N, dt, v_max):
    """Velocity excitation [rad/s] of N samples (see :func:`lugre_training_data`)."""
    T = N * dt
    t = np.arange(N) * dt
    # broadband part: multisine (random phases) + slow chirp + filtered random steps
    freqs = np.geomspace(0.05, 5.0, 12)
    phases = rng.uniform(0.0, 2.0 * np.pi, freqs.size)
    amps = rng.uniform(0.5, 1.0, freqs.size) / np.sqrt(1.0 + freqs)
    ms = np.zeros(N)
    for a, f, ph in zip(amps, freqs, phases):
        ms += a * np.sin(2.0 * np.pi * f * t + ph)
    ms /= np.max(np.abs(ms))
    f0, f1 = 0.02, 2.0
    chirp = np.sin(2.0 * np.pi * (f0 * t + 0.5 * (f1 - f0) * t * t / T) + rng.uniform(0.0, 2.0 * np.pi))
    steps = np.empty(N)
    i = 0
    while i < N:
        L = max(1, int(rng.uniform(0.1, 0.8) / dt))
        steps[i:i + L] = rng.uniform(-1.0, 1.0)
        i += L
    steps = _first_order(steps, dt, 0.05)
    broad = ms + 0.5 * chirp + 0.7 * steps
    broad *= v_max / np.max(np.abs(broad))

    # segments: sliding (broadband), dwell near v = 0 with pre-sliding micro-motion, slow crossings
    v = np.empty(N)
    sliding = np.zeros(N, dtype=bool)
    i = 0
    while i < N:
        L = min(N - i, max(1, int(rng.uniform(0.4, 1.6) / dt)))
        kind = rng.choice(3, p=[0.6, 0.2, 0.2])
        tt = np.arange(L) * dt
        if kind == 0:
            v[i:i + L] = broad[i:i + L]
            sliding[i:i + L] = True
        elif kind == 1:
            # dwell: rest (1/3 of dwells) or micro-oscillation with displacement amplitude
            # A / (2 pi f) below the bristle break-away deflection (pre-sliding)
            A = 0.0 if rng.uniform() < 1.0 / 3.0 else rng.uniform(1e-3, 3e-2)
            f = rng.uniform(0.5, 5.0)
            v[i:i + L] = A * np.sin(2.0 * np.pi * f * tt + rng.uniform(0.0, 2.0 * np.pi))
        else:
            a = rng.uniform(0.02, 0.5) * v_max / 3.0 * rng.choice([-1.0, 1.0])
            v[i:i + L] = a * (1.0 - 2.0 * tt / max(tt[-1], dt))
        i += L
    v = _first_order(v, dt, 0.01)
    # the sliding segments reach max |v| = v_max exactly (after the filter); if there are none
    # (very short records) nothing is rescaled, so dwell/crossing amplitudes keep their meaning
    if np.any(sliding):
        peak = np.max(np.abs(v[sliding]))
        if peak > 0.0:
            v *= v_max / peak
    return np.clip(v, -v_max, v_max)


def lugre_training_data(lugre: LuGre, joint: int = 0, duration: float = 20.0, dt: float = 1e-4,
                        seed: int = 0, v_max: float = 3.0, max_samples: int | None = None):
    """LuGre training data ``(X, y)`` for one joint: ``X = [z, zdot, v]`` (k, 3), ``y`` (k,) [N m].

    Excitation (all from ``np.random.default_rng(seed)``): the time axis is cut into segments of
    0.4-1.6 s, each of one kind -- *sliding* (60 %): a broadband signal = 12-tone multisine
    (0.05-5 Hz, random phases) + slow linear chirp (0.02 -> 2 Hz) + random steps (0.1-0.8 s
    holds) low-passed at 50 ms; *dwell* (20 %): rest, or a micro-oscillation of 1e-3..3e-2 rad/s
    at 0.5-5 Hz whose displacement stays inside the bristle (pre-sliding); *slow crossing* (20 %):
    a linear ramp through v = 0 from +-(0.02..0.5) v_max/3.  The concatenation is low-passed at
    10 ms and scaled so that the sliding segments peak at exactly |v| = ``v_max`` (then clipped
    to +-v_max; a record without a sliding segment is not rescaled).

    The bristle state starts at z = 0 and is integrated with the exact update of
    :func:`fitsmc.friction.lugre_step` (what :meth:`LuGre.step` calls) with v held over each
    ``dt``.  Per step, ``X`` holds the step means ``z_mean``, ``zdot_mean`` and the held ``v``,
    and ``y = sigma0 z_mean + sigma1 zdot_mean + sigma2 v`` -- exactly the torque the plant holds
    over that step.  (The target is therefore *linear* in X; the net has to learn that linear map
    over the visited region, and saturates outside it.)  ``max_samples`` decimates by a constant
    stride ``ceil(N / max_samples)``, starting at the first step.

    Input modes: the same data serve the 'paper' mode (X from the plant's z, zdot) and the
    'observer' mode (X from a LuGre copy driven by the estimated velocity): during training the
    copy is driven by the true v, so both coincide; they differ only in closed loop.
    """
    if not isinstance(lugre, LuGre):
        raise ValueError(f"lugre must be a fitsmc.friction.LuGre, got {type(lugre).__name__}")
    if isinstance(joint, bool) or not isinstance(joint, (int, np.integer)) or not 0 <= joint < lugre.n:
        raise ValueError(f"joint must be an integer in [0, {lugre.n}), got {joint!r}")
    joint = int(joint)
    if lugre.enabled[joint] == 0.0:
        raise ValueError(f"joint {joint} is frictionless (enabled=False): nothing to train")
    for name, val in (("duration", duration), ("dt", dt), ("v_max", v_max)):
        if isinstance(val, bool) or not isinstance(val, (int, float, np.floating)) or not (math.isfinite(val) and val > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {val!r}")
    N = int(round(duration / dt))
    if N < 2:
        raise ValueError(f"duration / dt must give at least 2 steps, got {N}")
    if max_samples is not None:
        max_samples = _check_int("max_samples", max_samples, 1)
    rng = np.random.default_rng(seed)
    v = _excitation(rng, N, float(dt), float(v_max))
    zm = np.empty(N)
    zd = np.empty(N)
    _integrate_bristle(lugre.model, joint, v, float(dt), zm, zd)
    s0, s1, s2 = lugre.sigma0[joint], lugre.sigma1[joint], lugre.sigma2[joint]
    y = s0 * zm + s1 * zd + s2 * v
    X = np.column_stack([zm, zd, v])
    if max_samples is not None and N > max_samples:
        stride = -(-N // max_samples)
        X, y = X[::stride], y[::stride]
    return np.ascontiguousarray(X), np.ascontiguousarray(y)


def train_default(lugre: LuGre, joint: int = 0, seed: int = 0, *, duration: float = 20.0,
                  dt: float = 1e-4, v_max: float = 3.0, max_samples: int = 5000,
                  **estimator_params) -> FrictionNN:
    """Fit the default 3-10-1 net on :func:`lugre_training_data` (used by the simulator).

    ``seed`` seeds both the excitation and the estimator (``random_state``); remaining keywords
    go to :class:`FrictionNN`.  ~5,000 decimated samples keep it well under 5 s.
    """
    X, y = lugre_training_data(lugre, joint=joint, duration=duration, dt=dt, seed=seed,
                               v_max=v_max, max_samples=max_samples)
    params = dict(random_state=seed)
    params.update(estimator_params)
    return FrictionNN(**params).fit(X, y)
