"""turn_valve and release on the real lock-step stack: the robot placed in front of the wheel by
the world file; the angle judged against the simulator's valve angle (referee only)."""

from __future__ import annotations

import numpy as np
import pytest

from executive.sim_session import CONTROL_PERIOD_S
from sim_worlds.lockstep import ORDER_OBSERVER
from sim_worlds.referee import Referee
from skills.find_valve import FindValve
from skills.grasp import Grasp
from skills.hand import finger_positions
from skills.release import Release
from skills.turn_valve import TurnValve
from motion.footsteps import Stance
from tests.test_grasp import FRONT_OF_WHEEL, rim_distance_m


def referee(sim) -> Referee:
    """The referee on the run's clock, as a mission run has it: the true centre of pressure in the
    support polygon every control cycle, and actuators at their force limit."""
    ref = Referee(sim.session.physics)
    sim.session.runner.add(ref, CONTROL_PERIOD_S, ORDER_OBSERVER)
    return ref


def assert_released(sim, rel, angle_before: float) -> None:
    assert rel.succeeded, rel.reason
    assert float(np.max(finger_positions(sim.ctx.state()))) < 0.2  # open
    assert rim_distance_m(sim) > 0.08  # clear of the rim
    assert abs(sim.truth.valve_angle_deg() - angle_before) < 3.0  # letting go did not drag the wheel


def arm_ghosts(sim) -> int:
    """Voxels of perception's obstacle map between the robot and the wheel, where only the robot's
    own arm has been (FRONT_OF_WHEEL has nothing else there): the map must hold none."""
    occ = sim.ctx.perception.obstacles.occupied()
    world = [sim.truth.odom_to_world(Stance(float(p[0]), float(p[1]), 0.0)) for p in occ]
    between = [(1.3 < w.x < 1.5) and abs(w.y) < 0.45 and p[2] > 0.5 for w, p in zip(world, occ, strict=True)]
    return int(sum(between))


@pytest.mark.slow  # over 20 s of wall time: in make test-all (CI), not make test
def test_one_cycle_turns_the_wheel_by_the_angle_then_release_clears(skill_sim):
    sim = skill_sim(text=FRONT_OF_WHEEL.format(resistance=15))
    ref = referee(sim)
    run = sim.run(TurnValve(sim.ctx, {"angle": "60 deg"}), timeout_s=40)
    assert run.succeeded, run.reason
    assert not run.fell
    assert run.max_torque_ratio <= 1.0
    truth = sim.truth.valve_angle_deg()
    assert abs(truth - 60.0) <= 5.0, (truth, run.figures)
    assert abs(run.figures["turned_deg"] - truth) <= 2.0, (truth, run.figures)  # the skill's own reading
    assert run.figures["cycles"] == 1
    assert ref.min_cop_margin_m >= 0.01, ref.min_cop_margin_m
    assert ref.torque_limit_cycles == 0, ref.torque_limit_actuators
    assert_released(sim, sim.run(Release(sim.ctx), timeout_s=20), truth)
    assert arm_ghosts(sim) == 0


@pytest.mark.slow  # about a minute of wall time
def test_a_slipping_grip_is_regrasped_firmer(skill_sim):
    """A loose grip (fingers at 40 % of closed) slides along the rim: the reading at rest shows the
    wheel stayed behind the hand, the skill counts a slip, regrasps with the fingers closed further,
    and still turns the wheel by the angle asked."""
    sim = skill_sim(text=FRONT_OF_WHEEL.format(resistance=15))
    run = sim.run(TurnValve(sim.ctx, {"angle": "120 deg", "finger_force_scale": 0.4}), timeout_s=90)
    assert run.succeeded, run.reason
    assert run.figures["slips"] >= 1, run.figures
    assert run.figures["grip"] > 0.4
    assert run.figures["hand_turned_deg"] > run.figures["turned_deg"] + 30.0  # the hand slid that far
    truth = sim.truth.valve_angle_deg()
    assert abs(truth - 120.0) <= 5.0, (truth, run.figures)
    assert not run.fell and run.max_torque_ratio < 1.0


@pytest.mark.slow  # about a minute of wall time
def test_a_60_n_wheel_turns_within_the_torque_limits(skill_sim):
    """Four times the default resistance: the arm's compliance loses more of each arc, and a short
    last arc the wheel holds back is pushed again further, within the motors' torque limits."""
    sim = skill_sim(text=FRONT_OF_WHEEL.format(resistance=60))
    run = sim.run(TurnValve(sim.ctx, {"angle": "90 deg"}), timeout_s=90)
    assert run.succeeded, run.reason
    truth = sim.truth.valve_angle_deg()
    assert abs(truth - 90.0) <= 5.0, (truth, run.figures)
    assert not run.fell
    assert run.max_torque_ratio < 1.0
    assert not run.refusals, run.refusals


WHEEL = """
name: wheel_{radius}_{height}
valve: {{type: wheel, position: [1.6, {lateral}, {height}], yaw_deg: {yaw}, radius_m: {radius}, resistance_n: 22}}
robot: {{start: {{x: 1.1, y: 0.0, yaw_deg: 0.0}}}}
"""


@pytest.mark.slow  # a few minutes of wall time each
@pytest.mark.parametrize(
    "radius, height, yaw, lateral, cycles, straight_home_blocked",
    [
        (0.19, 1.02, 180.0, 0.0, 2, False),  # the DRC's nominal wheel
        # Small and high: the arc folds the arm, the seat matters most; after the turn the waist
        # is round and the arm folded, and the straight joint-space way home swings the open hand
        # back through the rim
        (0.144, 1.13, 180.0, 0.0, 2, True),
        (0.12, 1.15, -165.0, 0.03, 2, False),  # the smallest, face turned away
        # Low, face turned the other way: against 22 N the arcs come out short, and more grasps
        # make up the angle
        (0.17, 0.95, 165.0, -0.03, None, False),
    ],
)
def test_a_22_n_wheel_turns_150_deg_then_release_gets_home_untouched(
    skill_sim, radius, height, yaw, lateral, cycles, straight_home_blocked
):
    """The DRC's stiffest wheel (22 N on the rim) held by 10 N fingers, across random_world's
    sizes, heights and face yaws: 150 deg (in two grasps where the arcs allow), no slip, ended
    within 5 deg of the request by ground truth, the skill's reading within 3 deg of it. Then
    release: the fingers open, the hand off the rim and the wound-up arm home with no refusal,
    letting go does not drag the wheel, and perception's obstacle map keeps no ghost of the arm.
    Throughout, the true centre of pressure at least 1 cm inside the support polygon, no
    self-contact and no actuator at its force limit."""
    sim = skill_sim(text=WHEEL.format(radius=radius, height=height, yaw=yaw, lateral=lateral))
    ref = referee(sim)
    run = sim.run(TurnValve(sim.ctx, {"angle": "150 deg"}), timeout_s=120)
    assert run.succeeded, run.reason
    assert not run.fell and run.max_torque_ratio <= 1.0
    truth = sim.truth.valve_angle_deg()
    assert abs(truth - 150.0) <= 5.0, (truth, run.figures)
    assert abs(run.figures["turned_deg"] - truth) <= 3.0, (truth, run.figures)
    assert run.figures["slips"] == 0, run.figures
    assert cycles is None or run.figures["cycles"] == cycles, run.figures
    rel = sim.run(Release(sim.ctx), timeout_s=40)
    print(f"release: {rel.reason}; figures {rel.figures}; referee {ref.figures()}")
    assert_released(sim, rel, truth)
    assert not rel.refusals, rel.refusals
    assert rel.figures["safe_posture_error_deg"] < 3.0
    if straight_home_blocked:
        assert rel.figures["direct_clearance_m"] < 0.0 and rel.figures["way_home"] != "direct", rel.figures
    assert arm_ghosts(sim) == 0
    assert ref.min_cop_margin_m >= 0.01, ref.min_cop_margin_m
    assert ref.torque_limit_cycles == 0, ref.torque_limit_actuators
    assert ref.self_collision_cycles == 0, ref.self_collision_pairs


def test_bad_parameters_and_goals_are_refused(skill_sim):
    sim = skill_sim(text=FRONT_OF_WHEEL.format(resistance=15))
    with pytest.raises(ValueError, match="angle"):
        TurnValve(sim.ctx, {"angle": "-5 deg"})
    with pytest.raises(ValueError, match="step"):
        TurnValve(sim.ctx, {"step": "2 m"})
    with pytest.raises(ValueError, match="unknown goal keys"):
        TurnValve(sim.ctx).start({"hand": 1})
    with pytest.raises(ValueError, match="valve"):
        TurnValve(sim.ctx).start({"valve": 1})
    with pytest.raises(ValueError, match="grasp"):
        TurnValve(sim.ctx).start({"grasp": {"centre": [0, 0, 1]}})
    with pytest.raises(ValueError, match="unknown goal keys"):
        Release(sim.ctx).start({"hand": "left"})


SMALL_HIGH_WHEEL = """
name: small_high_wheel
valve: {type: wheel, position: [1.6, 0.0, 1.13], yaw_deg: 180, radius_m: 0.144, resistance_n: 7}
robot: {start: {x: 1.1, y: 0.0, yaw_deg: 0.0}}
"""


@pytest.mark.slow  # over 20 s of wall time: in make test-all (CI), not make test
def test_release_goes_home_around_a_small_high_wheel(skill_sim):
    # A small wheel high up: after a turn the waist is 60 deg round and the arm folded, and the straight
    # joint-space way home swings the open hand back through the rim (it dragged the wheel 40 deg).
    sim = skill_sim(text=SMALL_HIGH_WHEEL)
    assert sim.run(TurnValve(sim.ctx, {"angle": "70 deg"}), timeout_s=40).succeeded
    before = sim.truth.valve_angle_deg()
    rel = sim.run(Release(sim.ctx), timeout_s=20)
    assert rel.figures["direct_clearance_m"] < 0.0  # straight home would hit the wheel
    assert rel.figures["way_home"].startswith("via"), rel.figures
    assert_released(sim, rel, before)
    assert not rel.refusals, rel.refusals


@pytest.mark.slow  # a few minutes of wall time
def test_a_grasp_handed_over_counts_the_turn_of_its_check_pull(skill_sim):
    """As the missions run it: grasp is its own node and turn_valve takes the rim held. On a small
    wheel the grasp's 2 cm check pull turns the wheel by about 10 deg before turn_valve starts; the
    turn still counts from the wheel's angle before the hand touched it, and the last regrasp's pull
    does not push it past the request."""
    sim = skill_sim(text=WHEEL.format(radius=0.12, height=0.9, yaw=180.0, lateral=0.0))
    assert sim.run(FindValve(sim.ctx), timeout_s=30).succeeded
    grasp = sim.run(Grasp(sim.ctx), timeout_s=40)
    assert grasp.succeeded, grasp.reason
    pulled = sim.truth.valve_angle_deg()
    assert pulled > 4.0, pulled  # the case this covers: the pull turned the held wheel
    run = sim.run(TurnValve(sim.ctx, {"angle": "170 deg"}), {"grasp": grasp.outputs["grasp"]}, timeout_s=150)
    assert run.succeeded, run.reason
    truth = sim.truth.valve_angle_deg()
    assert abs(truth - 170.0) <= 5.0, (pulled, truth, run.figures)
    assert abs(run.figures["turned_deg"] - truth) <= 3.0, (truth, run.figures)
    assert not run.fell and run.max_torque_ratio < 1.0
