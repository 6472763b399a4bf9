"""Leg IK: the closed form against Pinocchio's forward kinematics of the same MJCF."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from lowlevel.joints import HOME_POSTURE
from motion.leg_ik import FOOT_FRAMES, LEG_JOINTS, LegIK, LegIKError
from supervisor.robot_model import RobotModel

LEG_NAMES = LEG_JOINTS["right"] + LEG_JOINTS["left"]


@pytest.fixture(scope="module")
def ik(robot) -> LegIK:
    return LegIK(robot)


def feet_of(robot: RobotModel, joints: dict[str, float], pelvis: pin.SE3) -> tuple[pin.SE3, pin.SE3]:
    q = robot.configuration(joints, pelvis.translation, pin.Quaternion(pelvis.rotation).coeffs())
    robot.forward(q)
    return tuple(robot.frame_placement(FOOT_FRAMES[s]).copy() for s in ("right", "left"))


def pose_error(a: pin.SE3, b: pin.SE3) -> tuple[float, float]:
    return float(np.linalg.norm(a.translation - b.translation)), float(
        np.linalg.norm(pin.log3(a.rotation.T @ b.rotation))
    )


def test_geometry_is_read_from_the_model(ik):
    right, left = ik.geometry["right"], ik.geometry["left"]
    assert right.thigh == pytest.approx(0.28, abs=1e-4) and right.shank == pytest.approx(0.28, abs=1e-4)
    assert left.hip_centre[1] - right.hip_centre[1] == pytest.approx(0.177, abs=1e-6)  # hip width
    assert right.ankle_to_sole[2] == pytest.approx(-0.106359, abs=1e-9)  # ankle 0.106 above the sole


def test_random_postures_round_trip_through_forward_kinematics(robot, ik):
    """FK of random leg postures (any pelvis pose), IK back: same joints, the feet far inside 1 mm."""
    rng = np.random.default_rng(7)
    worst_joint = worst_pos = worst_rot = 0.0
    for _ in range(500):
        joints = {}
        for name in LEG_NAMES:
            lo, hi = robot.joints[name].lower, robot.joints[name].upper
            if name.endswith("KN"):
                lo = 0.05  # a straight knee has two solutions; the IK returns the bent one
            joints[name] = rng.uniform(max(lo, -1.0), min(hi, 1.5))
        pelvis = pin.SE3(pin.exp3(rng.normal(size=3) * 0.3), rng.normal(size=3))
        right, left = feet_of(robot, joints, pelvis)
        solved = ik.solve(pelvis, right, left)
        worst_joint = max(worst_joint, max(abs(solved[n] - joints[n]) for n in LEG_NAMES))
        for want, got in zip((right, left), feet_of(robot, solved, pelvis)):
            dp, dr = pose_error(want, got)
            worst_pos, worst_rot = max(worst_pos, dp), max(worst_rot, dr)
    assert worst_pos < 1e-9 and worst_rot < 1e-9  # the closed form is exact; the brief asks < 1 mm
    assert worst_joint < 1e-8


def test_home_posture_is_recovered_from_its_own_feet(robot, ik):
    pelvis = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.816]))
    right, left = feet_of(robot, HOME_POSTURE, pelvis)
    solved = ik.solve(pelvis, right, left)
    for name in LEG_NAMES:
        assert solved[name] == pytest.approx(HOME_POSTURE.get(name, 0.0), abs=1e-9)


def test_walking_poses_put_the_feet_where_asked(robot, ik):
    """Feet flat on the floor, a step apart, the pelvis turned and shifted over one foot."""
    for dx, dy, yaw in [(0.15, 0.0, 0.0), (-0.08, 0.04, 0.0), (0.1, 0.0, math.radians(20)), (0.0, -0.03, -0.3)]:
        pelvis = pin.SE3(pin.utils.rpyToMatrix(0.0, 0.0, yaw / 2), np.array([dx / 2, 0.04, 0.80]))
        right = pin.SE3(np.eye(3), np.array([0.07, -0.088, 0.0]))
        left = pin.SE3(pin.utils.rpyToMatrix(0.0, 0.0, yaw), np.array([0.07 + dx, 0.088 + dy, 0.03]))
        solved = ik.solve(pelvis, right, left)
        for want, got in zip((right, left), feet_of(robot, solved, pelvis)):
            dp, dr = pose_error(want, got)
            assert dp < 1e-3 and dr < 1e-6


def test_a_foot_out_of_reach_is_refused_naming_the_leg(ik):
    pelvis = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.80]))
    far = pin.SE3(np.eye(3), np.array([0.07, -0.088, -0.2]))  # 1 m below the pelvis
    with pytest.raises(LegIKError, match=r"right.*beyond the leg's reach"):
        ik.solve_leg("right", pelvis, far)
    assert issubclass(LegIKError, ValueError)


def test_a_joint_beyond_its_limit_is_refused_naming_it(ik):
    """A foot 0.14 m outboard with the sole flat needs 15 deg of ankle roll; Hubo2+ has 11."""
    pelvis = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.80]))
    wide = pin.SE3(np.eye(3), np.array([0.07, 0.088 + 0.14, 0.0]))
    with pytest.raises(LegIKError, match=r"LAR = .* outside its limits"):
        ik.solve_leg("left", pelvis, wide)


def test_bad_input_is_a_value_error(ik):
    pelvis = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.80]))
    foot = pin.SE3(np.eye(3), np.array([0.07, -0.088, math.nan]))
    with pytest.raises(ValueError, match="right foot pose is not finite"):
        ik.solve_leg("right", pelvis, foot)
    with pytest.raises(ValueError, match="side must be"):
        ik.solve_leg("middle", pelvis, foot)
