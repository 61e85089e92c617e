"""Declared layouts (fitsmc.layout): one declaration per packed array, read by packer and kernel."""

from __future__ import annotations

import inspect
import re

import numpy as np
import pytest

import fitsmc
from fitsmc import layout as lay
from fitsmc import observer as obs
from fitsmc import reference as refm
from fitsmc import sensors as sen
from fitsmc._jit import kernel
from fitsmc.controller import FITSMC, PD, PID, SMC, ComputedTorque
from fitsmc.controller import base as cbase
from fitsmc.controller import ctc as ctcm
from fitsmc.controller import fitsmc as fsm
from fitsmc.controller import pid as pidm
from fitsmc.controller import smc as smcm
from fitsmc.estimator import compensation as comp
from fitsmc.estimator import nn as nnm
from fitsmc.friction import LuGre

N = 3
L = lay.Layout("controller 'demo' params", scalars=("mode", "gain"), rows=("alpha", "beta"), blobs=("model", "w"))


def _net():
    rng = np.random.default_rng(0)
    p = rng.uniform(-1.0, 1.0, nnm.packed_size(4))
    p[:2] = [4, 3]
    lay_ = nnm.packed_layout(4)
    p[lay_["x_min"]] = [-3e-3, -10.0, -10.0]
    p[lay_["x_max"]] = [3e-3, 10.0, 10.0]
    return nnm.FrictionNN.from_packed(p)


def all_blocks(n=N):
    """One instance of every block implementation (with non-trivial blob sizes)."""
    arm = fitsmc.ed7220c(joints=n)
    enc = sen.Encoder(n, counts_per_rev=4096, noise_std=1e-4, delay=2, seed=1)
    enc.prepare(7, 1e-3)
    return [
        refm.Step(n, 0.0, 1.0), refm.Quintic(n, 0.0, 1.0), refm.Sine(n, 0.1, 0.2, 0.3, 0.4),
        sen.IdealEncoder(n), enc, sen.IdealActuator(n), sen.LimitedActuator(n, torque_limit=5.0, disturbance="sine"),
        obs.RED(n), obs.Levant(n), obs.BackwardDifference(n, 0.01), obs.TrueState(n),
        comp.NoCompensation(n), comp.IdealCompensation(n), comp.LuGreObserver(LuGre(n)),
        comp.NNCompensation([_net()] * n, LuGre(n), adapt_rate=1.0),
        FITSMC(arm), ComputedTorque(arm), PID(arm, 10.0, 1.0, 1.0), SMC(arm), PD(arm),
    ]


def test_every_registered_block_has_a_declared_layout_case():
    """The cases above cover the block registry (a new block must come with its layout case)."""
    from fitsmc.blocks import available

    have = {(b.kind, b.name) for b in all_blocks()}
    registered = {(k, nm) for k, names in available().items() for nm in names}
    assert registered <= have, sorted(registered - have)


# ============================================================================ the declaration
def test_offsets_follow_the_declaration():
    # scalars first, then the blob table (blobs + 1 entries), then rows of n, then blobs
    assert (L.mode, L.gain) == (0, 1)
    assert (L.model, L.w) == (2, 3)
    assert L.alpha == (5, 0) and L.beta == (5, 1)
    assert L.size(N, model=4, w=2) == 5 + 2 * N + 6


def test_pack_and_view_round_trip():
    m, w = np.arange(4.0) + 100, np.array([7.0, 8.0])
    p = L.pack(N, mode=2, gain=0.5, alpha=[1.0, 2.0, 3.0], beta=4.0, model=m, w=w)
    assert p.dtype == np.float64 and p.size == L.size(N, model=4, w=2)
    assert L.view(p, "mode", N) == 2 and L.view(p, "gain", N) == 0.5
    np.testing.assert_array_equal(L.view(p, "alpha", N), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(L.view(p, "beta", N), [4.0, 4.0, 4.0])   # a number is broadcast
    np.testing.assert_array_equal(L.view(p, "model", N), m)
    np.testing.assert_array_equal(L.view(p, "w", N), w)
    with pytest.raises(KeyError, match="no field 'nope'"):
        L.view(p, "nope", N)


def test_kernel_reads_the_same_fields_as_the_packer():
    # the namedtuple of offsets is a compile-time constant inside a kernel (and plain Python without JIT)
    @kernel(cache=False)
    def read(p, n):
        return p[L.gain] + lay.row(p, L.beta, n)[n - 1] + lay.blob(p, L.model)[1] + lay.part(lay.blob(p, L.w), 1, 1)[0]

    p = L.pack(N, mode=0, gain=0.5, alpha=1.0, beta=[0.0, 0.0, 2.0], model=np.array([0.0, 30.0]),
               w=np.array([1.0, 400.0]))
    assert read(p, N) == 0.5 + 2.0 + 30.0 + 400.0


def test_fill_gives_zero_state_fields():
    S = lay.Layout("observer 'x' state", scalars=("t_prev", "started"), rows=("x1",), blobs=("ring",))
    s = S.pack(N, fill=0.0, ring=np.ones(4))
    assert s.size == 2 + 2 + N + 4 and S.view(s, "t_prev", N) == 0.0
    np.testing.assert_array_equal(S.view(s, "x1", N), np.zeros(N))


def test_empty_layout_packs_to_nothing():
    E = lay.Layout("sensor 'ideal' params")
    assert E.pack(4).size == 0 and "(empty)" in E.describe()


@pytest.mark.parametrize("values, needle", [
    (dict(alpha=[1.0, 2.0]), r"^controller 'demo' params: row 'alpha' must have n = 3 values, got shape \(2,\)$"),
    (dict(gain=[1.0, 2.0]), r"^controller 'demo' params: scalar 'gain' must be one number"),
    (dict(model=np.zeros((2, 2))), r"^controller 'demo' params: blob 'model' must be a 1-D array"),
    (dict(extra=1.0), r"^controller 'demo' params: unknown field\(s\) \['extra'\]"),
])
def test_pack_errors_name_the_block_and_the_field(values, needle):
    good = dict(mode=0, gain=1.0, alpha=1.0, beta=1.0, model=np.zeros(2), w=np.zeros(1))
    good.update(values)
    with pytest.raises(ValueError, match=needle):
        L.pack(N, **good)


def test_missing_field_is_an_error_without_fill():
    with pytest.raises(ValueError, match=r"^controller 'demo' params: field 'beta' is missing$"):
        L.pack(N, mode=0, gain=1.0, alpha=1.0, model=np.zeros(2), w=np.zeros(1))
    with pytest.raises(ValueError, match=r"blob 'w' is missing"):
        L.pack(N, fill=0.0, model=np.zeros(2))


def test_check_refuses_an_array_of_another_size():
    p = L.pack(N, mode=0, gain=1.0, alpha=1.0, beta=1.0, model=np.zeros(2), w=np.zeros(1))
    L.check(p, N)
    with pytest.raises(ValueError, match=r"^controller 'demo' params: packed array of 15 values does not match"):
        L.check(np.append(p, 0.0), N)
    with pytest.raises(ValueError, match=r"^controller 'demo' params: .*n = 4"):
        L.check(p, 4)
    R = lay.Layout("reference 'step' params", scalars=("t_step",), rows=("initial", "final"))
    msg = r"^reference 'step' params: packed array has 8 values, the layout for n = 3 has 7$"
    with pytest.raises(ValueError, match=msg):
        R.check(np.zeros(8), N)


@pytest.mark.parametrize("kw, needle", [
    (dict(scalars=("a", "a")), r"field names \['a'\] are declared twice"),
    (dict(rows=("pack",)), r"field name 'pack' must be"),
    (dict(blobs=("_x",)), r"field name '_x' must be"),
    (dict(scalars=("count",)), r"field name 'count' must be"),
])
def test_bad_declarations(kw, needle):
    with pytest.raises(ValueError, match=needle):
        lay.Layout("estimator 'x' params", **kw)


# ============================================================================ every block
@pytest.mark.parametrize("blk", all_blocks(), ids=lambda b: f"{b.kind}-{b.name}")
def test_every_block_packs_its_declared_layouts(blk):
    p = blk.params()
    s = blk.initial_state(np.zeros(N))
    blk.PARAMS.check(p, N)
    blk.STATE.check(s, N)
    # the class owns its own declaration (not the Block default) unless it has nothing to pack
    assert blk.PARAMS is not fitsmc.blocks.Block.PARAMS and blk.STATE is not fitsmc.blocks.Block.STATE
    assert blk.kind in blk.PARAMS.owner and blk.kind in blk.STATE.owner
    text = blk.layout()
    for name in blk.PARAMS._fields + blk.STATE._fields:
        assert re.search(rf"^  {name} ", text, re.M), (name, text)


def test_block_layout_prints_the_slots_for_its_n():
    text = FITSMC(fitsmc.ed7220c(joints=N)).layout()
    assert "controller 'fitsmc' params: (n = 3)" in text
    assert re.search(r"^  alpha +row +\[\d+:\d+\]$", text, re.M)
    assert re.search(r"^  model +blob +\[a\[3\]:a\[4\]\] = \[\d+:\d+\]$", text, re.M)
    assert "controller 'fitsmc' state: (n = 3)" in text and re.search(r"^  integral +row", text, re.M)


def test_controller_state_shares_the_clock_fields_of_finish_update():
    # finish_update stamps t_prev/started of whichever state layout it is given
    from fitsmc.controller import pd as pdm

    for mod in (ctcm, fsm, pidm, smcm, pdm):
        assert {"t_prev", "started"} <= set(mod.STATE.scalars) and "scratch" in mod.STATE.blobs
        assert "model" in mod.PARAMS.blobs
    s = ctcm.STATE.pack(N, fill=0.0, scratch=np.zeros(4))
    tau, fb = np.ones(N), np.ones(N)
    assert cbase.finish_update(s, ctcm.STATE, 0.25, tau, np.zeros(N), fb) == 0
    assert ctcm.STATE.view(s, "t_prev", N) == 0.25 and ctcm.STATE.view(s, "started", N) == 1.0


# ============================================================================ no offsets by hand
def _block_modules():
    """Every module holding a registered block (from the registry), plus the controllers' base."""
    import sys

    from fitsmc.blocks import registrations

    mods = {r.cls.__module__: sys.modules[r.cls.__module__] for r in registrations()}
    return tuple(mods[k] for k in sorted(mods)) + (cbase,)


KERNEL_MODULES = _block_modules()


@pytest.mark.parametrize("mod", KERNEL_MODULES, ids=lambda m: m.__name__)
def test_block_kernels_have_no_hand_written_offsets(mod):
    src = inspect.getsource(mod)
    # a literal index or an offset sum into params/state (p[3], s[2 + n + i], p[o + i], st[oc + i])
    bad = re.findall(r"\b(?:p|s|st)\[(?:\d|o\w* *\+|\d+ *\+)[^\]]*\]", src)
    assert not bad, f"{mod.__name__}: hand-written offsets {bad[:5]}"
    # and no layout written in a docstring (``[n, ...]`` lists drift from the code)
    assert not re.search(r"(Params|state|Layout:?) ``\[", src), f"{mod.__name__}: a layout docstring is back"


def test_row_names_of_the_ports_are_used():
    from fitsmc import blocks

    src = "".join(inspect.getsource(m) for m in KERNEL_MODULES)
    for name in ("TRUTH_Q", "TRUTH_QD", "TRUTH_Z", "TRUTH_ZDOT", "TRUTH_TF", "REF_Q", "REF_QD", "REF_QDD",
                 "OBS_Q", "OBS_QD"):
        assert hasattr(blocks, name) and re.search(rf"\[{name}\b", src), name


def test_a_hand_packed_array_is_checked_against_the_declaration():
    class Sloppy(refm.Step):
        def params(self):
            return np.append(super().params(), 0.0)     # one value too many

    blk = Sloppy(N, 0.0, 1.0)
    with pytest.raises(ValueError, match=r"^reference 'step' params: packed array has 8 values, the layout for n = 3"):
        blk.params()

    class Undeclared(fitsmc.blocks.Block):               # no PARAMS/STATE: nothing to check against
        kind, name, n = "reference", "free", N

        def params(self):
            return np.zeros(5)

    assert Undeclared().params().size == 5
