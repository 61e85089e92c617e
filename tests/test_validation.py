"""Validation at the Python API boundary: one table of bad inputs, one row per boundary.

Every row calls one public function or constructor with one bad argument and states the
exception type and a regular expression the message must match.  The pattern names the
argument or field (``q``, ``friction.sigma0``, ``joint[0] (j0): mass``, ...) and, where there
is one, the allowed range or the expected shape, so the one-line message a user reads says
what to change.  Messages are single lines (the CLI prints them on one line).

Rows marked ``xfail(strict=True)`` are bugs in modules owned by other work in progress
(``simulation.py``, ``reference.py``); the reason names the file, the function and the fix.
When the fix lands the row XPASSes, the suite fails, and the mark is removed.

What the table does not repeat: the TOML config loader (tests/test_config.py, and the fuzz in
tests/test_fuzz.py), ``metrics.step_info`` (tests/test_metrics.py::test_step_info_validation)
and the shapes/ranges already asserted in tests/test_arm.py, test_friction.py,
test_observer.py, test_controller.py and test_simulation.py.
"""

from __future__ import annotations

import json
import pickle
from functools import cached_property

import numpy as np
import pytest

import fitsmc
from fitsmc.arm import Arm
from fitsmc.arm.model import MAX_ARM_FILE_BYTES, load_preset
from fitsmc.controller import FITSMC, ComputedTorque
from fitsmc.deploy import DeployedController
from fitsmc.estimator import FrictionNN, LuGreObserver, NNCompensation, NoCompensation
from fitsmc.estimator.nn import packed_size
from fitsmc.friction import LuGre
from fitsmc.metrics import step_info
from fitsmc.observer import RED, BackwardDifference, Levant, TrueState
from fitsmc.reference import Step
from fitsmc.simulation import SimResult, simulate

NAN, INF = float("nan"), float("inf")
Z4 = np.zeros(4)

# a one-joint arm file: every key of the format once (mutated row by row below)
MINI_ARM = """\
[arm]
name = "mini"
gravity = [0.0, 0.0, -9.81]
tool_offset = [0.0, 0.0, 0.1]
payload_default = 0.0
payload_provenance = "test"

[[joint]]
name = "j0"
a = 0.1
alpha_deg = 0.0
d = 0.0
offset_deg = 0.0
limits_deg = [-90.0, 90.0]
mass = 1.0
com = [0.05, 0.0, 0.0]
inertia_diag = [0.001, 0.001, 0.001]
armature = 0.01
"""


class Ctx:
    """Objects the rows need, built once per module (fixtures cannot be used inside lambdas)."""

    def __init__(self, tmp):
        self.tmp = tmp
        self._n = 0

    @cached_property
    def arm(self):
        return fitsmc.ed7220c(joints=4)

    @cached_property
    def lugre(self):
        return LuGre(4)

    @cached_property
    def net(self) -> FrictionNN:
        # a fitted net without training: seeded weights through the packed form
        p = np.random.default_rng(0).uniform(-1.0, 1.0, packed_size(10))
        p[:2] = [10, 3]
        p[-6:-3] = [-1e-3, -1.0, -1.0]
        p[-3:] = [1e-3, 1.0, 1.0]
        return FrictionNN.from_packed(p)

    @cached_property
    def result(self) -> SimResult:
        return simulate(self.arm, self.lugre, reference=Step(4, 0.0, 0.1), controller=ComputedTorque(self.arm),
                        t_final=0.001, dt_plant=1e-4)

    def deployed(self) -> DeployedController:
        return DeployedController(FITSMC(self.arm), RED(4), LuGreObserver(self.lugre), Step(4, 0.0, 0.1))

    def file(self, content, name="f.toml"):
        """Write ``content`` (str or bytes) to a fresh file and return its path."""
        self._n += 1
        d = self.tmp / f"case{self._n}"
        d.mkdir()
        p = d / name
        (p.write_bytes if isinstance(content, bytes) else p.write_text)(content)
        return p

    def arm_file(self, old=None, new=None, text=MINI_ARM):
        if old is not None:
            assert old in text, old
            text = text.replace(old, new, 1)
        return Arm.from_file(self.file(text))

    def npz(self, **arrays):
        """A result-like .npz: valid arrays of 3 samples x 2 joints, overridden by ``arrays``."""
        d = {k: np.zeros((3, 2)) for k in SimResult.ARRAYS}
        d["time"] = np.zeros(3)
        d["header"] = header()
        d.update(arrays)
        for k in [k for k, v in d.items() if v is None]:
            del d[k]
        p = self.file(b"", "r.npz")
        np.savez(p, **d)
        return SimResult.load_npz(p)


def header(**kw):
    h = {"format": "fitsmc-result", "version": 1, "joint_names": ["a", "b"], "status": "ok", "message": "",
         "config": {}, "meta": {}, "signals": []}
    h.update(kw)
    return np.array(json.dumps(h))


class Unpickled:
    """Creates ``marker`` if a loader ever unpickles it."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _massless(arm):
    return arm.replace(mass=np.zeros(arm.n), inertia=np.zeros((arm.n, 3, 3)), armature=np.zeros(arm.n))


def _fit(ctx, X=None, y=None, **params):
    X = np.random.default_rng(1).uniform(-1.0, 1.0, (300, 3)) if X is None else X
    y = X @ np.array([1.0, 2.0, 3.0]) if y is None else y
    return FrictionNN(max_iter=2, **params).fit(X, y)


# (id, call(ctx), exception, pattern); pattern is re.search'ed in str(exception)
ROWS = [
    # ------------------------------------------------------------------ Arm methods
    ("Arm.mass_matrix q too long", lambda c: c.arm.mass_matrix(np.zeros(5)), ValueError,
     r"^q must have length 4, got shape \(5,\)$"),
    ("Arm.mass_matrix q column", lambda c: c.arm.mass_matrix(np.zeros((4, 1))), ValueError,
     r"^q must have length 4, got shape \(4, 1\)$"),
    ("Arm.mass_matrix q NaN", lambda c: c.arm.mass_matrix([NAN, 0, 0, 0]), ValueError, r"^q must be finite, got \[nan"),
    ("Arm.mass_matrix q string", lambda c: c.arm.mass_matrix("abcd"), TypeError, r"^q must be real numbers"),
    ("Arm.mass_matrix q complex", lambda c: c.arm.mass_matrix(Z4 + 1j), TypeError, r"^q must be real numbers.*complex"),
    ("Arm.mass_matrix q None", lambda c: c.arm.mass_matrix(None), TypeError, r"^q must be real numbers.*object"),
    ("Arm.coriolis qdot short", lambda c: c.arm.coriolis(Z4, np.zeros(3)), ValueError, r"^qdot must have length 4"),
    ("Arm.coriolis qdot inf", lambda c: c.arm.coriolis(Z4, [INF] * 4), ValueError, r"^qdot must be finite"),
    ("Arm.gravity q long", lambda c: c.arm.gravity(np.zeros(5)), ValueError, r"^q must have length 4"),
    ("Arm.bias qdot string", lambda c: c.arm.bias(Z4, "x"), TypeError, r"^qdot must be real numbers"),
    ("Arm.inverse_dynamics qddot short", lambda c: c.arm.inverse_dynamics(Z4, Z4, np.zeros(2)), ValueError,
     r"^qddot must have length 4, got shape \(2,\)$"),
    ("Arm.forward_dynamics tau NaN", lambda c: c.arm.forward_dynamics(Z4, Z4, [NAN] * 4), ValueError,
     r"^tau must be finite"),
    ("Arm.forward_dynamics massless arm", lambda c: _massless(c.arm).forward_dynamics(Z4, Z4, Z4), ValueError,
     r"mass matrix is not positive definite"),
    ("Arm.energy qdot long", lambda c: c.arm.energy(Z4, np.zeros(5)), ValueError, r"^qdot must have length 4"),
    ("Arm.frames q inf", lambda c: c.arm.frames([INF] * 4), ValueError, r"^q must be finite"),
    ("Arm.tool_position q short", lambda c: c.arm.tool_position(np.zeros(3)), ValueError, r"^q must have length 4"),
    # ------------------------------------------------------------------ Arm construction
    ("Arm dh shape", lambda c: c.arm.replace(dh=np.zeros((3, 4))), ValueError,
     r"^arm\.dh must have shape \(4, 4\), got \(3, 4\)$"),
    ("Arm mass strings", lambda c: c.arm.replace(mass=["a"] * 4), TypeError, r"^arm\.mass must be real numbers"),
    ("Arm mass negative", lambda c: c.arm.replace(mass=-c.arm.mass), ValueError, r"^arm\.mass must be >= 0 kg"),
    ("Arm armature negative", lambda c: c.arm.replace(armature=-np.ones(4)), ValueError,
     r"^arm\.armature must be >= 0 kg m\^2"),
    ("Arm gravity NaN", lambda c: c.arm.replace(gravity_vector=[0.0, 0.0, NAN]), ValueError,
     r"^arm\.gravity_vector must be finite"),
    ("Arm joint_names a string", lambda c: c.arm.replace(joint_names="abcd"), TypeError,
     r"^arm\.joint_names must be a sequence of strings"),
    ("Arm no joints", lambda c: c.arm.replace(joint_names=()), ValueError, r"^an arm needs at least one joint, got 0$"),
    ("Arm limits reversed", lambda c: c.arm.replace(limits=[[1.0, 0.0]] * 4), ValueError,
     r"^arm\.limits\[0\] \(waist\) must have lower < upper, got \[1\.0, 0\.0\] rad$"),
    ("Arm inertia asymmetric", lambda c: c.arm.replace(inertia=np.array([np.eye(3)] * 3 + [[[1, 0.1, 0], [0, 1, 0], [0, 0, 1]]]) * 1e-3),
     ValueError, r"^arm\.inertia\[3\] \(wrist_pitch\) must be symmetric$"),
    ("Arm inertia triangle", lambda c: c.arm.replace(inertia=np.array([np.diag([1.0, 0.1, 0.1])] * 4)), ValueError,
     r"^arm\.inertia\[0\] \(waist\) violates the triangle inequality"),
    ("ed7220c joints 6", lambda c: fitsmc.ed7220c(joints=6), ValueError, r"^joints must be an integer in \[1, 5\] \(the joints of .*ed7220c\.toml\), got 6$"),
    ("ed7220c joints 4.0", lambda c: fitsmc.ed7220c(joints=4.0), ValueError, r"^joints must be an integer in \[1, 5\] \(the joints of .*\), got 4\.0$"),
    ("ed7220c joints True", lambda c: fitsmc.ed7220c(joints=True), ValueError, r"^joints must be an integer in \[1, 5\]"),
    ("ed7220c payload negative", lambda c: fitsmc.ed7220c(payload=-1.0), ValueError,
     r"^payload must be a finite mass >= 0 kg, got -1\.0$"),
    ("ed7220c payload NaN", lambda c: fitsmc.ed7220c(payload=NAN), ValueError, r"^payload must be a finite mass >= 0 kg"),
    ("ed7220c payload string", lambda c: fitsmc.ed7220c(payload="1"), ValueError, r"^payload must be a finite mass >= 0 kg, got '1'$"),
    ("load_preset unknown", lambda c: load_preset("nope"), ValueError, r"^arm\.preset must be one of \['ed7220c'\], got 'nope'$"),
    # ------------------------------------------------------------------ Arm.from_file: bad files
    ("Arm.from_file missing", lambda c: Arm.from_file(c.tmp / "missing.toml"), ValueError, r"missing\.toml: no such arm file$"),
    ("Arm.from_file directory", lambda c: Arm.from_file(c.tmp), ValueError, r": no such arm file$"),
    ("Arm.from_file path None", lambda c: Arm.from_file(None), TypeError, r"^arm file path must be a str or os\.PathLike, got NoneType$"),
    ("Arm.from_file over 1 MiB", lambda c: Arm.from_file(c.file(MINI_ARM + "#" * MAX_ARM_FILE_BYTES)), ValueError,
     r": arm file is \d+ bytes; the limit is 1048576 bytes \(1 MiB\)$"),
    ("Arm.from_file not UTF-8", lambda c: Arm.from_file(c.file(b"\xff\xfe[arm]")), ValueError, r": arm file is not UTF-8 text"),
    ("Arm.from_file invalid TOML", lambda c: Arm.from_file(c.file("[[joint]\n")), ValueError, r"f\.toml: invalid TOML: "),
    ("Arm.from_file no joints", lambda c: c.arm_file(text="[arm]\nname = 'x'\n"), ValueError, r": no \[\[joint\]\] tables$"),
    ("Arm.from_file unknown top-level key", lambda c: c.arm_file(text="robot = 1\n" + MINI_ARM), ValueError,
     r": unknown top-level key\(s\) \['robot'\] \(allowed: \[arm\] and \[\[joint\]\]\)$"),
    ("Arm.from_file [arm] unknown key", lambda c: c.arm_file("payload_default", "payload_defualt"), ValueError,
     r": \[arm\]: unknown key 'payload_defualt' \(allowed: "),
    ("Arm.from_file arm not a table", lambda c: c.arm_file(text="arm = 5\n" + MINI_ARM.split("\n\n", 1)[1]), ValueError,
     r": arm must be a table \(\[arm\]\), got 5$"),
    ("Arm.from_file joint not tables", lambda c: c.arm_file(text="joint = [1, 2]\n"), ValueError,
     r": joint must be an array of tables \(\[\[joint\]\]\), got \[1, 2\]$"),
    ("Arm.from_file [arm] gravity length", lambda c: c.arm_file("gravity = [0.0, 0.0, -9.81]", "gravity = [0.0, -9.81]"),
     ValueError, r": \[arm\]: gravity must be a list of 3 finite numbers \[m/s\^2\], got \[0\.0, -9\.81\]$"),
    ("Arm.from_file payload_default negative", lambda c: c.arm_file("payload_default = 0.0", "payload_default = -1.0"),
     ValueError, r": payload_default must be a mass in \[0, 100000\] kg, got -1\.0$"),
    ("Arm.from_file joint missing name", lambda c: c.arm_file('name = "j0"\n', ""), ValueError, r": joint\[0\]: missing key 'name'$"),
    ("Arm.from_file joint name not a string", lambda c: c.arm_file('name = "j0"', "name = 5"), ValueError,
     r": joint\[0\]: name must be a string, got 5$"),
    ("Arm.from_file joint missing mass", lambda c: c.arm_file("mass = 1.0\n", ""), ValueError,
     r": joint\[0\] \(j0\): missing key 'mass'$"),
    ("Arm.from_file mass a string", lambda c: c.arm_file("mass = 1.0", 'mass = "heavy"'), ValueError,
     r": joint\[0\] \(j0\): mass must be a finite number \[kg\], got 'heavy'$"),
    ("Arm.from_file mass NaN", lambda c: c.arm_file("mass = 1.0", "mass = nan"), ValueError,
     r": joint\[0\] \(j0\): mass must be a finite number \[kg\], got nan$"),
    ("Arm.from_file mass negative", lambda c: c.arm_file("mass = 1.0", "mass = -1.0"), ValueError,
     r": joint\[0\] \(j0\): mass must be a finite value >= 0 kg, got -1\.0$"),
    ("Arm.from_file com length", lambda c: c.arm_file("com = [0.05, 0.0, 0.0]", "com = [0.05, 0.0]"), ValueError,
     r": joint\[0\] \(j0\): com must be a list of 3 finite numbers \[m\], got \[0\.05, 0\.0\]$"),
    ("Arm.from_file alpha a string", lambda c: c.arm_file("alpha_deg = 0.0", "alpha_deg = 'x'"), ValueError,
     r": joint\[0\] \(j0\): alpha_deg must be a finite number \[deg\], got 'x'$"),
    ("Arm.from_file limits length", lambda c: c.arm_file("limits_deg = [-90.0, 90.0]", "limits_deg = [10.0]"), ValueError,
     r": joint\[0\] \(j0\): limits_deg must be a list of 2 finite numbers \[deg\], got \[10\.0\]$"),
    ("Arm.from_file limits reversed", lambda c: c.arm_file("limits_deg = [-90.0, 90.0]", "limits_deg = [90.0, -90.0]"),
     ValueError, r"^arm\.limits\[0\] \(j0\) must have lower < upper"),
    ("Arm.from_file inertia 2x2", lambda c: c.arm_file("inertia_diag = [0.001, 0.001, 0.001]", "inertia = [[1.0, 0.0], [0.0, 1.0]]"),
     ValueError, r": joint\[0\] \(j0\): inertia must be a 3x3 nested list of finite numbers \[kg m\^2\]"),
    ("Arm.from_file inertia and inertia_diag", lambda c: c.arm_file("armature", "inertia = [[1e-3, 0, 0], [0, 1e-3, 0], [0, 0, 1e-3]]\narmature"),
     ValueError, r": joint\[0\] \(j0\): give exactly one of inertia \(3x3\) and inertia_diag \(3\)$"),
    ("Arm.from_file no inertia", lambda c: c.arm_file("inertia_diag = [0.001, 0.001, 0.001]\n", ""), ValueError,
     r": joint\[0\] \(j0\): give exactly one of inertia"),
    ("Arm.from_file inertia negative", lambda c: c.arm_file("inertia_diag = [0.001, 0.001, 0.001]", "inertia_diag = [0.001, -0.001, 0.001]"),
     ValueError, r": joint\[0\] \(j0\): inertia must be positive semi-definite"),
    ("Arm.from_file joint unknown key", lambda c: c.arm_file("armature = 0.01", "armatur = 0.01"), ValueError,
     r": joint\[0\] \(j0\): unknown key 'armatur' \(allowed: name, a, alpha_deg"),
    ("Arm.from_file duplicate joint", lambda c: c.arm_file(text=MINI_ARM + MINI_ARM.split("\n\n", 1)[1]), ValueError,
     r": joint\[1\] \(j0\): duplicate joint name 'j0'$"),
    ("Arm.from_file joints 0", lambda c: Arm.from_file(c.file(MINI_ARM), joints=0), ValueError,
     r"^joints must be an integer in \[1, 1\] \(the joints of .*\), got 0$"),
    # ------------------------------------------------------------------ LuGre
    ("LuGre n 0", lambda c: LuGre(0), ValueError, r"^friction n must be an integer >= 1, got 0$"),
    ("LuGre n 2.5", lambda c: LuGre(2.5), ValueError, r"^friction n must be an integer >= 1, got 2\.5$"),
    ("LuGre sigma0 zero", lambda c: LuGre(2, sigma0=0.0), ValueError, r"^friction\.sigma0 must be > 0\.0, got \[0\.0, 0\.0\]$"),
    ("LuGre sigma0 string", lambda c: LuGre(2, sigma0="abc"), ValueError,
     r"^friction\.sigma0 must be a number or 2 of them \(one per joint\), got 'abc'$"),
    ("LuGre sigma1 three values", lambda c: LuGre(2, sigma1=[1.0, 2.0, 3.0]), ValueError,
     r"^friction\.sigma1 must be a number or 2 of them"),
    ("LuGre sigma2 negative", lambda c: LuGre(2, sigma2=-1.0), ValueError, r"^friction\.sigma2 must be >= 0\.0"),
    ("LuGre tau_coulomb NaN", lambda c: LuGre(2, tau_coulomb=NAN), ValueError, r"^friction\.tau_coulomb must be finite"),
    ("LuGre tau_static < tau_coulomb", lambda c: LuGre(2, tau_static=1.0), ValueError,
     r"^friction\.tau_static must be >= friction\.tau_coulomb, got \[1\.0, 1\.0\] < \[6\.975275, 6\.975275\]$"),
    ("LuGre omega_stribeck negative", lambda c: LuGre(2, omega_stribeck=-1.0), ValueError, r"^friction\.omega_stribeck must be > 0\.0"),
    ("LuGre exponent zero", lambda c: LuGre(2, exponent=0.0), ValueError, r"^friction\.exponent must be > 0\.0"),
    ("LuGre enabled a string", lambda c: LuGre(2, enabled="yes"), TypeError, r"^friction\.enabled must be true/false or 2 of them"),
    ("LuGre enabled three values", lambda c: LuGre(2, enabled=[True] * 3), ValueError,
     r"^friction\.enabled must be true/false or 2 of them"),
    ("LuGre.step dt zero", lambda c: LuGre(2).step(np.zeros(2), np.zeros(2), 0.0), ValueError,
     r"^dt must be a finite number > 0 s, got 0\.0$"),
    ("LuGre.step v length", lambda c: LuGre(2).step(np.zeros(3), np.zeros(2), 1e-3), ValueError,
     r"^v must have last dimension 2, got shape \(3,\)$"),
    ("LuGre.step z NaN", lambda c: LuGre(2).step(np.zeros(2), [NAN, 0.0], 1e-3), ValueError, r"^z must be finite"),
    ("LuGre.g v complex", lambda c: LuGre(2).g(np.zeros(2) + 1j), TypeError, r"^v must be real numbers"),
    # ------------------------------------------------------------------ observers
    ("RED n 0", lambda c: RED(0), ValueError, r"^observer n \(number of joints\) must be an integer >= 1, got 0$"),
    ("RED n 2.5", lambda c: RED(2.5), ValueError, r"^observer n \(number of joints\) must be an integer >= 1, got 2\.5$"),
    ("RED eps zero", lambda c: RED(2, eps=0.0), ValueError, r"^observer\.eps must be > 0\.0 and <= 1000\.0, got \[0\.0, 0\.0\]$"),
    ("RED beta string", lambda c: RED(2, beta="x"), ValueError, r"^observer\.beta must be a finite number or 2 of them, got 'x'$"),
    ("RED offset three values", lambda c: RED(2, offset=[1.0, 2.0, 3.0]), ValueError, r"^observer\.offset must be a finite number or 2"),
    ("RED accel_bound negative", lambda c: RED(2, accel_bound=-1.0), ValueError, r"^observer\.accel_bound must be >= 0\.0"),
    ("RED method rk4", lambda c: RED(2, method="rk4"), ValueError,
     r"^observer\.method must be one of \['euler', 'implicit'\], got 'rk4'$"),
    ("RED method list", lambda c: RED(2, method=[]), ValueError, r"^observer\.method must be one of"),
    ("Levant n 0", lambda c: Levant(0), ValueError, r"^observer n \(number of joints\) must be an integer >= 1"),
    ("Levant lipschitz zero", lambda c: Levant(1, lipschitz=0.0), ValueError, r"^observer\.lipschitz must be > 0\.0"),
    ("Levant lipschitz inf", lambda c: Levant(1, lipschitz=INF), ValueError, r"^observer\.lipschitz must be finite"),
    ("BackwardDifference n 0", lambda c: BackwardDifference(0), ValueError, r"^observer n \(number of joints\)"),
    ("BackwardDifference tau negative", lambda c: BackwardDifference(1, filter_time_constant=-1.0), ValueError,
     r"^observer\.filter_time_constant must be a finite time in \[0, 10\] s, got -1\.0$"),
    ("BackwardDifference tau string", lambda c: BackwardDifference(1, filter_time_constant="x"), ValueError,
     r"^observer\.filter_time_constant must be a finite time in \[0, 10\] s, got 'x'$"),
    ("TrueState n 0", lambda c: TrueState(0), ValueError, r"^observer n \(number of joints\)"),
    # ------------------------------------------------------------------ controllers
    # the constructor validates through the config's own pydantic table (issue 10: one validation),
    # so its messages are the config's: field, range, value
    ("FITSMC exponent 1", lambda c: FITSMC(c.arm, exponent=1.0), ValueError, r"^controller\.exponent: must be less than 1 \(got 1\.0\)$"),
    ("FITSMC exponent 0", lambda c: FITSMC(c.arm, exponent=0.0), ValueError, r"^controller\.exponent: must be greater than 0 \(got 0\.0\)$"),
    ("FITSMC alpha zero", lambda c: FITSMC(c.arm, alpha=0.0), ValueError, r"^controller\.alpha: must be greater than or equal to 0\.001 \(got 0\.0\)$"),
    ("FITSMC alpha string", lambda c: FITSMC(c.arm, alpha="x"), ValueError, r"^controller\.alpha: Input should be a valid number \(got 'x'\)"),
    ("FITSMC alpha three values", lambda c: FITSMC(c.arm, alpha=[1.0] * 3), ValueError, r"^controller\.alpha must have length 4 \(the arm's joints\), got 3$"),
    ("FITSMC beta NaN", lambda c: FITSMC(c.arm, beta=NAN), ValueError, r"^controller\.beta: Input should be a finite number \(got nan\)$"),
    ("FITSMC reaching_linear negative", lambda c: FITSMC(c.arm, reaching_linear=-1.0), ValueError, r"^controller\.reaching_linear: must be greater than"),
    ("FITSMC reaching_switch negative", lambda c: FITSMC(c.arm, reaching_switch=-1.0), ValueError, r"^controller\.reaching_switch: must be greater than or equal to 0"),
    ("FITSMC boundary_layer zero", lambda c: FITSMC(c.arm, boundary_layer=0.0), ValueError, r"^controller\.boundary_layer: must be greater than or equal to 1e-09 \(got 0\.0\)$"),
    ("FITSMC switch unknown", lambda c: FITSMC(c.arm, switch="bang"), ValueError,
     r"^controller\.switch: Input should be 'sat', 'tanh' or 'sign' \(got 'bang'\)$"),
    ("FITSMC switch list", lambda c: FITSMC(c.arm, switch=[]), ValueError, r"^controller\.switch: Input should be 'sat', 'tanh' or 'sign'"),
    ("FITSMC feedback unknown", lambda c: FITSMC(c.arm, feedback="q"), ValueError, r"^controller\.feedback: Input should be 'minv_s', 's' or 'none' \(got 'q'\)$"),
    ("FITSMC reaching_inside_mass string", lambda c: FITSMC(c.arm, reaching_inside_mass="no"), ValueError,
     r"^controller\.reaching_inside_mass: Input should be a valid boolean \(got 'no'\)$"),
    ("FITSMC nominal not an Arm", lambda c: FITSMC("arm"), TypeError, r"^controller nominal model must be an Arm, got str$"),
    ("ComputedTorque omega zero", lambda c: ComputedTorque(c.arm, omega=0.0), ValueError, r"^controller\.omega must be > 0\.0"),
    ("ComputedTorque zeta NaN", lambda c: ComputedTorque(c.arm, zeta=NAN), ValueError, r"^controller\.zeta must be finite"),
    ("ComputedTorque omega two values", lambda c: ComputedTorque(c.arm, omega=[1.0, 2.0]), ValueError,
     r"^controller\.omega must be a finite number or 4 of them"),
    ("ComputedTorque nominal None", lambda c: ComputedTorque(None), TypeError, r"^controller nominal model must be an Arm, got NoneType$"),
    # ------------------------------------------------------------------ estimators
    ("NNCompensation nets not a list", lambda c: NNCompensation(c.net, c.lugre), TypeError,
     r"^estimator nets must be a list of 4 FrictionNN \(one per joint\), got FrictionNN$"),
    ("NNCompensation one net for four joints", lambda c: NNCompensation([c.net], c.lugre), ValueError,
     r"^estimator needs one net per joint \(4\), got 1$"),
    ("NNCompensation net of the wrong type", lambda c: NNCompensation([c.net] * 3 + [1], c.lugre), TypeError,
     r"^estimator nets\[3\] must be a fitted FrictionNN, got int$"),
    ("NNCompensation unfitted net", lambda c: NNCompensation([FrictionNN()] * 4, c.lugre), ValueError, r"not fitted yet"),
    ("NNCompensation friction not LuGre", lambda c: NNCompensation([c.net] * 4, "lugre"), TypeError,
     r"^estimator nominal friction must be a LuGre, got str$"),
    ("NNCompensation inputs unknown", lambda c: NNCompensation([c.net] * 4, c.lugre, inputs="truth"), ValueError,
     r"^estimator\.inputs must be one of \['observer', 'paper'\], got 'truth'$"),
    ("NNCompensation adapt_rate negative", lambda c: NNCompensation([c.net] * 4, c.lugre, adapt_rate=-1e-3), ValueError,
     r"^estimator\.adapt_rate must be a finite number in \[0, 1000\], got -0\.001$"),
    ("NNCompensation adapt_rate bool", lambda c: NNCompensation([c.net] * 4, c.lugre, adapt_rate=True), ValueError,
     r"^estimator\.adapt_rate must be a finite number in \[0, 1000\], got True$"),
    ("NNCompensation leakage NaN", lambda c: NNCompensation([c.net] * 4, c.lugre, leakage=NAN), ValueError,
     r"^estimator\.leakage must be a finite number in \[0, 1000\], got nan$"),
    ("LuGreObserver friction not LuGre", lambda c: LuGreObserver("x"), TypeError, r"^estimator nominal friction must be a LuGre, got str$"),
    ("NoCompensation n 0", lambda c: NoCompensation(0), ValueError, r"^estimator n \(number of joints\) must be an integer >= 1, got 0$"),
    # ------------------------------------------------------------------ reference
    ("Step initial NaN", lambda c: Step(2, NAN, 1.0), ValueError, r"^reference\.initial must be finite"),
    ("Step t_step negative", lambda c: Step(2, 0.0, 1.0, t_step=-1.0), ValueError,
     r"^reference\.t_step must be a finite time >= 0 s, got -1\.0$"),
    ("Step n 0", lambda c: Step(0, 0.0, 1.0), ValueError, r"n .*must be an integer >= 1"),
    ("Step t_step a string", lambda c: Step(2, 0.0, 1.0, t_step="x"), ValueError, r"^reference\.t_step must be"),
    ("Step final three values", lambda c: Step(2, 0.0, [1.0, 2.0, 3.0]), ValueError, r"^reference\.final must"),
    # ------------------------------------------------------------------ simulate()
    ("simulate dt_plant a string", lambda c: simulate(c.arm, c.lugre, reference=Step(4, 0.0, 1.0), controller=ComputedTorque(c.arm),
                                                      t_final=0.01, dt_plant="1e-4"), ValueError,
     r"^sim\.dt_plant must be a finite number > 0, got '1e-4'$"),
    ("simulate t_final True", lambda c: simulate(c.arm, c.lugre, reference=Step(4, 0.0, 1.0), controller=ComputedTorque(c.arm),
                                                 t_final=True, dt_plant=1e-4), ValueError,
     r"^sim\.t_final must be a finite number > 0, got True$"),
    ("simulate log_period negative", lambda c: simulate(c.arm, c.lugre, reference=Step(4, 0.0, 1.0), controller=ComputedTorque(c.arm),
                                                        t_final=0.01, dt_plant=1e-4, log_period=-1.0), ValueError,
     r"^sim\.log_period must be a finite number > 0, got -1\.0$"),
    ("simulate qd0 length", lambda c: simulate(c.arm, c.lugre, reference=Step(4, 0.0, 1.0), controller=ComputedTorque(c.arm),
                                               t_final=0.01, dt_plant=1e-4, qd0=np.zeros(5)), ValueError,
     r"^qd0 must have length 4, got 5$"),
    ("simulate reference None", lambda c: simulate(c.arm, c.lugre, reference=None, controller=ComputedTorque(c.arm),
                                                   t_final=0.01, dt_plant=1e-4), TypeError,
     r"^reference must be a reference block, got NoneType$"),
    ("simulate controller is an observer", lambda c: simulate(c.arm, c.lugre, reference=Step(4, 0.0, 1.0), controller=RED(4),
                                                              t_final=0.01, dt_plant=1e-4), TypeError,
     r"^controller must be a controller block, got RED$"),
    ("simulate estimator for 5 joints", lambda c: simulate(c.arm, c.lugre, reference=Step(4, 0.0, 1.0), controller=ComputedTorque(c.arm),
                                                           estimator=LuGreObserver(LuGre(5)), t_final=0.01, dt_plant=1e-4),
     ValueError, r"^estimator 'lugre_observer' is built for 5 joints, the arm has 4$"),
    ("simulate unknown keyword", lambda c: simulate(c.arm, c.lugre, reference=Step(4, 0.0, 1.0), controller=ComputedTorque(c.arm),
                                                    t_final=0.01, dt_plant=1e-4, bogus=1), TypeError,
     r"unexpected keyword argument 'bogus'"),
    pytest.param("simulate arm None", lambda c: simulate(None, c.lugre, reference=Step(4, 0.0, 1.0), controller=ComputedTorque(c.arm),
                                                         t_final=0.01, dt_plant=1e-4), TypeError, r"^arm must be"),
    pytest.param("simulate friction None", lambda c: simulate(c.arm, None, reference=Step(4, 0.0, 1.0), controller=ComputedTorque(c.arm),
                                                              t_final=0.01, dt_plant=1e-4), TypeError, r"^friction must be"),
    pytest.param("simulate t0 NaN", lambda c: simulate(c.arm, c.lugre, reference=Step(4, 0.0, 1.0), controller=ComputedTorque(c.arm),
                                                       t_final=0.01, dt_plant=1e-4, t0=NAN), ValueError, r"^t0 must be"),
    pytest.param("simulate t_final < dt_plant", lambda c: simulate(c.arm, c.lugre, reference=Step(4, 0.0, 1.0),
                                                                   controller=ComputedTorque(c.arm), t_final=1e-5, dt_plant=1e-4),
                 ValueError, r"sim\.t_final"),
    pytest.param("simulate q0 a string", lambda c: simulate(c.arm, c.lugre, reference=Step(4, 0.0, 1.0), controller=ComputedTorque(c.arm),
                                                            t_final=0.01, dt_plant=1e-4, q0="abcd"), ValueError, r"^q0 must"),
    pytest.param("simulate q0 complex", lambda c: simulate(c.arm, c.lugre, reference=Step(4, 0.0, 1.0), controller=ComputedTorque(c.arm),
                                                           t_final=0.01, dt_plant=1e-4, q0=Z4 + 1j), TypeError, r"^q0 must be real"),
    pytest.param("simulate seed a string", lambda c: simulate(c.arm, c.lugre, reference=Step(4, 0.0, 1.0), controller=ComputedTorque(c.arm),
                                                              t_final=0.01, dt_plant=1e-4, seed="x"), TypeError, r"seed"),
    # ------------------------------------------------------------------ DeployedController
    ("DeployedController controller None", lambda c: DeployedController(None, RED(4)), TypeError,
     r"^controller must be a controller block, got NoneType$"),
    ("DeployedController observer reads truth", lambda c: DeployedController(FITSMC(c.arm), TrueState(4)), ValueError,
     r"^observer 'true_state' reads plant internals and cannot be deployed"),
    ("DeployedController observer for 5 joints", lambda c: DeployedController(FITSMC(c.arm), RED(5)), ValueError,
     r"^observer 'red' is built for 5 joints, the controller for 4$"),
    ("DeployedController.step t NaN", lambda c: c.deployed().step(NAN, Z4), ValueError, r"^t must be a finite time \[s\], got nan$"),
    ("DeployedController.step t a string", lambda c: c.deployed().step("0", Z4), TypeError, r"^t must be a real number \[s\], got str '0'$"),
    ("DeployedController.step t going back", lambda c: (lambda d: (d.step(1.0, Z4), d.step(0.5, Z4)))(c.deployed()), ValueError,
     r"^t must not decrease between calls: got t = 0\.5 s after t = 1\.0 s"),
    ("DeployedController.step q length", lambda c: c.deployed().step(0.0, np.zeros(5)), ValueError,
     r"^q_measured must have length 4, got shape \(5,\)$"),
    ("DeployedController.step q complex", lambda c: c.deployed().step(0.0, Z4 + 1j), TypeError, r"^q_measured must be real joint angles"),
    ("DeployedController.step q NaN", lambda c: c.deployed().step(0.0, np.array([0.0, NAN, 0.0, 0.0])), ValueError,
     r"^q_measured must be finite with \|q\| < 1e10 rad"),
    ("DeployedController.step q huge", lambda c: c.deployed().step(0.0, np.full(4, 1e11)), ValueError,
     r"^q_measured must be finite with \|q\| < 1e10 rad"),
    ("DeployedController.reset q0 length", lambda c: c.deployed().reset(np.zeros(3)), ValueError, r"^q0 must have length 4, got shape \(3,\)$"),
    ("DeployedController.reset q0 inf", lambda c: c.deployed().reset([INF] * 4), ValueError, r"^q0 must be finite angles \[rad\]"),
    ("DeployedController.reset t0 inf", lambda c: c.deployed().reset(Z4, INF), ValueError, r"^t0 must be a finite time \[s\], got inf$"),
    ("DeployedController.reset t0 None", lambda c: c.deployed().reset(Z4, None), TypeError, r"^t0 must be a real number \[s\]"),
    # ------------------------------------------------------------------ FrictionNN
    ("FrictionNN.fit hidden_units 0", lambda c: _fit(c, hidden_units=0), ValueError, r"^hidden_units must be an integer >= 1, got 0$"),
    ("FrictionNN.fit hidden_units '10'", lambda c: _fit(c, hidden_units="10"), ValueError, r"^hidden_units must be an integer >= 1, got '10'$"),
    ("FrictionNN.fit max_iter 0", lambda c: FrictionNN(max_iter=0).fit(np.zeros((300, 3)), np.zeros(300)), ValueError,
     r"^max_iter must be an integer >= 1, got 0$"),
    ("FrictionNN.fit tol 0", lambda c: _fit(c, tol=0.0), ValueError, r"^tol must be a finite float >= machine epsilon"),
    ("FrictionNN.fit scaling unknown", lambda c: _fit(c, scaling="z"), ValueError, r"^scaling must be 'minmax' or 'none', got 'z'$"),
    ("FrictionNN.fit init unknown", lambda c: _fit(c, init="zeros"), ValueError, r"^init must be 'nguyen-widrow' or 'normal'"),
    ("FrictionNN.fit n_restarts 0", lambda c: _fit(c, n_restarts=0), ValueError, r"^n_restarts must be an integer >= 1"),
    ("FrictionNN.fit validation_fraction 0.5", lambda c: _fit(c, validation_fraction=0.5), ValueError,
     r"^validation_fraction must be a float in \[0, 0\.5\), got 0\.5$"),
    ("FrictionNN.fit max_fail 0", lambda c: _fit(c, max_fail=0), ValueError, r"^max_fail must be an integer >= 1"),
    ("FrictionNN.fit random_state a string", lambda c: _fit(c, random_state="x"), ValueError,
     r"^random_state must be None, an integer >= 0, a numpy SeedSequence or Generator, got 'x'$"),
    ("FrictionNN.fit random_state negative", lambda c: _fit(c, random_state=-1), ValueError, r"^random_state must be None, an integer >= 0"),
    ("FrictionNN.fit X two columns", lambda c: _fit(c, X=np.zeros((300, 2)), y=np.zeros(300)), ValueError,
     r"^X must have shape \(k, 3\) = \[z, zdot, v\], got shape \(300, 2\)$"),
    ("FrictionNN.fit X NaN", lambda c: _fit(c, X=np.full((300, 3), NAN), y=np.zeros(300)), ValueError, r"^X must be finite"),
    ("FrictionNN.fit X complex", lambda c: _fit(c, X=np.zeros((300, 3)) + 1j, y=np.zeros(300)), ValueError,
     r"^X must be real-valued, got complex values$"),
    ("FrictionNN.fit y length", lambda c: _fit(c, y=np.zeros(299)), ValueError,
     r"^y must have shape \(k,\) = \(300,\) matching X, got shape \(299,\)$"),
    ("FrictionNN.fit y inf", lambda c: _fit(c, y=np.full(300, INF)), ValueError, r"^y must be finite"),
    ("FrictionNN.fit too few samples", lambda c: _fit(c, X=np.zeros((10, 3)), y=np.zeros(10)), ValueError,
     r"^X needs at least 4 \* n_params = 204 samples for hidden_units=10"),
    ("FrictionNN.predict before fit", lambda c: FrictionNN().predict(np.zeros((1, 3))), ValueError, r"not fitted yet"),
    ("FrictionNN.predict X 1-D", lambda c: c.net.predict(np.zeros(3)), ValueError,
     r"^X must have shape \(k, 3\) = \[z, zdot, v\], got shape \(3,\) \(use X\.reshape\(1, -1\)"),
    ("FrictionNN.set_params unknown", lambda c: FrictionNN().set_params(hidden=3), ValueError, r"^invalid parameter 'hidden' for FrictionNN"),
    ("FrictionNN.load path None", lambda c: FrictionNN.load(None), TypeError,
     r"^FrictionNN\.load: path must be a str or os\.PathLike, got NoneType$"),
    # a missing file is the one documented OSError (as open() raises it), asserted in test_nn
    ("FrictionNN.load missing", lambda c: FrictionNN.load(c.tmp / "missing.npz"), FileNotFoundError, r"missing\.npz"),
    ("FrictionNN.load a directory", lambda c: FrictionNN.load(c.tmp), ValueError, r"^FrictionNN\.load: .* is not a FrictionNN \.npz file"),
    ("FrictionNN.load a TOML file", lambda c: FrictionNN.load(c.file(MINI_ARM)), ValueError, r"is not a FrictionNN \.npz file"),
    ("FrictionNN.load no meta", lambda c: FrictionNN.load((lambda p: (np.savez(p, x=np.zeros(2)), p)[1])(c.tmp / "nometa.npz")),
     ValueError, r"lacks key 'meta'$"),
    # ------------------------------------------------------------------ metrics (the rest: test_metrics)
    ("step_info t None", lambda c: step_info(None, [0.0, 1.0]), TypeError, r"^t must be a real numeric array"),
    ("step_info y_final complex", lambda c: step_info([0.0, 1.0, 2.0], [0.0, 1.0, 1.0], y_final=1j), TypeError, r"^y_final must be real"),
    # ------------------------------------------------------------------ SimResult.load_npz
    ("SimResult.load_npz path None", lambda c: SimResult.load_npz(None), TypeError,
     r"^path must be a file path \(str or os\.PathLike\), got NoneType$"),
    ("SimResult.load_npz missing", lambda c: SimResult.load_npz(c.tmp / "missing.npz"), ValueError, r"missing\.npz: no such file$"),
    ("SimResult.load_npz a pickle", lambda c: SimResult.load_npz(c.file(pickle.dumps({"header": 1}), "p.npz")), ValueError,
     r"p\.npz: not an \.npz archive \(refusing to unpickle anything\)$"),
    ("SimResult.load_npz object array in q", lambda c: c.npz(q=np.array([Unpickled(c.tmp / "pwned")], dtype=object)), ValueError,
     r"r\.npz: refused, it holds object/pickled data"),
    ("SimResult.load_npz missing array", lambda c: c.npz(tau=None), ValueError, r"r\.npz: missing keys \['tau'\]$"),
    ("SimResult.load_npz header not JSON", lambda c: c.npz(header=np.array("{oops")), ValueError, r"r\.npz: header is not valid JSON"),
    ("SimResult.load_npz header format", lambda c: c.npz(header=header(format="other")), ValueError,
     r"r\.npz: not a fitsmc result file \(format='other'\)$"),
    pytest.param("SimResult.load_npz header a list", lambda c: c.npz(header=np.array("[1, 2]")), ValueError, r"header"),
    pytest.param("SimResult.load_npz header without joint_names",
                 lambda c: c.npz(header=np.array(json.dumps({"format": "fitsmc-result"}))), ValueError, r"joint_names"),
    pytest.param("SimResult.load_npz listed signal missing", lambda c: c.npz(header=header(signals=["s"])), ValueError, r"signal"),
    pytest.param("SimResult.load_npz q shape", lambda c: c.npz(q=np.zeros((5, 2))), ValueError, r"q .*shape"),
]


def _id(row):
    return row.values[0] if hasattr(row, "values") else row[0]


@pytest.fixture(scope="module")
def ctx(tmp_path_factory):
    return Ctx(tmp_path_factory.mktemp("validation"))


@pytest.mark.filterwarnings("error::numpy.exceptions.ComplexWarning")
@pytest.mark.parametrize("name, call, exc, pattern", ROWS, ids=[_id(r) for r in ROWS])
def test_bad_input_names_the_argument_and_the_allowed_range(ctx, name, call, exc, pattern):
    with pytest.raises(exc, match=pattern) as ei:
        call(ctx)
    assert "\n" not in str(ei.value), str(ei.value)


def test_object_array_result_file_is_never_unpickled(ctx):
    marker = ctx.tmp / "pwned"
    with pytest.raises(ValueError):
        ctx.npz(q=np.array([Unpickled(marker)], dtype=object))
    assert not marker.exists()


def test_every_row_is_a_distinct_case():
    ids = [_id(r) for r in ROWS]
    assert len(ids) == len(set(ids)) >= 150, len(ids)


def test_the_bundled_preset_still_loads_through_the_checked_reader():
    # the arm-file checks accept the shipped data file (through importlib.resources and a path)
    from fitsmc.arm.model import preset_path

    a = Arm.from_file(preset_path("ed7220c"))
    b = Arm.from_file(str(preset_path("ed7220c")))
    assert a.n == b.n == 5 and np.array_equal(a.mass, b.mass)
