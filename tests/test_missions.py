"""The shipped missions and the mission format's JSON Schema: every file valid, the schema current."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from executive.cli import main
from executive.mission import load_mission
from executive.mission_schema import SCHEMA_PATH, mission_schema, schema_text
from executive.validate_cli import default_registry

REPO = Path(__file__).resolve().parents[1]
MISSIONS = sorted((REPO / "missions").glob("*.yaml"))


@pytest.fixture(scope="module")
def registry():
    return default_registry()


def test_every_skill_of_the_valve_task_is_a_registered_leaf(registry):
    for name in ("find_valve", "approach", "grasp", "turn_valve", "push_lever", "release", "retreat", "home"):
        spec = registry.get(name)
        assert spec is not None and spec.kind == "skill", name
        for p in spec.params:
            assert p.doc, f"{name}.{p.name} has no documentation"
            if p.type == "float":
                assert p.min is not None and p.max is not None, f"{name}.{p.name} has no range"


@pytest.mark.parametrize("path", MISSIONS, ids=[p.name for p in MISSIONS])
def test_shipped_missions_validate(path, registry, capsys):
    load_mission(path, registry)
    assert main(["validate", str(path)]) == 0
    assert "is valid" in capsys.readouterr().out


def test_the_shipped_schema_is_the_generated_one(registry):
    shipped = (REPO / SCHEMA_PATH).read_text()
    assert shipped == schema_text(registry), "run `hubo-drc schema` to regenerate missions/mission.schema.json"


def test_the_schema_knows_every_leaf_and_its_parameters(registry):
    schema = mission_schema(registry)
    skills = schema["$defs"]["skill"]["properties"]["skill"]["anyOf"]
    assert set(skills[0]["enum"]) == set(registry.names("skill"))
    turn = next(s for s in skills[1:] if "turn_valve" in s["properties"])
    angle = turn["properties"]["params"]["properties"]["angle"]
    assert "deg" in json.dumps(angle)
    assert turn["properties"]["params"]["additionalProperties"] is False


def test_nodes_lists_skills_with_units_and_ranges(capsys):
    assert main(["nodes"]) == 0
    out = capsys.readouterr().out
    assert "turn_valve:" in out and "angle: float deg in [" in out and "writes blackboard valve (valve_estimate)" in out
