"""The obstacle map: what the head camera's depth saw, in the odometry frame, less the floor and the robot.

The map-level tests feed it frames built here (a wall of known depth, a pole before a wall); the in-the-loop test runs
the real camera and stack on a world with a box beside the valve and checks the map against the
world file's geometry.
"""

from __future__ import annotations

import numpy as np
import pytest

from lowlevel.camera_frame import CameraFrame, Intrinsics
from perception.obstacle_map import BodyCapsules, ObstacleCloud, ObstacleMap, ObstacleMapConfig
from skills.find_valve import FindValve

K = Intrinsics.from_fovy(58.0, 64, 48)
# The OpenCV camera looking along the odometry frame's +x from 1 m up (x right = -y, y down = -z).
T_LOOK_AHEAD = np.array([[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0]])
FAR_BODY = BodyCapsules(np.array([[-5.0, 0.0, 0.0]]), np.array([[-5.0, 0.0, 1.0]]), np.array([0.1]))


def wall_frame(depth_m: float, seq: int = 0) -> CameraFrame:
    """A flat wall `depth_m` ahead of the camera, filling the image (seen from T_LOOK_AHEAD)."""
    return CameraFrame(
        0.1 * seq, seq, np.zeros((K.height, K.width, 3), np.uint8), np.full((K.height, K.width), depth_m, np.float32), K
    )


def test_a_wall_seen_twice_is_occupied_where_it_stands():
    m = ObstacleMap(ObstacleMapConfig(pixel_stride=2))
    assert m.integrate(wall_frame(1.0), T_LOOK_AHEAD, FAR_BODY) > 0
    assert len(m) == 0  # seen once: could be noise
    m.integrate(wall_frame(1.0, 1), T_LOOK_AHEAD, FAR_BODY)
    occ = m.occupied()
    assert len(occ) > 10
    assert np.all(np.abs(occ[:, 0] - 1.0) < m.config.voxel_m)  # the wall's voxels, 1 m ahead
    cloud = m.snapshot(np.array([0.0, 0.0, 1.0]), 2.0)
    d = cloud.distance(np.array([[0.5, 0.0, 1.0], [3.0, 0.0, 1.0]]))
    assert 0.5 - 2 * m.config.voxel_m < d[0] < 0.5  # a ball of the voxel's half diagonal: never too far
    assert d[1] < 2.0


def test_the_floor_far_returns_and_the_robot_itself_mark_nothing():
    m = ObstacleMap()
    assert m.integrate(wall_frame(3.0), T_LOOK_AHEAD, FAR_BODY) == 0  # beyond the useful range
    floor = wall_frame(0.5)
    look_down = np.array([[0.0, -1.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.5], [0.0, 0.0, 0.0, 1.0]])
    assert m.integrate(floor, look_down, FAR_BODY) == 0  # all floor
    body = BodyCapsules(np.array([[1.0, 0.0, 0.0]]), np.array([[1.0, 0.0, 2.0]]), np.array([1.0]))
    assert m.integrate(wall_frame(1.0, 2), T_LOOK_AHEAD, body) == 0  # the wall is inside the robot's capsules
    assert m.integrate(wall_frame(1.0, 3), T_LOOK_AHEAD, None) == 0  # the body unknown: nothing is marked


def test_space_the_body_fills_is_forgotten():
    m = ObstacleMap()
    for seq in range(3):
        m.integrate(wall_frame(1.0, seq), T_LOOK_AHEAD, FAR_BODY)
    before = len(m)
    arm = BodyCapsules(np.array([[1.0, 0.0, 0.9]]), np.array([[1.0, 0.0, 1.1]]), np.array([0.1]))
    m.integrate(wall_frame(1.0, 3), T_LOOK_AHEAD, arm)  # the arm stands in the wall: its returns are dropped
    occ = m.occupied()
    assert 0 < len(occ) < before
    assert np.all(arm.distance(occ) >= 0.0)


def _look_ahead_from(x_m: float, y_m: float = 0.0) -> np.ndarray:
    """T_LOOK_AHEAD with the camera at (x_m, y_m) along the odometry frame."""
    T = T_LOOK_AHEAD.copy()
    T[:2, 3] = (x_m, y_m)
    return T


K_HEAD = Intrinsics.from_fovy(58.0, 640, 480)  # the head camera's size: the map's default stride is for it


def _frame(depth: np.ndarray, seq: int) -> CameraFrame:
    return CameraFrame(0.2 * seq, seq, np.zeros((*depth.shape, 3), np.uint8), depth.astype(np.float32), K_HEAD)


def test_a_wall_marked_from_a_misplaced_frame_is_cleared_by_the_frames_that_see_through_it():
    """Frames placed 0.3 m wrong (dead reckoning drifted over a walk) mark a wall that is not
    there; the frames taken where the robot stands see the real wall behind those marks and clear
    them, and the real wall stays."""
    m = ObstacleMap()
    wall = np.full((K_HEAD.height, K_HEAD.width), 1.2)
    for seq in range(2):
        m.integrate(_frame(wall, seq), _look_ahead_from(-0.3), FAR_BODY)  # the wall marked at 0.9 m
    assert len(m) > 100 and np.all(np.abs(m.occupied()[:, 0] - 0.9) < m.config.voxel_m)
    for seq in range(2, 4):
        m.integrate(_frame(wall, seq), _look_ahead_from(0.0), FAR_BODY)  # where it stands: 1.2 m
    occ = m.occupied()
    real, phantom = occ[np.abs(occ[:, 0] - 1.2) < m.config.voxel_m], occ[np.abs(occ[:, 0] - 0.9) < m.config.voxel_m]
    assert len(real) > 100 and len(real) + len(phantom) == len(occ)
    # what is left of the wrong wall is outside the view from where the robot stands (0.1 m in from its edges)
    half_w, half_h = 0.9 * K_HEAD.cx / K_HEAD.fx, 0.9 * K_HEAD.cy / K_HEAD.fy
    in_view = (np.abs(phantom[:, 1]) < half_w - 0.1) & (np.abs(phantom[:, 2] - 1.0) < half_h - 0.1)
    assert not np.any(in_view), phantom[in_view]


def test_a_thin_pole_before_a_wall_stays_when_seen_from_beside_where_it_was_marked():
    """Seeing through is judged over a voxel's whole image: a pole 2.5 cm wide, 0.8 m ahead of
    a wall, is still in the map after a frame taken 2 cm to the side (a walking frame's pose
    error), and a frame without returns (NaN depth) sees nothing through."""
    fx, cx = K_HEAD.fx, K_HEAD.cx

    def pole_frame(camera_y: float, seq: int) -> CameraFrame:
        depth = np.full((K_HEAD.height, K_HEAD.width), 1.6)
        # the pole stands at y = 0 (odometry); the camera's x runs along -y
        u0, u1 = (cx + fx * (camera_y + sign * 0.0125) / 0.8 for sign in (-1.0, 1.0))
        depth[:, int(np.ceil(u0)) : int(np.floor(u1)) + 1] = 0.8
        return _frame(depth, seq)

    m = ObstacleMap()
    for seq in range(2):
        m.integrate(pole_frame(0.0, seq), _look_ahead_from(0.0), FAR_BODY)
    on_pole = lambda occ: occ[np.abs(occ[:, 0] - 0.8) < m.config.voxel_m]  # noqa: E731
    before = len(on_pole(m.occupied()))
    assert before >= 10
    m.integrate(pole_frame(0.02, 2), _look_ahead_from(0.0, 0.02), FAR_BODY)
    assert len(on_pole(m.occupied())) == before
    m.integrate(_frame(np.full((K_HEAD.height, K_HEAD.width), np.nan), 3), _look_ahead_from(0.0), FAR_BODY)
    assert len(on_pole(m.occupied())) == before


def test_body_capsules_and_clouds_measure_distances():
    body = BodyCapsules(np.array([[0.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 1.0]]), np.array([0.1]))
    d = body.distance(np.array([[0.5, 0.0, 0.5], [0.0, 0.0, 1.5], [0.0, 0.0, 0.5]]))
    assert np.allclose(d, [0.4, 0.4, -0.1])
    later = body.interpolated(BodyCapsules(body.a + 1.0, body.b + 1.0, body.radius), 0.5)
    assert np.allclose(later.a, [[0.5, 0.5, 0.5]])
    assert np.all(np.isinf(ObstacleCloud(np.zeros((0, 3)), 0.02).distance(np.zeros((2, 3)))))


@pytest.mark.parametrize(
    "bad", [dict(voxel_m=0.0), dict(pixel_stride=0), dict(min_hits=0), dict(max_range_m=float("nan"))]
)
def test_a_bad_configuration_is_refused_by_name(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        ObstacleMapConfig(**bad)


BOX_BESIDE_WHEEL = """
name: box_beside_wheel
valve: {type: wheel, position: [1.6, 0.0, 0.95], yaw_deg: 180, radius_m: 0.15, resistance_n: 8, mount: stand}
distractors:
  - {kind: box, position: [1.6, -0.5, 0.9], size_m: [0.24, 0.18, 0.14], color: [0.95, 0.95, 0.95]}
"""


def test_the_map_holds_the_box_beside_the_valve_and_not_the_robot(skill_sim):
    sim = skill_sim(text=BOX_BESIDE_WHEEL)
    run = sim.run(FindValve(sim.ctx), timeout_s=20)
    assert run.status.value == "success", run.reason
    sim.advance(1.0)
    m = sim.ctx.perception.obstacles
    occ = m.occupied()
    # the robot starts at the origin facing +x: odometry and world frames agree before it walks
    box_lo, box_hi = np.array([1.48, -0.59, 0.83]), np.array([1.72, -0.41, 0.97])
    near_box = np.all((occ > box_lo - m.config.voxel_m) & (occ < box_hi + m.config.voxel_m), axis=1)
    print(f"{m.frames} frames, {len(occ)} occupied voxels, {near_box.sum()} on the box")
    assert near_box.sum() >= 5
    assert np.all(occ[:, 2] > m.config.floor_z_m)
    # nothing of the robot's own is in the map: nothing else stands within 0.3 m of it in this world
    body = sim.ctx.odometry.body_capsules(sim.ctx.state())
    assert np.min(body.distance(occ)) > 0.3
