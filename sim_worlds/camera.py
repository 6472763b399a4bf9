"""The simulated head camera: RGB and metric depth rendered from the MJCF camera, with sensor noise.

Software rendering is the expensive part of any camera loop (tens of ms a frame on a CPU), so
nothing renders until a frame is asked for: `HeadCamera.capture` renders once, and
`CameraComponent` captures only when perception has requested a frame, either through `request()`
(lock-step, in-process) or through the `camera-head-request` channel (real time). Frames leave as
`lowlevel.camera_frame.CameraFrame`s, in the OpenCV camera convention. This module is the sensor:
it must not detect anything or hand out ground truth.
"""

from __future__ import annotations

from typing import Protocol

import mujoco
import numpy as np

from lowlevel.ach_status import AchStatus
from lowlevel.camera_frame import (
    CAMERA_FRAMES,
    CAMERA_REQUESTS,
    FRAME_REQUEST_DTYPE,
    CameraFrame,
    CameraFrameError,
    Intrinsics,
    frame_nbytes,
    parse_request,
)
from lowlevel.channel import Channel
from sim_worlds.world_file import Sensors

HEAD_CAMERA = "head_camera"
CAMERA_FRAME_PERIOD_S = 0.033  # the fastest the sensor answers requests: ~30 Hz on a 1 ms tick
FRAMES_IN_CHANNEL = 4
REQUESTS_IN_CHANNEL = 8
NOISE_BANK_FRAMES = 3  # pre-drawn sensor noise, in frames' worth: each frame reads a window at a random offset

# MuJoCo cameras look down their -z axis with +y up; OpenCV looks down +z with +y down.
_MUJOCO_TO_OPENCV = np.diag([1.0, -1.0, -1.0])


class HeadCamera:
    """Renders the named MJCF camera of `model` as seen in `data`; one renderer, reused."""

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        sensors: Sensors,
        rng: np.random.Generator,
        camera: str = HEAD_CAMERA,
    ):
        self._data, self._rng = data, rng
        self._cam = model.camera(camera).id
        width, height = (int(x) for x in model.cam_resolution[self._cam])
        self.intrinsics = Intrinsics.from_fovy(float(model.cam_fovy[self._cam]), width, height)
        self._depth_sigma_at_1m = sensors.depth_noise_m_at_1m
        self._color_sigma = sensors.color_noise
        self._renderer = mujoco.Renderer(model, height, width)
        self._rgb = np.empty((height, width, 3), np.uint8)
        self._depth = np.empty((height, width), np.float32)
        self._far_m = float(model.vis.map.zfar * model.stat.extent)
        self._seq = 0
        self._rgb_bank: np.ndarray | None = None  # drawn at the first noisy frame
        self._depth_bank: np.ndarray | None = None

    def pose(self) -> np.ndarray:
        """T_world_camera (OpenCV convention) at the current state of `data`: the simulator's truth,
        for tests and benchmarks that judge perception; frames never carry it."""
        T = np.eye(4)
        T[:3, :3] = self._data.cam_xmat[self._cam].reshape(3, 3) @ _MUJOCO_TO_OPENCV
        T[:3, 3] = self._data.cam_xpos[self._cam]
        return T

    def capture(self, now_s: float) -> CameraFrame:
        """Render one noisy RGB-D frame of the current state, stamped `now_s`."""
        r = self._renderer
        r.update_scene(self._data, camera=self._cam)
        r.render(out=self._rgb)
        r.enable_depth_rendering()
        try:
            r.render(out=self._depth)  # the scene just built: depth rendering only changes what is read back
        finally:
            r.disable_depth_rendering()
        self._seq += 1
        return CameraFrame(now_s, self._seq, self._noisy_rgb(), self._noisy_depth(), self.intrinsics)

    def _noise_window(self, bank: np.ndarray, n: int) -> np.ndarray:
        """n consecutive draws from `bank`, starting at a random offset (seeded with the camera)."""
        start = int(self._rng.integers(0, bank.size - n + 1))
        return bank[start : start + n]

    def _noisy_rgb(self) -> np.ndarray:
        if self._color_sigma <= 0.0:
            return self._rgb.copy()
        if self._rgb_bank is None:
            # Drawing 0.9 M normals a frame cost more than both renders. A bank of NOISE_BANK_FRAMES
            # frames' worth, drawn once, read at a random offset per frame, keeps every frame noisy
            # and the run seeded. Rounded to integers now: adding round(noise) to an integer pixel
            # is the rounding the float path did per frame.
            noise = self._rng.standard_normal(NOISE_BANK_FRAMES * self._rgb.size, dtype=np.float32)
            self._rgb_bank = np.floor(noise * np.float32(self._color_sigma) + np.float32(0.5)).astype(np.int16)
        noisy = self._rgb.astype(np.int16)
        noisy += self._noise_window(self._rgb_bank, self._rgb.size).reshape(self._rgb.shape)
        np.clip(noisy, 0, 255, out=noisy)
        return noisy.astype(np.uint8)

    def _noisy_depth(self) -> np.ndarray:
        depth = self._depth.copy()
        # A ray that hits nothing reads the far plane: a real sensor reports no return there.
        depth[depth >= 0.999 * self._far_m] = np.nan
        if self._depth_sigma_at_1m > 0.0:
            if self._depth_bank is None:
                self._depth_bank = self._rng.standard_normal(NOISE_BANK_FRAMES * depth.size, dtype=np.float32)
            # Structured-light and stereo depth error grows with the square of the range.
            sigma = np.float32(self._depth_sigma_at_1m) * depth * depth
            sigma *= self._noise_window(self._depth_bank, depth.size).reshape(depth.shape)
            depth += sigma
        return depth

    def close(self) -> None:
        self._renderer.close()


class CameraNamespace(Protocol):
    """Where camera channels are made: a shared-memory or in-process channel namespace."""

    def create(
        self, name: str, frame_count: int = ..., frame_size: int = ..., *, mode: int = ..., exist_ok: bool = ...
    ) -> Channel: ...


def create_camera_channels(namespace: CameraNamespace, intrinsics: Intrinsics) -> tuple[Channel, Channel]:
    """(frames, requests) channels of a camera of this resolution, created or reopened."""
    frames = namespace.create(
        CAMERA_FRAMES, FRAMES_IN_CHANNEL, frame_nbytes(intrinsics.width, intrinsics.height), exist_ok=True
    )
    requests = namespace.create(CAMERA_REQUESTS, REQUESTS_IN_CHANNEL, FRAME_REQUEST_DTYPE.itemsize, exist_ok=True)
    return frames, requests


class CameraComponent:
    """The camera as a runner component: on a step after a request, capture and publish one frame.

    Requests come from `request()` (in-process) or as messages on `requests`; any number of
    requests since the last capture give one frame. Each frame is kept as `latest` and, with a
    `frames` channel, put there. Steps without a pending request cost one non-blocking channel read.
    """

    name = "head_camera"

    def __init__(self, camera: HeadCamera, frames: Channel | None = None, requests: Channel | None = None):
        self._camera, self._frames, self._requests = camera, frames, requests
        self._pending = False
        self.latest: CameraFrame | None = None
        self.captures = 0
        self.bad_requests = 0

    def request(self) -> None:
        self._pending = True

    def step(self, now_s: float) -> None:
        self._pending |= self._drain_requests()
        if not self._pending or not self._idle():
            return
        self._pending = False
        self._capture(now_s)

    def _idle(self) -> bool:
        """Whether a capture may start now (one rendering off the physics thread may still be busy)."""
        return True

    def _capture(self, now_s: float) -> None:
        self._publish(self._camera.capture(now_s))

    def _publish(self, frame: CameraFrame) -> None:
        self.latest = frame
        if self._frames is not None:
            status = self._frames.put(frame.to_bytes())
            if status is not AchStatus.OK:
                raise RuntimeError(f"{CAMERA_FRAMES}: put failed with {status.name}")
        # counted once the frame is out: a worker thread's count read before its put would send a
        # reader to an empty channel
        self.captures += 1

    def _drain_requests(self) -> bool:
        if self._requests is None:
            return False
        asked = False
        while True:
            got = self._requests.get()
            if got.data is None:
                return asked
            try:
                parse_request(got.data)
            except CameraFrameError:
                self.bad_requests += 1
                continue
            asked = True
