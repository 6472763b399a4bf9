"""The cheaper ways the supervisor's checks are computed give the answers of the full computation:
the torques held at rest from a gravity map, the smallest self-distance from a bounded search, the
balance margins without shrinking the polygon."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from lowlevel.joints import HOME_POSTURE, HUBO2PLUS_JOINTS
from sim_worlds.scene import ROBOT_MJCF
from supervisor.balance import BalanceGuard, signed_distance
from supervisor.reference_guard import tilt_quaternion
from supervisor.robot_model import RobotModel, shrink_polygon
from supervisor.self_collision import SelfCollisionGuard
from supervisor.torque_guard import TorqueGuard

ARMS = [j for j in HUBO2PLUS_JOINTS if j[1:3] in ("SP", "SR", "SY", "EB", "WY", "WP")] + ["WST"]
FEET = ("rightFoot", "leftFoot")


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel(ROBOT_MJCF)


def random_postures(robot: RobotModel, n: int, seed: int, joints=ARMS) -> list[dict[str, float]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        p = dict(HOME_POSTURE)
        for j in joints:
            p[j] = float(rng.uniform(robot.joints[j].lower, robot.joints[j].upper))
        out.append(p)
    return out


@pytest.mark.parametrize("feet", [FEET, ("leftFoot",), ()])
def test_torques_held_at_rest_from_the_gravity_map_are_those_of_inverse_dynamics_at_any_tilt(robot, feet):
    guard = TorqueGuard(robot)
    rng = np.random.default_rng(3)
    rest = np.zeros(robot.model.nv)
    for joints in random_postures(robot, 5, seed=1):
        gravity_map = guard.gravity_map(robot.configuration(joints), feet)
        for roll, pitch in rng.uniform(-0.2, 0.2, size=(4, 2)):
            rotation = pin.rpy.rpyToMatrix(roll, pitch, 0.0)
            q = robot.configuration(joints, base_quat_xyzw=pin.Quaternion(rotation).coeffs())
            full = guard.torques(q, rest, rest, feet)
            g_base = rotation.T @ robot.model.gravity.linear
            np.testing.assert_allclose(gravity_map @ g_base, list(full.torques.values()), atol=1e-9)
            ratio, joint = guard.static_ratio(gravity_map, rotation)
            assert joint == full.joint and ratio == pytest.approx(full.max_ratio, abs=1e-12)
            assert (ratio <= guard.margin) == full.within_limits


def test_the_smallest_self_distance_is_the_minimum_over_every_pair(robot):
    guard = SelfCollisionGuard(robot)
    data = robot.model.createData()
    for joints in random_postures(robot, 60, seed=2):
        q = robot.configuration(joints)
        distance, pair = guard.min_distance(q)
        pin.computeDistances(robot.model, data, guard.geometry_model, guard.geometry_data, q)
        every = np.array([r.min_distance for r in guard.geometry_data.distanceResults])
        assert distance == pytest.approx(every.min(), abs=1e-6)  # GJK's own tolerance
        assert every[guard.pair_names.index(pair)] == pytest.approx(every.min(), abs=1e-6)


def test_balance_margins_are_distances_to_the_shrunk_support_polygon(robot):
    guard = BalanceGuard(robot)
    cfg = guard.config
    rng = np.random.default_rng(4)
    legs = ("RHP", "LHP", "RKN", "LKN", "RAP", "LAP", "WST")
    seen_outside = False
    for joints in random_postures(robot, 30, seed=5, joints=ARMS + list(legs)):
        q = robot.configuration(joints)
        v = rng.normal(0.0, 0.3, robot.model.nv)
        a = rng.normal(0.0, 2.0, robot.model.nv)
        for feet in (FEET, ("rightFoot",)):
            vq, aq = guard.supported_motion(q, v, a, feet)
            try:
                report = guard.check(q, vq, aq, feet)
            except ValueError:  # a posture with the COM below the soles: not standing
                continue
            polygon = report.support_polygon
            expected = signed_distance(shrink_polygon(polygon, cfg.static_margin_m), report.com_xy)
            assert report.com_margin_m == pytest.approx(expected, abs=1e-12)
            expected = signed_distance(shrink_polygon(polygon, cfg.capture_margin_m), report.capture_point_xy)
            assert report.capture_margin_m == pytest.approx(expected, abs=1e-12)
            if report.zmp_xy is not None:
                expected = signed_distance(shrink_polygon(polygon, cfg.zmp_margin_m), report.zmp_xy)
                assert report.zmp_margin_m == pytest.approx(expected, abs=1e-12)
            seen_outside |= report.com_margin_m < 0.0
            assert seen_outside or report.com_margin_m >= 0.0
    assert seen_outside  # both branches: points inside and outside the shrunk polygon


def test_the_imu_tilt_turns_the_base_as_pinocchios_roll_pitch_yaw_does():
    rng = np.random.default_rng(6)
    for roll, pitch in rng.uniform(-0.6, 0.6, size=(20, 2)):
        expected = pin.Quaternion(pin.rpy.rpyToMatrix(roll, pitch, 0.0)).coeffs()
        np.testing.assert_allclose(tilt_quaternion(roll, pitch), expected, atol=1e-15)
