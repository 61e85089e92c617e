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


    def arguments(self, ctx):
        n = ctx.n
        return dict(n=n, counts_per_rev=joint_array(self.counts_per_rev, n), noise_std=joint_array(self.noise_std, n),
                    delay=self.delay, seed=ctx.sim_seed if self.seed is None else self.seed)
