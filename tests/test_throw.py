"""The first pitch: the throw's planning and refusals, the held ball, and the throw skill on the
whole lock-step stack (the referee's ground truth for the release)."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from lowlevel.config_files import ConfigError
from lowlevel.joints import HOME_POSTURE
from motion.body_checks import BodyChecks, Stand
from motion.keyframes import load_keyframes
from motion.stream_player import Score
from motion.throw_plan import PLAN_JOINTS, ThrowPlanner, ThrowRefused, ThrowRequest
from sim_worlds.lockstep import ORDER_OBSERVER
from sim_worlds.referee import Referee
from sim_worlds.scene import BALL_BODY, ROBOT_MJCF, build_scene
from sim_worlds.world_file import load_world, world_from_text
from skills.throw import Throw
from supervisor.otg import limits_from_mjcf
from supervisor.robot_model import RobotModel
from supervisor.torque_guard import TorqueGuard

ROOT = Path(__file__).resolve().parents[1]
PITCH_WORLD = ROOT / "sim_worlds" / "worlds" / "pitch.yaml"
KEYFRAMES = ROOT / "missions" / "keyframes" / "pitch.yaml"


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel(ROBOT_MJCF)


@pytest.fixture(scope="module")
def stand(robot: RobotModel) -> Stand:
    return Stand({j: HOME_POSTURE.get(j, 0.0) for j in robot.joints})


def test_keyframe_throw_at_the_thesis_figures_plans_within_every_limit(robot, stand):
    plan = ThrowPlanner(robot).plan(ThrowRequest("keyframe", 4.8, 40.0), stand, load_keyframes(KEYFRAMES, robot))
    v = plan.hand_velocity
    assert np.linalg.norm(v) == pytest.approx(4.8, abs=0.01)
    assert math.degrees(math.atan2(v[2], np.linalg.norm(v[:2]))) == pytest.approx(40.0, abs=0.5)
    assert abs(v[1]) < 0.01
    limits = limits_from_mjcf(robot.mjcf_path, PLAN_JOINTS)
    assert np.all(plan.positions >= limits.q_min) and np.all(plan.positions <= limits.q_max)
    assert np.all(np.abs(plan.velocities) <= limits.v_max)
    assert plan.peak_torque_ratio < 1.0 and plan.min_balance_margin_m > 0.0
    # at rest at both ends, the release inside the motion
    assert np.allclose(plan.velocities[0], 0) and np.allclose(plan.velocities[-1], 0, atol=0.01)
    assert 0 < plan.release_index < len(plan.positions) - 1


def test_a_throw_over_a_joints_speed_is_refused_naming_the_joint(robot, stand):
    with pytest.raises(ThrowRefused, match=r"RSP at \d+\.\d+ rad/s, over its 12\.38 rad/s"):
        ThrowPlanner(robot).plan(ThrowRequest("keyframe", 7.0, 40.0), stand, load_keyframes(KEYFRAMES, robot))


def test_a_throw_over_a_motors_torque_is_refused_with_the_torque_and_limit(robot, stand):
    # Motors allowed a fifth of their rating: the planner slows the pieces around the line, and
    # when even 3x slower does not fit, it says which joint needs how much against what.
    checks = BodyChecks(robot)
    checks.torque = TorqueGuard(robot, margin=0.2)
    with pytest.raises(ThrowRefused, match=r"\w+ would need \d+\.\d N m at t = .* against its \d+\.\d N m allowed"):
        ThrowPlanner(robot, checks).plan(ThrowRequest("keyframe", 4.8, 40.0), stand, load_keyframes(KEYFRAMES, robot))


def test_a_bad_throw_request_says_what_is_wrong():
    with pytest.raises(ValueError, match="keyframe or srm"):
        ThrowRequest("overhand", 4.8, 40.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="finite"):
        ThrowRequest("keyframe", math.nan, 40.0)


def test_a_score_checks_its_groups():
    with pytest.raises(ValueError, match="unknown joint group"):
        Score(0.0, 0.005, {"tail": np.zeros((3, 1))})
    with pytest.raises(ValueError, match=r"right_arm needs \(n, 6\)"):
        Score(0.0, 0.005, {"right_arm": np.zeros((3, 5))})
    with pytest.raises(ValueError, match="same number"):
        Score(0.0, 0.005, {"right_arm": np.zeros((3, 6)), "left_arm": np.zeros((4, 6))})


def test_the_ball_world_key_is_range_checked():
    with pytest.raises(ConfigError, match=r"ball\.radius_m"):
        world_from_text("valve: null\nball: {radius_m: 0.2}\n")


def test_the_held_ball_starts_in_the_right_hand():
    scene = build_scene(load_world(PITCH_WORLD))
    data = mujoco.MjData(scene.model)
    scene.reset(data)
    gap = np.linalg.norm(data.body(BALL_BODY).xpos - data.site("rightGrasp").xpos)
    assert gap < 0.005
    assert scene.model.body(BALL_BODY).mass[0] == pytest.approx(0.145)


@pytest.mark.slow
def test_the_throw_skill_throws_the_ball_by_physics_within_every_guarantee(skill_sim):
    sim = skill_sim(PITCH_WORLD, settle_s=0.05)
    referee = Referee(sim.session.physics)
    sim.session.runner.add(referee, 0.005, ORDER_OBSERVER)
    skill = Throw(sim.ctx, {})
    run = sim.run(skill, timeout_s=15.0)
    sim.advance(0.5)
    assert run.succeeded, run.reason
    assert run.refusals == []
    assert referee.torque_limit_cycles == 0 and referee.self_collision_cycles == 0
    release = referee.ball_release
    assert release is not None, "the ball never left the hand for the floor"
    planned = run.figures["planned_release_s"]
    # The ball leaves during the pitch (not dropped in the wind-up), thrown forward.
    assert planned - 0.1 <= release.time_s <= planned + 0.1
    assert release.velocity[0] > 2.0 and release.distance_m > 0.5
    peak, _ = referee.peak_torque()
    assert peak < 1.0


def test_a_throw_the_motors_cannot_make_moves_nothing(skill_sim):
    sim = skill_sim(PITCH_WORLD, settle_s=0.05)
    before = sim.session.physics.data.qpos[7:35].copy()
    run = sim.run(Throw(sim.ctx, {"speed": 7.5}), timeout_s=5.0)
    assert not run.succeeded
    assert "refused before moving" in run.reason and "RSP" in run.reason
    assert np.max(np.abs(sim.session.physics.data.qpos[7:35] - before)) < 0.01
