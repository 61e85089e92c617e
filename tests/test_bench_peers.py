"""``fitsmc bench --peers``: each peer steps the kernel scenario and agrees with fitsmc (speed never asserted)."""

import json
import subprocess
import sys

import numpy as np
import pytest

import fitsmc
from fitsmc import bench, bench_peers
from fitsmc.bench_peers import AGREEMENT_RAD, PEERS, make_peer, run_peers

T_SHORT = 0.01          # 100 steps: the step reference is well into its transient by then


@pytest.fixture(scope="module")
def arm():
    return fitsmc.ed7220c(joints=4)


@pytest.fixture(scope="module")
def short_run():
    return run_peers(t_final=T_SHORT, repeats=1)


def _installed(name):
    mod = {"pinocchio": "pinocchio", "mujoco": "mujoco", "solve_ivp": "scipy", "numpy": "numpy"}[name]
    pytest.importorskip(mod)


@pytest.mark.parametrize("name", PEERS)
def test_peer_dynamics_match_fitsmc(arm, name):
    """M and C qd + G of every peer equal fitsmc's at random states (independent implementations)."""
    _installed(name)
    peer = make_peer(name, arm, 1e-4)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, qd = rng.uniform(-1.5, 1.5, 4), rng.uniform(-2.0, 2.0, 4)
        M, b = peer.mass_bias(q, qd)
        np.testing.assert_allclose(M, arm.mass_matrix(q), rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(b, arm.bias(q, qd), rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("name", PEERS)
def test_each_peer_agrees_with_fitsmc(short_run, name):
    _installed(name)
    e = short_run["peers"][name]
    assert e["status"] == "agrees", e
    assert 0.0 <= e["agreement_rad"] <= AGREEMENT_RAD
    assert e["ratio"] is not None and e["ratio"] > 0
    assert e["steps_per_s"]["median"] > 0


def test_the_agreement_check_can_fail(arm, monkeypatch):
    """A peer with a 1 % heavier arm moves differently: reported as disagreeing, without a ratio."""
    heavy = arm.replace(mass=np.asarray(arm.mass) * 1.01)
    real = bench_peers.make_peer
    monkeypatch.setattr(bench_peers, "make_peer", lambda name, a, dt: real(name, heavy, dt))
    e = run_peers(["numpy"], t_final=0.05, repeats=1)["peers"]["numpy"]
    assert e["status"] == "disagrees", e
    assert e["agreement_rad"] > AGREEMENT_RAD and e["ratio"] is None
    assert "no ratio" in e["note"]


def test_the_trajectory_moves(arm):
    """Agreement over a horizon in which nothing moved would prove nothing."""
    q, _ = bench_peers.fitsmc_trajectory(T_SHORT)
    assert q.shape == (round(T_SHORT / 1e-4) + 1, 4)
    assert np.max(np.abs(q[-1] - q[0])) > 1e-4


@pytest.mark.parametrize("name,module", [("pinocchio", "pinocchio"), ("mujoco", "mujoco")])
def test_missing_peer_is_skipped_with_a_note(monkeypatch, name, module):
    monkeypatch.setitem(sys.modules, module, None)          # import raises ImportError
    e = run_peers([name], t_final=0.002, repeats=1)["peers"][name]
    assert e["status"] == "skipped"
    assert module in e["note"] and "not installed" in e["note"]
    assert e["ratio"] is None and e["agreement_rad"] is None and e["steps_per_s"] is None


def test_peer_keys_and_table(short_run):
    keys = bench.peer_keys(short_run)
    assert set(keys["peer_ratios"]) == set(PEERS) == set(keys["peer_agreement_rad"])
    lines = bench.peer_table(short_run, 300_000.0)
    assert lines[0].startswith("fitsmc's kernel against")
    for name in PEERS:
        assert any(line.startswith(f"| {name} |") for line in lines)
    json.dumps(keys)                                          # JSON-ready


def test_skipped_peer_in_table():
    fake = {"steps": 10, "agreement_limit_rad": 1e-6,
            "peers": {"mujoco": {"status": "skipped", "note": "mujoco is not installed", "agreement_rad": None,
                                 "steps_per_s": None, "ratio": None}}}
    assert "| mujoco | skipped: mujoco is not installed | | | | n/a |" in bench.peer_table(fake, 1.0)
    assert bench.peer_keys(fake)["peer_ratios"] == {"mujoco": None}


@pytest.mark.parametrize("kw,match", [
    (dict(names=["matlab"]), "peer must be one of"),
    (dict(names="matlab"), "got .matlab."),
    (dict(t_final=float("nan")), "peer horizon"),
    (dict(t_final=0.0), "peer horizon"),
    (dict(repeats=0), "peer repeats"),
    (dict(repeats=True), "peer repeats"),
])
def test_bad_arguments(kw, match):
    with pytest.raises(ValueError, match=match):
        run_peers(**kw)


@pytest.mark.slow
def test_bench_quick_peers_json():
    out = subprocess.run([sys.executable, "-m", "fitsmc.cli", "bench", "--quick", "--json", "--peers"],
                         capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    data = json.loads(out.stdout)
    for key in ("peer_ratios", "peer_agreement_rad"):
        assert set(data[key]) == set(PEERS), data[key]
    for name in PEERS:
        st = data["details"]["peers"]["peers"][name]["status"]
        assert st in ("agrees", "skipped"), (name, st)
        assert (data["peer_ratios"][name] is not None) == (st == "agrees")
