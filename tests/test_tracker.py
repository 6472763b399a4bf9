"""The valve tracker: world-frame fusion from a moving camera, outlier rejection and restart,
the age and confidence of the estimate, and a valve that turns. Fixed seeds throughout."""

from __future__ import annotations

import math
import os

import mujoco
import numpy as np
import pytest

from perception.tracker import TrackerConfig, ValveTracker
from perception.valve_detector import LeverDetection, NotFound, ValveDetector, ValveTarget, WheelDetection
from sim_worlds.camera import HeadCamera
from sim_worlds.scene import VALVE_JOINT, build_scene
from sim_worlds.world_file import World

os.environ.setdefault("MUJOCO_GL", "egl")

VALVE = np.array([2.0, 0.1, 1.0])
NORMAL = np.array([-1.0, 0.0, 0.0])
OPENCV_LOOKING_X = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # z forward = world +x


def _pose(x: float, y: float, yaw: float = 0.0) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ OPENCV_LOOKING_X
    T[:3, 3] = [x, y, 1.2]
    return T


def _wheel(
    T: np.ndarray,
    t: float,
    rng: np.random.Generator,
    centre_world: np.ndarray = VALVE,
    angle: float = 0.3,
    noise_m: float = 0.003,
    confidence: float = 1.0,
    seq: int = 1,
) -> WheelDetection:
    R, p = T[:3, :3], T[:3, 3]
    centre = R.T @ (centre_world + rng.normal(0.0, noise_m, 3) - p)
    return WheelDetection(
        seq,
        t,
        T,
        centre,
        R.T @ NORMAL,
        0.17 + rng.normal(0, 0.001),
        angle + rng.normal(0, 0.005),
        3,
        confidence,
        1.0,
        2000,
    )


def test_fuses_detections_from_a_moving_camera_in_the_world_frame():
    rng = np.random.default_rng(1)
    tracker = ValveTracker()
    poses = [_pose(0.2 + 0.1 * k, -0.3 + 0.06 * k, math.radians(-10 + 2 * k)) for k in range(12)]
    singles = []
    for k, T in enumerate(poses):
        det = _wheel(T, 0.1 * k, rng, seq=k)
        singles.append(np.linalg.norm(det.centre_world() - VALVE))
        assert tracker.update(det).accepted
    est = tracker.estimate(1.1)
    assert est.kind == "wheel" and est.detections == 12 and est.spoke_count == 3
    assert np.linalg.norm(est.centre - VALVE) < 0.5 * np.median(singles)
    assert est.centre_sigma_m < 0.004
    assert np.degrees(np.arccos(est.normal @ NORMAL)) < 0.5
    assert est.size_m == pytest.approx(0.17, abs=0.001)
    assert est.angle_rad == pytest.approx(0.3, abs=0.005)


def test_rejects_an_outlier_and_keeps_the_estimate():
    rng = np.random.default_rng(2)
    tracker = ValveTracker()
    for k in range(5):
        tracker.update(_wheel(_pose(0.3, 0.0), 0.1 * k, rng))
    before = tracker.estimate(0.5)
    result = tracker.update(_wheel(_pose(0.3, 0.0), 0.5, rng, centre_world=VALVE + [0.0, 0.25, 0.0]))
    assert not result.accepted and result.reason.startswith("outlier") and result.mahalanobis2 > 100
    after = tracker.estimate(0.5)
    np.testing.assert_array_equal(after.centre, before.centre)
    assert after.detections == 5
    assert tracker.update(_wheel(_pose(0.3, 0.0), 0.6, rng)).accepted


def test_restarts_when_several_detections_in_a_row_agree_elsewhere():
    rng = np.random.default_rng(3)
    tracker = ValveTracker(TrackerConfig(restart_after=3))
    for k in range(4):
        tracker.update(_wheel(_pose(0.3, 0.0), 0.1 * k, rng))
    moved = VALVE + np.array([0.0, 0.4, 0.0])
    results = [tracker.update(_wheel(_pose(0.3, 0.2), 0.4 + 0.1 * k, rng, centre_world=moved)) for k in range(3)]
    assert [r.accepted for r in results] == [False, False, True]
    assert results[-1].reason.startswith("restarted")
    est = tracker.estimate(0.7)
    assert np.linalg.norm(est.centre - moved) < 0.01 and est.detections == 3


def test_a_face_turned_away_is_an_outlier():
    rng = np.random.default_rng(4)
    tracker = ValveTracker()
    T = _pose(0.3, 0.0)
    tracker.update(_wheel(T, 0.0, rng))
    d = _wheel(T, 0.1, rng)
    tilted = WheelDetection(
        d.seq,
        d.time_s,
        T,
        d.centre,
        T[:3, :3].T @ np.array([-0.7, 0.7, 0.0]) / math.sqrt(0.98),
        d.radius_m,
        d.spoke_angle_rad,
        3,
        1.0,
        1.0,
        2000,
    )
    result = tracker.update(tilted)
    assert not result.accepted and "face turned" in result.reason


def test_age_and_confidence_of_the_estimate():
    rng = np.random.default_rng(5)
    tracker = ValveTracker(TrackerConfig(confidence_half_life_s=2.0))
    assert tracker.estimate(0.0) is None
    for k in range(9):
        tracker.update(_wheel(_pose(0.3, 0.0), 1.0 + 0.1 * k, rng))
    fresh = tracker.estimate(1.8)
    assert fresh.last_update_s == pytest.approx(1.8) and fresh.age_s == 0.0
    assert fresh.confidence == pytest.approx(0.9)
    miss = tracker.update(NotFound(10, 2.0, "no pixels of the target colour"))
    assert not miss.accepted and tracker.misses == 1
    later = tracker.estimate(3.8)
    assert later.age_s == pytest.approx(2.0)
    assert later.confidence == pytest.approx(0.45)
    assert later.angle_sigma_rad > fresh.angle_sigma_rad  # it may have been turned since
    np.testing.assert_array_equal(later.centre, fresh.centre)


def test_follows_a_turning_wheel_across_its_spoke_symmetry():
    rng = np.random.default_rng(6)
    tracker = ValveTracker()
    period = 2 * math.pi / 3
    angle = 0.9
    for k in range(20):
        angle += 0.05  # 0.5 rad/s at 10 Hz: crosses +pi/3 and wraps to -pi/3
        wrapped = (angle + period / 2) % period - period / 2
        tracker.update(_wheel(_pose(0.3, 0.0), 0.1 * k, rng, angle=wrapped))
    est = tracker.estimate(1.9)
    expected = (angle + period / 2) % period - period / 2
    assert abs((est.angle_rad - expected + period / 2) % period - period / 2) < 0.03


def test_fuses_a_lever_direction():
    rng = np.random.default_rng(7)
    tracker = ValveTracker()
    direction = np.array([0.0, -math.cos(0.5), -math.sin(0.5)])
    for k in range(6):
        T = _pose(0.2 + 0.05 * k, 0.0)
        R, p = T[:3, :3], T[:3, 3]
        noisy = direction + rng.normal(0, 0.01, 3)
        noisy /= np.linalg.norm(noisy)
        det = LeverDetection(
            k,
            0.1 * k,
            T,
            R.T @ (VALVE + rng.normal(0, 0.003, 3) - p),
            R.T @ noisy,
            R.T @ NORMAL,
            0.5 + rng.normal(0, 0.01),
            0.33,
            0.9,
            800,
        )
        assert tracker.update(det).accepted
    est = tracker.estimate(0.5)
    assert est.kind == "lever" and est.spoke_count is None
    assert np.degrees(np.arccos(est.direction @ direction)) < 0.8
    assert est.angle_rad == pytest.approx(0.5, abs=0.01)
    wheel = tracker.update(_wheel(_pose(0.3, 0.0), 0.6, rng))
    assert not wheel.accepted and "lever" in wheel.reason


def test_tracks_a_rendered_valve_while_the_robot_walks_past():
    """Lock-step: the robot's pelvis moves between frames; detections fuse to the valve's place."""
    world = World.model_validate(
        {
            "valve": {"position": list(VALVE), "yaw_deg": 180.0, "radius_m": 0.17},
            "robot": {"start": {"x": 0.3, "y": -0.3}},
        },
        strict=False,
    )
    scene = build_scene(world)
    data = mujoco.MjData(scene.model)
    scene.reset(data)
    data.joint(VALVE_JOINT).qpos = 0.5
    camera = HeadCamera(scene.model, data, world.sensors, np.random.default_rng(8))
    detector = ValveDetector(ValveTarget(tuple(world.valve.color), spokes=3))
    tracker = ValveTracker()
    errors = []
    for k in range(4):
        data.qpos[0], data.qpos[1] = 0.3 + 0.15 * k, -0.3 + 0.2 * k
        cam = np.array([data.qpos[0] + 0.09, data.qpos[1], 1.19])
        d = VALVE - cam
        data.joint("NKY").qpos = math.atan2(d[1], d[0])
        data.joint("NK1").qpos = data.joint("NK2").qpos = math.atan2(-d[2], math.hypot(d[0], d[1])) / math.sqrt(2)
        mujoco.mj_forward(scene.model, data)
        det = detector.detect(camera.capture(0.5 * k), camera.pose())
        assert isinstance(det, WheelDetection), det
        errors.append(np.linalg.norm(det.centre_world() - VALVE))
        assert tracker.update(det).accepted
    camera.close()
    est = tracker.estimate(1.5)
    assert est.detections == 4 and est.age_s == 0.0
    assert np.linalg.norm(est.centre - VALVE) < 0.003
    assert abs((est.angle_rad - 0.5 + math.pi / 3) % (2 * math.pi / 3) - math.pi / 3) < math.radians(1.0)
