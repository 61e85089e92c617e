"""Offline training of the friction network: Levenberg-Marquardt with early stopping.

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
  weight) so the tansig "active regions" tile the scaled input cube; the linear output layer is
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
  of :func:`~fitsmc.estimator.nn.lugre_training_data`).  ``validation_fraction=0`` trains on everything.
* ``n_restarts`` independent initialisations (consecutive draws of one generator); the one with
  the lowest validation MSE (training MSE without validation) is kept.

Everything random comes from ``np.random.default_rng(random_state)``, and MINPACK is
deterministic, so two fits with the same ``random_state`` and data are bitwise identical.
"""

from __future__ import annotations

import math

import numpy as np

from .packed import N_INPUTS, tansig

__all__ = ["lm_residuals", "lm_jacobian"]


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
    P = tansig(Xs @ W1.T + b1)
    return P @ w2 + b2 - ys


def lm_jacobian(theta, Xs, hidden_units):
    """Analytic Jacobian (k, H (n_in + 2) + 1) of :func:`lm_residuals` w.r.t. ``theta``.

    With ``D = w2 (1 - P^2)``: d r / d W1[j, i] = D_j xs_i, d r / d b1_j = D_j,
    d r / d w2_j = P_j, d r / d b2 = 1.
    """
    k, n = Xs.shape
    H = hidden_units
    W1, b1, w2, _ = _split_theta(theta, H, n)
    P = tansig(Xs @ W1.T + b1)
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



def _minmax(a):
    """(min, max) of a 1-D array with the constant-column rule (unit gain: max = min + 2)."""
    lo, hi = float(np.min(a)), float(np.max(a))
    if not hi > lo:
        hi = lo + 2.0
    return lo, hi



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

    # imported here: scipy.optimize is only needed when a network is trained, not by every
    # ``import fitsmc`` (see fitsmc.metrics.tracking._trapezoid)
    from scipy.optimize import least_squares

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


