"""The judge on real result.json files: every rule can fail a run, failures are classified by skill
and cause, and a campaign's report groups them so. A rule is broken by changing the one figure it
reads in a real result; every other figure stays what the run measured.

tests/data/results/ holds results written by `hubo-drc run` (lock-step, commit 19307f4's stack):
stand_blink (tests/data/campaign_blink.yaml on random_world(0)), find_timeout and find_nothing
(tests/data/campaign_find_briefly.yaml and campaign_find_nothing.yaml in a world with
`valve: null`), valve_wheel_20s
(missions/valve_wheel.yaml on its world with `budget: 20 s`) and valve_lever
(missions/valve_lever.yaml on its world).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from executive.campaign import world_entry
from executive.campaign_report import report_text
from executive.campaign_store import CampaignFile, CampaignStore, Totals
from executive.campaign_world import WorldRun
from executive.campaign_worlds import seed_worlds
from executive.judge import Cause, crashed, judge
from supervisor.requests import Answer, Guarantee, Verdict

RESULTS = Path(__file__).resolve().parent / "data" / "results"


def _result(name: str) -> dict:
    return json.loads((RESULTS / f"{name}.json").read_text())


@pytest.fixture
def stand() -> dict:
    """tests/data/campaign_blink.yaml on random_world(0): stood 0.2 s, held, succeeded."""
    return _result("stand_blink")


@pytest.fixture
def wheel() -> dict:
    """missions/valve_wheel.yaml on its world with a 20 s mission budget: stopped before the turn."""
    return _result("valve_wheel_20s")


def test_a_run_that_breaks_no_rule_is_ok(stand):
    verdict = judge(stand)
    assert verdict.ok and verdict.failures == () and verdict.failure is None and verdict.valve is None


def test_a_valve_not_found_fails_in_find_valve():
    verdict = judge(_result("find_nothing"))  # find_valve giving up after 1 s in a world without a valve
    assert not verdict.ok and verdict.causes == (Cause.NOT_FOUND,)
    assert (verdict.failure.skill, verdict.failure.node) == ("find_valve", "look")
    assert verdict.reasons[0].startswith("outcome failure: look: valve not found after 1.1 s")


def test_a_skill_out_of_its_budget_fails_by_timeout_in_that_skill():
    verdict = judge(_result("find_timeout"))  # find_valve with a 1 s node budget, in a world without a valve
    assert not verdict.ok and verdict.reasons == ("outcome failure: find budget: timed out after 1 s",)
    assert verdict.failure.cause is Cause.TIMEOUT
    assert (verdict.failure.skill, verdict.failure.node) == ("find_valve", "find")


def test_a_spent_mission_budget_fails_in_the_skill_it_stopped(wheel):
    verdict = judge(wheel)
    assert not verdict.ok and verdict.valve == "wheel"
    assert verdict.failure.cause is Cause.TIMEOUT and "budget of 20 s is spent" in verdict.failure.reason
    halted = [t for t in wheel["history"] if t["from"] == "running" and t["to"] == "invalid"][-1]
    assert verdict.failure.node == halted["node"] and verdict.failure.skill == wheel["nodes"][halted["node"]]["kind"]
    assert Cause.TURNED_SHORT in verdict.causes  # and the wheel is not turned


def test_a_fall_fails_the_run_even_after_success(stand):
    stand["fell"] = True
    stand["fall"] = {"time_s": 1.15, "reason": "pelvis below 0.45 m"}
    verdict = judge(stand)
    assert not verdict.ok and verdict.causes == (Cause.FELL,)
    assert verdict.reasons == ("fell at 1.15 s: pelvis below 0.45 m",)


def test_any_self_collision_contact_fails_the_run(stand):
    stand["referee"]["self_collision_cycles"] = 3
    stand["referee"]["self_collision_pairs"] = {"leftHand-pelvis": 3}
    verdict = judge(stand)
    assert not verdict.ok and verdict.causes == (Cause.SELF_COLLISION,) and verdict.failure.skill is None
    assert verdict.reasons == ("self-collision contact in 3 cycles (leftHand-pelvis 3)",)


def test_any_actuator_at_its_force_limit_fails_the_run(stand):
    stand["referee"]["torque_limit_cycles"] = 1
    stand["referee"]["torque_limit_actuators"] = {"RKN": 1}
    verdict = judge(stand)
    assert not verdict.ok and verdict.causes == (Cause.FORCE_LIMIT,)
    assert verdict.reasons == ("an actuator at its force limit in 1 cycles (RKN 1)",)
    assert verdict.failure.skill is None  # an older result: no cycles by skill


def test_a_force_limit_is_laid_to_the_skill_that_ran_through_most_of_its_cycles(stand):
    stand["referee"]["torque_limit_cycles"] = 29
    stand["referee"]["torque_limit_actuators"] = {"RSP": 18, "RWP": 15}
    stand["referee"]["torque_limit_cycles_by_skill"] = {"grasp": 4, "turn_valve": 25, "release": 0}
    verdict = judge(stand)
    assert verdict.causes == (Cause.FORCE_LIMIT,) and verdict.failure.skill == "turn_valve"
    stand["referee"]["torque_limit_cycles_by_skill"] = {"grasp": 0}  # between skills only
    assert judge(stand).failure.skill is None


def test_refusals_are_counted_but_do_not_fail_a_run(stand):
    stand["supervisor"]["refusals"] = {"balance": 4, "torque": 1}
    verdict = judge(stand)
    assert verdict.ok and verdict.refusals == 5


@pytest.mark.parametrize(
    "turned, cause",
    [
        (355.0, None),
        (365.0, None),
        (354.9, Cause.TURNED_SHORT),
        (365.1, Cause.TURNED_OVER),
        (-360.0, Cause.WRONG_WAY),
        (0.0, Cause.TURNED_SHORT),
    ],
)
def test_a_wheel_must_turn_the_requested_way_within_5_deg(wheel, turned, cause):
    wheel["valve"]["turned_deg"] = turned
    turns = [f for f in judge(wheel).failures if f.cause in (Cause.TURNED_SHORT, Cause.TURNED_OVER, Cause.WRONG_WAY)]
    if cause is None:
        assert turns == []
    else:
        [turn] = turns
        assert turn.cause is cause and (turn.skill, turn.node) == ("turn_valve", "turn")
        assert turn.reason.startswith(f"wheel turned {turned:.1f} deg of 360 requested")


def test_a_lever_mission_that_succeeds_with_the_lever_short_of_88_deg_fails():
    # missions/valve_lever.yaml on its world: push_lever ended "pushed to 15.2 deg (asked 90)" and the
    # mission succeeded; by ground truth the lever turned 16.0 deg.
    verdict = judge(_result("valve_lever"))
    assert not verdict.ok and verdict.valve == "lever"
    assert verdict.causes == (Cause.TURNED_SHORT,)
    assert (verdict.failure.skill, verdict.failure.node) == ("push_lever", "push_down")
    assert verdict.reasons == ("lever at 16.0 deg, short of 88 deg (requested 90)",)


@pytest.mark.parametrize("turned, short", [(88.0, False), (90.0, False), (87.9, True), (45.0, True)])
def test_a_lever_must_end_at_88_deg_or_more(turned, short):
    lever = _result("valve_lever")
    lever["valve"]["turned_deg"] = turned
    verdict = judge(lever)
    assert verdict.ok is not short, verdict.reasons
    if short:
        assert verdict.causes == (Cause.TURNED_SHORT,)
        assert verdict.reasons == (f"lever at {turned:.1f} deg, short of 88 deg (requested 90)",)


@pytest.mark.parametrize(
    "guarantee, cause",
    [
        (Guarantee.BALANCE, Cause.REFUSED_BALANCE),
        (Guarantee.SELF_COLLISION, Cause.REFUSED_SELF_COLLISION),
        (Guarantee.TORQUE, Cause.REFUSED_TORQUE),
        (Guarantee.JOINT_LIMITS, Cause.REFUSED_JOINT_LIMITS),
        (Guarantee.OWNERSHIP, Cause.REFUSED_OTHER),
    ],
)
def test_a_refused_motion_is_classified_by_the_guarantee_that_refused_it(guarantee, cause):
    result = _result("find_timeout")
    answer = Answer(7, "find", Verdict.REFUSED, guarantee, "NKY", 0.02, "over by 0.02")
    result["reason"] = f"find: supervisor refused the head scan: {answer}"  # find_valve's words, the supervisor's
    assert judge(result).failure.cause is cause


def test_every_broken_rule_is_a_failure_and_the_first_decides(stand):
    stand["referee"]["torque_limit_cycles"] = 2
    stand["fell"] = True
    verdict = judge(stand)
    assert verdict.causes == (Cause.FELL, Cause.FORCE_LIMIT) and verdict.failure.cause is Cause.FELL


def test_a_crashed_world_process_is_a_failure_with_its_last_words():
    verdict = crashed(-9, "loading the scene\n")
    assert not verdict.ok and verdict.causes == (Cause.CRASHED,)
    assert verdict.reasons == ("the world process crashed (killed by SIGKILL): loading the scene",)
    assert crashed(3, "").reasons == ("the world process crashed (exit code 3): no output",)


def test_the_report_groups_failures_by_skill_and_cause(tmp_path, stand):
    store = CampaignStore(tmp_path)
    worlds = seed_worlds(range(0, 4), None, None)
    collided = json.loads(json.dumps(stand))
    collided["referee"]["self_collision_cycles"] = 1
    runs = [_result("find_timeout"), stand, _result("find_timeout"), collided]
    entries = []
    for world, result in zip(worlds, runs, strict=True):
        store.clear(world.id)
        entries.append(world_entry(world, WorldRun(0, "", result, "here", 10.0), store, None, False))
    totals = Totals(
        worlds=4,
        ok=1,
        failed=3,
        success_rate=0.25,
        wilson_95=(0.0456, 0.6994),
        refusals=0,
        complete=True,
        commit="c",
        pool="p",
        mission="m",
        faults=None,
        held_out_seeds=False,
        machine={"processor": "p", "cpus": 2, "python": "3", "host": "h", "world_hosts": []},
        wall_time_s=1.0,
        finished="now",
    )
    report = report_text(CampaignFile(worlds=entries, totals=totals), [])
    assert "| find_valve (find) | timeout | 2 | seed0, seed2 |" in report
    assert "| (whole run) | self-collision | 1 | seed3 |" in report
    assert "1 of 4 worlds OK: 25.0 % (95 % Wilson interval 4.6-69.9 %)" in report
