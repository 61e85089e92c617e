"""The friction-network estimator class (scikit-learn contract): hyper-parameters, fit, predict.

Per joint, a 3-H-1 feed-forward net estimates the LuGre friction torque ``T_F`` from the inputs
``X = [z, zdot, v]`` (Eq. 23).  Training: :mod:`.training`; packed form for the kernels:
:mod:`.packed`; files: :mod:`.files`.
"""

from __future__ import annotations

import inspect
import math
from pathlib import Path

import numpy as np

from ... import checks
from . import files as _files
from .packed import N_INPUTS, packed_layout, scale_inputs as _scale_inputs, tansig, validate_packed
from .training import _minmax, _n_params, _split_theta, _train_lm, lm_residuals

__all__ = ["FrictionNN", "NotFittedError"]


class NotFittedError(ValueError, AttributeError):
    """The estimator is used before :meth:`FrictionNN.fit` (as scikit-learn's NotFittedError)."""





class FrictionNN:
    """3-H-1 tansig/linear net for the LuGre friction torque (scikit-learn estimator contract).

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
        H = checks.integer("hidden_units", self.hidden_units, 1)
        max_iter = checks.integer("max_iter", self.max_iter, 1)
        tol = self.tol
        if isinstance(tol, bool) or not isinstance(tol, (int, float, np.floating)) or not (
                math.isfinite(tol) and tol >= np.finfo(np.float64).eps):
            raise ValueError(f"tol must be a finite float >= machine epsilon (2.2e-16), got {tol!r}")
        if self.scaling not in ("minmax", "none"):
            raise ValueError(f"scaling must be 'minmax' or 'none', got {self.scaling!r}")
        if self.init not in ("nguyen-widrow", "normal"):
            raise ValueError(f"init must be 'nguyen-widrow' or 'normal', got {self.init!r}")
        n_restarts = checks.integer("n_restarts", self.n_restarts, 1)
        vf = self.validation_fraction
        if isinstance(vf, bool) or not isinstance(vf, (int, float, np.floating)) or not (0.0 <= vf < 0.5):
            raise ValueError(f"validation_fraction must be a float in [0, 0.5), got {vf!r}")
        max_fail = checks.integer("max_fail", self.max_fail, 1)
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
        """Hidden-layer outputs P (k, H) (Eq. 23): tansig of the scaled input."""
        self._check_fitted()
        X = self._check_X(X)
        Xs = _scale_inputs(X, self.x_min_, self.x_max_)
        return tansig(Xs @ self.coefs_hidden_.T + self.intercepts_hidden_)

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
    def save(self, path) -> Path:
        """Write an ``.npz`` (plain float arrays + JSON ``meta``); returns the path written.

        Like ``np.savez``, ``.npz`` is appended when ``path`` does not end with it.
        Format: :mod:`fitsmc.estimator.nn.files`.
        """
        return _files.save(self, path)

    @classmethod
    def load(cls, path) -> "FrictionNN":
        """Read a file written by :meth:`save` (``allow_pickle=False``); ValueError otherwise."""
        return _files.load(cls, path)


def _same(a, b):
    try:
        return bool(a == b) and type(a) is type(b)
    except Exception:   # arrays, generators
        return a is b


