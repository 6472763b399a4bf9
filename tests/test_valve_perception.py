"""Perception in the loop: the valve estimate in the odometry frame, from the real camera and stack."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception.valve_detector import NotFound, ValveTarget
from perception.valve_perception import ValvePerception
from sim_worlds.lockstep import ORDER_EXECUTIVE
from motion.footsteps import Stance

NO_VALVE = """
name: empty_wall
valve: null
distractors:
  - {kind: disk, position: [1.6, 0.0, 1.0], radius_m: 0.15, color: [0.1, 0.3, 0.8]}
"""


def odom_point_to_world(sim, p: np.ndarray) -> np.ndarray:
    """The referee's conversion: odometry frame (origin = start stance on the floor) to the world."""
    w = sim.truth.odom_to_world(Stance(float(p[0]), float(p[1]), 0.0))
    return np.array([w.x, w.y, float(p[2])])


def run_until_estimate(sim, perception: ValvePerception, limit_s: float):
    t0 = sim.now_s
    while sim.now_s - t0 < limit_s:
        sim.session.runner.step_once()
        est = perception.estimate(sim.now_s)
        if est is not None:
            return est, sim.now_s - t0
    return None, limit_s


@pytest.mark.parametrize(
    "world, kind", [("sim_worlds/worlds/valve_wheel.yaml", "wheel"), ("sim_worlds/worlds/valve_lever.yaml", "lever")]
)
def test_estimate_appears_fast_and_matches_the_truth(skill_sim, world, kind):
    sim = skill_sim(world=world)
    perception = sim.ctx.perception
    perception.reset()  # it has been looking while the fixture settled: time it from nothing
    est, after_s = run_until_estimate(sim, perception, 2.0)
    assert est is not None, f"no estimate within 2 s: last detection {perception.last_detection}"
    assert est.kind == kind
    sim.advance(1.0)  # a few more detections fused
    est = perception.estimate(sim.now_s)
    centre_world = odom_point_to_world(sim, est.centre)
    error_mm = float(np.linalg.norm(centre_world - sim.truth.valve_position())) * 1e3
    print(
        f"{kind}: estimate after {after_s:.2f} s sim, centre error {error_mm:.1f} mm, "
        f"sigma {est.centre_sigma_m * 1e3:.1f} mm, {est.detections} detections"
    )
    assert after_s <= 1.5
    assert error_mm < 30.0
    assert est.normal[0] < -0.9  # the face looks back at the robot (-x)
    assert perception.frames_processed >= perception.detections >= est.detections
    assert perception.last_update_s > sim.now_s - 0.5
    assert perception.last_frame is not None and perception.last_frame.time_s == perception.last_detection.time_s


def test_no_valve_gives_no_estimate(skill_sim):
    sim = skill_sim(text=NO_VALVE)
    perception = sim.ctx.perception
    sim.advance(2.0)
    assert perception.frames_processed >= 8
    assert perception.detections == 0
    assert perception.estimate(sim.now_s) is None
    assert isinstance(perception.last_detection, NotFound)
    assert perception.last_update_s == -math.inf


@pytest.mark.parametrize("bad", [None, np.full((4, 4), np.nan), np.eye(3)])
def test_bad_camera_pose_skips_the_frame(skill_sim, bad):
    sim = skill_sim(world="sim_worlds/worlds/valve_wheel.yaml")
    sim.ctx.perception.enabled = False  # only the perception under test asks for frames
    source = {"pose": lambda: bad}
    perception = ValvePerception(sim.ctx.namespace, sim.ctx.target, lambda: source["pose"]())
    sim.session.runner.add(perception, perception.period_s, ORDER_EXECUTIVE)
    sim.advance(1.0)
    assert perception.frames_processed == 0 and perception.frames_skipped >= 3
    assert "no valid camera pose" in perception.skip_reason
    assert perception.estimate(sim.now_s) is None
    # The pose source comes back: perception recovers without a restart.
    source["pose"] = lambda: sim.ctx.odometry.camera_pose(sim.ctx.state())
    est, _ = run_until_estimate(sim, perception, 2.0)
    assert est is not None


def test_disabled_asks_for_no_frames_and_reset_forgets(skill_sim):
    sim = skill_sim(world="sim_worlds/worlds/valve_wheel.yaml")
    perception, camera = sim.ctx.perception, sim.session.camera
    sim.advance(1.0)
    assert perception.estimate(sim.now_s) is not None
    perception.enabled = False
    sim.advance(0.1)
    captures = camera.captures
    sim.advance(1.0)
    assert camera.captures == captures
    assert perception.estimate(sim.now_s) is None  # stale after max_age_s without detections
    perception.reset()
    assert perception.last_detection is None and perception.detections == 0
    assert perception.last_update_s == -math.inf
    perception.enabled = True
    est, _ = run_until_estimate(sim, perception, 2.0)
    assert est is not None and camera.captures > captures


def test_bad_construction_is_a_clear_error():
    target = ValveTarget((0.8, 0.08, 0.06))
    with pytest.raises(ValueError, match="period_s"):
        ValvePerception(None, target, lambda: None, period_s=0.0)
    with pytest.raises(ValueError, match="camera_pose"):
        ValvePerception(None, target, None)
    with pytest.raises(ValueError, match="target"):
        ValvePerception(None, (0.8, 0.1, 0.1), lambda: None)


def test_the_valve_is_placed_by_the_robot_s_camera_pose_alone(skill_sim):
    """Frames carry no pose: shift the pose perception is given and the estimate moves with it."""
    sim = skill_sim(world="sim_worlds/worlds/valve_wheel.yaml")
    sim.ctx.perception.enabled = False  # only the perceptions under test ask for frames
    shift = np.array([0.0, 0.3, 0.0])

    def shifted() -> np.ndarray:
        T = sim.ctx.odometry.camera_pose(sim.ctx.state()).copy()
        T[:3, 3] += shift
        return T

    honest = ValvePerception(sim.ctx.namespace, sim.ctx.target, lambda: sim.ctx.odometry.camera_pose(sim.ctx.state()))
    moved = ValvePerception(sim.ctx.namespace, sim.ctx.target, shifted)
    for p in (honest, moved):
        sim.session.runner.add(p, p.period_s, ORDER_EXECUTIVE)
    sim.advance(2.0)
    a, b = honest.estimate(sim.now_s), moved.estimate(sim.now_s)
    assert a is not None and b is not None
    np.testing.assert_allclose(b.centre - a.centre, shift, atol=0.01)
    np.testing.assert_allclose(moved.last_pose[:3, 3] - honest.last_pose[:3, 3], shift, atol=0.01)
