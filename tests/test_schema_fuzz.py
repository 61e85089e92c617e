"""The fuzz strategies of tests/schema_fuzz.py draw the same data for the same choices.

A strategy that hands out shared mutable objects lets a later mutation edit them, so that the same
choices draw different data further on: Hypothesis' FlakyStrategyDefinition in test_cli_fuzz
(ur5.toml was left out of the fuzz bases for it).  These tests fail on that version of
schema_fuzz.py."""

from __future__ import annotations

import copy
import json

from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

try:
    import schema_fuzz as S
except ImportError:  # tests/ importable as a package
    from tests import schema_fuzz as S

SETTINGS = dict(derandomize=True, deadline=None, database=None, phases=[Phase.generate],
                suppress_health_check=list(HealthCheck))


def _snapshot():
    return repr(S.HOSTILE), json.dumps(S.BASES, sort_keys=True, default=repr)


def test_every_shipped_config_is_a_fuzz_base():
    assert set(S.BASES) == {p.name for p in (S.ROOT / "configs").glob("*.toml")} | {"{}"}
    assert "ur5.toml" in S.BASES


def test_hostile_values_are_fresh_copies():
    before = _snapshot()

    @settings(max_examples=200, **SETTINGS)
    @given(S.HOSTILE_VALUES)
    def one(v):
        if isinstance(v, dict):
            v["written"] = 1
        elif isinstance(v, list):
            v.append("written")

    one()
    assert _snapshot() == before


def test_mutated_configs_leave_their_sources_alone():
    # 4,000 derandomised examples: the old strategy wrote into HOSTILE's {} within them (a table
    # replaced by it, then a key set inside), and Hypothesis raised FlakyStrategyDefinition
    before = _snapshot()
    seen = []

    @settings(max_examples=4000, **SETTINGS)
    @given(S.mutated_configs())
    def one(case):
        if _snapshot() != before and not seen:
            seen.append(case)

    one()
    assert not seen and _snapshot() == before, seen[:1]
