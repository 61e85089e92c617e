"""Tests of the neural-network friction estimator (fitsmc.estimator.nn)."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

from fitsmc.estimator.nn import (
    FORMAT_VERSION, FrictionNN, NotFittedError, lm_jacobian, lm_residuals, lugre_training_data,
    nn_forward_packed, nn_forward_with_weights, nn_hidden_packed, nn_preactivation_packed, packed_layout,
    packed_output_layer, packed_size, train_default, validate_packed,
)
from fitsmc.friction import LuGre

try:
    from reference import nn_ref as ref
except ImportError:  # pragma: no cover - run from the repository root as a package
    from tests.reference import nn_ref as ref

TOL = dict(rtol=1e-12, atol=1e-12)


@pytest.fixture(scope="module")
def lugre():
    return LuGre(1)


@pytest.fixture(scope="module")
def data(lugre):
    return lugre_training_data(lugre, seed=0, duration=10.0, max_samples=3000)


@pytest.fixture(scope="module")
def heldout(lugre):
    return lugre_training_data(lugre, seed=1, duration=10.0, max_samples=4000)


@pytest.fixture(scope="module")
def model(lugre):
    return train_default(lugre, seed=0, duration=10.0, max_samples=3000)


@pytest.fixture(scope="module")
def probe(heldout):
    """Held-out samples plus points far outside the training range."""
    X, _ = heldout
    extra = np.array([[0.0, 0.0, 0.0], [1e-2, 5.0, 10.0], [-1e-2, -5.0, -10.0],
                      [3e-3, -2.0, 4.0], [1.0, 100.0, -50.0]])
    return np.vstack([X[::20], extra])


def _small_fit(X, y, **kw):
    params = dict(max_iter=15, random_state=3)
    params.update(kw)
    return FrictionNN(**params).fit(X[:800], y[:800])


# ------------------------------------------------------------------ accuracy
def test_heldout_r2(model, heldout):
    X, y = heldout
    r2 = model.score(X, y)
    assert r2 >= 0.99, r2
    assert model.loss_ >= 0 and math.isfinite(model.loss_)
    assert model.coefs_hidden_.shape == (10, 3)
    assert model.intercepts_hidden_.shape == (10,)
    assert model.coefs_out_.shape == (10,)
    assert isinstance(model.intercept_out_, float)
    assert model.x_min_.shape == model.x_max_.shape == (3,)
    assert isinstance(model.y_min_, float) and isinstance(model.y_max_, float)
    assert 1 <= model.n_iter_ <= model.max_iter


def test_training_data_is_lugre(lugre):
    """Data = exact LuGre.step along the excitation; y = sigma0 z_mean + sigma1 zdot_mean + sigma2 v."""
    X, y = lugre_training_data(lugre, seed=5, duration=0.5, dt=1e-4)
    assert X.shape == (5000, 3) and y.shape == (5000,)
    z = np.zeros(1)
    for k in range(200):
        z_new, z_mean, zdot_mean = lugre.step(X[k, 2:3], z, 1e-4)
        assert X[k, 0] == z_mean[0] and X[k, 1] == zdot_mean[0]
        z = z_new
    m = lugre
    np.testing.assert_array_equal(y, m.sigma0[0] * X[:, 0] + m.sigma1[0] * X[:, 1] + m.sigma2[0] * X[:, 2])


def test_training_data_excitation(lugre):
    X, y = lugre_training_data(lugre, seed=0, duration=20.0, v_max=2.0)
    v, z = X[:, 2], X[:, 0]
    assert np.isclose(np.max(np.abs(v)), 2.0)
    assert np.mean(np.abs(v) < 0.02) > 0.05                    # dwell / slow crossings
    assert np.any(v > 1.5) and np.any(v < -1.5)                # sliding both ways
    assert np.all(np.abs(z) <= lugre.z_bound()[0] * (1 + 1e-9))
    # pre-sliding: moving, yet the bristle far from its steady deflection
    zss = np.abs(lugre.z_steady(v[:, None])[:, 0])
    assert np.mean((np.abs(v) > 1e-4) & (np.abs(z) < 0.5 * zss)) > 0.005
    X2, y2 = lugre_training_data(lugre, seed=0, duration=20.0, v_max=2.0)
    np.testing.assert_array_equal(X, X2)
    X3, _ = lugre_training_data(lugre, seed=1, duration=20.0, v_max=2.0)
    assert not np.array_equal(X, X3)
    Xd, yd = lugre_training_data(lugre, seed=0, duration=20.0, v_max=2.0, max_samples=1000)
    assert Xd.shape == (1000, 3)
    np.testing.assert_array_equal(Xd, X[::200])


def test_training_data_validation(lugre):
    with pytest.raises(ValueError, match="joint"):
        lugre_training_data(lugre, joint=1)
    with pytest.raises(ValueError, match="frictionless"):
        lugre_training_data(LuGre(2, enabled=[True, False]), joint=1)
    with pytest.raises(ValueError, match="dt"):
        lugre_training_data(lugre, dt=0.0)


# ------------------------------------------------------------------ forward pass vs reference
def test_forward_matches_reference(model, probe):
    m = model
    P_ref = ref.hidden_ref(m.coefs_hidden_, m.intercepts_hidden_, m.x_min_, m.x_max_, probe)
    y_ref = ref.predict_ref(m.coefs_hidden_, m.intercepts_hidden_, m.coefs_out_, m.intercept_out_,
                            m.x_min_, m.x_max_, m.y_min_, m.y_max_, probe)
    np.testing.assert_allclose(m.hidden(probe), P_ref, **TOL)
    np.testing.assert_allclose(m.predict(probe), y_ref, **TOL)
    Q, c = m.physical_output_layer()
    Q_ref, c_ref = ref.physical_layer_ref(m.coefs_out_, m.intercept_out_, m.y_min_, m.y_max_)
    np.testing.assert_allclose(Q, Q_ref, **TOL)
    np.testing.assert_allclose(c, c_ref, **TOL)
    np.testing.assert_allclose(m.hidden(probe) @ Q + c, m.predict(probe), **TOL)


def test_packed_kernels_match_reference(model, probe):
    p = model.pack()
    H = model.hidden_units
    assert p.dtype == np.float64 and p.shape == (packed_size(H, 3),) == (59,)
    lay = packed_layout(H, 3)
    np.testing.assert_array_equal(p[:2], [H, 3])
    np.testing.assert_array_equal(p[lay["W1"]], model.coefs_hidden_.ravel())
    np.testing.assert_array_equal(p[lay["x_min"]], model.x_min_)
    np.testing.assert_array_equal(p[lay["x_max"]], model.x_max_)
    Q, c = model.physical_output_layer()
    np.testing.assert_array_equal(p[lay["Q"]], Q)
    assert p[lay["c"]][0] == c
    Qp, cp = packed_output_layer(p)
    np.testing.assert_array_equal(Qp, Q)
    assert cp == c

    y_ref, P_ref = ref.packed_forward_ref(p, probe)
    rng = np.random.default_rng(0)
    Qa = Q + rng.normal(0.0, 1.0, H)
    ca = c - 0.3
    ya_ref, _ = ref.packed_forward_ref(p, probe, Q=Qa, c=ca)
    P = np.empty(H)
    out = np.empty(len(probe))
    out_w = np.empty(len(probe))
    for k, x in enumerate(probe):
        nn_hidden_packed(p, x, P)
        np.testing.assert_allclose(P, P_ref[k], **TOL)
        out[k] = nn_forward_packed(p, x, P)
        np.testing.assert_allclose(P, P_ref[k], **TOL)
        out_w[k] = nn_forward_with_weights(p, x, Qa, ca, P)
    np.testing.assert_allclose(out, y_ref, **TOL)
    np.testing.assert_allclose(out, model.predict(probe), **TOL)
    np.testing.assert_allclose(out_w, ya_ref, **TOL)


@pytest.mark.parametrize("n_in", [1, 2, 3, 4])
def test_packed_hidden_layer_for_any_input_count(n_in):
    """The three-input path (scaled inputs in registers) and the general loop: both against the
    NumPy reference, and bit for bit the per-neuron sums ``((b + W_0 x_0) + W_1 x_1) + ...``."""
    rng = np.random.default_rng(n_in)
    H = 7
    lay = packed_layout(H, n_in)
    p = np.zeros(packed_size(H, n_in))
    p[0], p[1] = H, n_in
    p[lay["W1"]] = rng.normal(0.0, 2.0, H * n_in)
    p[lay["b1"]] = rng.normal(0.0, 1.0, H)
    p[lay["Q"]] = rng.normal(0.0, 1.0, H)
    p[lay["c"]] = 0.25
    p[lay["x_min"]] = -rng.uniform(0.5, 2.0, n_in)
    p[lay["x_max"]] = rng.uniform(0.5, 2.0, n_in)
    X = np.vstack([rng.uniform(-3.0, 3.0, (40, n_in)), np.full((1, n_in), 1e300), np.full((1, n_in), -np.inf)])
    _, P_ref = ref.packed_forward_ref(p, X)
    W = p[lay["W1"]].reshape(H, n_in)
    lo, hi = p[lay["x_min"]], p[lay["x_max"]]
    P = np.empty(H)
    for k, x in enumerate(X):
        nn_hidden_packed(p, x, P)
        np.testing.assert_allclose(P, P_ref[k], **TOL)
        xs = np.clip((x - lo) * (2.0 / (hi - lo)) - 1.0, -1e100, 1e100)
        pre = p[lay["b1"]].copy()
        for i in range(n_in):
            pre = pre + W[:, i] * xs[i]
        Pre = np.empty(H)
        nn_preactivation_packed(p, x, Pre)
        np.testing.assert_array_equal(Pre, pre)


def test_from_packed(model, probe):
    m2 = FrictionNN.from_packed(model.pack())
    np.testing.assert_allclose(m2.predict(probe), model.predict(probe), **TOL)
    np.testing.assert_array_equal(m2.pack(), model.pack())
    with pytest.raises(ValueError, match="entries"):
        FrictionNN.from_packed(model.pack()[:-1])
    bad = model.pack()
    bad[0] = 2.5
    with pytest.raises(ValueError, match="header"):
        validate_packed(bad)


def test_kernels_saturate_without_nan(model):
    p = model.pack()
    H = model.hidden_units
    P = np.empty(H)
    Q, c = model.physical_output_layer()
    big = [1e10, -1e10, 1e300, -1e300, np.inf, -np.inf]
    for a in big:
        for b in big[:2]:
            for x in (np.array([a, b, a]), np.array([a, 0.0, 0.0]), np.array([0.0, 0.0, a]), np.array([b, a, -a])):
                y = nn_forward_packed(p, x, P)
                assert np.all(np.isfinite(P)) and np.all(np.abs(P) <= 1.0)
                assert math.isfinite(y)
                assert math.isfinite(nn_forward_with_weights(p, x, Q, c, P))
                assert np.all(np.isfinite(model.predict(x[None, :])))
    # NaN propagates (divergence detection)
    assert math.isnan(nn_forward_packed(p, np.array([np.nan, 0.0, 0.0]), P))


# ------------------------------------------------------------------ estimator contract
def test_fit_returns_self_and_is_deterministic(data):
    X, y = data
    est = FrictionNN(max_iter=15, random_state=3)
    assert est.fit(X[:800], y[:800]) is est
    a = _small_fit(X, y)
    b = _small_fit(X, y)
    for attr in ("coefs_hidden_", "intercepts_hidden_", "coefs_out_", "x_min_", "x_max_"):
        assert np.array_equal(getattr(a, attr), getattr(b, attr)), attr
        assert getattr(a, attr).tobytes() == getattr(b, attr).tobytes()
    assert a.intercept_out_ == b.intercept_out_ and a.loss_ == b.loss_ and a.n_iter_ == b.n_iter_
    assert a.pack().tobytes() == b.pack().tobytes() == est.pack().tobytes()
    c = _small_fit(X, y, random_state=4)
    assert not np.array_equal(a.coefs_hidden_, c.coefs_hidden_)
    d = _small_fit(X, y, init="normal", validation_fraction=0.0, n_restarts=2)
    assert np.isnan(d.validation_loss_) and d.n_iter_ <= 15


def test_init_does_no_validation(data):
    X, y = data
    bad = {"hidden_units": -1, "max_iter": 0, "tol": -1.0, "scaling": "zscore", "init": "glorot",
           "n_restarts": 0, "validation_fraction": 0.9, "max_fail": 0}
    for key, value in bad.items():
        est = FrictionNN(**{key: value})
        assert est.get_params()[key] == value
        with pytest.raises(ValueError, match=key):
            est.fit(X, y)
    est = FrictionNN().set_params(hidden_units="ten")
    with pytest.raises(ValueError, match="hidden_units"):
        est.fit(X, y)
    with pytest.raises(ValueError, match="invalid parameter"):
        FrictionNN().set_params(nope=1)


def test_get_params_roundtrip():
    est = FrictionNN(hidden_units=7, random_state=11, init="normal")
    params = est.get_params()
    assert params == dict(hidden_units=7, max_iter=200, tol=1e-10, random_state=11, scaling="minmax",
                          init="normal", n_restarts=1, validation_fraction=0.15, max_fail=6)
    clone = FrictionNN(**params)
    assert clone.get_params() == params and not hasattr(clone, "coefs_hidden_")
    assert "hidden_units=7" in repr(est)


def test_input_validation_messages(data, model):
    X, y = data
    est = FrictionNN()
    with pytest.raises(ValueError, match=r"X must have shape \(k, 3\)"):
        est.fit(X[:, :2], y)
    with pytest.raises(ValueError, match=r"X must have shape \(k, 3\)"):
        est.fit(X[0], y[:1])
    with pytest.raises(ValueError, match=r"y must have shape \(k,\)"):
        est.fit(X, y[:-1])
    with pytest.raises(ValueError, match=r"y must have shape \(k,\)"):
        est.fit(X, y[:, None])
    Xn = X.copy()
    Xn[3, 1] = np.nan
    with pytest.raises(ValueError, match="X must be finite"):
        est.fit(Xn, y)
    yn = y.copy()
    yn[0] = np.inf
    with pytest.raises(ValueError, match="y must be finite"):
        est.fit(X, yn)
    with pytest.raises(ValueError, match="4 \\* n_params = 204"):
        est.fit(X[:100], y[:100])
    with pytest.raises(ValueError, match="X must be a numeric"):
        est.fit([["a", "b", "c"]] * 300, y[:300])
    with pytest.raises(NotFittedError):
        FrictionNN().predict(X)
    with pytest.raises(ValueError, match="reshape"):
        model.predict(X[0])


def test_scaling_none_and_constant_column(data):
    X, y = data
    Xc = X[:800].copy()
    Xc[:, 0] = 0.25                      # constant column: unit gain
    m = FrictionNN(max_iter=20, random_state=0).fit(Xc, y[:800])
    assert m.x_min_[0] == 0.25 and m.x_max_[0] == 2.25
    assert np.all(np.isfinite(m.predict(Xc)))
    m2 = FrictionNN(max_iter=5, random_state=0, scaling="none").fit(X[:800], y[:800])
    np.testing.assert_array_equal(m2.x_min_, -1.0)
    np.testing.assert_array_equal(m2.x_max_, 1.0)
    assert (m2.y_min_, m2.y_max_) == (-1.0, 1.0)


# ------------------------------------------------------------------ LM Jacobian
def test_lm_jacobian_matches_finite_differences():
    rng = np.random.default_rng(7)
    H, k = 4, 25
    Xs = rng.uniform(-1.0, 1.0, (k, 3))
    ys = rng.uniform(-1.0, 1.0, k)
    theta = rng.normal(0.0, 0.8, H * 5 + 1)
    J = lm_jacobian(theta, Xs, H)
    assert J.shape == (k, H * 5 + 1)
    Jfd = np.empty_like(J)
    h = 1e-6
    for i in range(theta.size):
        tp, tm = theta.copy(), theta.copy()
        tp[i] += h
        tm[i] -= h
        Jfd[:, i] = (lm_residuals(tp, Xs, ys, H) - lm_residuals(tm, Xs, ys, H)) / (2 * h)
    np.testing.assert_allclose(J, Jfd, rtol=1e-7, atol=1e-8)


# ------------------------------------------------------------------ files
def test_save_load_roundtrip(model, probe, tmp_path):
    path = model.save(tmp_path / "net")
    assert path.name == "net.npz" and path.exists()
    m2 = FrictionNN.load(path)
    np.testing.assert_array_equal(m2.predict(probe), model.predict(probe))
    assert m2.pack().tobytes() == model.pack().tobytes()
    assert m2.get_params() == model.get_params()
    assert (m2.n_iter_, m2.loss_, m2.stop_reason_) == (model.n_iter_, model.loss_, model.stop_reason_)
    with np.load(path, allow_pickle=False) as f:
        meta = json.loads(str(f["meta"]))
        assert meta["version"] == FORMAT_VERSION
        assert all(f[k].dtype == np.float64 for k in f.files if k != "meta")


def _copy_with(src, dst, **override):
    with np.load(src, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}
    for k, v in override.items():
        if v is None:
            arrays.pop(k)
        else:
            arrays[k] = v
    np.savez(dst, **arrays)
    return dst


def test_load_refuses_pickles_and_bad_files(model, tmp_path):
    crafted = tmp_path / "crafted.npz"
    np.savez(crafted, a=np.array([object()], dtype=object))
    with pytest.raises(ValueError, match="FrictionNN.load"):
        FrictionNN.load(crafted)
    good = model.save(tmp_path / "good.npz")
    obj = _copy_with(good, tmp_path / "obj.npz", coefs_out=np.array([object()] * 10, dtype=object))
    with pytest.raises(ValueError, match="coefs_out.*pickle"):
        FrictionNN.load(obj)
    # a raw pickle stream (protocol 4, the int 1) renamed .npz; written by hand
    fake = tmp_path / "fake.npz"
    fake.write_bytes(b"\x80\x04K\x01.")
    with pytest.raises(ValueError, match="not a FrictionNN .npz"):
        FrictionNN.load(fake)
    npy = tmp_path / "single.npy"
    np.save(npy, np.zeros(3))
    with pytest.raises(ValueError, match="single .npy"):
        FrictionNN.load(npy)
    with pytest.raises(ValueError, match="'coefs_hidden'"):
        FrictionNN.load(_copy_with(good, tmp_path / "m.npz", coefs_hidden=None))
    with pytest.raises(ValueError, match="'intercepts_hidden'"):
        FrictionNN.load(_copy_with(good, tmp_path / "s.npz", intercepts_hidden=np.zeros(9)))
    with pytest.raises(ValueError, match="'x_max'"):
        FrictionNN.load(_copy_with(good, tmp_path / "x.npz", x_max=np.zeros((3, 1))))
    meta = json.loads(str(np.load(good)["meta"]))
    meta["version"] = 99
    with pytest.raises(ValueError, match="version"):
        FrictionNN.load(_copy_with(good, tmp_path / "v.npz", meta=np.array(json.dumps(meta))))
    with pytest.raises(ValueError, match="'meta'"):
        FrictionNN.load(_copy_with(good, tmp_path / "j.npz", meta=np.array("{not json")))
    with pytest.raises(FileNotFoundError):
        FrictionNN.load(tmp_path / "missing.npz")


def test_tansig_is_matlabs_formula_and_tanh_to_a_few_ulp():
    """Eq. 23's activation is MATLAB's tansig, 2 / (1 + exp(-2 n)) - 1, in the kernel (with the
    vectorisable exp_poly) and in the NumPy statement that training and FrictionNN use; both are
    tanh to 4e-16 absolute (not relative: near 0 the formula rounds n away, tansig(1e-17) = 0)."""
    from fitsmc.estimator.nn import forward, packed

    big = np.finfo(float).max
    fl = packed.TANSIG_FLOOR
    x = np.concatenate([np.linspace(-30.0, 30.0, 20001),
                        [0.0, -0.0, 5e-324, -5e-324, 1e-300, -1e-300, -354.0, -355.0, 355.0, 1e10, -1e10, big, -big,
                         fl, -fl, np.nextafter(fl, 0.0), np.nextafter(-fl, 0.0), np.inf, -np.inf]])
    k = np.array([forward.tansig(v) for v in x])
    safe = x >= -fl
    # where exp cannot overflow, the kernel is MATLAB's expression to 2 ulp of 1 (exp_poly is
    # within 1 ulp of libm's exp), and bit for bit beyond the clamp, where both round to +-1
    matlab = np.array([2.0 / (1.0 + math.exp(-2.0 * float(v))) - 1.0 for v in x[safe]])
    assert np.abs(k[safe] - matlab).max() <= 4.5e-16
    assert np.mean(k[safe] == matlab) > 0.99
    np.testing.assert_array_equal(k[x >= fl], 1.0)
    assert np.all(k[~safe] == -1.0)
    # the layer form is the scalar one, entry by entry
    layer = x.copy()
    forward.tansig_layer(layer)
    np.testing.assert_array_equal(layer, k)
    # below the floor the expression rounds to -1 anyway: the shortcut changes no number
    assert all(2.0 / (1.0 + math.exp(-2.0 * v)) - 1.0 == -1.0 for v in np.linspace(-350.0, -packed.TANSIG_FLOOR, 3001))
    assert np.abs(k - np.tanh(x)).max() <= 4e-16
    assert np.abs(packed.tansig(x) - np.tanh(x)).max() <= 4e-16
    assert np.all(np.abs(k) <= 1.0)
    assert math.isnan(forward.tansig(math.nan)) and np.isnan(packed.tansig(np.nan))
    # NumPy's form: float64 of the input's shape, a scalar for a scalar (as np.tanh), no warning
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for v in (0.5, 3, -400.0, np.float64(-1e300), np.inf, -np.inf):
            a = packed.tansig(v)
            assert isinstance(a, np.float64) and a == pytest.approx(np.tanh(v), abs=4e-16)
        a = packed.tansig(np.array([[1.0, -50.0, np.inf]]))
        assert a.shape == (1, 3) and a.dtype == np.float64
        np.testing.assert_allclose(a, [[np.tanh(1.0), -1.0, 1.0]], rtol=0, atol=4e-16)


def test_exp_poly_is_libm_exp_to_one_ulp():
    """The kernel's vectorisable exponential (forward.exp_poly, Cody-Waite + degree-13 Taylor +
    exponent bits) against NumPy's exp: within 1 ulp on its range [-700, 700], dense where
    tansig uses it ([-40, 40]); exact at 0; NaN stays NaN."""
    from fitsmc.estimator.nn import forward

    rng = np.random.default_rng(7)
    x = np.concatenate([np.linspace(-40.0, 40.0, 80001), rng.uniform(-40.0, 40.0, 20000),
                        rng.uniform(-700.0, 700.0, 20000), [-700.0, 700.0, 1e-300, -1e-300, 0.5 * math.log(2.0)]])
    e = np.array([forward.exp_poly(v) for v in x])
    ref = np.exp(x)
    assert np.max(np.abs(e - ref) / np.spacing(ref)) <= 1.0
    assert forward.exp_poly(0.0) == 1.0 and forward.exp_poly(-0.0) == 1.0
    assert math.isnan(forward.exp_poly(math.nan))
