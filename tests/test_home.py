"""home: the robot comes back to HOME_POSTURE through the supervisor, on the real lock-step stack."""

from __future__ import annotations

import math

import pytest

from lowlevel.joints import HOME_POSTURE, JOINT_SLOTS
from motion.footsteps import Stance
from motion.walking_types import WalkStatus
from skills.home import Home
from supervisor.requests import GROUPS

AWAY = {"left_arm": {"LSP": -0.6, "LSR": 0.3, "LEB": -1.0}, "head": {"NKY": 0.6, "NK1": 0.3, "NK2": 0.3}}


def measured_deg(sim, joint: str) -> float:
    return math.degrees(float(sim.ctx.state()["joint"]["pos"][JOINT_SLOTS[joint]]))


def move_away(sim, hold: bool = False):
    """An arm and the head moved off home by someone else, who then lets go (or keeps holding)."""
    other = sim.ctx.client("operator")
    for group, joints in AWAY.items():
        other.target(group, {j: joints.get(j, HOME_POSTURE.get(j, 0.0)) for j in GROUPS[group]}, 0.5, lease_s=5.0)
    sim.advance(2.5)
    assert abs(measured_deg(sim, "LSP") - math.degrees(-0.6)) < 3.0 and abs(measured_deg(sim, "NKY") - 34.4) < 3.0
    if not hold:
        for group in AWAY:
            other.cancel(group)
        sim.advance(0.05)
    return other


@pytest.fixture
def sim(skill_sim):
    s = skill_sim(world="sim_worlds/worlds/valve_wheel.yaml")
    s.ctx.perception.enabled = False  # no camera needed: saves the rendering
    return s


def test_home_brings_arm_and_head_back(sim):
    move_away(sim)
    run = sim.run(Home(sim.ctx), timeout_s=20)
    print(f"home: {run.reason}; {run.sim_time_s:.2f} s sim, {run.wall_time_s:.1f} s wall, figures {run.figures}")
    assert run.succeeded, run.reason
    assert not run.refusals and not run.fell
    for joint in ("LSP", "LSR", "LEB", "NKY", "NK1", "NK2"):
        assert abs(measured_deg(sim, joint) - math.degrees(HOME_POSTURE.get(joint, 0.0))) < 3.0, joint
    sim.advance(1.0)  # released: the supervisor holds home, nothing drifts
    assert abs(measured_deg(sim, "LSP") - math.degrees(HOME_POSTURE.get("LSP", 0.0))) < 3.0


def test_home_of_named_groups_only(sim):
    move_away(sim)
    run = sim.run(Home(sim.ctx, {"groups": "head"}), timeout_s=20)
    assert run.succeeded, run.reason
    assert abs(measured_deg(sim, "NKY")) < 3.0
    assert abs(measured_deg(sim, "LSP") - math.degrees(-0.6)) < 3.0  # the arm was not asked


def test_home_of_the_legs_waits_for_a_walk_left_finishing_its_step(sim):
    """A skill halted mid-walk (find_valve's body turn, when a selector's condition comes true)
    stops its walk at the end of the step under way; until the feet close the walker owns the
    legs. Home started then waits for the walk to stand, and is not refused the legs."""
    walker, here = sim.ctx.walker, sim.ctx.odometry.stance
    walker.walk_to(Stance(here.x + 0.3, here.y, here.yaw))
    sim.advance(1.5)
    assert walker.status is not WalkStatus.STOPPED and walker.step_index >= 0
    walker.stop()
    run = sim.run(Home(sim.ctx), timeout_s=20)
    assert run.succeeded and not run.refusals and not run.fell, (run.reason, run.refusals)
    assert run.figures["waited_to_stand_s"] > 0.0 and walker.status is WalkStatus.STOPPED and not walker.error


def test_home_fails_with_the_supervisors_refusal(sim):
    move_away(sim, hold=True)  # the operator still owns the arm and the head
    run = sim.run(Home(sim.ctx), timeout_s=10)
    assert not run.succeeded
    assert "supervisor refused" in run.reason and "owned by 'operator'" in run.reason, run.reason


def test_home_fails_when_not_reached_in_time(sim):
    move_away(sim)
    run = sim.run(Home(sim.ctx, {"speed_scale": 0.05, "timeout": "0.5 s"}), timeout_s=5)
    assert not run.succeeded
    assert run.reason.startswith("not home after 0.5 s:") and "deg from home" in run.reason, run.reason


def test_bad_parameters_are_refused_before_anything_moves(sim):
    with pytest.raises(ValueError, match="unknown group"):
        Home(sim.ctx, {"groups": "left_arm, tail"})
    with pytest.raises(ValueError, match="speed_scale"):
        Home(sim.ctx, {"speed_scale": 2.0})
    with pytest.raises(ValueError, match="takes no goal"):
        Home(sim.ctx).start({"where": "home"})
