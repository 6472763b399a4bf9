"""The grasp skill on the real lock-step stack: the rim held by friction after PBVS, a deliberate miss
retried, bad input refused. The robot is placed in front of the wheel by the world file (no walking)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from executive.sim_session import CONTROL_PERIOD_S
from sim_worlds.lockstep import ORDER_OBSERVER
from sim_worlds.referee import Referee
from skills.grasp import Grasp

#: The default wheel (r 0.19 m at 1.02 m), the robot standing with its centre 0.5 m ahead.
WHEEL_AHEAD = """
name: in_front_of_wheel
valve: {{type: wheel, position: [1.6, 0.0, {height}], yaw_deg: 180, radius_m: {radius}, resistance_n: {resistance}}}
robot: {{start: {{x: 1.1, y: 0.0, yaw_deg: 0.0}}}}
"""
FRONT_OF_WHEEL = WHEEL_AHEAD.replace("{height}", "1.02").replace("{radius}", "0.19")


def rim_distance_m(sim) -> float:
    """Referee: how far the grasp site really is from the rim's centre line (simulator truth)."""
    d = sim.session.physics.data
    site = d.site("rightGrasp").xpos
    centre = sim.truth.valve_position()
    rel = site - centre
    yaw = math.radians(sim.world.valve.yaw_deg)
    axis = np.array([math.cos(yaw), math.sin(yaw), 0.0])  # the wheel's axis, out of its face
    axial = float(rel @ axis)
    radial = float(np.linalg.norm(rel - axial * axis))
    return math.hypot(radial - sim.world.valve.radius_m, axial)


@pytest.mark.slow  # over 20 s of wall time: in make test-all (CI), not make test
def test_grasp_holds_the_default_wheel(skill_sim):
    sim = skill_sim(text=FRONT_OF_WHEEL.format(resistance=15))
    before = sim.truth.valve_angle_deg()
    run = sim.run(Grasp(sim.ctx), timeout_s=30)
    assert run.succeeded, run.reason
    assert run.figures["attempts"] == 1
    grasp = run.outputs["grasp"]
    # the check pull turns the held wheel, and the grasp reports the hand's travel for turn_valve
    # to count: the wheel's turn, and up to 3.5 deg more while the fingers take up their slack
    turned = sim.truth.valve_angle_deg() - before
    assert 1.0 < turned < grasp["pull_travel_deg"] + 0.5 < turned + 4.0, (grasp["pull_travel_deg"], turned)
    fingers = np.array(grasp["finger_positions_rad"])
    assert fingers.min() > 0.5, fingers  # closed on the tube
    assert grasp["pull_force_n"] >= 6.0
    assert abs(grasp["radius_m"] - 0.19) < 0.01
    assert rim_distance_m(sim) < 0.03  # truth: the rim (tube r 14 mm) is inside the closed hand
    assert not run.refusals, run.refusals
    # still held by friction a second later: the fingers keep their grip with no one servoing
    sim.advance(1.0)
    assert rim_distance_m(sim) < 0.03


@pytest.mark.slow  # over 20 s of wall time: in make test-all (CI), not make test
def test_a_missed_first_attempt_is_retried(skill_sim):
    """The first attempt stops 8 cm short of the rim (param first_offset): the fingers close on air,
    the pull does not load the wrist, and the second attempt holds."""
    sim = skill_sim(text=FRONT_OF_WHEEL.format(resistance=15))
    run = sim.run(Grasp(sim.ctx, {"first_offset": "8 cm"}), timeout_s=45)
    assert run.succeeded, run.reason
    assert run.figures["attempts"] == 2
    assert run.figures["misses"] == 1
    assert rim_distance_m(sim) < 0.03


@pytest.mark.slow  # over 20 s of wall time: in make test-all (CI), not make test
def test_every_attempt_missing_fails_with_the_reasons(skill_sim):
    sim = skill_sim(text=FRONT_OF_WHEEL.format(resistance=15))
    run = sim.run(Grasp(sim.ctx, {"first_offset": "8 cm", "attempts": 1}), timeout_s=30)
    assert not run.succeeded
    assert "closed on nothing" in run.reason and "1 attempts" in run.reason
    assert "pull did not load the wrist" in run.reason
    assert not run.fell


@pytest.mark.slow  # over 20 s of wall time: in make test-all (CI), not make test
def test_the_way_up_to_a_wheel_above_the_shoulder_leaves_it_untouched(skill_sim):
    """A small wheel at 1.20 m (the top of random_world's range): the pre-grasp posture's straight
    joint-space profile swings the hand up through the rim, so the way there is judged against the
    perceived wheel and planned around it; the wheel does not move until the servo brings the hand
    onto it, and no actuator reaches its force limit."""
    sim = skill_sim(text=WHEEL_AHEAD.format(resistance=15, height=1.20, radius=0.145))
    before = sim.truth.valve_angle_deg()
    moved: list[float] = []

    class Watched(Grasp):
        def on_tick(self, now_s):
            status = super().on_tick(now_s)
            if self.phase.value in ("look", "route", "pregrasp"):
                moved.append(abs(sim.truth.valve_angle_deg() - before))
            return status

    referee = Referee(sim.session.physics)
    sim.session.runner.add(referee, CONTROL_PERIOD_S, ORDER_OBSERVER)
    run = sim.run(Watched(sim.ctx), timeout_s=40)
    figures = referee.figures()
    assert run.succeeded, run.reason
    assert moved and max(moved) < 0.5, max(moved)
    assert figures["torque_limit_cycles"] == 0, figures
    assert figures["self_collision_cycles"] == 0, figures
    assert run.figures["pregrasp_clearance_m"] > 0.0, run.figures
    assert not run.refusals, run.refusals


def test_bad_parameters_and_goals_are_refused(skill_sim):
    sim = skill_sim(text=FRONT_OF_WHEEL.format(resistance=15))
    with pytest.raises(ValueError, match="attempts"):
        Grasp(sim.ctx, {"attempts": 0})
    with pytest.raises(ValueError, match="rim_angle"):
        Grasp(sim.ctx, {"rim_angle": "400 deg"})
    skill = Grasp(sim.ctx)
    with pytest.raises(ValueError, match="unknown goal keys"):
        skill.start({"where": "there"})
