"""result.json's least centre-of-pressure margin per skill: the referee's series of margins cut by
the executive's history of which skill ran when."""

from __future__ import annotations

import json
from pathlib import Path

from executive.mission import mission_from_text
from executive.mission_run import RunOptions, run_mission
from executive.run_cli import resolve_world
from executive.validate_cli import default_registry

REPO = Path(__file__).resolve().parents[1]

MISSION = f"""\
schema_version: 1
name: stand_then_home
world: {REPO}/sim_worlds/worlds/valve_wheel.yaml
tick_hz: 20
budget: 1 min
tree:
  sequence:
    name: main
    children:
      - action: {{wait: , name: stand, params: {{duration: 1 s}}}}
      - skill: {{home: , name: go_home}}
"""


def test_the_result_gives_the_least_cop_margin_of_each_skill_that_ran(tmp_path):
    registry = default_registry()
    mission = mission_from_text(MISSION, registry)
    world, source = resolve_world(mission, None, None)
    run_mission(mission, registry, world, source, RunOptions(tmp_path))
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["outcome"] == "success", result["reason"]
    referee = result["referee"]
    by_skill = referee["min_cop_margin_by_skill_m"]
    assert set(by_skill) == {"home"}  # skills only: the wait is an action
    # standing still at home: the centre of pressure well inside the soles, and no lower than the
    # run's least (which also covers the wait and the hold after the mission)
    assert referee["min_cop_margin_m"] <= by_skill["home"] and by_skill["home"] > 0.03
