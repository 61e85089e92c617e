"""Tests for :mod:`fitsmc.metrics` (MATLAB-stepinfo-style metrics)."""

from __future__ import annotations

import doctest
import json
import math
from pathlib import Path

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from fitsmc import metrics
from fitsmc.metrics import (
    STEP_INFO_KEYS,
    chattering_index,
    final_error,
    iae,
    itae,
    peak_abs,
    rms_error,
    step_info,
)

GOLDEN = json.loads((Path(__file__).parent / "golden" / "stepinfo_matlab.json").read_text())
EXAMPLES = {ex["name"]: ex for ex in GOLDEN["examples"]}


def _system(ex):
    if "ss" in ex:
        m = ex["ss"]
        return control.ss(m["A"], m["B"], m["C"], m["D"])
    return control.tf(ex["num"], ex["den"])


def _simulate(sys, t):
    t, y = control.step_response(sys, t)
    return np.asarray(t, dtype=float), np.asarray(y, dtype=float).ravel()


def _second_order(t, wn, zeta):
    """Unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2), 0 < zeta < 1."""
    wd = wn * math.sqrt(1.0 - zeta**2)
    return 1.0 - np.exp(-zeta * wn * t) * (
        np.cos(wd * t) + zeta / math.sqrt(1.0 - zeta**2) * np.sin(wd * t)
    )


# ---------------------------------------------------------------------------
# MATLAB golden values
# ---------------------------------------------------------------------------
# MATLAB evaluates stepinfo(sys) on its own coarse automatic grid and prints
# 4 decimals; we evaluate on a fine grid (dt = 1 ms).  Observed differences
# (see the JSON notes) come from MATLAB's grid, hence the tolerances:
#   times (rise, settling): 0.1 % relative; levels (SettlingMin/Max, Peak):
#   0.05 % relative; Overshoot/Undershoot: 0.05 percentage points; PeakTime
#   (flat maximum, MATLAB grid ~0.08 s): 0.05 s absolute.
FINE_TOL = {
    "rise_time": dict(rtol=1e-3, atol=0.0),
    "settling_time": dict(rtol=1e-3, atol=0.0),
    "settling_min": dict(rtol=5e-4, atol=0.0),
    "settling_max": dict(rtol=5e-4, atol=0.0),
    "peak": dict(rtol=5e-4, atol=0.0),
    "overshoot": dict(rtol=0.0, atol=0.05),
    "undershoot": dict(rtol=0.0, atol=0.05),
    "peak_time": dict(rtol=0.0, atol=0.05),
}


@pytest.mark.parametrize(
    "name",
    [
        "doc_stepinfo_tf_1_5_5",
        "doc_obtain_system_characteristics_H",
        "doc_obtain_system_characteristics_H_ST0p005",
    ],
)
@pytest.mark.parametrize("offset", [0.0, -3.5])
def test_matlab_documented_examples(name, offset):
    """MathWorks doc examples; with an initial offset given as ``y_initial``
    (MATLAB ``yinit``) the relative characteristics must be unchanged."""
    ex = EXAMPLES[name]
    sys = _system(ex)
    t, y = _simulate(sys, np.arange(0.0, ex["t_final"] + 5e-4, 1e-3))
    y_final = float(np.real(control.dcgain(sys)))
    info = step_info(
        t,
        y + offset,
        y_final=y_final + offset,
        y_initial=ex["y_initial"] + offset,
        settling_threshold=ex["settling_threshold"],
        rise_limits=tuple(ex["rise_limits"]),
    )
    for key, expected in ex["expected"].items():
        if offset != 0.0 and key in ("settling_min", "settling_max", "peak", "peak_time"):
            continue  # absolute levels (Peak = max|y|) move with the offset
        np.testing.assert_allclose(info[key], expected, err_msg=f"{name}: {key}", **FINE_TOL[key])
    if offset != 0.0 and "settling_min" in ex["expected"]:
        np.testing.assert_allclose(
            info["settling_min"], ex["expected"]["settling_min"] + offset, rtol=0, atol=2e-3
        )


def test_matlab_answers_example_on_inferred_matlab_grid():
    """Full-precision MATLAB output, evaluated on MATLAB's (inferred) grid.

    Peak, SettlingMin and SettlingMax are sample values and match to ~1e-9
    (the grid step is known to 9 significant digits);
    the interpolated rise time matches MATLAB to 1e-4 s, whereas sample-time
    crossings (no interpolation) would be off by 0.016 s.
    """
    ex = EXAMPLES["answers_ss_30_1p2"]
    sys = _system(ex)
    dt = ex["inferred_matlab_grid_dt"]
    t, y = _simulate(sys, dt * np.arange(int(ex["t_final"] / dt)))
    info = step_info(t, y, y_final=1.0)
    exp = ex["expected"]
    for key in ("settling_min", "settling_max", "peak", "overshoot"):
        np.testing.assert_allclose(info[key], exp[key], rtol=1e-8, err_msg=key)
    assert info["undershoot"] == exp["undershoot"] == 0.0
    assert abs(info["rise_time"] - exp["rise_time"]) < 1e-4
    assert abs(info["settling_time"] - exp["settling_time"]) < 0.01  # < dt / 6
    # python-control's sample-time rise time on the same grid is far off
    pc = control.step_info(y, t, final_output=1.0)
    assert abs(pc["RiseTime"] - exp["rise_time"]) > 0.01


# ---------------------------------------------------------------------------
# Agreement with python-control where the definitions agree
# ---------------------------------------------------------------------------
PC_SYSTEMS = {
    "underdamped": control.tf([4.0], [1.0, 1.2, 4.0]),
    "overdamped": control.tf([2.0], [1.0, 3.0, 2.0]),
    "nonminimum_phase": control.tf([-1.0, 1.0], [1.0, 1.0, 1.0]),
    "negative_gain": control.tf([-3.0], [1.0, 2.0, 5.0]),
}


@pytest.mark.parametrize("name", sorted(PC_SYSTEMS))
def test_against_python_control(name):
    sys = PC_SYSTEMS[name]
    dt = 1e-3
    t, y = _simulate(sys, np.arange(0.0, 20.0, dt))
    yf = float(np.real(control.dcgain(sys)))
    ours = step_info(t, y, y_final=yf)
    pc = control.step_info(y, t, final_output=yf)
    # Durations: python-control reports sample times, we interpolate, so we
    # are earlier by less than one sample interval.
    for ours_key, pc_key in [("rise_time", "RiseTime"), ("settling_time", "SettlingTime")]:
        assert abs(ours[ours_key] - pc[pc_key]) <= dt * (1 + 1e-9), ours_key
    assert ours["settling_time"] <= pc["SettlingTime"] + 1e-12
    # Identical definitions (y_init = 0): same values.
    for ours_key, pc_key in [
        ("overshoot", "Overshoot"),
        ("undershoot", "Undershoot"),
        ("peak", "Peak"),
        ("peak_time", "PeakTime"),
    ]:
        np.testing.assert_allclose(ours[ours_key], pc[pc_key], rtol=1e-12, atol=1e-12)
    if name != "overdamped":
        # python-control clips SettlingMin/Max at the final value; for
        # responses that cross it after rising the definitions coincide.
        for ours_key, pc_key in [("settling_min", "SettlingMin"), ("settling_max", "SettlingMax")]:
            np.testing.assert_allclose(ours[ours_key], pc[pc_key], rtol=1e-12)
    if name == "nonminimum_phase":
        assert ours["undershoot"] > 20.0


# ---------------------------------------------------------------------------
# Closed forms
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("zeta", [0.1, 0.3, 0.5, 0.7, 0.9])
def test_second_order_overshoot_closed_form(zeta):
    wn = 3.0
    t = np.linspace(0.0, 20.0, 40001)
    info = step_info(t, _second_order(t, wn, zeta), y_final=1.0)
    expected = 100.0 * math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta**2))
    assert info["overshoot"] == pytest.approx(expected, abs=1e-4)
    assert info["peak"] == pytest.approx(1.0 + expected / 100.0, abs=1e-6)
    wd = wn * math.sqrt(1.0 - zeta**2)
    assert info["peak_time"] == pytest.approx(math.pi / wd, abs=t[1] - t[0])
    assert info["undershoot"] == 0.0


@pytest.mark.parametrize("tau", [0.05, 0.3, 1.0, 2.5])
def test_first_order_rise_and_settling_closed_form(tau):
    t = np.linspace(0.0, 15.0 * tau, 30001)
    y = 2.0 * (1.0 - np.exp(-t / tau))  # gain 2
    info = step_info(t, y, y_final=2.0)
    assert info["rise_time"] == pytest.approx(tau * math.log(9.0), rel=1e-6)
    assert info["settling_time"] == pytest.approx(tau * math.log(50.0), rel=1e-6)
    assert info["overshoot"] == 0.0 and info["undershoot"] == 0.0
    assert info["peak_time"] == pytest.approx(t[-1] - t[0])  # monotone: end of window
    # custom limits: 0 -> 63.2 % is the time constant
    info2 = step_info(t, y, y_final=2.0, rise_limits=(0.0, 1.0 - math.exp(-1.0)))
    assert info2["rise_time"] == pytest.approx(tau, rel=1e-6)


def test_interpolation_on_coarse_grid():
    """Linear interpolation of the crossings (MATLAB), exact for a ramp."""
    t = np.arange(0.0, 11.0)  # 1 s samples
    y = np.clip(t / 10.0, 0.0, 1.0)
    info = step_info(t, y, y_final=1.0, rise_limits=(0.15, 0.85), settling_threshold=0.05)
    assert info["rise_time"] == pytest.approx(7.0)  # 8.5 s - 1.5 s
    assert info["settling_time"] == pytest.approx(9.5)
    assert info["settling_min"] == pytest.approx(0.9)  # first sample >= 0.85
    assert info["settling_max"] == pytest.approx(1.0)


def test_negative_step_and_offset():
    t = np.linspace(0.0, 10.0, 20001)
    base = _second_order(t, 2.0, 0.4)
    y = 5.0 - 2.0 * base  # from 5 down to 3
    info = step_info(t, y, y_final=3.0, y_initial=5.0)
    ref = step_info(t, base, y_final=1.0)
    for key in ("rise_time", "settling_time", "overshoot", "undershoot"):
        assert info[key] == pytest.approx(ref[key], rel=1e-9, abs=1e-12)
    assert info["settling_min"] == pytest.approx(5.0 - 2.0 * ref["settling_max"])
    assert info["peak"] == pytest.approx(5.0)  # max |y| is at t = 0
    assert info["peak_time"] == 0.0


def test_defaults_follow_matlab():
    """y_final defaults to the last sample, y_initial to 0."""
    t = np.linspace(0.0, 5.0, 501)
    y = 0.8 * _second_order(t, 3.0, 0.5)
    assert step_info(t, y) == step_info(t, y, y_final=y[-1], y_initial=0.0)


# ---------------------------------------------------------------------------
# NaN instead of exceptions
# ---------------------------------------------------------------------------
def test_sustained_oscillation_never_settles():
    t = np.linspace(0.0, 10.0, 2001)
    y = 1.0 - np.cos(np.pi * t)  # ends at y = 0, far from y_final = 1
    info = step_info(t, y, y_final=1.0)
    assert math.isnan(info["settling_time"])
    assert info["rise_time"] > 0.0
    assert info["overshoot"] == pytest.approx(100.0)


def test_ramp_never_rises_or_settles():
    t = np.linspace(0.0, 5.0, 501)
    info = step_info(t, t / 10.0, y_final=2.0)  # reaches 0.5 of 2.0
    for key in ("rise_time", "settling_time", "settling_min", "settling_max"):
        assert math.isnan(info[key]), key
    assert info["overshoot"] == 0.0 and info["undershoot"] == 0.0
    assert info["peak"] == pytest.approx(0.5)
    assert info["peak_time"] == pytest.approx(5.0)


@pytest.mark.parametrize("y0", [0.0, 1.7])
def test_zero_amplitude_gives_nan(y0):
    t = np.linspace(0.0, 1.0, 11)
    y = np.full_like(t, y0)
    info = step_info(t, y, y_initial=y0)  # y_final = y[-1] = y0
    relative = ("rise_time", "settling_time", "settling_min", "settling_max")
    for key in relative + ("overshoot", "undershoot"):
        assert math.isnan(info[key]), key
    assert info["peak"] == pytest.approx(abs(y0))
    assert info["peak_time"] == 0.0


def test_nan_per_channel_in_2d():
    t = np.linspace(0.0, 5.0, 501)
    y = np.column_stack([1.0 - np.exp(-3.0 * t), t / 10.0, np.zeros_like(t)])
    info = step_info(t, y, y_final=[1.0, 2.0, 0.0])
    assert info["rise_time"].shape == (3,)
    assert np.isfinite(info["rise_time"][0])
    assert np.isnan(info["rise_time"][1:]).all()
    assert np.isnan(info["overshoot"][2]) and info["overshoot"][1] == 0.0


def test_2d_matches_columns():
    t = np.linspace(0.0, 6.0, 1201)
    cols = [
        _second_order(t, 2.0, 0.2),
        3.0 * _second_order(t, 5.0, 0.8),
        -_second_order(t, 1.0, 0.5),
    ]
    Y = np.column_stack(cols)
    yi = [0.0, 0.5, 0.0]
    multi = step_info(t, Y, y_initial=yi)
    assert set(multi) == set(STEP_INFO_KEYS)
    for j, col in enumerate(cols):
        single = step_info(t, col, y_initial=yi[j])
        for key in STEP_INFO_KEYS:
            np.testing.assert_equal(multi[key][j], single[key])
    assert isinstance(single["rise_time"], float)


# ---------------------------------------------------------------------------
# Input validation
# ---------------------------------------------------------------------------
T_OK = np.linspace(0.0, 1.0, 11)
Y_OK = 1.0 - np.exp(-5.0 * T_OK)


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        (dict(t=T_OK[:, None]), ValueError, r"t must be 1-D"),
        (dict(t=T_OK[:1], y=Y_OK[:1]), ValueError, r"t must have at least 2"),
        (dict(t=np.r_[0.0, 0.2, 0.1, T_OK[3:]]), ValueError, r"strictly increasing.*t\[1\]"),
        (dict(t=np.r_[0.0, 0.0, T_OK[2:]]), ValueError, r"t must be strictly increasing"),
        (dict(t=np.r_[np.nan, T_OK[1:]]), ValueError, r"t must be finite.*t\[0\]"),
        (dict(t="abc"), TypeError, r"t must be a real numeric array"),
        (dict(y=Y_OK[:-1]), ValueError, r"y must have as many samples .* expected 11, got 10"),
        (dict(y=np.r_[Y_OK[:-1], np.inf]), ValueError, r"y must be finite.*y\[10\]"),
        (dict(y=np.zeros((11, 2, 2))), ValueError, r"y must be 1-D .* or 2-D"),
        (dict(y=Y_OK + 1j), TypeError, r"y must be real-valued"),
        (dict(y=["a"] * 11), TypeError, r"y must be a real numeric array"),
        (
            dict(settling_threshold=0.0),
            ValueError,
            r"settling_threshold must be in the open interval \(0, 1\), got 0.0",
        ),
        (dict(settling_threshold=1.0), ValueError, r"settling_threshold .*\(0, 1\), got 1.0"),
        (dict(settling_threshold=-0.02), ValueError, r"settling_threshold"),
        (dict(settling_threshold="2%"), TypeError, r"settling_threshold must be a real number"),
        (dict(settling_threshold=True), TypeError, r"settling_threshold must be a real number"),
        (
            dict(rise_limits=(0.9, 0.1)),
            ValueError,
            r"rise_limits must satisfy 0 <= rise_limits\[0\] < rise_limits\[1\] <= 1, "
            r"got \(0.9, 0.1\)",
        ),
        (dict(rise_limits=(0.5, 0.5)), ValueError, r"rise_limits must satisfy"),
        (dict(rise_limits=(-0.1, 0.9)), ValueError, r"rise_limits must satisfy"),
        (dict(rise_limits=(0.1, 1.1)), ValueError, r"rise_limits must satisfy"),
        (dict(rise_limits=(0.1, 0.5, 0.9)), ValueError, r"rise_limits must be a pair"),
        (dict(rise_limits=0.9), TypeError, r"rise_limits must be a pair"),
        (dict(rise_limits=("a", 0.9)), TypeError, r"rise_limits\[0\] must be a real number"),
        (dict(y_final=np.nan), ValueError, r"y_final must be finite"),
        (dict(y_final=[1.0, 2.0]), ValueError, r"y_final must be a scalar or have one value per"),
        (dict(y_initial=np.inf), ValueError, r"y_initial must be finite"),
        (dict(y_initial="0"), TypeError, r"y_initial must be a real numeric array"),
    ],
)
def test_step_info_validation(kwargs, exc, match):
    args = dict(t=T_OK, y=Y_OK)
    args.update(kwargs)
    t, y = args.pop("t"), args.pop("y")
    with pytest.raises(exc, match=match):
        step_info(t, y, **args)


@pytest.mark.parametrize(
    "func, args, exc, match",
    [
        (iae, (T_OK, Y_OK[:-1]), ValueError, r"e must have as many samples"),
        (itae, (T_OK[::-1], Y_OK), ValueError, r"t must be strictly increasing"),
        (rms_error, (np.zeros((2, 2, 2)),), ValueError, r"e must be 1-D"),
        (rms_error, (Y_OK, T_OK[:-1]), ValueError, r"e must have as many samples"),
        (final_error, (np.array([]),), ValueError, r"e must not be empty"),
        (peak_abs, (np.r_[1.0, np.nan],), ValueError, r"x must be finite"),
        (chattering_index, (T_OK, "tau"), TypeError, r"tau must be a real numeric array"),
    ],
)
def test_tracking_validation(func, args, exc, match):
    with pytest.raises(exc, match=match):
        func(*args)


# ---------------------------------------------------------------------------
# Property-based tests
# ---------------------------------------------------------------------------
T_PROP = np.linspace(0.0, 8.0, 801)


@st.composite
def step_responses(draw):
    """Second-order-like responses, possibly non-minimum-phase, not settled."""
    wn = draw(st.floats(0.5, 8.0))
    zeta = draw(st.floats(0.05, 0.95))
    nmp = draw(st.floats(0.0, 1.5))  # weight of a derivative term -> undershoot
    base = _second_order(T_PROP, wn, zeta)
    deriv = np.gradient(base, T_PROP) / wn
    return base - nmp * deriv


NONZERO_GAIN = st.one_of(st.floats(0.1, 100.0), st.floats(-100.0, -0.1))


@settings(derandomize=True, deadline=None, max_examples=60)
@given(y=step_responses(), a=NONZERO_GAIN, b=st.floats(-100.0, 100.0), y_final=st.floats(0.5, 1.5))
def test_affine_invariance(y, a, b, y_final):
    """y -> a y + b with y_initial, y_final transformed the same way."""
    ref = step_info(T_PROP, y, y_final=y_final, y_initial=0.0)
    new = step_info(T_PROP, a * y + b, y_final=a * y_final + b, y_initial=b)
    for key in ("rise_time", "settling_time"):
        np.testing.assert_allclose(new[key], ref[key], rtol=1e-9, atol=1e-9, err_msg=key)
    for key in ("overshoot", "undershoot"):
        np.testing.assert_allclose(new[key], ref[key], rtol=1e-9, atol=1e-7, err_msg=key)
    lo, hi = ("settling_min", "settling_max") if a > 0 else ("settling_max", "settling_min")
    scale = abs(a) + abs(b)
    np.testing.assert_allclose(new[lo], a * ref["settling_min"] + b, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(new[hi], a * ref["settling_max"] + b, rtol=0, atol=1e-9 * scale)


@settings(derandomize=True, deadline=None, max_examples=60)
@given(y=step_responses(), shift=st.floats(-1000.0, 1000.0), y_final=st.floats(0.5, 1.5))
def test_time_shift_invariance(y, shift, y_final):
    ref = step_info(T_PROP, y, y_final=y_final)
    new = step_info(T_PROP + shift, y, y_final=y_final)
    for key in ("rise_time", "settling_time", "peak_time"):
        np.testing.assert_allclose(new[key], ref[key], rtol=0, atol=1e-9, err_msg=key)
    for key in ("overshoot", "undershoot", "peak", "settling_min", "settling_max"):
        assert new[key] == ref[key] or (math.isnan(new[key]) and math.isnan(ref[key])), key
    e = 1.0 - y
    np.testing.assert_allclose(itae(T_PROP + shift, e), itae(T_PROP, e), rtol=1e-9)
    np.testing.assert_allclose(iae(T_PROP + shift, e), iae(T_PROP, e), rtol=1e-9)


FINITE = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)


@settings(derandomize=True, deadline=None, max_examples=200)
@given(
    y=hnp.arrays(np.float64, st.integers(2, 40), elements=FINITE),
    y_final=st.one_of(st.none(), FINITE),
    y_initial=st.one_of(st.none(), FINITE),
    threshold=st.floats(0.001, 0.5),
)
def test_general_properties(y, y_final, y_initial, threshold):
    """Never raises on valid input; percentages >= 0; durations in range."""
    t = np.linspace(0.0, 1.0, y.size)
    info = step_info(t, y, y_final=y_final, y_initial=y_initial, settling_threshold=threshold)
    for key in ("overshoot", "undershoot"):
        assert math.isnan(info[key]) or info[key] >= 0.0, key
    for key in ("rise_time", "settling_time"):
        v = info[key]
        assert math.isnan(v) or -1e-12 <= v <= 1.0 + 1e-12, key
    assert 0.0 <= info["peak_time"] <= 1.0
    assert info["peak"] == pytest.approx(np.max(np.abs(y)))
    if not math.isnan(info["settling_min"]):
        assert info["settling_min"] <= info["settling_max"]


# ---------------------------------------------------------------------------
# Tracking metrics
# ---------------------------------------------------------------------------
def test_iae_itae_exponential_error():
    tau, T = 0.5, 4.0
    t = np.linspace(0.0, T, 40001)
    e = -np.exp(-t / tau)  # sign must not matter
    assert iae(t, e) == pytest.approx(tau * (1.0 - math.exp(-T / tau)), rel=1e-7)
    expected_itae = tau**2 * (1.0 - math.exp(-T / tau) * (1.0 + T / tau))
    assert itae(t, e) == pytest.approx(expected_itae, rel=1e-7)


def test_iae_itae_sine_and_channels():
    t = np.linspace(0.0, 2.0 * math.pi, 20001)
    E = np.column_stack([np.sin(t), 2.0 * np.sin(t), np.zeros_like(t)])
    np.testing.assert_allclose(iae(t, E), [4.0, 8.0, 0.0], rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(
        itae(t, E), [4.0 * math.pi, 8.0 * math.pi, 0.0], rtol=1e-6, atol=1e-12
    )
    assert isinstance(iae(t, E[:, 0]), float)


def test_rms_final_peak():
    t = np.linspace(0.0, 2.0, 20001)  # two periods of a 1 Hz sine
    e = 3.0 * np.sin(2.0 * math.pi * t)
    assert rms_error(e, t) == pytest.approx(3.0 / math.sqrt(2.0), rel=1e-6)
    assert rms_error(e) == pytest.approx(3.0 / math.sqrt(2.0), rel=1e-3)
    assert rms_error(np.array([3.0, -4.0])) == pytest.approx(math.sqrt(12.5))
    E = np.column_stack([e, -e + 1.0])
    np.testing.assert_allclose(final_error(E), [e[-1], 1.0 - e[-1]])
    np.testing.assert_allclose(peak_abs(E), [3.0, 4.0], rtol=1e-9)


def test_chattering_index_square_wave():
    A, f = 3.0, 5.0
    t = np.linspace(0.0, 1.0, 10001)
    tau = np.where(np.floor(2.0 * f * t + 1e-9) % 2 == 0, A, -A)
    # 2 f T transitions of size 2 A over T = 1 s  ->  4 A f
    assert chattering_index(t, tau) == pytest.approx(4.0 * A * f)
    ramp = np.linspace(0.0, 6.0, t.size)
    np.testing.assert_allclose(
        chattering_index(t, np.column_stack([tau, ramp, np.ones_like(t)])), [60.0, 6.0, 0.0]
    )
    # independent of the time origin, inversely proportional to duration
    assert chattering_index(2.0 * t + 7.0, tau) == pytest.approx(2.0 * A * f)


# performance_table was removed: fitsmc.metrics.evaluate_run (tests/test_evaluate.py) is the one
# per-joint table, with step metrics only for step joints.


def test_module_doctests():
    from fitsmc.metrics import run, step, tracking

    for mod in (metrics, step, tracking, run):
        result = doctest.testmod(mod, optionflags=doctest.NORMALIZE_WHITESPACE)
        assert result.failed == 0, mod.__name__
    assert doctest.testmod(step, optionflags=doctest.NORMALIZE_WHITESPACE).attempted > 0
