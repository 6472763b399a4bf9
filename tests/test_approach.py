"""`approach` and `retreat` on the whole lock-step stack: perception in the loop, walking through the supervisor.

The skills see only perception and odometry; the referee (sim.truth) judges where the robot really
ended against where the skill chose to stand and against the real valve.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from skills.approach import LEVER_PLAN_SHIFT_M, LEVER_STANCES_AFTER, Approach
from skills.find_valve import FindValve
from motion.walking_types import WalkStatus
from motion.footsteps import Stance
from lowlevel.joints import JOINT_SLOTS
from motion.lever_plan import HAND_POSTURES, LeverGeometry, PushPlanner
from motion.odometry import stance_pose
from perception.tracker import ValveEstimate
from skills.push_lever import PushLeverParams
from skills.retreat import Retreat
from motion.walker import stance_error

WORLD = """
name: {name}
seed: 0
valve:
  type: wheel
  position: [{x}, {y}, 1.02]
  yaw_deg: {yaw}
  radius_m: 0.19
  resistance_n: 15
  color: [0.80, 0.08, 0.06]
  mount: wall
robot:
  start: {{x: 0.0, y: 0.0, yaw_deg: 0.0}}
"""


def valve_world(x: float, y: float = 0.0, yaw_deg: float = 180.0, name: str = "approach_test") -> str:
    return WORLD.format(name=name, x=x, y=y, yaw=yaw_deg)


def judged(sim, run) -> dict[str, float]:
    """Ground truth against the chosen stance, and the valve as the robot really stands to it."""
    chosen = run.outputs["stance"]
    truth = sim.truth.stance()
    dist, yaw = stance_error(truth, sim.truth.odom_to_world(chosen))
    # Visual servoing: the real valve in the real stance's frame against the perceived valve in the odometry one.
    valve = sim.truth.valve_position()
    est = sim.ctx.perception.estimate(sim.now_s)
    odom = sim.ctx.odometry.stance
    real = truth.relative(Stance(float(valve[0]), float(valve[1]), 0.0))
    seen = odom.relative(Stance(float(est.centre[0]), float(est.centre[1]), 0.0))
    return {
        "stance_error_m": dist,
        "stance_error_deg": yaw,
        "valve_relative_error_m": math.hypot(real[0] - seen[0], real[1] - seen[1]),
    }


@pytest.mark.slow  # over 20 s of wall time: in make test-all (CI), not make test
def test_approach_a_valve_off_to_the_side_and_turned(skill_sim):
    sim = skill_sim(text=valve_world(1.5, 0.5, -160.0))
    run = sim.run(Approach(sim.ctx), timeout_s=120)
    assert run.succeeded, run.reason
    f = judged(sim, run)
    assert f["stance_error_m"] < 0.03 and f["stance_error_deg"] < 3.0, f
    chosen = run.outputs["stance"]
    # Facing the turned valve (20 deg), give or take the SRM's 30 deg of yaw for the right hand's reach.
    assert chosen.y > 0.2 and abs(math.degrees(chosen.yaw) - 20.0) <= 31.0
    print(
        f"side valve: {run.reason}; truth {1000 * f['stance_error_m']:.1f} mm {f['stance_error_deg']:.2f} deg; "
        f"{run.sim_time_s:.1f} s sim, {run.wall_time_s:.0f} s wall; figures {run.figures}"
    )


def test_no_valve_in_view_fails_as_lost(skill_sim):
    sim = skill_sim(text="valve: null\n")
    run = sim.run(Approach(sim.ctx, {"lost_timeout": "1.5 s"}), timeout_s=20)
    assert not run.succeeded and not run.fell
    assert run.reason.startswith("valve lost: no fresh estimate for 1.")
    assert run.sim_time_s < 3.0


@pytest.mark.slow  # a few seconds of walking: over 20 s of wall time
def test_an_approach_given_up_mid_walk_leaves_the_robot_standing_for_the_next_skill(skill_sim):
    """Out of budget mid-step, approach fails only once the walk has closed the feet, so the skill
    that comes next (find_valve again, as the missions retry) moves on both feet, not refused on one."""
    sim = skill_sim(text=valve_world(2.2))
    run = sim.run(Approach(sim.ctx, {"budget": "3 s"}), timeout_s=20)
    assert not run.succeeded and run.reason.startswith("not at the valve after the 3 s budget"), run.reason
    assert sim.ctx.walker.status is WalkStatus.STOPPED
    assert run.sim_time_s > 3.2  # the walk was under way when the budget ran out, and was let finish its step
    again = sim.run(FindValve(sim.ctx, {}), timeout_s=30)
    assert again.succeeded and again.refusals == [], (again.reason, again.refusals)


def test_bad_parameters_are_refused_before_anything_moves(skill_sim):
    sim = skill_sim(text="valve: null\n")
    with pytest.raises(ValueError, match="lost_timeout"):
        Approach(sim.ctx, {"lost_timeout": "-1 s"})
    skill = Approach(sim.ctx, {"standoff_min": "0.8 m", "standoff_max": "0.5 m"})
    with pytest.raises(ValueError, match="standoff_min"):
        skill.start({})


@pytest.mark.slow  # over 20 s of wall time: in make test-all (CI), not make test
def test_retreat_steps_back(skill_sim):
    sim = skill_sim(text="valve: null\n")
    start = sim.truth.stance()
    run = sim.run(Retreat(sim.ctx), timeout_s=30)
    assert run.succeeded, run.reason
    end = sim.truth.stance()
    back = start.relative(end)
    assert back[0] == pytest.approx(-0.3, abs=0.02) and abs(back[1]) < 0.02
    assert np.isclose(run.figures["stepped_back_m"], 0.3, atol=1e-3)


@pytest.mark.slow  # over 20 s of wall time: in make test-all (CI), not make test
def test_placement_lever_plans_a_stance_a_low_lever_s_push_reaches(skill_sim):
    """placement lever: from the default offset push_lever's planner reaches no low lever's arc
    (0.82 m high, 0.36 m handle, as random world 0's), so approach takes the first alternative that
    reaches it, and the pelvis ends that far out from the face and beside the grip point (referee),
    within the 2 cm the plan was made to hold for."""
    sim = skill_sim(
        text="valve: {type: lever, position: [1.5, 0.1, 0.82], yaw_deg: 180, handle_length_m: 0.36, "
        "resistance_n: 14, color: [0.95, 0.55, 0.05], mount: stand}"
    )
    run = sim.run(Approach(sim.ctx, {"placement": "lever"}), timeout_s=90)
    assert run.succeeded, run.reason
    chosen = (run.figures["lever_standoff_m"], run.figures["lever_lateral_m"])
    assert chosen in LEVER_STANCES_AFTER, chosen
    assert run.figures["lever_plans_tried"] > len(HAND_POSTURES)  # every posture from the default missed
    pelvis = sim.session.physics.data.body("Body_Hip").xpos
    grip_y = 0.1 - 0.7 * 0.36  # the handle runs to the robot's right
    err = math.hypot(pelvis[0] - (1.5 - chosen[0]), pelvis[1] - (grip_y + chosen[1]))
    print(
        f"lever placement {chosen}: pelvis {1000 * err:.0f} mm from it; {run.sim_time_s:.1f} s sim, "
        f"{run.wall_time_s:.0f} s wall; figures {run.figures}"
    )
    assert err < LEVER_PLAN_SHIFT_M, pelvis
    assert abs(math.degrees(sim.truth.stance().yaw)) < 4.0
    assert run.refusals == []


@pytest.mark.slow  # two minutes of wall time: in make test-all (CI), not make test
def test_a_far_high_lever_s_stance_is_planned_for_the_pelvis_standing(skill_sim):
    """A lever at the top of the range (1.2 m high, 2.4 m away, its face 11 deg off square): the
    stance planned from afar is planned again close up, standing, so the pelvis ends where the
    plan put it (within the 2 cm it was made to hold for; planned mid-step, the pelvis swayed over
    the support foot ended 7 cm off and push_lever's own plan missed the handle by 2 cm), and
    push_lever's planner, on the true lever from where the robot stands, reaches the whole push."""
    lever = {"position": [2.426, -0.356, 1.199], "yaw_deg": 168.71, "handle_length_m": 0.311}
    sim = skill_sim(
        text=f"valve: {{type: lever, position: {lever['position']}, yaw_deg: {lever['yaw_deg']}, "
        f"handle_length_m: {lever['handle_length_m']}, resistance_n: 14, color: [0.1, 0.65, 0.2], mount: wall}}"
    )
    assert sim.run(FindValve(sim.ctx, {}), timeout_s=30).succeeded  # as the lever mission starts
    run = sim.run(Approach(sim.ctx, {"placement": "lever"}), timeout_s=120)
    assert run.succeeded and run.figures["lever_replanned"], (run.reason, run.figures)
    yaw = math.radians(lever["yaw_deg"])
    normal = np.array([math.cos(yaw), math.sin(yaw)])
    handle = np.array([-normal[1], normal[0]])  # z x normal: the handle at 0 deg
    grip = np.array(lever["position"][:2]) + 0.7 * lever["handle_length_m"] * handle
    standoff, lateral = run.figures["lever_standoff_m"], run.figures["lever_lateral_m"]
    planned = grip + standoff * normal - lateral * handle
    pelvis = sim.session.physics.data.body("Body_Hip").xpos
    err = float(np.hypot(*(pelvis[:2] - planned)))
    print(f"far high lever: stance ({standoff}, {lateral}), pelvis {1000 * err:.0f} mm from it; figures {run.figures}")
    assert err < LEVER_PLAN_SHIFT_M, (pelvis, planned)
    here = sim.truth.stance()
    truth = ValveEstimate(
        "lever", np.array(lever["position"]), np.eye(3) * 1e-6, np.array([*normal, 0.0]), lever["handle_length_m"],
        0.0, 0.01, None, np.array([*handle, 0.0]), 10, 0.0, 0.0, 1.0,
    )  # fmt: skip
    hip = sim.session.physics.data.body("Body_Hip")
    robot = stance_pose(Stance(float(hip.xpos[0]), float(hip.xpos[1]), here.yaw))
    state = sim.ctx.state()
    posture = {j: float(state["joint"]["pos"][JOINT_SLOTS[j]]) for j in sim.ctx.robot.joints}
    push = PushLeverParams()
    planner = PushPlanner(
        sim.ctx.robot, posture, LeverGeometry.from_estimate(truth, robot.inverse()), angle_start=0.0,
        angle_goal=math.radians(push.angle), grip_fraction=push.grip_fraction, clearance=push.clearance,
        pelvis_drop=push.pelvis_drop,
    )  # fmt: skip
    plans = []
    while not planner.exhausted and not plans:
        plan = planner.try_next()
        if plan is not None:
            plans.append(plan)
    assert plans, "push_lever's planner reaches the true lever's push from no hand posture"
    assert run.refusals == [] and not run.fell


def test_placement_lever_on_a_wheel_fails_and_does_not_walk(skill_sim):
    sim = skill_sim(text=valve_world(1.5))
    start = sim.truth.stance()
    run = sim.run(Approach(sim.ctx, {"placement": "lever"}), timeout_s=20)
    assert not run.succeeded and "placement lever needs a lever" in run.reason
    assert stance_error(start, sim.truth.stance())[0] < 0.02 and not run.fell
