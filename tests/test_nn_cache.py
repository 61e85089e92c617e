"""The on-disk content-hash cache of trained friction networks (fitsmc.estimator.nn.cache)."""

import os

import numpy as np
import pytest

from fitsmc.config.estimator import _friction_key
from fitsmc.estimator.nn import cache
from fitsmc.friction import LuGre

# a short fit keeps these tests fast; the cache does not care how long the fit was
SETTINGS = dict(hidden_units=4, seed=0, duration=2.0, v_max=3.0)
KEY = _friction_key(LuGre(1), 0)


def _fit(key=KEY, **kw):
    s = dict(SETTINGS, **kw)
    return cache.trained_net(key, s["hidden_units"], s["seed"], s["duration"], s["v_max"])


def _files(root):
    return sorted((root / "nn").glob("*.npz")) if (root / "nn").exists() else []


@pytest.fixture
def root(tmp_path, monkeypatch):
    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path))
    return tmp_path


def test_hit_is_bit_identical_and_skips_training(root, monkeypatch):
    a = _fit()
    assert len(_files(root)) == 1
    calls = []
    monkeypatch.setattr(cache, "_train", lambda *a_: calls.append(a_))
    b = _fit()
    assert calls == []                                   # loaded, not retrained
    np.testing.assert_array_equal(a.pack(), b.pack())
    assert (a.n_iter_, a.stop_reason_, a.random_state) == (b.n_iter_, b.stop_reason_, b.random_state)


def test_equals_an_uncached_fit(root, monkeypatch):
    a = _fit()
    b = _fit()                                           # from disk
    monkeypatch.setenv(cache.CACHE_ENV, "off")
    c = _fit()
    np.testing.assert_array_equal(b.pack(), c.pack())
    np.testing.assert_array_equal(a.pack(), c.pack())


@pytest.mark.parametrize("change", [dict(seed=1), dict(hidden_units=5), dict(duration=2.5), dict(v_max=2.0),
                                    dict(key=KEY[:1] + (KEY[1] * 1.01,) + KEY[2:])])
def test_every_ingredient_keys_the_cache(root, change):
    kw = dict(SETTINGS)
    kw.update(change)
    key = kw.pop("key", KEY)
    assert cache.cache_key(key, kw["hidden_units"], kw["seed"], kw["duration"], kw["v_max"]) != \
        cache.cache_key(KEY, **SETTINGS)


def test_versions_and_code_key_the_cache(monkeypatch):
    k0 = cache.cache_key(KEY, **SETTINGS)
    monkeypatch.setattr(cache, "_code_digest", lambda: "other code")
    assert cache.cache_key(KEY, **SETTINGS) != k0
    monkeypatch.undo()
    import fitsmc

    monkeypatch.setattr(fitsmc, "__version__", "0.0.0-other")
    assert cache.cache_key(KEY, **SETTINGS) != k0


@pytest.mark.parametrize("garbage", [b"", b"not a zip", b"PK\x03\x04" + b"\x00" * 40])
def test_corrupt_file_is_retrained_and_replaced(root, garbage):
    a = _fit()
    (path,) = _files(root)
    path.write_bytes(garbage)
    b = _fit()
    np.testing.assert_array_equal(a.pack(), b.pack())
    assert path.stat().st_size > 100                     # replaced by a good file


@pytest.mark.parametrize("value", ["off", "", "0", "none", "OFF"])
def test_disabled(tmp_path, monkeypatch, value):
    monkeypatch.setenv(cache.CACHE_ENV, value)
    assert cache.cache_root() is None
    monkeypatch.chdir(tmp_path)
    _fit()
    assert list(tmp_path.iterdir()) == []


def test_default_root_follows_xdg(monkeypatch, tmp_path):
    monkeypatch.delenv(cache.CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache.cache_root() == tmp_path / "fitsmc"


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root writes anywhere")
def test_unwritable_root_still_returns_the_fit(tmp_path, monkeypatch):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    monkeypatch.setenv(cache.CACHE_ENV, str(ro))
    try:
        assert _fit().pack().size > 0
    finally:
        ro.chmod(0o700)


def test_root_that_is_a_file_still_returns_the_fit(tmp_path, monkeypatch):
    f = tmp_path / "a-file"
    f.write_text("x")
    monkeypatch.setenv(cache.CACHE_ENV, str(f))
    assert _fit().pack().size > 0
