"""The real-time sim's camera: frames rendered from a copy of the state on a worker thread, so the
physics goes on during a render, each frame showing the world at its stamp."""

from __future__ import annotations

import os
import time

import mujoco
import numpy as np

from lowlevel.camera_frame import CAMERA_FRAMES, CAMERA_REQUESTS, CameraFrame, request_bytes
from lowlevel.channel import MemoryNamespace
from sim_worlds.camera import HeadCamera
from sim_worlds.camera_worker import CameraWorker
from sim_worlds.scene import build_scene
from sim_worlds.world_file import World

os.environ.setdefault("MUJOCO_GL", "egl")

QUIET = {"depth_noise_m_at_1m": 0.0, "color_noise": 0.0}


def _scene() -> tuple[World, mujoco.MjModel, mujoco.MjData]:
    world = World.model_validate({"sensors": QUIET}, strict=False)
    scene = build_scene(world)
    data = mujoco.MjData(scene.model)
    scene.reset(data)
    mujoco.mj_forward(scene.model, data)
    return world, scene.model, data


def _wait_for(predicate, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "the camera worker did not answer"
        time.sleep(0.001)


def test_a_request_is_rendered_off_the_physics_thread_as_the_world_was_at_its_stamp():
    world, model, data = _scene()
    ns = MemoryNamespace()
    worker = CameraWorker(model, data, world.sensors, np.random.default_rng(0), ns)
    reader, asker = ns.open(CAMERA_FRAMES), ns.open(CAMERA_REQUESTS)
    try:
        worker.step(0.0)
        assert worker.captures == 0  # nothing renders unasked
        asker.put(request_bytes(1, 0.0))
        worker.step(0.5)
        stamped = data.qpos.copy()
        assert worker.captures == 0  # step hands the render over and returns at once
        # The physics goes on while the frame renders: the head turns away from what the frame shows.
        while worker.captures == 0:
            data.joint("NK1").qpos += 0.001
            mujoco.mj_kinematics(model, data)
        assert not np.array_equal(data.qpos, stamped)
        frame = CameraFrame.from_bytes(reader.get(last=True).data)
        assert frame.time_s == 0.5 and frame.seq == 1
        # The same state rendered in place gives the same image: the copy is the world at the stamp.
        data.qpos[:] = stamped
        mujoco.mj_forward(model, data)
        in_place = HeadCamera(model, data, world.sensors, np.random.default_rng(0))
        expected = in_place.capture(0.5)
        in_place.close()
        np.testing.assert_array_equal(frame.rgb, expected.rgb)
        np.testing.assert_array_equal(frame.depth_m, expected.depth_m)
        # Requests while a render is busy are answered by the next render, not dropped.
        asker.put(request_bytes(2, 0.6))
        worker.step(0.6)
        asker.put(request_bytes(3, 0.61))
        worker.step(0.61)
        _wait_for(lambda: worker._idle())
        worker.step(0.62)
        _wait_for(lambda: worker.captures == 3)
    finally:
        worker.close()
