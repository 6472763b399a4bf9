"""The shipped missions end to end in the lock-step simulation, judged by the simulator's ground truth.

Each runs `hubo-drc run`'s code path on a world and checks what a user relies on: the run is OK by
executive.judge (the mission succeeds, a wheel turned within 5 deg of the request, a lever onto its
stop at 88 deg or more, no fall, no self-collision contact, no actuator at its force limit), and the
result says so, with the true centre of pressure's least margin per skill. Slow (minutes).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from executive.judge import judge
from executive.mission_run import RunOptions, run_mission
from executive.run_cli import load_checked, resolve_world

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


def _run(mission_file: str, tmp_path: Path, world=None) -> dict:
    mission, registry = load_checked(REPO / mission_file)
    if world is None:
        world, source = resolve_world(mission, None, None)
    else:
        source = "test world"
    run_mission(mission, registry, world, source, RunOptions(tmp_path))
    return json.loads((tmp_path / "result.json").read_text())


def _judge(result: dict) -> None:
    verdict = judge(result)
    assert verdict.ok, verdict.reasons
    assert set(result["referee"]["min_cop_margin_by_skill_m"]) >= {"find_valve", "approach"}
    # Beyond the judge (which counts refusals and shows them): the shipped worlds need none of these.
    assert result["supervisor"]["torque_refusals"] == 0 and result["supervisor"]["self_collision_refusals"] == 0


def test_the_lever_mission_pushes_the_lever_down_90_deg(tmp_path):
    result = _run("missions/valve_lever.yaml", tmp_path)
    _judge(result)
    kinds = {a["kind"] for a in result["attempts"] if a["outcome"] == "success"}
    assert {"find_valve", "approach", "push_lever", "home", "retreat"} <= kinds
    assert result["nodes"]["push_down"]["final_status"] == "success"
    push = [a for a in result["attempts"] if a["kind"] == "push_lever" and a["outcome"] == "success"][-1]
    assert result["valve"]["turned_deg"] >= 88.0  # at its stop (90 deg), by ground truth
    assert push["figures"]["lever_angle_deg"] >= 88.0  # the skill's own measure, in the result


def test_the_wheel_mission_turns_the_wheel_a_full_turn(tmp_path):
    """`make run`'s mission on its world: find, approach, grasp, 360 deg counter-clockwise, release, retreat."""
    result = _run("missions/valve_wheel.yaml", tmp_path)
    _judge(result)
    kinds = {a["kind"] for a in result["attempts"] if a["outcome"] == "success"}
    assert {"find_valve", "approach", "grasp", "turn_valve", "release", "retreat"} <= kinds
    assert result["valve"]["turned_deg"] > 0  # counter-clockwise, as in the DRC Finals
    turn = [a for a in result["attempts"] if a["kind"] == "turn_valve"][-1]
    assert turn["figures"]["cycles"] >= 4 and turn["figures"]["turned_deg"] >= 356.0
