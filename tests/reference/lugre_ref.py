"""Independent pure-NumPy LuGre friction reference (Eqs. 6-9), scalar per call (tests only).

Nothing here calls :mod:`fitsmc.friction`.  With ``v`` held, Eq. 6 ``dz/dt = v - a z`` with
``a = sigma0 |v| / g(v)`` is a linear ODE whose solution relaxes exponentially to the steady
deflection ``z_ss = v / a = sign(v) g(v) / sigma0``::

    z(t)   = z_ss + (z0 - z_ss) exp(-a t)
    mean z = z_ss + (z0 - z_ss) (1 - exp(-a h)) / (a h)          over [0, h]
           = z0 + (z_ss - z0) psi(a h),   psi(x) = 1 - (1 - exp(-x)) / x
    mean dz/dt = (z(h) - z0) / h = (z_ss - z0) (1 - exp(-a h)) / h

``a = 0`` (``v = 0``, or ``sigma0 |v| / g`` underflowing) is its own branch: ``z`` moves as
``z0 + v t``.  ``1 - exp(-x)`` and ``psi`` are taken directly from ``math.exp`` for ``x >= 1e-2`` (relative
error ~1e-14) and from their Maclaurin series summed to 25 terms below, so the reference keeps
full precision without ``expm1`` and without the kernel's formulation through ``v - a z0``.
"""

from __future__ import annotations

import math

import numpy as np

from .twins import twin


def g(v, tau_c, tau_s, omega_s, k=1.0) -> float:
    """Stribeck curve g(v) = tau_c + (tau_s - tau_c) exp(-|v / omega_s|^k) (Eq. 9)."""
    return tau_c + (tau_s - tau_c) * math.exp(-(abs(v / omega_s) ** k))


def zdot(v, z, sigma0, tau_c, tau_s, omega_s, k=1.0) -> float:
    """dz/dt = v - sigma0 |v| z / g(v) (Eq. 6)."""
    return v - sigma0 * abs(v) * z / g(v, tau_c, tau_s, omega_s, k)


def torque(v, z, sigma0, sigma1, sigma2, tau_c, tau_s, omega_s, k=1.0) -> float:
    """T_F = sigma0 z + sigma1 dz/dt + sigma2 v (Eq. 8)."""
    return sigma0 * z + sigma1 * zdot(v, z, sigma0, tau_c, tau_s, omega_s, k) + sigma2 * v


def z_steady(v, sigma0, tau_c, tau_s, omega_s, k=1.0) -> float:
    """sign(v) g(v) / sigma0 [rad] (0 at v = 0)."""
    return float(np.sign(v)) * g(v, tau_c, tau_s, omega_s, k) / sigma0


def steady_state(v, sigma2, tau_c, tau_s, omega_s, k=1.0) -> float:
    """Steady friction torque at constant v: sign(v) g(v) + sigma2 v [N m]."""
    return float(np.sign(v)) * g(v, tau_c, tau_s, omega_s, k) + sigma2 * v


def one_minus_exp(x: float) -> float:
    """1 - exp(-x) for x >= 0 without expm1."""
    if x >= 1e-2:
        return 1.0 - math.exp(-x)
    # x - x^2/2! + x^3/3! - ...
    term = x
    s = 0.0
    for j in range(1, 26):
        s += term
        term *= -x / (j + 1)
    return s


def mean_gap(x: float) -> float:
    """psi(x) = 1 - (1 - exp(-x)) / x = x/2! - x^2/3! + x^3/4! - ... for x > 0."""
    if x >= 1e-2:
        return 1.0 - (1.0 - math.exp(-x)) / x
    term = x / 2.0
    s = 0.0
    for j in range(1, 26):
        s += term
        term *= -x / (j + 2)
    return s


@twin("estimator", "lugre_observer")
def step(v, z0, dt, sigma0, tau_c, tau_s, omega_s, k=1.0) -> tuple[float, float, float]:
    """Exact update over dt with v held: (z(dt), mean z, mean dz/dt).

    Written as ``z0 + (z_ss - z0) * weight`` so small changes are not lost against ``z0``.
    """
    a = sigma0 * abs(v) / g(v, tau_c, tau_s, omega_s, k)
    if a == 0.0:
        return z0 + v * dt, z0 + 0.5 * v * dt, float(v)
    zss = float(np.sign(v)) * g(v, tau_c, tau_s, omega_s, k) / sigma0
    x = a * dt
    om = one_minus_exp(x)
    z_end = z0 + (zss - z0) * om
    z_mean = z0 + (zss - z0) * mean_gap(x)
    zdot_mean = (zss - z0) * om / dt
    return z_end, z_mean, zdot_mean


def _mean_gap_slope(x: float) -> float:
    """psi'(x) = (1 - exp(-x) - x exp(-x)) / x^2 = 1/2 - 2x/3! + 3x^2/4! - ... for x > 0."""
    if x >= 1e-2:
        return (one_minus_exp(x) - x * math.exp(-x)) / (x * x)
    s = 0.0
    fact = 2.0                       # (j + 1)!
    for j in range(1, 26):
        s += (-1.0) ** (j + 1) * j * x ** (j - 1) / fact
        fact *= j + 2
    return s


def held(v, z0, dt, sigma0, sigma1, sigma2, tau_c, tau_s, omega_s, k=1.0) -> tuple[float, float, float]:
    """Over dt with v held: (z(dt), mean torque T = sigma0 mean z + sigma1 mean dz/dt + sigma2 v,
    dT/dv with z0 fixed), differentiated in the ``z_ss`` form of :func:`step`.

    With u = z_ss - z0, x = a dt, E = 1 - exp(-x), psi = 1 - E/x::

        T     = sigma0 (z0 + u psi) + sigma1 u E / dt + sigma2 v
        dT/dv = z_ss' (sigma0 psi + sigma1 E/dt) + u x' (sigma0 psi' + sigma1 exp(-x)/dt) + sigma2

    z_ss' = g_|v| / sigma0 and x' = dt sign(v) sigma0 (g - |v| g_|v|) / g^2, where g_|v| is the
    derivative of the Stribeck curve in |v|.  At v = 0 (a = 0): z moves as z0 + v t and
    dT/dv = sigma0 dt / 2 + sigma1 + sigma2.
    """
    z_end, z_mean, zdot_mean = step(v, z0, dt, sigma0, tau_c, tau_s, omega_s, k)
    t = sigma0 * z_mean + sigma1 * zdot_mean + sigma2 * v
    gv = g(v, tau_c, tau_s, omega_s, k)
    a = sigma0 * abs(v) / gv
    if a == 0.0:
        return z_end, t, sigma0 * dt / 2.0 + sigma1 + sigma2
    xs = abs(v / omega_s)
    g_abs = -(tau_s - tau_c) * k * xs ** (k - 1.0) * math.exp(-(xs ** k)) / omega_s
    zss = float(np.sign(v)) * gv / sigma0
    u = zss - z0
    x = a * dt
    E = one_minus_exp(x)
    psi = mean_gap(x)
    dx = dt * float(np.sign(v)) * sigma0 * (gv - abs(v) * g_abs) / (gv * gv)
    dt_dv = (g_abs / sigma0) * (sigma0 * psi + sigma1 * E / dt) \
        + u * dx * (sigma0 * _mean_gap_slope(x) + sigma1 * math.exp(-x) / dt) + sigma2
    return z_end, t, dt_dv
