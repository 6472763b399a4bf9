"""The head camera: intrinsics and pose from the MJCF, projection and depth against known geometry,
sensor noise as the world file says, rendering only on request, frames over a channel."""

from __future__ import annotations

import math
import os
import secrets

import mujoco
import numpy as np
import pytest

from lowlevel.camera_frame import (
    CAMERA_FRAMES,
    CAMERA_REQUESTS,
    FRAME_HEADER_DTYPE,
    CameraFrame,
    CameraFrameError,
    Intrinsics,
    frame_nbytes,
    parse_request,
    request_bytes,
)
from lowlevel.channel import MemoryNamespace, ShmNamespace
from sim_worlds.camera import CameraComponent, HeadCamera, create_camera_channels
from sim_worlds.scene import build_scene
from sim_worlds.world_file import World

os.environ.setdefault("MUJOCO_GL", "egl")

QUIET = {"depth_noise_m_at_1m": 0.0, "color_noise": 0.0}
CAMERA_X_M = 0.09  # the head camera's x in the world, robot at the origin in the home posture


def _camera(doc: dict, seed: int = 0) -> tuple[HeadCamera, mujoco.MjModel, mujoco.MjData]:
    world = World.model_validate(doc, strict=False)
    scene = build_scene(world)
    data = mujoco.MjData(scene.model)
    scene.reset(data)
    return HeadCamera(scene.model, data, world.sensors, np.random.default_rng(seed)), scene.model, data


def _wall_world(sensors: dict, distance_m: float = 2.0) -> dict:
    """No valve; a big box whose front face is `distance_m` ahead of the head camera."""
    return {
        "valve": None,
        "sensors": sensors,
        "distractors": [
            {
                "kind": "box",
                "position": [CAMERA_X_M + distance_m + 0.05, 0.0, 1.2],
                "size_m": [0.1, 3.0, 2.0],
                "color": [0.6, 0.6, 0.6],
            }
        ],
    }


@pytest.fixture(scope="module")
def wall_frame() -> tuple[CameraFrame, float, np.ndarray]:
    cam, _, _ = _camera(_wall_world(QUIET))
    frame, pose = cam.capture(0.0), cam.pose()
    cam.close()
    return frame, 2.0, pose


def test_intrinsics_come_from_the_mjcf_fovy_and_resolution():
    cam, model, _ = _camera({"valve": None})
    cam_id = model.camera("head_camera").id
    assert (model.cam_fovy[cam_id], *model.cam_resolution[cam_id]) == (58.0, 640, 480)
    k = cam.intrinsics
    f = 240.0 / math.tan(math.radians(29.0))
    assert (k.width, k.height) == (640, 480)
    assert k.fx == pytest.approx(f) and k.fy == pytest.approx(f)
    assert (k.cx, k.cy) == (319.5, 239.5)
    np.testing.assert_allclose(k.K, [[f, 0, 319.5], [0, f, 239.5], [0, 0, 1]])
    cam.close()


def test_pose_is_in_the_opencv_convention():
    """At home the head looks along world +x: OpenCV z forward = +x, x right = -y, y down = -z."""
    cam, _, _ = _camera({"valve": None})
    T = cam.pose()
    np.testing.assert_allclose(T[:3, 2], [1, 0, 0], atol=1e-6)
    np.testing.assert_allclose(T[:3, 0], [0, -1, 0], atol=1e-6)
    np.testing.assert_allclose(T[:3, 1], [0, 0, -1], atol=1e-6)
    assert T[0, 3] == pytest.approx(CAMERA_X_M, abs=1e-3) and T[2, 3] == pytest.approx(1.196, abs=0.01)
    cam.close()


def test_known_points_project_within_half_a_pixel():
    """Small green balls all over the view: their image centroids against Intrinsics.project."""
    points = [[2.0, 0.0, 1.2], [2.0, 0.9, 1.7], [1.8, -1.0, 0.8], [2.5, 1.2, 0.7], [1.5, -0.6, 1.55]]
    doc = {
        "valve": None,
        "sensors": QUIET,
        "distractors": [{"kind": "ball", "position": p, "radius_m": 0.02, "color": [0.1, 0.9, 0.1]} for p in points],
    }
    cam, _, _ = _camera(doc)
    frame, T_world_camera = cam.capture(0.0), cam.pose()
    cam.close()
    rgb = frame.rgb.astype(int)
    green = (rgb[:, :, 1] > 60) & (rgb[:, :, 1] > 2 * rgb[:, :, 0]) & (rgb[:, :, 1] > 2 * rgb[:, :, 2])
    T = np.linalg.inv(T_world_camera)
    for p in points:
        expected = frame.intrinsics.project((T[:3, :3] @ p + T[:3, 3])[None])[0]
        near = np.zeros_like(green)
        u, v = int(round(expected[0])), int(round(expected[1]))
        near[max(v - 15, 0) : v + 16, max(u - 15, 0) : u + 16] = True
        vv, uu = np.nonzero(green & near)
        assert len(uu) > 20, f"ball at {p} not seen near pixel {expected}"
        assert np.hypot(uu.mean() - expected[0], vv.mean() - expected[1]) < 0.5, (p, uu.mean(), vv.mean(), expected)


def test_depth_is_metric_along_the_optical_axis_within_1_mm_at_2_m(wall_frame):
    frame, distance, pose = wall_frame
    k = frame.intrinsics
    vv, uu = np.mgrid[0 : k.height, 0 : k.width]
    rays = k.backproject(uu, vv, np.ones(uu.shape))
    # The wall's front face is the plane x_world = camera x + distance; cut each ray with it.
    R, t = pose[:3, :3], pose[:3, 3]
    along_x = rays @ R[0]
    z_expected = (CAMERA_X_M + distance - t[0]) / along_x
    hit = R @ np.array([0, 0, 1.0])
    assert hit[0] == pytest.approx(1.0)
    height = t[2] + z_expected * (rays @ R[2])
    inside = (height > 0.3) & (height < 2.1)  # the box face spans 0.2-2.2 m
    assert inside.mean() > 0.8
    err = frame.depth_m[inside] - z_expected[inside]
    assert np.abs(err).max() < 1e-3
    assert np.abs(frame.depth_m[k.height // 2, k.width // 2] - distance) < 1e-3


def test_noise_follows_the_world_file_and_the_seed():
    sensors = {"depth_noise_m_at_1m": 0.002, "color_noise": 4.0}
    quiet, _, _ = _camera(_wall_world(QUIET))
    clean = quiet.capture(0.0)
    quiet.close()
    noisy_cam, _, _ = _camera(_wall_world(sensors), seed=7)
    noisy = noisy_cam.capture(0.0)
    again = noisy_cam.capture(0.1)
    noisy_cam.close()
    twin, _, _ = _camera(_wall_world(sensors), seed=7)
    same_seed = twin.capture(0.0)
    twin.close()
    ok = np.isfinite(clean.depth_m)
    rel = (noisy.depth_m[ok] - clean.depth_m[ok]) / clean.depth_m[ok] ** 2
    assert np.std(rel) == pytest.approx(0.002, rel=0.03)  # sigma = depth_noise_m_at_1m x z^2
    assert abs(np.mean(rel)) < 1e-4
    diff = noisy.rgb.astype(float) - clean.rgb.astype(float)
    unclipped = (clean.rgb > 20) & (clean.rgb < 235)
    assert np.std(diff[unclipped]) == pytest.approx(4.0, rel=0.05)
    np.testing.assert_array_equal(noisy.depth_m, same_seed.depth_m)  # the same seed, the same noise
    assert not np.array_equal(noisy.depth_m, again.depth_m)  # a new frame, new noise


def test_no_return_reads_nan():
    cam, model, data = _camera({"valve": None, "sensors": QUIET})
    data.joint("NK1").qpos = data.joint("NK2").qpos = -0.45  # look up at the empty sky
    mujoco.mj_forward(model, data)
    frame = cam.capture(0.0)
    cam.close()
    assert np.isnan(frame.depth_m[0]).all()


def test_component_renders_only_when_asked_and_publishes_on_the_channel():
    cam, _, _ = _camera({"valve": None})
    ns = MemoryNamespace()
    frames, requests = create_camera_channels(ns, cam.intrinsics)
    reader = ns.open(CAMERA_FRAMES)
    asker = ns.open(CAMERA_REQUESTS)
    component = CameraComponent(cam, frames, requests)
    for k in range(5):
        component.step(k * 0.001)
    assert component.captures == 0 and component.latest is None
    asker.put(request_bytes(1, 0.004))
    asker.put(request_bytes(2, 0.005))  # two requests before the next step: one frame
    component.step(0.006)
    component.step(0.007)
    assert component.captures == 1
    got = reader.get(last=True)
    frame = CameraFrame.from_bytes(got.data)
    assert frame.time_s == 0.006 and frame.seq == 1
    np.testing.assert_array_equal(frame.rgb, component.latest.rgb)
    np.testing.assert_array_equal(frame.depth_m, component.latest.depth_m)
    component.request()  # lock-step, in-process
    component.step(0.008)
    assert component.captures == 2 and component.latest.seq == 2
    asker.put(b"\x00" * 3)  # not a request: counted, ignored
    component.step(0.009)
    assert component.captures == 2 and component.bad_requests == 1
    cam.close()


def test_frames_cross_a_shared_memory_channel_between_handles():
    cam, _, _ = _camera({"valve": None})
    ns = ShmNamespace(prefix=f"test-cam-{secrets.token_hex(4)}-")
    try:
        frames, requests = create_camera_channels(ns, cam.intrinsics)
        component = CameraComponent(cam, frames, requests)
        ns.open(CAMERA_REQUESTS).put(request_bytes(1, 0.0))
        component.step(1.25)
        got = ns.open(CAMERA_FRAMES).get(last=True)
        frame = CameraFrame.from_bytes(got.data)
        assert frame.time_s == 1.25
        np.testing.assert_array_equal(frame.rgb, component.latest.rgb)
        assert frames.info().frame_size == frame_nbytes(640, 480)
    finally:
        for name in (CAMERA_FRAMES, CAMERA_REQUESTS):
            ns.unlink(name)
        cam.close()


def _frame(seed: int = 3) -> CameraFrame:
    rng = np.random.default_rng(seed)
    k = Intrinsics.from_fovy(58.0, 64, 48)
    depth = rng.uniform(0.5, 3.0, (48, 64)).astype(np.float32)
    depth[0, :5] = np.nan
    return CameraFrame(12.5, 42, rng.integers(0, 256, (48, 64, 3), dtype=np.uint8), depth, k)


def test_frame_bytes_round_trip_and_header_layout_is_pinned():
    frame = _frame()
    data = frame.to_bytes()
    assert len(data) == frame_nbytes(64, 48) == 64 + 64 * 48 * 7
    assert FRAME_HEADER_DTYPE.itemsize == 64
    offsets = {name: FRAME_HEADER_DTYPE.fields[name][1] for name in FRAME_HEADER_DTYPE.names}
    # No camera pose on the wire: where the camera was is the robot's estimate, not the simulator's.
    assert offsets == {
        "magic": 0,
        "version": 4,
        "header_size": 6,
        "seq": 8,
        "time": 16,
        "width": 24,
        "height": 28,
        "fx": 32,
        "fy": 40,
        "cx": 48,
        "cy": 56,
    }
    back = CameraFrame.from_bytes(data)
    assert (back.time_s, back.seq, back.intrinsics) == (frame.time_s, frame.seq, frame.intrinsics)
    np.testing.assert_array_equal(back.rgb, frame.rgb)
    np.testing.assert_array_equal(back.depth_m, frame.depth_m)  # NaN where NaN
    assert not hasattr(back, "T_world_camera")


@pytest.mark.parametrize(
    "mangle, message",
    [
        (lambda b: b[:40], "shorter than"),
        (lambda b: b[:-1], "must be"),
        (lambda b: b"XXXX" + b[4:], "bad magic"),
    ],
)
def test_bad_frame_bytes_are_refused_with_a_reason(mangle, message):
    with pytest.raises(CameraFrameError, match=message):
        CameraFrame.from_bytes(mangle(_frame().to_bytes()))


def test_frames_with_wrong_arrays_are_refused():
    f = _frame()
    with pytest.raises(CameraFrameError, match="rgb"):
        CameraFrame(0.0, 1, f.rgb[:, :-1], f.depth_m, f.intrinsics)
    with pytest.raises(CameraFrameError, match="depth"):
        CameraFrame(0.0, 1, f.rgb, f.depth_m.astype(np.float64), f.intrinsics)


def test_project_and_backproject_are_inverse():
    k = Intrinsics.from_fovy(58.0, 640, 480)
    rng = np.random.default_rng(1)
    u, v, z = rng.uniform(0, 640, 50), rng.uniform(0, 480, 50), rng.uniform(0.3, 5.0, 50)
    np.testing.assert_allclose(k.project(k.backproject(u, v, z)), np.stack([u, v], axis=1), atol=1e-9)
    assert np.isnan(k.project(np.array([[0.0, 0.0, -1.0]]))).all()  # behind the camera
    assert parse_request(request_bytes(9, 1.5)) == (9, 1.5)


def test_in_lock_step_a_request_is_answered_on_the_next_camera_tick():
    """The camera as a runner component beside the physics: frames carry the simulated time."""
    from executive.sim_session import SimSession
    from sim_worlds.camera import CAMERA_FRAME_PERIOD_S
    from sim_worlds.lockstep import ORDER_OBSERVER

    world = World.model_validate({"sensors": QUIET}, strict=False)
    session = SimSession(world)
    session.hold_home_posture()
    physics = session.physics
    component = CameraComponent(HeadCamera(physics.model, physics.data, world.sensors, np.random.default_rng(0)))
    session.runner.add(component, CAMERA_FRAME_PERIOD_S, ORDER_OBSERVER)
    session.run(0.05)
    assert component.captures == 0  # nobody asked: nothing rendered
    component.request()
    session.run(0.05)
    assert component.captures == 1
    frame = component.latest
    assert frame.time_s == pytest.approx(2 * CAMERA_FRAME_PERIOD_S)  # the first camera tick after 0.05 s
