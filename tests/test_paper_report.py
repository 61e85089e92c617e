"""The paper report is driven by data (issue 10): no paper number or scenario fact in its prose."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

from fitsmc.build import build_arm
from fitsmc.config import config_to_dict, load_config, parse_config
from fitsmc.paper import paper_config_path, paper_values
from fitsmc.paper.report import _scenario

REPORT = Path(__file__).resolve().parents[1] / "src" / "fitsmc" / "paper" / "report.py"
#: a number followed by a unit, as prose would quote a measured or paper value ("0.1064 %", "33 kg")
NUMBER_WITH_UNIT = re.compile(r"(?<![\w.^-])\d+(\.\d+)?\s?(s|%|kg|mm/s|N m|kg m\^2|rad|rad/s|ms)(?![\w/])")


def _string_constants(source: str):
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            yield node.lineno, node.value


def test_report_prose_holds_no_number_with_a_unit():
    found = [(ln, m.group(0)) for ln, text in _string_constants(REPORT.read_text())
             for m in NUMBER_WITH_UNIT.finditer(text)]
    assert not found, f"numbers written into the report's prose (take them from the data): {found}"


def test_the_check_catches_the_literals_the_report_used_to_carry():
    old = ('"Table 3 reports 0.1064 % on the shoulder"', '"a 33 kg educational arm"', '"about 100 mm/s"',
           '"a Table 2 Coulomb level of 6.98 N m"', '"The 1 rad steps"', '"0.05 kg m^2 per joint"',
           '"at most 1.0 %"', '"after 50 ms"', '"peak at 5 s and 4.9992 s"')
    for text in old:
        assert NUMBER_WITH_UNIT.search(text), text


def test_paper_results_carry_the_table1_facts_the_report_quotes():
    t1 = paper_values()["table1"]
    assert (t1["weight_kg"], t1["load_capacity_kg"], t1["tool_speed_mm_s"]) == (33.0, 1.0, 100.0)


@pytest.fixture(scope="module")
def paper_cfg():
    return load_config(paper_config_path())


def test_scenario_facts_come_from_the_config(paper_cfg):
    arm = build_arm(paper_cfg.arm)
    facts = _scenario(paper_cfg, arm)
    assert facts["steps"] == "1 rad steps"
    assert facts["friction"] == "LuGre friction of Table 2 on every joint"
    assert facts["coulomb"] == "Table 2 Coulomb level of 6.98 N m"
    assert facts["armature"] == "0.05 kg m^2 per joint"
    assert facts["actuator"] == "no actuator limits (as in the paper)"

    d = config_to_dict(paper_cfg)
    d["reference"]["final"] = [0.5, -0.5, 0.5, 0.5]
    d["friction"]["tau_coulomb"] = 5.0
    other = parse_config(d, source="test")
    facts = _scenario(other, build_arm(other.arm))
    assert facts["steps"] == "0.5 rad steps"
    assert facts["friction"] == "LuGre friction (not Table 2's values)"
    assert facts["coulomb"] == "Coulomb level of [5] N m"
