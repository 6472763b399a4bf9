"""The arm's path planner: home from an arm wound up by a full turn, around a box the camera saw
beside the wheel.

The start is an arm after a full turn of a 0.12 m wheel (the shoulder's yaw at its -170 deg limit,
the waist turned 31 deg); the box stands beside the wheel where an obstacle map places one (robot
frame), the wheel where perception does. The straight way home sweeps the hand through the box;
the planned path must not, nor through the wheel, nor into the body, nor be one the supervisor's
checks refuse.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from lowlevel.joints import HOME_POSTURE
from perception.obstacle_map import ObstacleCloud
from motion.arm_path import ArmPathPlanner, PathRequest, timed
from motion.clearance import Solids, ValveShape, sweep
from motion.ik import WholeBodyIK
from supervisor.otg import limits_from_mjcf
from supervisor.requests import MAX_POINTS
from supervisor.self_collision import SelfCollisionGuard

WOUND_UP = {
    "WST": 0.55,
    "RSP": -1.9,
    "RSR": 0.59,
    "RSY": -2.96,
    "REB": -1.87,
    "RWY": 1.57,
    "RWP": -1.44,
    "NKY": -0.78,
    "NK1": 0.35,
    "NK2": 0.44,
}
WHEEL = ValveShape("wheel", np.array([0.483, 0.011, 0.848]), np.array([-1.0, 0.0, 0.0]), 0.14, 0.02)
VOXEL_M = 0.03


def box_cloud(centre, half) -> ObstacleCloud:
    axes = [np.arange(c - h, c + h + 1e-9, VOXEL_M) for c, h in zip(centre, half, strict=False)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return ObstacleCloud(pts, 0.5 * math.sqrt(3.0) * VOXEL_M)


@pytest.fixture(scope="module")
def scene(robot):
    ik = WholeBodyIK(robot, ("waist", "right_arm", "head"), floating_base=False)
    ik.reset(WOUND_UP)
    home = {j: HOME_POSTURE.get(j, 0.0) for j in robot.joints}
    start = {**home, **WOUND_UP}
    solids = Solids((WHEEL, box_cloud((0.40, -0.48, 0.81), (0.12, 0.09, 0.07))))
    return ik.model, start, home, solids


def judged(robot, model, solids, postures, samples=100) -> float:
    return min(
        sweep(robot, model, a, b, solids, samples=samples).clearance_m
        for a, b in zip(postures, postures[1:], strict=False)
    )


def test_a_wound_up_arm_goes_home_around_the_box_and_the_wheel(robot, scene):
    model, start, home, solids = scene
    assert judged(robot, model, solids, [start, home]) < 0.0  # the straight way goes through the box
    planner = ArmPathPlanner(robot, model)
    result = planner.plan(PathRequest(start, home, model.joint_names, solids, clearance_m=0.03))
    assert result.postures is not None, result.why
    path = [start, *result.postures]
    print(
        f"{len(result.postures)} lines, {result.edges_checked} edges judged, "
        f"clearance {judged(robot, model, solids, path):.3f} m"
    )
    assert all(abs(path[-1][j] - home[j]) < 1e-9 for j in model.joint_names)
    assert judged(robot, model, solids, path) >= 0.025  # 3 cm as planned, less the coarser samples' miss
    guard = SelfCollisionGuard(robot)  # the supervisor's own: it would refuse what this one finds
    qs = [model.full_configuration(model.configuration(p)) for p in path]
    assert all(guard.check_motion(a, b) is None for a, b in zip(qs, qs[1:], strict=False))
    # seeded: the same scene gives the same path, also searched a few edges at a time (a skill's
    # ticks), none of which judges much more than it was given
    search, judged_by_step, again = planner.search(PathRequest(start, home, model.joint_names, solids, 0.03)), [], None
    while again is None:
        again = search.step(8)
        judged_by_step.append(search.edges_checked - sum(judged_by_step))
    print(f"stepped: {len(judged_by_step)} steps, at most {max(judged_by_step)} edges in one")
    assert again.postures == result.postures and again.edges_checked == result.edges_checked
    assert len(judged_by_step) >= result.edges_checked // 30 and max(judged_by_step) <= 30
    assert search.step(8) is again  # an ended search stays ended


def test_a_clear_straight_way_is_taken_as_it_is(robot, scene):
    model, start, home, _ = scene
    result = ArmPathPlanner(robot, model).plan(PathRequest(start, home, model.joint_names, Solids(()), 0.03))
    assert result.postures == [home]


class Everywhere:
    def distance(self, points):
        return np.full(len(np.atleast_2d(points)), -1.0)


class OnlyWhereTheArmIs:
    """Free only where the arm's judged points are at two postures: every move between is blocked."""

    def __init__(self, robot, model, postures):
        self.seen = []
        for p in postures:
            sweep(robot, model, p, p, self, samples=1)
        self.free = np.concatenate(self.seen)

    def distance(self, points):
        p = np.atleast_2d(points)
        if not hasattr(self, "free"):
            self.seen.append(p)
            return np.zeros(len(p))
        near = np.min(np.linalg.norm(p[:, None, :] - self.free[None], axis=2), axis=1) < 1e-6
        return np.where(near, 1.0, -1.0)


def test_no_path_is_reported_with_its_reason(robot, scene):
    model, start, home, _ = scene
    result = ArmPathPlanner(robot, model).plan(
        PathRequest(start, home, model.joint_names, OnlyWhereTheArmIs(robot, model, (start, home)), 0.03, max_edges=40)
    )
    assert result.postures is None and "40" in result.why
    assert result.edges_checked >= 40
    boxed_in = ArmPathPlanner(robot, model).plan(PathRequest(start, home, model.joint_names, Everywhere(), 0.03))
    # a start within the clearance may leave it; a goal within it cannot be reached
    assert boxed_in.postures is None and "goal itself" in boxed_in.why and boxed_in.edges_checked == 0
    with pytest.raises(ValueError, match="unknown joints"):
        ArmPathPlanner(robot, model).plan(PathRequest(start, home, ("XYZ",), Everywhere(), 0.03))


def test_a_timed_path_keeps_to_its_lines_and_within_the_limits(robot, scene):
    model, start, home, solids = scene
    path = ArmPathPlanner(robot, model).plan(PathRequest(start, home, model.joint_names, solids, 0.03)).postures
    names = model.joint_names
    limits = limits_from_mjcf(robot.mjcf_path, names)
    times, samples = timed(start, path, limits, speed_scale=0.3)
    q = np.array([[p[j] for j in names] for p in samples])
    vertices = np.array([[p[j] for j in names] for p in (start, *path)])
    assert np.allclose(q[-1], vertices[-1]) and np.all(np.diff(times) > 0)
    # every sample on one of the path's straight lines (rest at each vertex: no corner cut)
    for row in q:
        off = []
        for a, b in zip(vertices, vertices[1:], strict=False):
            t = np.clip(np.dot(row - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
            off.append(np.max(np.abs(a + t * (b - a) - row)))
        assert min(off) < 1e-6
    dt = np.diff(np.concatenate([[0.0], times]))
    speed = np.abs(np.diff(np.vstack([vertices[0], q]), axis=0)) / dt[:, None]
    assert np.all(speed <= 0.3 * np.asarray(limits.v_max) * 1.01)
    print(f"{len(path)} lines in {times[-1]:.2f} s, fastest joint at {np.max(speed / limits.v_max):.2f} of its limit")
    slow_times, slow = timed(start, path, limits, speed_scale=0.05)  # longer than one request at 20 ms
    assert slow_times[-1] > MAX_POINTS * 0.02 and len(slow_times) <= MAX_POINTS
    assert np.all(np.diff(slow_times) > 0) and slow[-1] == samples[-1]
    with pytest.raises(ValueError, match="speed_scale"):
        timed(start, path, limits, speed_scale=0.0)
