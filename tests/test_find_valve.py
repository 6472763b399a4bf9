"""find_valve: head scan and body turn until perception is confident, on the real lock-step stack."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lowlevel.messages import FT_LEFT_FOOT, FT_RIGHT_FOOT
from skills.find_valve import FindValve, scan_points
from motion.footsteps import Stance
from supervisor.requests import GROUP_NAMES


def valve_world(bearing_deg: float, distance_m: float = 1.6) -> str:
    """A wheel on a stand at this bearing from the robot's start (left-positive), facing the robot."""
    b = math.radians(bearing_deg)
    x, y = distance_m * math.cos(b), distance_m * math.sin(b)
    yaw = (bearing_deg + 180.0 + 180.0) % 360.0 - 180.0
    return f"""
name: valve_at_{bearing_deg:g}_deg
valve: {{type: wheel, position: [{x:.4f}, {y:.4f}, 1.02], yaw_deg: {yaw:.2f}, mount: stand}}
"""


NO_VALVE = "name: empty\nvalve: null\n"


def centre_error_mm(sim, estimate) -> float:
    p = estimate.centre
    w = sim.truth.odom_to_world(Stance(float(p[0]), float(p[1]), 0.0))
    return float(np.linalg.norm(np.array([w.x, w.y, p[2]]) - sim.truth.valve_position())) * 1e3


def report(label: str, sim, run) -> None:
    err = centre_error_mm(sim, run.outputs["valve"]) if "valve" in run.outputs else math.nan
    print(
        f"{label}: {run.status.value} in {run.sim_time_s:.1f} s sim / {run.wall_time_s:.1f} s wall, "
        f"centre error {err:.1f} mm, figures {run.figures}, reason: {run.reason}"
    )


def test_valve_ahead_is_found_in_a_few_seconds(skill_sim):
    sim = skill_sim(world="sim_worlds/worlds/valve_wheel.yaml")
    sim.ctx.perception.reset()  # find it from nothing, not from what was seen while settling
    run = sim.run(FindValve(sim.ctx), timeout_s=20)
    report("ahead", sim, run)
    assert run.succeeded, run.reason
    assert run.sim_time_s < 3.0
    assert run.outputs["valve"].kind == "wheel"
    assert centre_error_mm(sim, run.outputs["valve"]) < 30.0
    assert not run.refusals


def test_valve_to_the_side_is_found_by_the_head_scan(skill_sim):
    sim = skill_sim(text=valve_world(65.0))
    run = sim.run(FindValve(sim.ctx, {"max_turn": "0 deg"}), timeout_s=30)
    report("65 deg left", sim, run)
    assert run.succeeded, run.reason
    assert run.figures["head_yaw_deg"] > 30.0  # the neck turned to it
    assert run.figures["body_turn_deg"] == 0.0
    assert centre_error_mm(sim, run.outputs["valve"]) < 40.0
    assert not run.fell and not run.refusals


def test_a_scan_started_on_one_foot_waits_for_both_feet_to_carry_the_robot(skill_sim):
    """A walk gone quiet mid-step (its process stopped: the supervisor holds the legs with the
    swing foot in the air) leaves the robot on one foot until it tips onto the other, and the
    supervisor refuses any motion judged on that one foot. find_valve started then (the valve
    off to the side, out of view) waits until both feet carry the robot, then scans and finds it
    with no refusal."""
    sim = skill_sim(text=valve_world(65.0))
    runner, walker = sim.session.runner, sim.ctx.walker
    walker.walk_to(Stance(0.4, 0.0, 0.0))
    t0 = sim.now_s
    while sim.now_s - t0 < 2.0 or min(_foot_loads(sim)) > 5.0:  # the second step's swing
        assert sim.now_s - t0 < 10.0, "the walk never lifted a foot"
        runner.step_once()
    runner.remove(walker)  # the walker goes quiet mid-step
    sim.ctx.perception.reset()  # nothing seen yet: the head must scan
    run = sim.run(FindValve(sim.ctx), timeout_s=30)
    report("on one foot", sim, run)
    assert run.succeeded and not run.fell, run.reason
    assert [r for r in run.refusals if "'walker' went quiet" not in r] == []  # the scan's own: none
    assert run.figures["waited_to_stand_s"] > 0.3


def _foot_loads(sim) -> tuple[float, float]:
    fz = sim.ctx.state()["ft"]["fz"]
    return float(fz[FT_RIGHT_FOOT]), float(fz[FT_LEFT_FOOT])


def test_no_valve_fails_after_the_scan_with_what_it_scanned(skill_sim):
    sim = skill_sim(text=NO_VALVE)
    params = {"max_turn": "0 deg", "dwell": "0.6 s", "yaw_limit": "35 deg", "pitch_max": "0 deg"}
    run = sim.run(FindValve(sim.ctx, params), timeout_s=40)
    report("no valve, scan only", sim, run)
    assert not run.succeeded
    assert run.reason.startswith("valve not found after")
    assert "scanned yaw -35..35 deg, pitch 0..0 deg (3 scan points), turned 0 deg" in run.reason
    assert run.sim_time_s < 8.0
    assert not run.fell and not run.refusals


def test_no_valve_fails_within_its_budget(skill_sim):
    sim = skill_sim(text=NO_VALVE)
    run = sim.run(FindValve(sim.ctx, {"budget": "3 s"}), timeout_s=10)
    assert not run.succeeded
    assert run.reason.startswith("valve not found after 3.")
    assert 3.0 <= run.sim_time_s < 3.5
    # The head was released where it stood, for the next skill to take.
    sim.advance(0.02)
    status = sim.ctx.client("test").status()
    assert bytes(status["owners"][GROUP_NAMES.index("head")]) == b""


def test_halt_mid_scan_releases_the_head(skill_sim):
    sim = skill_sim(text=NO_VALVE)
    run = sim.run(FindValve(sim.ctx), timeout_s=1.5)  # the fixture halts it when the time is up
    assert "halted" in run.reason
    sim.advance(0.02)
    status = sim.ctx.client("test").status()
    assert bytes(status["owners"][GROUP_NAMES.index("head")]) == b""


def test_bad_parameters_and_goals_are_refused_before_anything_moves(skill_sim):
    sim = skill_sim(world="sim_worlds/worlds/valve_wheel.yaml")
    with pytest.raises(ValueError, match="pitch_min"):
        FindValve(sim.ctx, {"pitch_min": "30 deg", "pitch_max": "10 deg"})
    with pytest.raises(ValueError, match="yaw_limit"):
        FindValve(sim.ctx, {"yaw_limit": "120 deg"})
    with pytest.raises(ValueError, match="dwell"):
        FindValve(sim.ctx, {"dwell": "fast"})
    with pytest.raises(ValueError, match="takes no goal"):
        FindValve(sim.ctx).start({"valve": 1})


def test_scan_order_starts_ahead_and_visits_every_point_once():
    points = scan_points(70, 35, 0, 25, 25)
    assert points[0] == (0.0, 0.0)
    assert len(points) == len(set(points)) == 10
    assert {y for y, _ in points} == {-70.0, -35.0, 0.0, 35.0, 70.0}
    steps = [abs(a[0] - b[0]) + abs(a[1] - b[1]) for a, b in zip(points, points[1:])]
    assert max(steps) <= 35.0  # neighbours only: no sweep across the whole range
