"""``fitsmc bench --montecarlo``: the Monte Carlo batch figure runs and reports (its speed is never asserted)."""

import pytest

from fitsmc import bench


@pytest.fixture(scope="module")
def small():
    return bench.bench_montecarlo(sizes=(1, 2), workers=1, quick=True)


@pytest.mark.slow
def test_batches_reported(small):
    assert small["config"] == "configs/realistic.toml"
    assert small["controllers"] == ["fitsmc", "smc", "pid"]
    assert [b["runs"] for b in small["batches"]] == [1, 2]
    for b in small["batches"]:
        assert b["failed"] == 0
        assert b["wall_s"] > 0 and b["cpu_s"] > 0 and b["cpu_s_per_run"] == pytest.approx(b["cpu_s"] / b["runs"])
    assert small["cpu_s_per_run"] == small["batches"][-1]["cpu_s_per_run"]


@pytest.mark.slow
def test_markdown_line(small):
    line = bench.montecarlo_lines(small)
    assert line.startswith("Monte Carlo (configs/realistic.toml, controllers fitsmc, smc, pid")
    assert "1 runs:" in line and "2 runs:" in line and "CPU s/run" in line


def test_cpu_counter_counts_children():
    import subprocess
    import sys

    c0 = bench._cpu_s()
    subprocess.run([sys.executable, "-c", "s = 0\nfor i in range(3_000_000): s += i"], check=True)
    assert bench._cpu_s() - c0 > 0.05


@pytest.mark.slow
def test_profile_parts_add_up():
    p = bench.montecarlo_profile(runs=1)
    parts = p["parts_s"]
    assert parts["simulation kernel (numba run_loop)"] > 0
    assert sum(parts.values()) == pytest.approx(p["cpu_s_per_run"], rel=1e-9)
    assert p["per_worker_s"]["network training (cache miss)"] > p["per_worker_s"]["network load (cache hit)"]
    # a fresh interpreter's start-up, measured as a spawned worker pays it
    assert p["per_worker_s"]["start-up: imports (a spawned worker; a forked one has them)"] > 0.05
    assert p["config"] == {"dt_plant": 1e-3, "t_final": 3.0, "controllers": ["fitsmc", "smc", "pid"]}
    text = bench.montecarlo_lines({"config": "configs/realistic.toml", "controllers": ["fitsmc", "smc", "pid"],
                                   "batches": [], "profile": p})
    assert "3 controllers x 3 s at the plant step 1 ms (9,000 plant steps)" in text


@pytest.mark.slow
def test_network_is_cached_before_the_timed_batches(tmp_path, monkeypatch, small):
    """On a fresh machine the workers of the first timed batch each trained the friction network
    (8.75 s against 6.97 s for 200 runs); the bench now puts it into the cache first and says so."""
    from fitsmc import config as C
    from fitsmc.bench_montecarlo import _warm_network
    from fitsmc.estimator.nn import cache as nn_cache
    from fitsmc.paper import paper_config_path

    from fitsmc.config import estimator as est_cfg

    monkeypatch.setenv(nn_cache.CACHE_ENV, str(tmp_path))
    est_cfg._trained_net.cache_clear()                  # this process's memo of the nets
    cfg = C.load_config(paper_config_path())
    assert not any(tmp_path.rglob("*"))
    assert _warm_network(cfg) > 0
    entries = sorted(p for p in tmp_path.rglob("*") if p.is_file())
    assert entries, "the warm-up left no network in the cache"
    _warm_network(cfg)                                  # a load: nothing new is written
    assert sorted(p for p in tmp_path.rglob("*") if p.is_file()) == entries
    assert small["network_before_s"] >= 0
    assert "put into its on-disk cache before the batches" in bench.montecarlo_lines(small)


def test_markdown_line_names_how_the_workers_started():
    b = {"runs": 200, "workers": 2, "wall_s": 7.0, "cpu_s": 13.0, "cpu_s_per_run": 0.065, "failed": 0}
    mc = {"config": "configs/realistic.toml", "controllers": ["pid"], "targets_s": {"200": 12.0}}
    line = bench.montecarlo_lines({**mc, "batches": [{**b, "start_method": "fork"}]})
    assert "200 runs: 7.0 s wall on 2 workers (fork), 0.065 CPU s/run (CPU / workers = 6.5 s; target 12 s wall: met)" in line
    assert "targets: 200 runs <= 12 s of wall time on 2 cores, issue 14" in line
    # in one process there are no workers to start
    assert "workers (" not in bench.montecarlo_lines({**mc, "batches": [{**b, "workers": 1, "start_method": None}]})


def test_montecarlo_target_is_judged_on_wall_time():
    # 13 s of wall time misses a 12 s target even when the CPU spread over the workers (11.5 s)
    # would fit in it: serial parts and a busy machine are what the user waits for too
    b = {"runs": 200, "workers": 2, "wall_s": 13.0, "cpu_s": 23.0, "cpu_s_per_run": 0.115, "failed": 0}
    mc = {"config": "configs/realistic.toml", "controllers": ["pid"], "targets_s": {"1000": 60.0, "200": 12.0},
          "batches": [b]}
    line = bench.montecarlo_lines(mc)
    assert "(CPU / workers = 11.5 s; target 12 s wall: missed by 1.08x)" in line
    assert "targets: 200 runs <= 12 s, 1,000 runs <= 60 s of wall time" in line
    assert "targets: none" in bench.montecarlo_lines({**mc, "targets_s": {}})
