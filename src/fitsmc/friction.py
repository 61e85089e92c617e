"""Friction block of Fig. 2: the LuGre dynamic friction model per joint (Eqs. 6-9, Table 2).

Paper symbols -> names: z_F (r_z in Eq. 10) -> ``z`` [rad], omega (joint velocity) -> ``v``
[rad/s], sigma_0/1/2 -> ``sigma0``/``sigma1``/``sigma2``, tau_c -> ``tau_coulomb``, tau_s ->
``tau_static``, omega_s -> ``omega_stribeck``.

    dz/dt = v - sigma0 |v| z / g(v)                                   (Eq. 6)
    T_F   = sigma0 z + sigma1 dz/dt + sigma2 v                          (Eq. 8)
    g(v)  = tau_c + (tau_s - tau_c) exp(-|v / omega_s|^k)               (Eq. 9, k = 1 as printed)

Exact bristle update
--------------------
With ``v`` held over a step ``h`` (as MuJoCo does for its LuGre actuator), Eq. 6 is linear in
``z``: ``dz/dt = v - a z`` with ``a = sigma0 |v| / g(v) >= 0``.  Its exact solution is::

    z(h) = z0 + (v - a z0) h phi1(a h),       phi1(x) = (1 - e^-x) / x,   phi1(0) = 1

and the mean of ``z`` over the step is ``z0 + (v - a z0) h phi2(a h)`` with
``phi2(x) = (x - 1 + e^-x) / x^2``, ``phi2(0) = 1/2``.  Both are evaluated with ``expm1`` and a
series near 0, so ``v = 0`` divides by nothing and the stiff bristle (a up to ~4e3 1/s at
10 rad/s with Table 2) never limits the step.  The plant (:mod:`fitsmc.plant`) holds
``sigma0 z_mean + sigma1 dz_mean + sigma2 v`` over the step, with ``v`` the end-of-step velocity
of an implicit solve that uses the slope of this torque in ``v`` (:func:`lugre_held`).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ._jit import kernel


class LuGreModel(NamedTuple):
    """Packed per-joint LuGre parameters for kernels (each an (n,) float64 array)."""

    sigma0: np.ndarray
    sigma1: np.ndarray
    sigma2: np.ndarray
    tau_coulomb: np.ndarray
    tau_static: np.ndarray
    omega_stribeck: np.ndarray
    exponent: np.ndarray
    enabled: np.ndarray   # 1.0 = LuGre on this joint, 0.0 = frictionless


class PassivityWarning(UserWarning):
    """LuGre parameters that violate the passivity condition of Astrom & Canudas-de-Wit (2008)."""


def _per_joint(name, value, n, dtype, what="a number") -> np.ndarray:
    """``value`` broadcast to (n,) as ``dtype``, or a ValueError naming ``name``."""
    try:
        return np.broadcast_to(np.asarray(value, dtype=dtype), (n,)).copy()
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {what} or {n} of them (one per joint), got {value!r}") from None


# Table 2 of the paper, same set on every joint
TABLE2 = dict(
    sigma0=2750.0, sigma1=45.2, sigma2=1.819, tau_static=8.875, tau_coulomb=6.975275,
    omega_stribeck=6.109e-2, exponent=1.0,
)


@dataclass(frozen=True, eq=False)
class LuGre:
    """Per-joint LuGre friction (Eqs. 6-9); defaults are the paper's Table 2 on every joint.

    Parameters
    ----------
    n : int
        Number of joints.
    sigma0, sigma1, sigma2 : float or (n,) array
        Bristle stiffness [N m/rad], bristle damping [N m s/rad], viscous coefficient [N m s/rad].
    tau_coulomb, tau_static : float or (n,) array
        Coulomb and static (stiction) torque [N m]; ``tau_static >= tau_coulomb > 0``, and
        ``tau_coulomb`` at least the smallest normal float (2.2e-308): the held friction
        (:func:`lugre_held`) multiplies by ``1 / g`` with ``g >= tau_coulomb``, which overflows
        for a subnormal ``g``.
    omega_stribeck : float or (n,) array
        Stribeck velocity [rad/s] > 0.
    exponent : float or (n,) array
        Stribeck exponent k in Eq. 9; 1 as printed, 2 is the common form.
    enabled : bool or (n,) array of bool
        False on a joint makes it frictionless.
    """

    n: int
    sigma0: object = TABLE2["sigma0"]
    sigma1: object = TABLE2["sigma1"]
    sigma2: object = TABLE2["sigma2"]
    tau_coulomb: object = TABLE2["tau_coulomb"]
    tau_static: object = TABLE2["tau_static"]
    omega_stribeck: object = TABLE2["omega_stribeck"]
    exponent: object = TABLE2["exponent"]
    enabled: object = True

    def __post_init__(self):
        if isinstance(self.n, bool) or not isinstance(self.n, (int, np.integer)) or self.n < 1:
            raise ValueError(f"friction n must be an integer >= 1, got {self.n!r}")
        n = int(self.n)
        rules = {
            "sigma0": (0.0, False), "sigma1": (0.0, True), "sigma2": (0.0, True),
            # 1 / g (g >= tau_coulomb) must be finite in lugre_held: at least the smallest normal float
            "tau_coulomb": (float(np.finfo(np.float64).tiny), True), "tau_static": (0.0, False),
            "omega_stribeck": (0.0, False),
            "exponent": (0.0, False),
        }
        for key, (lo, closed) in rules.items():
            arr = _per_joint(f"friction.{key}", getattr(self, key), n, np.float64)
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"friction.{key} must be finite, got {arr.tolist()}")
            bad = arr < lo if closed else arr <= lo
            if np.any(bad):
                rng = f">= {lo}" if closed else f"> {lo}"
                raise ValueError(f"friction.{key} must be {rng}, got {arr.tolist()}")
            arr.setflags(write=False)
            object.__setattr__(self, key, arr)
        if np.any(self.tau_static < self.tau_coulomb):
            raise ValueError(
                f"friction.tau_static must be >= friction.tau_coulomb, got {self.tau_static.tolist()} < {self.tau_coulomb.tolist()}")
        if not all(isinstance(e, (bool, np.bool_)) for e in np.atleast_1d(np.asarray(self.enabled, dtype=object)).ravel()):
            raise TypeError(f"friction.enabled must be true/false or {n} of them, got {self.enabled!r}")
        en = _per_joint("friction.enabled", self.enabled, n, bool, "true/false").astype(np.float64)
        en.setflags(write=False)
        object.__setattr__(self, "enabled", en)
        object.__setattr__(self, "n", n)
        object.__setattr__(self, "_model", LuGreModel(
            self.sigma0, self.sigma1, self.sigma2, self.tau_coulomb, self.tau_static,
            self.omega_stribeck, self.exponent, self.enabled))

    @property
    def model(self) -> LuGreModel:
        """Packed tuple for kernels."""
        return self._model

    # ------------------------------------------------------------------ physics API
    def g(self, v) -> np.ndarray:
        """Stribeck curve g(v) [N m] (Eq. 9), per joint; ``v`` has shape (n,) or (k, n)."""
        v = self._v(v)
        return self.tau_coulomb + (self.tau_static - self.tau_coulomb) * np.exp(-np.abs(v / self.omega_stribeck) ** self.exponent)

    def steady_state(self, v) -> np.ndarray:
        """Steady-state friction torque ``sign(v) g(v) + sigma2 v`` [N m] at constant ``v``."""
        v = self._v(v)
        return (np.sign(v) * self.g(v) + self.sigma2 * v) * self.enabled

    def z_steady(self, v) -> np.ndarray:
        """Steady bristle deflection ``sign(v) g(v) / sigma0`` [rad]."""
        v = self._v(v)
        return np.sign(v) * self.g(v) / self.sigma0

    def z_bound(self) -> np.ndarray:
        """Invariant bound |z| <= tau_static / sigma0 [rad] (holds if it holds at t = 0)."""
        return self.tau_static / self.sigma0

    def zdot(self, v, z) -> np.ndarray:
        """Bristle rate dz/dt (Eq. 6) [rad/s], 0 on frictionless joints; ``v``, ``z`` (n,) or (k, n).

        Computed by the kernel :func:`lugre_zdot` (Eq. 6 is coded once, in :func:`bristle_rate`).
        """
        v, z = np.broadcast_arrays(self._v(v), self._v(z, "z"))
        out = np.empty(v.shape)
        rows_v = np.ascontiguousarray(v.reshape(-1, self.n))
        rows_z = np.ascontiguousarray(z.reshape(-1, self.n))
        rows = out.reshape(-1, self.n)
        for k in range(rows.shape[0]):
            lugre_zdot(self._model, rows_v[k], rows_z[k], rows[k])
        return out

    def torque(self, v, z) -> np.ndarray:
        """Instantaneous friction torque (Eq. 8) [N m]."""
        v = self._v(v)
        z = self._v(z, "z")
        return (self.sigma0 * z + self.sigma1 * self.zdot(v, z) + self.sigma2 * v) * self.enabled

    def step(self, v, z, dt: float):
        """Exact bristle update over ``dt`` with ``v`` held.

        Returns ``(z_new, z_mean, zdot_mean)``; the torque held over the step is
        ``sigma0 z_mean + sigma1 zdot_mean + sigma2 v``.
        """
        v = np.ascontiguousarray(self._v(v), dtype=np.float64)
        z = np.ascontiguousarray(self._v(z, "z"), dtype=np.float64)
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite number > 0 s, got {dt!r}")
        zn = np.empty(self.n)
        zm = np.empty(self.n)
        zd = np.empty(self.n)
        lugre_step(self.model, v, z, float(dt), zn, zm, zd)
        return zn, zm, zd

    def passivity_margin(self) -> np.ndarray:
        """``sigma2 - sigma1 (tau_s - tau_c) / tau_c`` per joint; negative = not passive."""
        return self.sigma2 - self.sigma1 * (self.tau_static - self.tau_coulomb) / self.tau_coulomb

    def check_passivity(self, warn: bool = True) -> bool:
        """Passivity condition sigma2 > sigma1 (tau_s - tau_c) / tau_c.

        Astrom & Canudas-de-Wit, "Revisiting the LuGre friction model", IEEE CSM 2008, Eq. (7)
        (as implemented in SchapplM/robotics-toolbox ``LuGre_check_parameter_passivity.m``).
        Table 2 violates it (45.2 * 1.8997 / 6.9753 = 12.31 > 1.819): the friction block can
        then inject energy in pre-sliding transients.  Reported as a :class:`PassivityWarning`,
        never an error, so the paper's values stay usable.
        """
        margin = self.passivity_margin()
        ok = bool(np.all((margin > 0) | (self.enabled == 0)))
        if not ok and warn:
            bad = [i for i in range(self.n) if margin[i] <= 0 and self.enabled[i]]
            need = (self.sigma1 * (self.tau_static - self.tau_coulomb) / self.tau_coulomb)[bad]
            warnings.warn(
                f"LuGre parameters are not passive on joints {bad}: sigma2 = {self.sigma2[bad].tolist()} "
                f"<= sigma1 (tau_s - tau_c)/tau_c = {np.round(need, 4).tolist()} N m s/rad "
                "(Astrom & Canudas-de-Wit 2008); kept as given",
                PassivityWarning, stacklevel=2)
        return ok

    def _v(self, v, name="v"):
        a = np.asarray(v)
        if a.dtype.kind not in "iuf":
            raise TypeError(f"{name} must be real numbers, got {type(v).__name__} of dtype {a.dtype}")
        a = a.astype(np.float64, copy=False)
        if a.shape[-1:] != (self.n,):
            raise ValueError(f"{name} must have last dimension {self.n}, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} must be finite, got {a.tolist()}")
        return a


# ----------------------------------------------------------------------------- kernels
@kernel(refcount=False)
def stribeck(m, i, v):
    """g(v) of joint i (Eq. 9) [N m]."""
    x = abs(v / m.omega_stribeck[i])
    k = m.exponent[i]
    if k == 1.0:
        e = np.exp(-x)
    elif k == 2.0:
        e = np.exp(-x * x)
    else:
        e = np.exp(-(x ** k))
    return m.tau_coulomb[i] + (m.tau_static[i] - m.tau_coulomb[i]) * e


@kernel(refcount=False)
def _phi12(x):
    """phi1(x) = (1 - e^-x)/x and phi2(x) = (x - 1 + e^-x)/x^2 for x >= 0, stable near 0."""
    if x < 1e-2:
        # Taylor series to O(x^5): truncation < x^6/720 < 2e-15 here, and no cancellation
        # (the closed form of phi2 loses log10(1/x) digits for small x)
        phi1 = 1.0 - x * (1.0 / 2 - x * (1.0 / 6 - x * (1.0 / 24 - x * (1.0 / 120 - x / 720.0))))
        phi2 = 0.5 - x * (1.0 / 6 - x * (1.0 / 24 - x * (1.0 / 120 - x * (1.0 / 720 - x / 5040.0))))
    else:
        em = -np.expm1(-x)          # 1 - e^-x, accurate for small x
        ix = 1.0 / x
        phi1 = em * ix
        phi2 = (x - em) * ix * ix
    return phi1, phi2


@kernel(refcount=False)
def lugre_step(m, v, z, dt, z_new, z_mean, zdot_mean):
    """Exact LuGre bristle update over ``dt`` with ``v`` held (see module docstring)."""
    n = v.shape[0]
    for i in range(n):
        if m.enabled[i] == 0.0:
            z_new[i] = z[i]
            z_mean[i] = z[i]
            zdot_mean[i] = 0.0
            continue
        vi = v[i]
        g = stribeck(m, i, vi)
        a = m.sigma0[i] * abs(vi) / g
        phi1, phi2 = _phi12(a * dt)
        r = vi - a * z[i]
        z_new[i] = z[i] + r * dt * phi1
        z_mean[i] = z[i] + r * dt * phi2
        zdot_mean[i] = r * phi1


@kernel(forceinline=True, refcount=False)
def _phi12_d(x):
    """phi1, phi2 of :func:`_phi12` and their derivatives phi1'(x), phi2'(x) for x >= 0.

    phi1' = (e^-x - phi1) / x and phi2' = (phi1 - 2 phi2) / x; below 1e-2 their Taylor series
    (the closed forms cancel there): phi1' = -1/2 + x/3 - x^2/8 + x^3/30 - x^4/144 + ...,
    phi2' = -1/6 + x/12 - x^2/40 + x^3/180 - x^4/1008 + ...  One transcendental call at most.
    """
    if x < 1e-2:
        phi1 = 1.0 - x * (1.0 / 2 - x * (1.0 / 6 - x * (1.0 / 24 - x * (1.0 / 120 - x / 720.0))))
        phi2 = 0.5 - x * (1.0 / 6 - x * (1.0 / 24 - x * (1.0 / 120 - x * (1.0 / 720 - x / 5040.0))))
        d1 = -0.5 + x * (1.0 / 3 - x * (1.0 / 8 - x * (1.0 / 30 - x * (1.0 / 144 - x / 840.0))))
        d2 = -1.0 / 6 + x * (1.0 / 12 - x * (1.0 / 40 - x * (1.0 / 180 - x * (1.0 / 1008 - x / 6720.0))))
    else:
        em = -np.expm1(-x)          # 1 - e^-x
        ix = 1.0 / x
        phi1 = em * ix
        phi2 = (x - em) * ix * ix
        d1 = (1.0 - em - phi1) * ix
        d2 = (phi1 - 2.0 * phi2) * ix
    return phi1, phi2, d1, d2


@kernel(forceinline=True, refcount=False)
def lugre_held(m, i, v, z0, dt):
    """Joint ``i`` over a step ``dt`` with ``v`` held: ``(z_new, T_held, dT_held/dv)``.

    ``T_held = sigma0 z_mean + sigma1 zdot_mean + sigma2 v`` [N m] is the mean of Eq. 8 over the
    exact bristle update of :func:`lugre_step` (same formulas), and ``dT_held/dv`` [N m s/rad]
    its derivative in ``v`` with ``z0`` fixed, for the implicit plant step
    (:mod:`fitsmc.plant`).  With ``r = v - a z0``, ``a = sigma0 |v| / g(v)``, ``x = a dt``::

        T_held = sigma0 z0 + r S(x) + sigma2 v,     S = sigma0 dt phi2(x) + sigma1 phi1(x)
        dT/dv  = (1 - a' z0) S + r dt a' S'(x) + sigma2
        a'     = sigma0 sign(v) (1/g + (tau_s - tau_c) k |v/omega_s|^k e^{-|v/omega_s|^k} / g^2)

    At ``v = 0`` the kink of ``|v|`` is resolved with sign(0) = 0: ``dT/dv = sigma0 dt/2 +
    sigma1 + sigma2``, the pre-sliding (stick) stiffness and damping of the step.
    """
    if m.enabled[i] == 0.0:
        return z0, 0.0, 0.0
    xk, e, ig, a, phi1, phi2, d1, d2 = lugre_velocity_terms(m, i, v, dt)
    return lugre_held_from_terms(m, i, v, z0, dt, xk, e, ig, a, phi1, phi2, d1, d2)


#: rows of the cache of :func:`lugre_held_cached`: the velocity, then :func:`lugre_velocity_terms`
LUGRE_CACHE_ROWS = 9


@kernel(forceinline=True, refcount=False)
def lugre_held_cached(m, i, v, z0, dt, cache):
    """:func:`lugre_held` that reuses its :func:`lugre_velocity_terms` when ``v`` is the velocity
    of the last call for joint ``i``: ``cache`` is (:data:`LUGRE_CACHE_ROWS`, n), row 0 that
    velocity (NaN, which equals nothing, for none), rows 1-8 its terms; updated on a miss.

    Bit for bit :func:`lugre_held`: the same terms of the same velocity.  The caller owns the
    cache for one friction model and one ``dt``; another model or step needs a NaN row 0 first."""
    if m.enabled[i] == 0.0:
        return z0, 0.0, 0.0
    if v == cache[0, i]:
        xk = cache[1, i]
        e = cache[2, i]
        ig = cache[3, i]
        a = cache[4, i]
        phi1 = cache[5, i]
        phi2 = cache[6, i]
        d1 = cache[7, i]
        d2 = cache[8, i]
    else:
        xk, e, ig, a, phi1, phi2, d1, d2 = lugre_velocity_terms(m, i, v, dt)
        cache[0, i] = v
        cache[1, i] = xk
        cache[2, i] = e
        cache[3, i] = ig
        cache[4, i] = a
        cache[5, i] = phi1
        cache[6, i] = phi2
        cache[7, i] = d1
        cache[8, i] = d2
    return lugre_held_from_terms(m, i, v, z0, dt, xk, e, ig, a, phi1, phi2, d1, d2)


@kernel(forceinline=True, refcount=False)
def lugre_velocity_terms(m, i, v, dt):
    """The part of :func:`lugre_held` that depends on the held velocity ``v`` (and ``dt``) only:
    ``(xk, e, ig, a, phi1, phi2, d1, d2)`` with ``xk = |v/omega_s|^k``, ``e = exp(-xk)``, ``ig =
    1/g(v)``, ``a = sigma0 |v| / g(v)`` and :func:`_phi12_d` of ``a dt``: both transcendental
    calls and the divisions.  The plant keeps them for the next step's predictor, which holds
    the very velocity the corrector ended at (:func:`fitsmc.plant.plant_solve`)."""
    s0 = m.sigma0[i]
    av = abs(v)
    # Eq. 9 with its exponential kept for a' (stribeck() computes the same g)
    xs = av / m.omega_stribeck[i]
    k = m.exponent[i]
    if k == 1.0:
        xk = xs
    elif k == 2.0:
        xk = xs * xs
    else:
        xk = xs ** k
    e = np.exp(-xk)
    dg = m.tau_static[i] - m.tau_coulomb[i]
    g = m.tau_coulomb[i] + dg * e
    ig = 1.0 / g
    a = s0 * av * ig
    x = a * dt
    phi1, phi2, d1, d2 = _phi12_d(x)
    return xk, e, ig, a, phi1, phi2, d1, d2


@kernel(forceinline=True, refcount=False)
def lugre_held_from_terms(m, i, v, z0, dt, xk, e, ig, a, phi1, phi2, d1, d2):
    """:func:`lugre_held` of an enabled joint from its :func:`lugre_velocity_terms` at ``v``."""
    s0 = m.sigma0[i]
    s1 = m.sigma1[i]
    k = m.exponent[i]
    dg = m.tau_static[i] - m.tau_coulomb[i]
    r = v - a * z0
    z_new = z0 + r * dt * phi1
    t_held = s0 * (z0 + r * dt * phi2) + s1 * (r * phi1) + m.sigma2[i] * v
    if v == 0.0:
        da = 0.0
    else:
        da = s0 * ig * (1.0 + dg * k * xk * e * ig)
        if v < 0.0:
            da = -da
    S = s0 * dt * phi2 + s1 * phi1
    dtdv = (1.0 - da * z0) * S + r * dt * da * (s0 * dt * d2 + s1 * d1) + m.sigma2[i]
    return z_new, t_held, dtdv


@kernel(refcount=False)
def bristle_torque(m, z_mean, zdot_mean, out):
    """Held bristle torque ``sigma0 z_mean + sigma1 zdot_mean`` [N m] (Eq. 8 without sigma2 v)."""
    for i in range(out.shape[0]):
        out[i] = (m.sigma0[i] * z_mean[i] + m.sigma1[i] * zdot_mean[i]) * m.enabled[i]


@kernel(refcount=False)
def bristle_rate(m, i, v, z):
    """Bristle rate dz/dt of joint ``i`` (Eq. 6) [rad/s]: ``v - sigma0 |v| z / g(v)``.

    The one statement of Eq. 6: the plant's truth rows and :meth:`LuGre.zdot` call it, and the
    nominal LuGre copies of the estimators its form :func:`bristle_rate_g`, with g(v) given.
    (The exact update :func:`lugre_step` and :func:`lugre_held` integrate the same equation
    written as ``v - a z``, ``a = sigma0 |v| / g``.)
    """
    return bristle_rate_g(m, i, v, z, stribeck(m, i, v))


@kernel(refcount=False)
def bristle_rate_g(m, i, v, z, g):
    """:func:`bristle_rate` with ``g = g(v)`` (Eq. 9) given, for a caller that has it already."""
    return v - m.sigma0[i] * abs(v) * z / g


@kernel(refcount=False)
def lugre_zdot(m, v, z, out):
    """Bristle rate (Eq. 6) per joint [rad/s]; 0 on frictionless joints."""
    for i in range(v.shape[0]):
        out[i] = bristle_rate(m, i, v[i], z[i]) * m.enabled[i]
