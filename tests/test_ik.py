"""Whole-body IK (pink QP) and the thesis's Jacobian-transpose baseline: convergence, limits, balance, gaze."""

from __future__ import annotations

import math

import numpy as np
import pink
import pinocchio as pin
import pytest

from lowlevel.joints import HOME_POSTURE
from motion.ik import DEFAULT_COM_MARGIN_M, GazeTask, IKError, WholeBodyIK, robot_frame_configuration
from motion.jacobian_transpose import JacobianTransposeIK
from supervisor.requests import GROUPS
from supervisor.robot_model import RobotModel, polygon_margin
from supervisor.self_collision import SelfCollisionGuard

ARM = GROUPS["right_arm"]


@pytest.fixture(scope="module")
def reachable(robot):
    """Right-palm poses (position, rotation) of collision-free random arm postures, in the robot frame."""
    guard = SelfCollisionGuard(robot)
    rng = np.random.default_rng(7)
    q0 = robot_frame_configuration(robot, HOME_POSTURE)
    out = []
    while len(out) < 12:
        q = q0.copy()
        for j in ARM:
            info = robot.joints[j]
            q[info.q_indices[0]] = rng.uniform(info.lower, info.upper)
        if guard.first_collision(q) is None:
            robot.forward(q)
            oMf = robot.frame_placement("rightPalm")
            out.append((oMf.translation.copy(), oMf.rotation.copy()))
    return out


def within_limits(robot: RobotModel, joints: dict[str, float]) -> bool:
    return all(robot.joints[j].lower - 1e-9 <= v <= robot.joints[j].upper + 1e-9 for j, v in joints.items())


def palm(robot: RobotModel, q: np.ndarray, frame: str = "rightPalm") -> pin.SE3:
    robot.forward(q)
    return robot.frame_placement(frame).copy()


def test_the_hand_reaches_with_the_feet_held_and_the_com_inside(robot, reachable):
    ik = WholeBodyIK(robot)
    feet0 = [palm(robot, ik.q, f).translation.copy() for f in ("rightFoot", "leftFoot")]
    reached = 0
    for target, _ in reachable:
        ik.reset(HOME_POSTURE)
        ik.set_hand_target("right", target)
        res = ik.reach(tolerance_m=1e-3, max_iterations=200)
        reached += res.converged
        if res.converged:
            # The full-model posture it reports is the one that reaches: the reduced model agrees.
            assert np.linalg.norm(palm(robot, res.q).translation - target) <= 1e-3
        for foot, p0 in zip(("rightFoot", "leftFoot"), feet0):
            assert np.linalg.norm(palm(robot, res.q, foot).translation - p0) < 1e-3
        assert res.com_margin_m >= DEFAULT_COM_MARGIN_M - 1e-3
        assert within_limits(robot, res.joints)
    assert reached >= len(reachable) - 1


def test_every_step_keeps_joint_position_and_velocity_limits(robot):
    ik = WholeBodyIK(robot, dt=0.01)
    ik.set_hand_target("right", np.array([1.5, -0.6, 1.6]))  # far out of reach: the limits must bind
    vmax = {j: robot.joints[j].vmax for j in ik.joint_names}
    prev = ik.joints
    for _ in range(80):
        ik.step()
        now = ik.joints
        assert within_limits(robot, now)
        for j in now:
            assert abs(now[j] - prev[j]) <= vmax[j] * ik.dt + 1e-9, j
        prev = now
    res = ik.result()
    assert not res.converged and res.position_error_m > 0.3


def test_a_forward_reach_stops_at_the_com_margin_instead_of_tipping(robot):
    ik = WholeBodyIK(robot)
    ik.set_hand_target("right", np.array([0.75, -0.2, 0.9]))
    res = ik.reach(max_iterations=150)
    # The COM limit is active: the COM sits on the shrunk polygon's edge, not beyond it.
    assert res.com_margin_m == pytest.approx(DEFAULT_COM_MARGIN_M, abs=2e-3)
    assert res.feet_error_m < 1e-3
    assert robot.com(res.q)[0] > robot.com(robot_frame_configuration(robot, HOME_POSTURE))[0] + 0.02


def test_a_pose_target_reaches_position_and_orientation(robot, reachable):
    ik = WholeBodyIK(robot)
    converged = 0
    for target, rotation in reachable[:6]:
        ik.reset(HOME_POSTURE)
        ik.set_hand_target("right", target, rotation)
        res = ik.reach(tolerance_m=1e-3, tolerance_rad=1e-2, max_iterations=300)
        if res.converged:
            converged += 1
            oMf = palm(robot, res.q)
            assert np.linalg.norm(oMf.translation - target) <= 1e-3
            assert np.linalg.norm(pin.log3(rotation.T @ oMf.rotation)) <= 1e-2
    assert converged >= 5


def test_the_head_camera_looks_at_the_gaze_point(robot):
    ik = WholeBodyIK(robot)
    point = np.array([1.0, -0.4, 0.8])
    ik.set_gaze_target(point)
    res = ik.reach(tolerance_rad=math.radians(1.0), max_iterations=100)
    assert res.converged and res.gaze_error_rad <= math.radians(1.0)
    cam = palm(robot, res.q, "Body_NK2")
    d = (point - cam.translation) / np.linalg.norm(point - cam.translation)
    assert float(cam.rotation[:, 0] @ d) > math.cos(math.radians(1.0))


def test_the_gaze_jacobian_is_the_derivative_of_its_error(robot):
    ik = WholeBodyIK(robot)
    ik.reset({**HOME_POSTURE, "NKY": 0.3, "NK1": 0.2, "WST": -0.2})
    task = GazeTask()
    task.set_target(np.array([0.9, 0.5, 0.7]))
    conf = ik.configuration
    e0, J = task.error_and_jacobian(conf)
    rng = np.random.default_rng(0)
    for _ in range(5):
        dv = rng.normal(0.0, 1.0, conf.model.nv) * 1e-6
        moved = pink.Configuration(conf.model, conf.model.createData(), pin.integrate(conf.model, conf.q, dv))
        assert np.allclose(task.compute_error(moved) - e0, J @ dv, atol=1e-10)


def test_group_targets_cover_each_moved_group_by_hubo_ach_name(robot, reachable):
    ik = WholeBodyIK(robot)
    ik.set_hand_target("right", reachable[0][0])
    targets = ik.reach().group_targets()
    assert set(targets) == {"legs", "waist", "left_arm", "right_arm", "head"}
    for group, joints in targets.items():
        assert tuple(joints) == GROUPS[group]
        assert within_limits(robot, joints)


def test_an_arm_alone_moves_only_the_arm_and_uses_the_locked_posture(robot, reachable):
    turned = {**HOME_POSTURE, "WST": 0.4}
    ik = WholeBodyIK(robot, groups=("right_arm",), floating_base=False)
    ik.reset(turned)
    target = reachable[1][0]
    ik.set_hand_target("right", target)
    res = ik.reach()
    assert res.converged and set(res.joints) == set(ARM)
    # The waist stays where the robot has it, and the posture reported reaches in the full model.
    assert res.q[robot.joints["WST"].q_indices[0]] == pytest.approx(0.4)
    assert np.linalg.norm(palm(robot, res.q).translation - target) <= 1e-3


def test_a_com_target_moves_the_com_over_the_feet_and_clearing_targets_empties_the_goal(robot):
    ik = WholeBodyIK(robot)
    polygon = ik.support_polygon
    centre = polygon.mean(axis=0)
    goal = centre + np.array([0.0, 0.05])  # towards the left foot, well inside the margin
    ik.set_com_target(goal)
    ik.set_frame_target("leftPalm", palm(robot, ik.q, "leftPalm").translation)  # the left hand stays
    res = ik.reach(max_iterations=60)
    assert np.linalg.norm(robot.com(res.q)[:2] - goal) < 2e-3
    assert res.feet_error_m < 1e-3
    ik.set_com_target(None)
    ik.clear_frame_target("leftPalm")
    with pytest.raises(ValueError, match="no target"):
        ik.reach()


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda ik: ik.set_hand_target("right", [np.nan, 0.0, 1.0]), "not finite"),
        (lambda ik: ik.set_hand_target("middle", [0.3, 0.0, 1.0]), "unknown hand 'middle'"),
        (lambda ik: ik.set_frame_target("noSuchFrame", [0.3, 0.0, 1.0]), "noSuchFrame"),
        (lambda ik: ik.set_frame_target("rightFoot", [0.3, 0.0, 0.0]), "held in contact"),
        (lambda ik: ik.set_hand_target("right", [0.3, 0.0, 1.0], np.ones((3, 3))), "not a rotation"),
        (lambda ik: ik.set_gaze_target([1.0, np.inf, 1.0]), "not finite"),
        (lambda ik: ik.reset({"XYZ": 0.1}), "XYZ"),
        (lambda ik: ik.reset({"RSP": math.nan}), "RSP"),
        (lambda ik: ik.reach(), "no target"),
    ],
)
def test_bad_input_is_a_value_error_naming_it(robot, call, message):
    ik = WholeBodyIK(robot)
    with pytest.raises(ValueError, match=message):
        call(ik)


def test_on_one_foot_the_com_moves_over_the_stance_foot_and_the_other_lifts(robot):
    ik = WholeBodyIK(robot)
    ik.reset(HOME_POSTURE, feet_in_contact=("rightFoot",))
    left = palm(robot, ik.q, "leftFoot")
    ik.set_frame_target("leftFoot", left.translation + [0.0, 0.0, 0.05], left.rotation)
    res = ik.reach(max_iterations=100)
    assert res.converged and res.feet_error_m <= 1e-3
    right_sole = robot.support_polygon(res.q, ["rightFoot"])
    assert polygon_margin(right_sole, robot.com(res.q)) >= DEFAULT_COM_MARGIN_M - 1e-3
    assert palm(robot, res.q, "leftFoot").translation[2] == pytest.approx(left.translation[2] + 0.05, abs=1e-3)


def test_a_posture_that_cannot_be_balanced_in_one_step_is_an_ik_error(robot):
    ik = WholeBodyIK(robot, dt=0.005)
    ik.reset({**HOME_POSTURE, "RHP": -1.2, "LHP": -1.2})  # bent over: the COM far beyond the toes
    assert ik.result().com_margin_m < -0.1
    ik.set_hand_target("right", np.array([0.3, -0.3, 0.8]))
    with pytest.raises(IKError, match="no solution"):
        ik.step()


def test_bad_construction_is_a_value_error(robot):
    with pytest.raises(ValueError, match="unknown joint group 'tail'"):
        WholeBodyIK(robot, groups=("legs", "tail"))
    with pytest.raises(ValueError, match="needs the legs"):
        WholeBodyIK(robot, groups=("right_arm",))
    with pytest.raises(ValueError, match="fingers"):
        WholeBodyIK(robot, groups=("right_hand",), floating_base=False)
    with pytest.raises(ValueError, match="vanished"):
        WholeBodyIK(robot, com_margin_m=0.3)


def test_jacobian_transpose_reaches_nearby_targets_within_limits(robot):
    """The thesis uses it between close points (0.5.4: "works best when there is a small difference")."""
    jt = JacobianTransposeIK(robot, "right_arm", "rightPalm")
    q0 = robot_frame_configuration(robot, {**HOME_POSTURE, "RSP": -0.6, "REB": -1.0})
    rng = np.random.default_rng(3)
    for _ in range(12):
        q = q0.copy()
        for j in ARM:
            info = robot.joints[j]
            i = info.q_indices[0]
            q[i] = np.clip(q[i] + rng.uniform(-0.4, 0.4), info.lower, info.upper)
        target = palm(robot, q).translation.copy()
        res = jt.reach(q0, target, tolerance_m=1e-3, max_iterations=300)
        assert res.converged and res.position_error_m <= 1e-3
        assert np.linalg.norm(palm(robot, res.q).translation - target) <= 1e-3
        assert within_limits(robot, res.joints)


def test_jacobian_transpose_clips_to_the_joint_limits(robot):
    jt = JacobianTransposeIK(robot, "right_arm", "rightPalm")
    # The right hand to the far left: the shoulder roll runs into its inward limit.
    res = jt.reach(robot_frame_configuration(robot, HOME_POSTURE), np.array([0.0, 0.5, 0.6]), max_iterations=100)
    assert not res.converged and res.iterations == 100
    assert within_limits(robot, res.joints)
    at_limit = [j for j, v in res.joints.items() if min(v - robot.joints[j].lower, robot.joints[j].upper - v) < 1e-9]
    assert at_limit, "the target is out of reach: some joint must have been stopped at its limit"


def test_jacobian_transpose_step_is_equation_17(robot):
    """q1 = q0 + k J^T e with the fixed gain k, for a small step well inside the limits."""
    k = 0.5
    jt = JacobianTransposeIK(robot, "right_arm", "rightPalm", gain=k)
    q0 = robot_frame_configuration(robot, {**HOME_POSTURE, "RSP": -0.5, "REB": -1.0})
    x = palm(robot, q0).translation.copy()
    target = x + np.array([0.01, 0.0, 0.01])
    J = robot.frame_jacobian(q0, "rightPalm")[:3, [robot.joints[j].v_indices[0] for j in ARM]]
    expected = np.array([q0[robot.joints[j].q_indices[0]] for j in ARM]) + k * J.T @ (target - x)
    q1 = jt.step(q0, target)
    assert np.allclose([q1[robot.joints[j].q_indices[0]] for j in ARM], expected)


def test_jacobian_transpose_bad_input(robot):
    with pytest.raises(ValueError, match="noFrame"):
        JacobianTransposeIK(robot, "right_arm", "noFrame")
    with pytest.raises(ValueError, match="gain"):
        JacobianTransposeIK(robot, "right_arm", "rightPalm", gain=-1.0)
    jt = JacobianTransposeIK(robot, "right_arm", "rightPalm")
    with pytest.raises(ValueError, match="finite"):
        jt.reach(robot_frame_configuration(robot, HOME_POSTURE), np.array([0.3, np.nan, 1.0]))
