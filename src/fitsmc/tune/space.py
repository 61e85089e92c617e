"""The search space of ``fitsmc tune``: ``[tune.space.<kind>]`` as Optuna parameters, and a trial's
parameters as the config it runs (:func:`trial_config`), or the config's own gains as the first
trial (:func:`start_params`).

Changes here when the way gains map to Optuna parameters changes (per-joint gains, integer
gains, the horizon of a trial).
"""

from __future__ import annotations

from .. import config as C


class TuneError(ValueError):
    """A bad ``fitsmc tune`` request (exit 2): one line naming the flag or key."""


def _space(cfg, controller: str) -> tuple[str, dict]:
    variants = C.compare_variants()
    if controller not in variants:
        raise TuneError(f"--controller {controller!r}: not one of {', '.join(variants)}")
    kind = variants[controller][0]
    space = cfg.tune.space.get(kind)
    if not space:
        have = ", ".join(cfg.tune.space) or "none"
        raise TuneError(f"--controller {controller}: the config has no [tune.space.{kind}] table (it has: {have}); "
                        f"declare the gains to tune, e.g. [tune.space.{kind}] with {{ low, high, log }} per gain")
    return kind, space


def _param_names(space: dict, n: int) -> list[tuple[str, str, int | None]]:
    """(Optuna parameter name, gain, joint or None) in a fixed order."""
    out = []
    for gain, rng in space.items():
        if rng.per_joint:
            out += [(f"{gain}[{j}]", gain, j) for j in range(n)]
        else:
            out.append((gain, gain, None))
    return out


def _is_int_gain(model, gain) -> bool:
    d = model.model_fields[gain].default
    return isinstance(d, int) and not isinstance(d, bool)


def trial_config(cfg, controller: str, params: dict) -> dict:
    """The config dict of one trial: the variant ``controller`` of ``cfg`` with ``params``
    (Optuna names, ``gain`` or ``gain[j]``) in ``[controller]`` and ``[compare.<kind>]``, the
    horizon ``tune.t_final``.  Validated; it re-runs with ``fitsmc simulate``."""
    from ..compare import variant_config

    kind, space = _space(cfg, controller)
    n = cfg.arm.joints
    model = C.schema().gain_tables[kind]
    vc = variant_config(cfg, controller)
    d = C.config_to_dict(vc)
    ctl = dict(d["controller"])
    for pname, gain, j in _param_names(space, n):
        if pname not in params:
            raise TuneError(f"trial parameters lack {pname!r} (the study's space differs from the config's)")
        v = params[pname]
        v = int(round(v)) if _is_int_gain(model, gain) else float(v)
        if j is None:
            ctl[gain] = v
        else:
            cur = ctl.get(gain)
            vec = list(cur) if isinstance(cur, list) else [cur] * n
            vec[j] = v
            ctl[gain] = vec
    d["controller"] = ctl
    d["compare"] = {**d.get("compare", {}), kind: {k: v for k, v in ctl.items()}}
    if cfg.tune.t_final is not None:
        d["sim"] = {**d["sim"], "t_final": cfg.tune.t_final}
    d["name"] = f"{cfg.name}:{controller}:tuned"
    C.parse_config(d, source="trial config")     # raises with the key if a gain combination is invalid
    return d


def _suggest(trial, space: dict, n: int):
    params = {}
    for pname, gain, j in _param_names(space, n):
        rng = space[gain]
        params[pname] = trial.suggest_float(pname, rng.low, rng.high, log=rng.log)
    return params


def start_params(cfg, controller: str) -> tuple[dict | None, str | None]:
    """(Optuna parameters of the config's own gains of ``controller``'s kind, None) or (None, why
    not): a gain outside its ``[low, high]``, or a per-joint value for a shared gain."""
    kind, space = _space(cfg, controller)
    n = cfg.arm.joints
    ctl = C.config_to_dict(_untuned(cfg, controller))["controller"]
    params = {}
    for pname, gain, j in _param_names(space, n):
        v = ctl.get(gain)
        if isinstance(v, list):
            if j is None and len(set(v)) > 1:
                return None, f"{gain} = {v} is per joint and the space shares one value"
            v = v[0] if j is None else v[j]
        rng = space[gain]
        if v is None or not rng.low <= float(v) <= rng.high:
            return None, f"{gain} = {v} is outside tune.space.{kind}.{gain} [{rng.low:g}, {rng.high:g}]"
        params[pname] = float(v)
    return params, None


def _untuned(cfg, controller):
    from ..compare import variant_config

    vc = variant_config(cfg, controller)
    if cfg.tune.t_final is None:
        return vc
    d = C.config_to_dict(vc)
    d["sim"] = {**d["sim"], "t_final": cfg.tune.t_final}
    return C.parse_config(d, source="untuned run")
