"""``[estimator]``: the friction estimate (block implementations in :mod:`fitsmc.estimator`)."""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Annotated, ClassVar, Literal  # noqa: F401

from pydantic import Field, model_validator  # noqa: F401

from .types import *  # noqa: F401,F403
from .types import BlockConfig, ControllerConfig, Variant, _J, _Table, _f, joint_array  # noqa: F401


class NoEstimatorConfig(BlockConfig):
    """``[estimator] kind = "none"`` (default): no friction compensation."""

    kind: Literal["none"]

    def arguments(self, ctx):
        return dict(n=ctx.nominal_friction.n)


class IdealEstimatorConfig(BlockConfig):
    """``[estimator] kind = "ideal"``: the true friction torque (upper bound; reads plant truth)."""

    kind: Literal["ideal"]

    def arguments(self, ctx):
        return dict(n=ctx.nominal_friction.n)


class LuGreObserverConfig(BlockConfig):
    """``[estimator] kind = "lugre_observer"``: nominal LuGre copy (friction table = nominal)."""

    kind: Literal["lugre_observer"]

    def arguments(self, ctx):
        return dict(nominal_friction=ctx.nominal_friction)


class NNEstimatorConfig(BlockConfig):
    """``[estimator] kind = "nn"``: 3-10-1 FFNN per joint with Eq. 56 adaptation (sign corrected).

    ``file`` loads one trained network for every joint; without it each joint's network is fitted
    offline to its nominal LuGre model (joints with identical nominal friction share one fit)."""

    kind: Literal["nn"]
    inputs: Literal["observer", "paper"] = "observer"
    #: zeta_1 (the paper: 1e-3) and the leakage [1/s per zeta]: up to 1e3, beyond which the
    #: forward-Euler weight update (Eq. 56) at any control period is unstable for unit features
    adapt_rate: _f(ge=0, le=1e3) = 0.0
    leakage: _f(ge=0, le=1e3) = 0.0
    #: N (the paper: 10).  Levenberg-Marquardt costs ~ samples x (4N + 1)^2 per iteration:
    #: measured 4.9 / 10.7 / 23.6 s for N = 10 / 20 / 32 on this 2-core machine under load, and
    #: N = 200 ran silently past 100 s (hostile test); 32 keeps a build under half a minute
    hidden_units: Annotated[int, Field(ge=1, le=32, strict=True)] = 10
    train_seed: Annotated[int, Field(ge=0, le=2**32 - 1, strict=True)] = 0
    train_duration: Annotated[float, Field(gt=0, le=600, allow_inf_nan=False)] = 20.0
    train_v_max: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False)] = 10.0
    file: str | None = None


    def arguments(self, ctx):
        nominal_friction = ctx.nominal_friction
        n = nominal_friction.n
        if self.file is not None:
            from ..estimator.nn import FrictionNN

            nets = [FrictionNN.load(existing_file("estimator.file", self.file))] * n
        else:
            nets = [_trained_net(_friction_key(nominal_friction, j), self.hidden_units, self.train_seed,
                                 self.train_duration, self.train_v_max) for j in range(n)]
        return dict(nets=nets, nominal_friction=nominal_friction, inputs=self.inputs, adapt_rate=self.adapt_rate,
                    leakage=self.leakage)


def existing_file(key: str, path: str) -> str:
    """``path`` made absolute; a missing file is an input error naming its key and the path it
    resolved to (FileNotFoundError is no ValueError).  load_config has made relative paths
    absolute against the config's folder, a config built from a dict resolves against the cwd."""
    resolved = Path(path).absolute()
    try:
        found = resolved.is_file()
    except OSError as exc:      # a name too long for the file system, a loop of links
        raise ValueError(f"{key} = {path[:80]!r}{'...' if len(path) > 80 else ''}: cannot be a file ({exc.strerror})") from None
    if not found:
        how = "" if Path(path).is_absolute() else " (relative to the working directory)"
        raise ValueError(f"{key} = {path!r}: no such file {resolved}{how}")
    return str(resolved)


def _friction_key(f, j: int):
    return tuple(float(getattr(f, k)[j]) for k in ("sigma0", "sigma1", "sigma2", "tau_coulomb", "tau_static", "omega_stribeck", "exponent"))


@functools.lru_cache(maxsize=32)
def _trained_net(key, hidden_units, seed, duration, v_max):
    # in this process by lru_cache, across processes by the on-disk content-hash cache
    from ..estimator.nn.cache import trained_net

    return trained_net(key, hidden_units, seed, duration, v_max)
