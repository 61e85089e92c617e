"""The block registry: every registered block is in the config schema, is built from its table,
is a compare variant (controllers), is compiled by ``fitsmc warmup`` and has a NumPy reference
twin; the registry refuses inconsistent registrations; defaults live in the config models."""

from __future__ import annotations

import importlib
import inspect

import pytest
from pydantic import BaseModel

from fitsmc import blocks
from fitsmc import config as C
from fitsmc._jit import LazyComponent
from fitsmc.build import build
from fitsmc.cli import warmup_modules
from fitsmc.compare import variant_config

try:
    from reference.twins import all_twins
except ImportError:  # pragma: no cover
    from tests.reference.twins import all_twins

REGS = blocks.registrations()
IDS = [f"{r.kind}.{r.name}" for r in REGS]
#: table values that keep a block's build fast (an NN fit on 20 s of data takes seconds)
FAST = {("estimator", "nn"): {"train_duration": 0.2}}


def test_available_lists_every_kind_in_block_order():
    av = blocks.available()
    assert tuple(av) == blocks.BLOCK_ORDER
    assert av["controller"][0] == "ctc" and {"ctc", "fitsmc", "pid", "smc"} <= set(av["controller"])
    assert {"red", "levant", "backward_difference", "true_state"} <= set(av["observer"])
    assert sum(len(v) for v in av.values()) == len(REGS)


@pytest.mark.parametrize("reg", REGS, ids=IDS)
def test_block_is_in_the_config_schema(reg):
    assert reg.name in C._kinds(reg.kind)
    schema = C.Config.model_json_schema()
    assert reg.config.__name__ in schema["$defs"]
    # a table of that kind validates to the registered model
    cfg = C.parse_config({reg.kind: {"kind": reg.name, **FAST.get((reg.kind, reg.name), {})}})
    assert type(getattr(cfg, reg.kind)) is reg.config


@pytest.mark.parametrize("reg", REGS, ids=IDS)
def test_block_is_built_from_its_table(reg):
    cfg = C.parse_config({reg.kind: {"kind": reg.name, **FAST.get((reg.kind, reg.name), {})}})
    block = build(cfg).blocks[reg.kind]
    assert type(block) is reg.cls and block.kind == reg.kind and block.name == reg.name


@pytest.mark.parametrize("reg", [r for r in REGS if r.kind == "controller"], ids=lambda r: r.name)
def test_controller_is_a_compare_variant(reg):
    mine = [nm for nm, (kind, _) in C.compare_variants().items() if kind == reg.name]
    assert mine, f"controller {reg.name} has no compare variant"
    assert set(mine) <= set(C.COMPARE_CONTROLLERS)
    assert reg.name in C.CompareConfig.model_fields      # its [compare.<kind>] gain table
    for nm in mine:
        assert variant_config(C.Config(), nm).controller.kind == reg.name


@pytest.mark.parametrize("reg", REGS, ids=IDS)
def test_block_is_warmed_up(reg):
    assert reg.cls.__module__ in warmup_modules()
    mod = importlib.import_module(reg.cls.__module__)
    step = inspect.getattr_static(reg.cls, "step")
    assert isinstance(step, LazyComponent)
    assert any(obj is step for obj in vars(mod).values()), "warm-up compiles the module's components"


def test_every_block_has_a_numpy_twin():
    twins = all_twins()
    missing = [f"{r.kind}.{r.name}" for r in REGS if (r.kind, r.name) not in twins]
    assert not missing, f"no NumPy reference twin in tests/reference/ for {missing}"
    assert all(callable(f) for f in twins.values())


@pytest.mark.parametrize("reg", REGS, ids=IDS)
def test_class_defaults_come_from_the_config_model(reg):
    sig = inspect.signature(reg.cls.__init__)
    for name, p in sig.parameters.items():
        f = reg.config.model_fields.get(name)
        if f is None or p.default is inspect.Parameter.empty or f.default is None or isinstance(f.default, BaseModel):
            continue
        assert p.default == f.default, f"{reg.cls.__name__}({name}={p.default!r}) but {reg.config.__name__}.{name} = {f.default!r}"


def test_registration_is_checked():
    from fitsmc.config.controller import CTCConfig
    from fitsmc.controller import ComputedTorque, FITSMC

    with pytest.raises(ValueError, match="block kind must be one of"):
        blocks.register("planner", "ctc", CTCConfig)
    with pytest.raises(ValueError, match=r"must declare kind: Literal\['pd2'\]"):
        blocks.register("controller", "pd2", CTCConfig)
    with pytest.raises(ValueError, match="declares kind 'controller', name 'fitsmc'"):
        blocks.register("controller", "ctc", CTCConfig)(FITSMC)
    with pytest.raises(TypeError, match="is not a fitsmc.blocks.Block"):
        blocks.register("controller", "ctc", CTCConfig)(int)
    before = blocks.generation()
    assert blocks.register("controller", "ctc", CTCConfig)(ComputedTorque) is ComputedTorque   # idempotent
    assert blocks.lookup("controller", "ctc").cls is ComputedTorque and blocks.generation() > before


def test_unregistered_kind_is_an_error_not_a_default():
    with pytest.raises(ValueError, match=r"controller.kind = 'lqr' is not a registered controller \(registered: 'ctc'"):
        blocks.lookup("controller", "lqr")


def test_a_block_registered_later_joins_the_schema_and_compare():
    """What a plugin outside the package does: register, and the schema is rebuilt."""
    from typing import ClassVar, Literal

    from fitsmc.config.controller import ControllerConfig
    from fitsmc.controller import ComputedTorque

    class LateConfig(ControllerConfig):
        description: ClassVar[str] = "a late controller"
        kind: Literal["late_ctc"]
        omega: float = 7.0

        def arguments(self, ctx):
            return dict(nominal_arm=ctx.nominal_arm, omega=self.omega)

    class Late(ComputedTorque):
        name = "late_ctc"

    try:
        blocks.register("controller", "late_ctc", LateConfig)(Late)
        cfg = C.parse_config({"controller": {"kind": "late_ctc", "omega": 9.0}})
        assert isinstance(build(cfg).blocks["controller"], Late)
        assert "late_ctc" in C.COMPARE_CONTROLLERS and "late_ctc" not in C.CompareConfig().controllers
        assert variant_config(cfg, "late_ctc").estimator.kind == "none"
    finally:
        blocks._unregister("controller", "late_ctc")
    assert "late_ctc" not in C.COMPARE_CONTROLLERS


def test_fitsmc_feedback_unused_without_adaptation_is_said():
    base = {"controller": {"kind": "fitsmc", "feedback": "minv_s"}}
    run = build(C.parse_config(base))            # estimator "none": nothing reads the feedback
    ctl = run.blocks["controller"]
    assert ctl.feedback == "none"
    assert "controller.feedback = 'minv_s' is unused" in ctl.describe()["notes"][0]
    adapting = dict(base, estimator={"kind": "nn", "adapt_rate": 1e-3, "train_duration": 0.2})
    ctl = build(C.parse_config(adapting)).blocks["controller"]
    assert ctl.feedback == "minv_s" and "notes" not in ctl.describe()


def test_compare_default_keeps_the_builtin_six_in_order():
    assert C.CompareConfig().controllers == ["pid", "ctc", "smc", "fitsmc", "fitsmc_nocomp", "fitsmc_ideal"]
    assert C.COMPARE_CONTROLLERS[:6] == ("pid", "ctc", "smc", "fitsmc", "fitsmc_nocomp", "fitsmc_ideal")


def test_readme_block_table_is_the_registry():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert blocks.markdown_table() in text, "README's block table is stale: paste python -m fitsmc.blocks"


def test_assembled_models_pickle():
    """Monte Carlo workers receive configs by pickle: the assembled models are found by name."""
    import pickle

    cfg = C.parse_config({"compare": {"pid": {"omega": 3.0}}, "montecarlo": {"controllers": ["pid"]}})
    back = pickle.loads(pickle.dumps(cfg))
    assert back == cfg and type(back.compare) is C.CompareConfig and type(back) is C.Config
