"""FIT-SMC's gains travel TOML -> dict -> FITSMCConfig (one validation) -> PARAMS.pack -> kernel
(issue 10, item 2): no keyword copy, no second validation, and the Python API gives the config's
error text."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as hs

import fitsmc
from fitsmc import config as C
from fitsmc.build import build
from fitsmc.config.controller import FITSMCConfig
from fitsmc.controller import FITSMC
from fitsmc.controller.fitsmc import PARAMS

FIELDS = ("alpha", "beta", "exponent", "reaching_linear", "reaching_switch", "boundary_layer")


@pytest.fixture(scope="module")
def arm():
    return fitsmc.ed7220c(joints=4)


def _config_error(table: dict) -> str:
    with pytest.raises(C.ConfigError) as err:
        C.parse_config({"arm": {"joints": 4}, "controller": dict(kind="fitsmc", **table)})
    # "config: controller.alpha: ..." -> "controller.alpha: ..."
    return str(err.value).split(": ", 1)[1]


@settings(derandomize=True, deadline=None, max_examples=40)
@given(field=hs.sampled_from(FIELDS + ("switch", "feedback", "reaching_inside_mass")),
       value=hs.one_of(hs.floats(allow_nan=True, allow_infinity=True), hs.just(-1.0), hs.just(0.0),
                       hs.just(1e300), hs.text(max_size=3), hs.lists(hs.floats(-10, 10), min_size=4, max_size=4)))
def test_constructor_and_config_refuse_with_the_same_text(arm, field, value):
    try:
        FITSMCConfig(kind="fitsmc", **{field: value})
    except Exception:
        pass
    else:
        return                                    # a valid value: nothing to compare
    with pytest.raises(ValueError) as err:
        FITSMC(arm, **{field: value})
    assert str(err.value) == _config_error({field: value})


def test_numpy_values_are_accepted_as_the_config_would(arm):
    a = FITSMC(arm, alpha=np.array([1.0, 2.0, 3.0, 4.0]), beta=np.float64(2.5))
    b = FITSMC(arm, alpha=[1.0, 2.0, 3.0, 4.0], beta=2.5)
    assert np.array_equal(a.params(), b.params())
    assert a.alpha.tolist() == [1.0, 2.0, 3.0, 4.0] and a.beta.tolist() == [2.5] * 4
    with pytest.raises(ValueError, match=r"controller\.alpha must have length 4 \(the arm's joints\), got 3"):
        FITSMC(arm, alpha=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match=r"controller\.alpha\.2: Input should be a finite number"):
        FITSMC(arm, alpha=np.array([1.0, 2.0, np.nan, 3.0]))


def test_a_config_builds_the_controller_without_its_constructor(monkeypatch):
    # the hop "arguments() copy -> __init__ re-validates" is gone: building from a config never
    # calls FITSMC.__init__, and the packed params are the table's values through PARAMS
    def refuse(*a, **k):
        raise AssertionError("FITSMC.__init__ called on the config path")

    from fitsmc.paper import paper_config_path

    cfg = C.load_config(paper_config_path())
    monkeypatch.setattr(FITSMC, "__init__", refuse)
    run = build(cfg)
    ctl = run.blocks["controller"]
    assert isinstance(ctl, FITSMC) and ctl.config is cfg.controller
    p = ctl.params()
    for f in FIELDS:
        assert np.array_equal(PARAMS.view(p, f, 4), np.broadcast_to(getattr(cfg.controller, f), (4,)))


def test_python_api_and_config_pack_the_same_params(arm):
    table = dict(alpha=30.0, beta=[1.0, 2.0, 3.0, 4.0], exponent=0.5, reaching_linear=30.0, reaching_switch=1.0,
                 switch="tanh", boundary_layer=0.05, reaching_inside_mass=False, feedback="s")
    from fitsmc.blocks import BuildContext

    via_cfg = FITSMCConfig(kind="fitsmc", **table).build(FITSMC, BuildContext(n=4, nominal_arm=arm,
                                                                              estimator_adapts=True))
    assert np.array_equal(via_cfg.params(), FITSMC(arm, **table).params())
    # params() hands out a copy: a caller's edit does not reach the controller
    p = via_cfg.params()
    p[:] = 0.0
    assert np.array_equal(via_cfg.params(), FITSMC(arm, **table).params())


def test_numpy_items_and_tuples_count_as_numbers_and_bools_do_not(arm):
    a = FITSMC(arm, alpha=(np.float32(2.0), 3, np.int64(4), 5.0))
    assert a.alpha.tolist() == [2.0, 3.0, 4.0, 5.0]
    with pytest.raises(ValueError, match=r"^controller\.alpha: "):
        FITSMC(arm, alpha=True)
    with pytest.raises(ValueError, match=r"^controller\.alpha: must have at most 32 items"):
        FITSMC(arm, alpha=np.ones(10_000))
