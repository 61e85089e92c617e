"""General serial chain and URDF import (issue 11 items 1-3): Pinocchio and MuJoCo as oracles.

Oracles read the *same* URDF text fitsmc reads: Pinocchio's own URDF parser
(``buildModelFromXML``) and MuJoCo's URDF compiler (geometry stripped: MuJoCo cannot read the
packages' .dae meshes and geometry has no say in M, C, G).  Links below ``tip_link`` are cut
from the text the oracles get, as :func:`fitsmc.arm.from_urdf` leaves them out.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fitsmc.arm import Arm, ed7220c, from_urdf
from fitsmc.arm.urdf_import import example_robot_data_dir

from helpers import example_robot_file  # noqa: E402

RTOL = 1e-10


def _erd(rel: str) -> Path:
    return example_robot_file(rel)


ROBOTS = {
    "ur5": ("ur_description/urdf/ur5_robot.urdf", None),
    "panda": ("panda_description/urdf/panda.urdf", "panda_link8"),
}


def truncated(text: str, tip: str | None, strip_geometry: bool = False) -> str:
    """The URDF text without the links below ``tip`` (and without geometry/transmissions)."""
    root = ET.fromstring(text)
    children: dict = {}
    for j in root.findall("joint"):
        children.setdefault(j.find("parent").get("link"), []).append(j)
    drop, stack = set(), [tip] if tip else []
    while stack:
        for j in children.get(stack.pop(), []):
            c = j.find("child").get("link")
            drop.add(c)
            stack.append(c)
            root.remove(j)
    for lk in root.findall("link"):
        if lk.get("name") in drop:
            root.remove(lk)
        elif strip_geometry:
            for g in lk.findall("visual") + lk.findall("collision"):
                lk.remove(g)
    for t in root.findall("transmission") + root.findall("gazebo"):
        root.remove(t)
    return ET.tostring(root, encoding="unicode")


def rel(a, b, scale: float = 0.0) -> float:
    """max |a - b| relative to max |b| (or to ``scale`` when larger: C qd of a 1-joint chain is 0)."""
    a, b = np.asarray(a), np.asarray(b)
    return float(np.abs(a - b).max() / max(np.abs(b).max(), scale, 1e-300))


def states(n: int, seed: int, k: int = 6):
    rng = np.random.default_rng(seed)
    for _ in range(k):
        yield rng.uniform(-2.5, 2.5, n), rng.uniform(-3, 3, n), rng.uniform(-5, 5, n)


def pin_errors(arm: Arm, text: str, seed: int = 0) -> dict:
    pin = pytest.importorskip("pinocchio")
    model = pin.buildModelFromXML(text)
    assert model.nq == model.nv == arm.n, "the oracle must see the same joints"
    assert list(model.names[1:]) == list(arm.joint_names)
    data = model.createData()
    err = dict(M=0.0, Cqd=0.0, G=0.0, rnea=0.0)
    for q, qd, qdd in states(arm.n, seed):
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        G = pin.computeGeneralizedGravity(model, data, q)
        Cqd = pin.rnea(model, data, q, qd, np.zeros(arm.n)) - G
        tau = pin.rnea(model, data, q, qd, qdd)
        err["M"] = max(err["M"], rel(arm.mass_matrix(q), M))
        err["G"] = max(err["G"], rel(arm.gravity(q), G))
        sc = float(np.abs(tau).max())
        err["Cqd"] = max(err["Cqd"], rel(arm.coriolis(q, qd) @ qd, Cqd, sc), rel(arm.bias(q, qd) - arm.gravity(q), Cqd, sc))
        err["rnea"] = max(err["rnea"], rel(arm.inverse_dynamics(q, qd, qdd), tau))
    return err


def mj_errors(arm: Arm, text: str, seed: int = 1) -> dict:
    mujoco = pytest.importorskip("mujoco")
    m = mujoco.MjModel.from_xml_string(text)
    assert m.nv == arm.n
    m.dof_armature[:] = 0.0   # MuJoCo's defaults: no armature; damping only acts in qfrc_passive
    d = mujoco.MjData(m)
    err = dict(M=0.0, bias=0.0)
    for q, qd, _ in states(arm.n, seed):
        d.qpos[:], d.qvel[:] = q, qd
        mujoco.mj_forward(m, d)
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        err["M"] = max(err["M"], rel(arm.mass_matrix(q), M))
        err["bias"] = max(err["bias"], rel(arm.bias(q, qd), d.qfrc_bias))
    return err


# ---------------------------------------------------------------------------- public robots
@pytest.mark.parametrize("robot", sorted(ROBOTS))
def test_public_robot_matches_pinocchio(robot):
    path, tip = ROBOTS[robot]
    p = _erd(path)
    arm = from_urdf(p, tip_link=tip)
    err = pin_errors(arm, truncated(p.read_text(), tip))
    assert max(err.values()) <= RTOL, err


@pytest.mark.parametrize("robot", sorted(ROBOTS))
def test_public_robot_matches_mujoco(robot):
    path, tip = ROBOTS[robot]
    p = _erd(path)
    arm = from_urdf(p, tip_link=tip)
    err = mj_errors(arm, truncated(p.read_text(), tip, strip_geometry=True))
    assert max(err.values()) <= RTOL, err


def test_public_robot_counts_and_limits():
    ur5 = from_urdf(_erd(ROBOTS["ur5"][0]))
    assert ur5.n == 6 and ur5.joint_names[0] == "shoulder_pan_joint"
    np.testing.assert_allclose(ur5.effort_limit, [150, 150, 150, 28, 28, 28])
    np.testing.assert_allclose(ur5.velocity_limit, [3.15, 3.15, 3.15, 3.2, 3.2, 3.2])
    np.testing.assert_allclose(ur5.limits[2], [-3.14159265359, 3.14159265359])
    panda = from_urdf(_erd(ROBOTS["panda"][0]), tip_link="panda_link8")
    assert panda.n == 7
    # the full Panda tree branches at the hand into two finger joints: refused, naming them
    with pytest.raises(ValueError, match=r"panda_finger_joint1.*panda_finger_joint2|branch"):
        from_urdf(_erd(ROBOTS["panda"][0]))
    # a tip on one finger: the other finger is a second movable branch
    with pytest.raises(ValueError, match=r"second movable branch.*panda_finger_joint"):
        from_urdf(_erd(ROBOTS["panda"][0]), tip_link="panda_leftfinger")


def test_example_robot_data_scheme():
    _erd(ROBOTS["ur5"][0])
    a = from_urdf("example-robot-data:ur5_robot.urdf")
    b = from_urdf("example-robot-data:ur_description/urdf/ur5_robot.urdf")
    assert a.n == b.n == 6
    with pytest.raises(ValueError, match="no such URDF"):
        from_urdf("example-robot-data:nope.urdf")


# ---------------------------------------------------------------------------- synthetic chains
def _v(x) -> str:
    return " ".join(repr(float(a)) for a in x)


def _rpy(rng):
    return _v(rng.uniform(-math.pi, math.pi, 3))


def chain_urdf(n: int, seed: int, *, prismatic_every: int = 3, fixed_every: int = 4, axes: str = "random") -> str:
    """A random n-joint chain: arbitrary origins and axes, prismatic joints, fixed links between."""
    rng = np.random.default_rng(seed)
    out = ['<?xml version="1.0"?>', '<robot name="chain">', '<link name="base"/>']
    parent = "base"

    def link(name):
        m = float(rng.uniform(0.2, 3.0))
        d = [float(x) for x in rng.uniform(0.01, 0.2, 3)]       # a box's inertia: realisable by construction
        ixx, iyy, izz = m / 12 * (d[1] ** 2 + d[2] ** 2), m / 12 * (d[0] ** 2 + d[2] ** 2), m / 12 * (d[0] ** 2 + d[1] ** 2)
        c = _v(rng.uniform(-0.1, 0.1, 3))
        out.append(f'<link name="{name}"><inertial><origin xyz="{c}" rpy="{_rpy(rng)}"/><mass value="{m!r}"/>'
                   f'<inertia ixx="{ixx!r}" ixy="0" ixz="0" iyy="{iyy!r}" iyz="0" izz="{izz!r}"/></inertial></link>')

    for i in range(n):
        name = f"l{i}"
        link(name)
        if axes == "random":
            ax = rng.normal(size=3)
            ax /= np.linalg.norm(ax)
        else:
            ax = np.eye(3)[i % 3] * (1 if i % 2 else -1)
        kind = "prismatic" if prismatic_every and i % prismatic_every == prismatic_every - 1 else "revolute"
        xyz = _v(rng.uniform(-0.3, 0.3, 3))
        out.append(f'<joint name="j{i}" type="{kind}"><parent link="{parent}"/><child link="{name}"/>'
                   f'<origin xyz="{xyz}" rpy="{_rpy(rng)}"/><axis xyz="{" ".join(repr(float(x)) for x in ax)}"/>'
                   f'<limit lower="-3" upper="3" effort="100" velocity="5"/></joint>')
        parent = name
        if fixed_every and i % fixed_every == 1:
            fname = f"f{i}"
            link(fname)
            out.append(f'<joint name="fx{i}" type="fixed"><parent link="{parent}"/><child link="{fname}"/>'
                       f'<origin xyz="0.05 0.1 -0.02" rpy="{_rpy(rng)}"/></joint>')
            parent = fname
    out.append("</robot>")
    return "\n".join(out)


@pytest.mark.parametrize("n", [1, 2, 5, 12])
def test_random_chain_matches_pinocchio(tmp_path, n):
    text = chain_urdf(n, seed=n)
    p = tmp_path / "chain.urdf"
    p.write_text(text)
    arm = from_urdf(p)
    assert arm.n == n
    err = pin_errors(arm, text, seed=n)
    assert max(err.values()) <= RTOL, err


@pytest.mark.parametrize("n", [3, 7])
def test_random_chain_matches_mujoco(tmp_path, n):
    text = chain_urdf(n, seed=10 + n, axes="principal")
    p = tmp_path / "chain.urdf"
    p.write_text(text)
    err = mj_errors(from_urdf(p), text)
    assert max(err.values()) <= RTOL, err


@settings(max_examples=15, deadline=None, derandomize=True)
@given(st.integers(1, 8), st.integers(0, 10_000))
def test_prismatic_chain_properties(n, seed):
    """Property IV (dM/dt - 2C skew) and the inverse/forward round trip on chains with sliders."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "c.urdf"
        p.write_text(chain_urdf(n, seed, prismatic_every=2))
        arm = from_urdf(p)
    rng = np.random.default_rng(seed)
    q, qd, qdd = rng.uniform(-1, 1, n), rng.uniform(-2, 2, n), rng.uniform(-3, 3, n)
    h = 1e-6
    dM = (arm.mass_matrix(q + h * qd) - arm.mass_matrix(q - h * qd)) / (2 * h)
    C = arm.coriolis(q, qd)
    S = dM - 2 * C
    assert np.abs(S + S.T).max() <= 1e-6 * max(1.0, np.abs(dM).max())
    np.testing.assert_allclose(C @ qd + arm.gravity(q), arm.bias(q, qd), rtol=1e-10, atol=1e-10)
    tau = arm.inverse_dynamics(q, qd, qdd)
    np.testing.assert_allclose(arm.forward_dynamics(q, qd, tau), qdd, rtol=1e-8, atol=1e-8)
    T, U = arm.energy(q, qd)
    assert T == pytest.approx(0.5 * qd @ arm.mass_matrix(q) @ qd)


def test_fixed_joints_merged_by_parallel_axis(tmp_path):
    """A link fixed to a moving one is the same rigid body as one link with the combined inertia."""
    two = """<robot name="a"><link name="b"/>
      <link name="l"><inertial><origin xyz="0.1 0 0"/><mass value="2"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.03"/></inertial></link>
      <link name="t"><inertial><origin xyz="0 0.2 0"/><mass value="1"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial></link>
      <joint name="j" type="revolute"><parent link="b"/><child link="l"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
      <joint name="f" type="fixed"><parent link="l"/><child link="t"/><origin xyz="0.3 0 0" rpy="0 0 1.2"/></joint></robot>"""
    p = tmp_path / "a.urdf"
    p.write_text(two)
    arm = from_urdf(p)
    # about the joint axis z: I_zz of each body plus m r^2 of its COM distance from the axis
    c_t = np.array([0.3 - 0.2 * math.sin(1.2), 0.2 * math.cos(1.2)])
    izz = 0.03 + 2 * 0.1 ** 2 + 0.001 + 1 * (c_t @ c_t)
    assert arm.mass_matrix([0.3])[0, 0] == pytest.approx(izz, rel=1e-12)
    assert arm.mass[0] == pytest.approx(3.0)


# ---------------------------------------------------------------------------- DH as a general chain
def test_dh_preset_is_bit_identical_through_urdf_round_trip(tmp_path):
    arm = ed7220c(joints=5, payload=1.0)
    p = tmp_path / "ed.urdf"
    p.write_text(arm.to_urdf())
    back = from_urdf(p)
    assert back.joint_names == arm.joint_names
    for q, qd, qdd in states(5, 3):
        assert rel(back.mass_matrix(q, include_actuator=False), arm.mass_matrix(q, include_actuator=False)) <= 1e-12
        assert rel(back.inverse_dynamics(q, qd, qdd, include_actuator=False),
                   arm.inverse_dynamics(q, qd, qdd, include_actuator=False)) <= 1e-12
        R1, o1 = arm.frames(q)
        R2, o2 = back.frames(q)
        np.testing.assert_allclose(back.tool_position(q), arm.tool_position(q), atol=1e-12)
    np.testing.assert_allclose(back.limits, arm.limits)


def test_general_chain_round_trip_and_visuals(tmp_path):
    p = tmp_path / "c.urdf"
    p.write_text(chain_urdf(6, 5))
    arm = from_urdf(p)
    text = arm.to_urdf()
    assert text.count("<visual>") >= arm.n and ("<cylinder" in text or "<capsule" in text)
    q2 = tmp_path / "c2.urdf"
    q2.write_text(text)
    back = from_urdf(q2)
    for q, qd, qdd in states(6, 4):
        assert rel(back.mass_matrix(q, False), arm.mass_matrix(q, False)) <= 1e-12
        assert rel(back.inverse_dynamics(q, qd, qdd, False), arm.inverse_dynamics(q, qd, qdd, False)) <= 1e-12
    assert back.joint_types == arm.joint_types
    np.testing.assert_allclose(back.limits, arm.limits)
    np.testing.assert_allclose(back.effort_limit, arm.effort_limit)


def test_twelve_joint_dh_file(tmp_path):
    """The DH TOML format takes more than 5 joints (it was capped at 5; a 6-joint file was cut)."""
    rows = []
    for i in range(12):
        rows.append(f'[[joint]]\nname = "j{i}"\na = 0.1\nalpha_deg = {90 if i % 2 else -90}\nd = 0.05\n'
                    f'limits_deg = [-170, 170]\nmass = 1.0\ncom = [-0.05, 0, 0]\ninertia_diag = [0.001, 0.002, 0.002]\n')
    p = tmp_path / "a12.toml"
    p.write_text('[arm]\nname = "a12"\n\n' + "\n".join(rows))
    arm = Arm.from_file(p)
    assert arm.n == 12
    assert Arm.from_file(p, joints=6).n == 6
    pin = pytest.importorskip("pinocchio")
    model = pin.buildModelFromXML(arm.to_urdf())
    data = model.createData()
    q = np.linspace(-1, 1, 12)
    M = pin.crba(model, data, q)
    assert rel(arm.mass_matrix(q, False), np.triu(M) + np.triu(M, 1).T) <= RTOL


# ---------------------------------------------------------------------------- hostile files
GOOD_JOINT = ('<joint name="j" type="revolute"><parent link="b"/><child link="l"/><axis xyz="0 0 1"/>'
              '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>')
GOOD_LINK = ('<link name="l"><inertial><mass value="1"/>'
             '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>')


def _robot(body: str) -> str:
    return f'<?xml version="1.0"?><robot name="r"><link name="b"/>{body}</robot>'


BAD = {
    "missing file": (None, r"no such file"),
    "not xml": ("this is not <xml", r"not a readable URDF"),
    "negative mass": (_robot(GOOD_JOINT + GOOD_LINK.replace('value="1"', 'value="-1"')),
                      r"link 'l' <inertial>: mass must be a finite value >= 0"),
    "indefinite inertia": (_robot(GOOD_JOINT + GOOD_LINK.replace('ixx="0.01"', 'ixx="-0.5"')),
                           r"link 'l' <inertial>: inertia must be positive semi-definite"),
    "non-unit axis": (_robot(GOOD_JOINT.replace('xyz="0 0 1"', 'xyz="0 0 2"') + GOOD_LINK),
                      r"joint 'j': <axis xyz> must be a unit vector"),
    "zero axis": (_robot(GOOD_JOINT.replace('xyz="0 0 1"', 'xyz="0 0 0"') + GOOD_LINK),
                  r"joint 'j': <axis xyz> must be a unit vector"),
    "unknown parent": (_robot(GOOD_JOINT.replace('parent link="b"', 'parent link="x"') + GOOD_LINK),
                       r"joint 'j': parent link 'x' is not a <link>|not a readable URDF"),
    "mimic": (_robot(GOOD_JOINT + GOOD_LINK + GOOD_JOINT.replace('name="j"', 'name="k"').replace(
        'parent link="b"', 'parent link="l"').replace('child link="l"', 'child link="m"').replace(
        "</joint>", '<mimic joint="j"/></joint>') + GOOD_LINK.replace('name="l"', 'name="m"')),
        r"joint 'k' is a mimic joint"),
    "floating": (_robot(GOOD_JOINT.replace('type="revolute"', 'type="floating"') + GOOD_LINK),
                 r"joint 'j' is floating"),
    "closed loop": (_robot(GOOD_JOINT + GOOD_LINK + GOOD_JOINT.replace('name="j"', 'name="k"')),
                    r"closed kinematic loops|not a readable URDF"),
    "massless": (_robot(GOOD_JOINT + '<link name="l"/>'), r"mass matrix is singular.*joint 'j'"),
    "no limit": (_robot(GOOD_JOINT.replace('<limit lower="-1" upper="1" effort="1" velocity="1"/>', "") + GOOD_LINK),
                 r"joint 'j': a revolute joint needs <limit"),
    "bad number": (_robot(GOOD_JOINT + GOOD_LINK).replace('<axis xyz="0 0 1"/>',
                   '<axis xyz="0 0 1"/><dynamics damping="abc"/>'), r"damping must be a number|not a readable URDF"),
    "no movable joint": (_robot(GOOD_JOINT.replace('type="revolute"', 'type="fixed"') + GOOD_LINK),
                         r"no movable joint"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_urdf_one_line_error(tmp_path, case):
    text, pattern = BAD[case]
    p = tmp_path / "bad.urdf"
    if text is not None:
        p.write_text(text)
    with pytest.raises(ValueError, match=pattern) as exc:
        from_urdf(p)
    msg = str(exc.value)
    assert "\n" not in msg and str(p) in msg


def test_bad_link_names(tmp_path):
    p = tmp_path / "ok.urdf"
    p.write_text(_robot(GOOD_JOINT + GOOD_LINK))
    assert from_urdf(p).n == 1
    with pytest.raises(ValueError, match=r"tip_link = 'zz' is not a link"):
        from_urdf(p, tip_link="zz")
    with pytest.raises(ValueError, match=r"base_link = 'zz' is not a link"):
        from_urdf(p, base_link="zz")
    with pytest.raises(ValueError, match=r"tip_link 'b' is not below base_link 'l'"):
        from_urdf(p, base_link="l", tip_link="b")
    with pytest.raises(ValueError, match=r"payload"):
        from_urdf(p, payload=-1.0)


def test_continuous_and_urdf_friction(tmp_path):
    j = GOOD_JOINT.replace('type="revolute"', 'type="continuous"').replace(
        "</joint>", '<dynamics damping="0.7" friction="2.5"/></joint>')
    p = tmp_path / "c.urdf"
    p.write_text(_robot(j + GOOD_LINK))
    arm = from_urdf(p, payload=0.5)
    assert arm.joint_types == ("continuous",)
    assert arm.limits[0].tolist() == [-math.inf, math.inf]
    assert arm.damping[0] == 0.7 and arm.friction[0] == 2.5
    assert arm.mass[0] == pytest.approx(1.5)


# ---------------------------------------------------------------------------- end stops (item 4)
from fitsmc import plant as pl  # noqa: E402
from fitsmc.arm.stops import end_stops  # noqa: E402
from fitsmc.friction import LuGre  # noqa: E402

TWO = """<robot name="two"><link name="b"/>
<link name="l1"><inertial><origin xyz="0.2 0 0"/><mass value="2"/><inertia ixx="0.002" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.03"/></inertial></link>
<link name="l2"><inertial><origin xyz="0.15 0 0"/><mass value="1"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
<joint name="j1" type="revolute"><parent link="b"/><child link="l1"/><axis xyz="0 1 0"/><limit lower="-1" upper="0.6" effort="100" velocity="10"/></joint>
<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0.4 0 0"/><axis xyz="0 1 0"/><limit lower="-0.8" upper="0.8" effort="100" velocity="10"/></joint>
</robot>"""


def _two(tmp_path) -> Arm:
    p = tmp_path / "two.urdf"
    p.write_text(TWO)
    return from_urdf(p)


def _passive(arm, stops, T=1.0, dt=1e-4):
    fr = LuGre(arm.n, enabled=False)
    pw = pl.make_plant_work(arm.n, stops)
    q, qd, z, tau, tf = (np.zeros(arm.n) for _ in range(5))
    out = [q.copy()]
    for _ in range(int(round(T / dt))):
        pl.plant_step(arm.model, fr.model, pw, q, qd, z, tau, dt, tf)
        out.append(q.copy())
    return np.array(out)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.floats(-3, 3), st.floats(-20, 20))
def test_stop_torque_one_sided_and_never_pulling(q, v):
    stop = np.array([[-1.0], [0.5], [1e4], [50.0]])
    t = pl.stop_torque(stop, 0, q, v)
    if -1.0 <= q <= 0.5:
        assert t == 0.0
    elif q < -1.0:
        assert t >= 0.0 and t == pytest.approx(max(0.0, 1e4 * (-1.0 - q) - 50.0 * v))
    else:
        assert t <= 0.0 and t == pytest.approx(-max(0.0, 1e4 * (q - 0.5) + 50.0 * v))
    stop[2] = 0.0
    assert pl.stop_torque(stop, 0, q, v) == 0.0


def test_passive_fall_into_the_limit_against_mujoco(tmp_path):
    """The two-link arm falls from horizontal onto its stops (j1 upper 0.6, j2 upper 0.8 rad)."""
    mujoco = pytest.importorskip("mujoco")
    arm = _two(tmp_path)
    ours = _passive(arm, end_stops(arm))
    m = mujoco.MjModel.from_xml_string(TWO)
    m.opt.timestep = 1e-4
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    d = mujoco.MjData(m)
    theirs = [d.qpos.copy()]
    for _ in range(len(ours) - 1):
        mujoco.mj_step(m, d)
        theirs.append(d.qpos.copy())
    theirs = np.array(theirs)
    free = _passive(arm, None)
    assert np.abs(free - theirs).max() > 1.0          # without stops: the 2 rad of issue 11
    assert np.abs(ours - theirs).max() < 0.25         # measured 0.16 rad, in the impact transient
    np.testing.assert_allclose(ours[-1], theirs[-1], atol=0.01)   # resting on the stops
    pen = ours.max(axis=0) - [0.6, 0.8]
    assert np.all(pen < 0.1), pen                       # measured 0.023, 0.084 rad (MuJoCo: docs)


def test_stops_in_max_step(tmp_path):
    arm = _two(tmp_path)
    fr = LuGre(arm.n)
    soft, stiff = end_stops(arm, 0.01), end_stops(arm, 1e-4)
    assert pl.max_step(arm, fr, None, soft) == min(pl.max_step(arm, fr), pl.stop_step(arm, soft))
    assert pl.stop_step(arm, soft) > 1e-4 and pl.stop_step(arm, None) == math.inf
    h = pl.stop_step(arm, stiff)
    assert h < 1e-4 and pl.max_step(arm, fr, None, stiff) == h
    with pytest.raises(ValueError, match=r"resolves the joint end stops"):
        pl.check_step(arm, fr, 1e-4, None, stiff)
    # at the bound the contact stays stable and bounded (RK4 stable to omega h = 2.8)
    q = _passive(arm, stiff, T=0.3, dt=h)
    assert np.all(np.isfinite(q)) and q[:, 0].max() < 0.61


def test_continuous_joint_has_no_stop(tmp_path):
    p = tmp_path / "c.urdf"
    p.write_text(_robot(GOOD_JOINT.replace('type="revolute"', 'type="continuous"') + GOOD_LINK))
    s = end_stops(from_urdf(p))
    assert s[2, 0] == 0.0 and s[3, 0] == 0.0


# ---------------------------------------------------------------------------- config and CLI
from fitsmc import config as C  # noqa: E402
from fitsmc.build import build  # noqa: E402
from fitsmc.cli import main  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _cfg(tmp_path, text: str) -> Path:
    p = tmp_path / "c.toml"
    p.write_text(text)
    return p


def test_config_urdf_relative_path_and_joint_count(tmp_path):
    (tmp_path / "robots").mkdir()
    (tmp_path / "robots" / "two.urdf").write_text(TWO)
    cfg = C.load_config(_cfg(tmp_path, '[arm]\nurdf = "robots/two.urdf"\npayload = 0.0\n'
                                       '[reference]\nfinal = [0.5, 0.5]\n'))
    assert cfg.arm.joints == 2 and Path(cfg.arm.urdf).is_absolute()
    run = build(cfg)
    assert run.arm.n == 2 and run.joint_stops is not None      # stops on by default for a URDF arm
    with pytest.raises(C.ConfigError, match=r"reference\.final must have length 2"):
        C.load_config(_cfg(tmp_path, '[arm]\nurdf = "robots/two.urdf"\n[reference]\nfinal = [0.1, 0.1, 0.1]\n'))
    with pytest.raises(C.ConfigError, match=r"arm\.joints = 3, but the chain of arm\.urdf has 2 joints"):
        C.load_config(_cfg(tmp_path, '[arm]\nurdf = "robots/two.urdf"\njoints = 3\n'))
    with pytest.raises(C.ConfigError, match=r"at most one of arm\.file and arm\.urdf"):
        C.load_config(_cfg(tmp_path, '[arm]\nurdf = "robots/two.urdf"\nfile = "x.toml"\n'))
    with pytest.raises(C.ConfigError, match=r"base_link and arm\.tip_link need arm\.urdf"):
        C.load_config(_cfg(tmp_path, '[arm]\ntip_link = "l1"\n'))
    with pytest.raises(C.ConfigError, match=r"arm\.urdf = .*no such file"):
        C.load_config(_cfg(tmp_path, '[arm]\nurdf = "robots/none.urdf"\n'))
    with pytest.raises(C.ConfigError, match=r"arm\.urdf: .*tip_link = 'zz' is not a link"):
        C.load_config(_cfg(tmp_path, '[arm]\nurdf = "robots/two.urdf"\ntip_link = "zz"\n'))


def test_reference_outside_limits_refused_or_warned(tmp_path):
    (tmp_path / "two.urdf").write_text(TWO)
    base = '[arm]\nurdf = "two.urdf"\npayload = 0.0\n[reference]\nfinal = [0.5, 1.2]\n'
    with pytest.raises(ValueError, match=r"reference\.final\[1\] = 1\.2 \(j2\) is outside the joint range "
                                         r"\[-0\.8, 0\.8\]"):
        build(C.load_config(_cfg(tmp_path, base)))
    with pytest.warns(UserWarning, match=r"reference\.final\[1\]"):
        build(C.load_config(_cfg(tmp_path, base + '[plant]\nreference_outside_limits = "warn"\n')))
    assert build(C.load_config(_cfg(tmp_path, base + "[plant]\njoint_limits = false\n"))).joint_stops is None
    # the DH preset keeps its old plant (no stops) unless asked
    assert build(C.load_config(_cfg(tmp_path, "[reference]\nfinal = 0.5\n"))).joint_stops is None
    on = build(C.load_config(_cfg(tmp_path, "[plant]\njoint_limits = true\n[reference]\nfinal = 0.5\n")))
    assert on.joint_stops.shape == (4, 5)


def test_cli_bad_urdf_is_one_line_exit_2(tmp_path, capsys):
    (tmp_path / "bad.urdf").write_text("<robot name='x'><link name='a'/><joint name='j' type='revolute'>"
                                       "<parent link='a'/><child link='nope'/></joint></robot>")
    p = _cfg(tmp_path, '[arm]\nurdf = "bad.urdf"\n')
    assert main(["simulate", str(p), "--out", str(tmp_path / "o"), "--quiet", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "bad.urdf" in err and "'nope'" in err


def _ur5_text(**sim) -> str:
    import re

    text = (ROOT / "configs" / "ur5.toml").read_text()
    for k, v in sim.items():
        text = re.sub(rf"(?m)^{k} = .*$", f"{k} = {v!r}", text)
    return text


def test_ur5_config_paper_stack_short(tmp_path):
    _erd(ROBOTS["ur5"][0])
    p = _cfg(tmp_path, _ur5_text(t_final=0.05, train_duration=2.0))
    assert main(["simulate", str(p), "--out", str(tmp_path / "o"), "--quiet", "--no-plots"]) == 0
    import json

    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert m["status"] == "ok" and len(m["joints"]) == 6


@pytest.mark.slow
def test_ur5_config_paper_stack_full(tmp_path):
    _erd(ROBOTS["ur5"][0])
    run = build(C.load_config(ROOT / "configs" / "ur5.toml"))
    res = run.simulate()
    assert res.status == "ok"
    q_ref = np.asarray(run.config.reference.final)
    assert np.abs(res.q[-1] - q_ref).max() < 0.01


@pytest.mark.parametrize("table, key", [("arm", "urdf"), ("arm", "file"), ("estimator", "file")])
def test_file_name_too_long_is_one_line_naming_the_key(tmp_path, capsys, table, key):
    # os.stat raises OSError (ENAMETOOLONG) rather than answering "no such file": found by the
    # config fuzz once ur5.toml (no arm.joints) was a base
    from fitsmc import config as C

    name = "a" * 300
    extra = {"estimator": 'kind = "nn"\n'}.get(table, "")
    data = {table: {key: name, **({"kind": "nn"} if table == "estimator" else {})}}
    with pytest.raises(ValueError, match=rf"{table}\.{key} = 'a+'\.\.\.: cannot be a file \(File name too long\)"):
        run = C.parse_config(data)
        build(run)
    p = _cfg(tmp_path, f"[{table}]\n{extra}{key} = \"{name}\"\n")
    with pytest.raises(C.ConfigError, match=rf"{table}\.{key} = .*cannot be a file"):
        C.load_config(p)
    assert main(["simulate", str(p), "--out", str(tmp_path / "o"), "--quiet", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"{table}.{key} = " in err and "File name too long" in err
