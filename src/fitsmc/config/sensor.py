"""``[sensor]``: what the controller measures (block implementations in :mod:`fitsmc.sensors`)."""

from __future__ import annotations

import math  # noqa: F401
from typing import Annotated, ClassVar, Literal, Union  # noqa: F401

from pydantic import Field, model_validator  # noqa: F401

from .types import *  # noqa: F401,F403
from .types import BlockConfig, ControllerConfig, Variant, _J, _Table, _f, _vec, joint_array  # noqa: F401


class IdealSensorConfig(BlockConfig):
    """``[sensor] kind = "ideal"`` (default): exact joint angles (the paper)."""

    kind: Literal["ideal"]

    def arguments(self, ctx):
        return dict(n=ctx.n)


class EncoderConfig(BlockConfig):
    """``[sensor] kind = "encoder"``: q_meas = quantise(q + noise), delayed by ``delay`` samples.

    ``counts_per_rev`` counts per joint revolution (0 = not quantised), ``noise_std`` [rad]
    (Gaussian, drawn from ``np.random.default_rng(seed)``; ``seed`` defaults to ``sim.seed``),
    ``delay`` in control samples.

    Motor-side encoders: ``motor_counts_per_rev`` (counts per motor revolution, after the
    quadrature decoding, 1 to 1e7) and ``gear_ratio`` (motor turns per joint turn, 1 to 1e5) give
    ``counts_per_rev = motor_counts_per_rev x gear_ratio`` (give both instead of
    ``counts_per_rev``; a dumped config carries all three, consistent).

    Ranges: ``counts_per_rev`` 0 or >= 64 (a count of at most 0.1 rad: coarser cannot resolve a
    servo task; the reference's move must also span a count, a Config check) up to 1e9 (a count
    of 6e-9 rad, beyond any encoder); ``noise_std`` <= 0.1 rad (5.7 deg: a larger noise hides
    any commanded motion; a Config check also compares it with the move); ``delay`` shorter
    than the run.
    """

    kind: Literal["encoder"]
    counts_per_rev: _J(_f(ge=0, le=1e9)) = 0.0
    noise_std: _J(_f(ge=0, le=0.1)) = 0.0
    delay: Annotated[int, Field(ge=0, le=10_000, strict=True)] = 0
    seed: Annotated[int, Field(ge=0, le=2**63 - 1, strict=True)] | None = None
    #: an encoder on the motor shaft (the paper, Sec. II: "optical encoders equipped on each joint
    #: actuator axis"): counts per *motor* revolution and the gear ratio (motor turns per joint
    #: turn); the joint-side resolution is their product, ``counts_per_rev = motor x gear``
    motor_counts_per_rev: _J(_f(ge=1, le=1e7)) | None = None
    gear_ratio: _J(_f(ge=1, le=1e5)) | None = None

    @model_validator(mode="before")
    @classmethod
    def _joint_counts(cls, data):
        # counts_per_rev from the motor encoder and the gear (both given, counts_per_rev not)
        if not isinstance(data, dict) or "counts_per_rev" in data:
            return data
        m, g = data.get("motor_counts_per_rev"), data.get("gear_ratio")
        num = (int, float)

        def ok(v):
            return (isinstance(v, num) and not isinstance(v, bool)) or (
                isinstance(v, list) and 0 < len(v) <= 5 and all(isinstance(x, num) and not isinstance(x, bool) for x in v))
        if ok(m) and ok(g):
            mv, gv = (v if isinstance(v, list) else [v] for v in (m, g))
            if len(mv) != len(gv) and 1 not in (len(mv), len(gv)):
                return data            # the after-check names the length mismatch
            k = max(len(mv), len(gv))
            prod = [float(a) * float(b) for a, b in zip(mv * k if len(mv) == 1 else mv, gv * k if len(gv) == 1 else gv)]
            data = {**data, "counts_per_rev": prod[0] if not isinstance(m, list) and not isinstance(g, list) else prod}
        return data

    @model_validator(mode="after")
    def _motor_side(self):
        m, g = self.motor_counts_per_rev, self.gear_ratio
        if (m is None) != (g is None):
            have, miss = ("motor_counts_per_rev", "gear_ratio") if g is None else ("gear_ratio", "motor_counts_per_rev")
            raise ValueError(f"sensor.{have} needs sensor.{miss} too (joint counts = motor counts x gear ratio)")
        if m is None:
            return self
        mv, gv = (v if isinstance(v, list) else [v] for v in (m, g))
        if len(mv) != len(gv) and 1 not in (len(mv), len(gv)):
            raise ValueError(f"sensor.motor_counts_per_rev ({len(mv)} values) and sensor.gear_ratio ({len(gv)} values) "
                             "must have the same length (or one value)")
        k = max(len(mv), len(gv))
        prod = [a * b for a, b in zip(mv * k if len(mv) == 1 else mv, gv * k if len(gv) == 1 else gv)]
        cpr = self.counts_per_rev if isinstance(self.counts_per_rev, list) else [self.counts_per_rev]
        cpr = cpr * len(prod) if len(cpr) == 1 else cpr
        if len(cpr) != len(prod) or any(abs(a - b) > 1e-9 * b for a, b in zip(cpr, prod)):
            raise ValueError(f"sensor.counts_per_rev = {self.counts_per_rev} disagrees with motor_counts_per_rev x "
                             f"gear_ratio = {prod}: give counts_per_rev (joint side) or the two motor-side keys")
        return self


    def arguments(self, ctx):
        n = ctx.n
        return dict(n=n, counts_per_rev=joint_array(self.counts_per_rev, n), noise_std=joint_array(self.noise_std, n),
                    delay=self.delay, seed=ctx.sim_seed if self.seed is None else self.seed)
