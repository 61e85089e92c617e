"""The first JIT compiles each dynamics kernel once: the plant and the blocks share argument types.

numba compiles a kernel once per argument type.  A controller's nominal model reaches its kernel
as writable views of its packed parameters; the plant gets writable copies of its models
(:func:`fitsmc.plant.kernel_model`), so one compiled forward kinematics, CRBA, RNEA and
L D L^T solve serve both, and the plant's accuracy check (:func:`fitsmc.plant.check_step`)
reuses the plant's compiled :func:`~fitsmc.arm.dynamics.forward_dynamics`.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import fitsmc
from fitsmc import plant as pl
from fitsmc.arm import dynamics as dyn
from fitsmc.friction import LuGre
from fitsmc._jit import JIT_DISABLED

# runs in a fresh process: the test process itself calls the kernels with other types elsewhere
_PROBE = r"""
import json
from fitsmc.bench import kernel_scenario
from fitsmc.simulation import simulate
from fitsmc.arm import dynamics as dyn
from fitsmc import friction as fr
from fitsmc import plant as pl
arm, f, kw = kernel_scenario(t_final=0.002)
simulate(arm, f, **kw)
names = {"forward_kinematics": dyn.forward_kinematics, "crba": dyn.crba, "rnea": dyn.rnea,
         "ldl_solve": dyn.ldl_solve, "ldl_substitute": dyn.ldl_substitute,
         "forward_dynamics": dyn.forward_dynamics, "stribeck": fr.stribeck, "_factor_solve": pl._factor_solve,
         "_friction_eval": pl._friction_eval, "_residual": pl._residual, "plant_solve": pl.plant_solve}
print(json.dumps({k: [str(s) for s in v.signatures] for k, v in names.items()}))
"""


@pytest.mark.slow
@pytest.mark.skipif(JIT_DISABLED, reason="signatures exist only when compiled")
def test_one_compiled_signature_per_dynamics_kernel(tmp_path):
    # an empty cache: a kernel loaded from the cache compiles nothing, so shows no callee types
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    env.pop("NUMBA_DISABLE_JIT", None)
    out = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, check=True)
    sigs = json.loads(out.stdout.strip().splitlines()[-1])
    for name, s in sigs.items():
        # the plant (run_loop), the FIT-SMC controller and check_step reach each kernel with one type;
        # rnea twice on purpose: with qdd (the controllers) and qdd = None (the plant's bias, no qdd terms)
        if name == "plant_solve":
            # inlined into the loop at numba-IR level: never a compile unit of its own
            assert s == [], (name, s)
            continue
        if name == "rnea":
            assert len(s) == 2 and sum("none" in x for x in s) == 1, (name, s)
        else:
            assert len(s) == 1, (name, s)
        assert not any("readonly" in x for x in s), (name, s)


def test_kernel_model_is_a_writable_equal_copy():
    arm = fitsmc.ed7220c(joints=4)
    m = pl.kernel_model(arm.model)
    assert type(m) is dyn.ArmModel
    for a, b in zip(arm.model, m):
        assert not np.shares_memory(a, b)
        assert b.flags.writeable and b.flags.c_contiguous and b.dtype == np.float64
        np.testing.assert_array_equal(a, b)
    f = LuGre(4)
    fm = pl.kernel_model(f.model)
    assert type(fm) is type(f.model)
    for a, b in zip(f.model, fm):
        assert b.flags.writeable
        np.testing.assert_array_equal(a, b)


def test_plant_step_is_bitwise_the_same_on_the_kernel_model():
    arm = fitsmc.ed7220c(joints=4)
    f = LuGre(4)
    rng = np.random.default_rng(3)
    q0, qd0, z0, tau = rng.normal(size=4), rng.normal(size=4), 1e-5 * rng.normal(size=4), 5 * rng.normal(size=4)
    out = []
    for am, fm in [(arm.model, f.model), (pl.kernel_model(arm.model), pl.kernel_model(f.model))]:
        q, qd, z, tf = q0.copy(), qd0.copy(), z0.copy(), np.zeros(4)
        pw = pl.make_plant_work(4)
        for _ in range(20):
            assert pl.plant_step(am, fm, pw, q, qd, z, tau, 1e-4, tf) == 0
        out.append(np.concatenate([q, qd, z, tf]))
    np.testing.assert_array_equal(out[0], out[1])


@pytest.mark.parametrize("joints", [1, 4, 5])
def test_max_step_equals_the_mass_matrix_oracle(joints):
    """check_step's M (from forward_dynamics) is arm.mass_matrix's, so the bound is unchanged."""
    arm = fitsmc.ed7220c(joints=joints)
    f = LuGre(joints)
    q = np.linspace(-0.3, 0.4, joints)
    lo, hi = np.asarray(arm.limits, dtype=np.float64).T
    lo = np.where(np.isfinite(lo), lo, -np.pi)
    hi = np.where(np.isfinite(hi), hi, np.pi)
    rng = np.random.default_rng(0)
    poses = [q] + [lo + (hi - lo) * rng.random(arm.n) for _ in range(pl.MAX_STEP_POSES)]
    eig = np.array([np.linalg.eigvalsh(arm.mass_matrix(p))[[0, -1]] for p in poses])
    assert pl._inertia_range(arm, q) == (float(eig[:, 0].min()), float(eig[:, 1].max()))
