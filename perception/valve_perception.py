"""Perception in the loop: asks the head camera for frames, detects the valve, tracks it in the odometry frame.

`ValvePerception` is a runner component (`step(now_s)` every `period_s`): each step it takes the
newest frame the camera has answered with, runs `ValveDetector` on it and feeds `ValveTracker`,
then asks for the next frame. Frames carry no pose: the camera pose is `camera_pose()` (the
robot's T_odom_camera from measured joints and odometry), sampled every step and interpolated to
the frame's timestamp and handed to the detector and the obstacle map with the frame (and kept as
`last_pose` beside `last_frame`), so the detections and the estimate are in the odometry frame
and walking drift is seen as the valve "moving" (which visual servoing then corrects). Each placed frame also
goes to `obstacles` (`perception.obstacle_map`), with the robot's body at the frame's time (from
the `body` source, sampled alongside the camera pose), so that what stands around the valve is
remembered too.

This module reads camera frames and the pose source only: it must not import the simulator, read
ground truth, or command any motion.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from lowlevel.ach_status import AchStatus, ChannelError
from lowlevel.camera_frame import CAMERA_FRAMES, CAMERA_REQUESTS, CameraFrame, CameraFrameError, request_bytes
from perception.detections import Detection, NotFound, ValveTarget
from perception.detector_config import DetectorConfig
from perception.obstacle_map import BodyCapsules, ObstacleMap
from perception.tracker import TrackerConfig, ValveEstimate, ValveTracker
from perception.valve_detector import ValveDetector

POSE_HISTORY = 8  # pose samples kept: a frame older than this many steps cannot be placed
POSE_MATCH_S = 0.002  # a frame this close to one pose sample takes that pose as is


@dataclass(frozen=True)
class EstimateGate:
    """When the tracker's estimate is good enough to hand out (`ValvePerception.estimate`).

    Three fused detections make a track that one lucky false positive cannot fake (the tracker's
    gate rejects detections that disagree); an estimate older than a second is no longer "seen
    now" (the head or the body may have moved the valve out of view); 5 cm one-sigma is the
    largest centre uncertainty a grasp approach can still servo out of.
    """

    min_detections: int = 3
    max_age_s: float = 1.0
    max_centre_sigma_m: float = 0.05


@dataclass(frozen=True)
class _PoseSample:
    time_s: float
    T: np.ndarray | None  # None: the pose source had no valid pose at that time
    body: BodyCapsules | None = None  # the robot's body then (None: no body source, or no state yet)


def _valid_pose(T: Any) -> np.ndarray | None:
    """The pose as a float 4x4 rigid transform, or None if it is not one (None, NaN, bad shape)."""
    if T is None:
        return None
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)) or not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0]):
        return None
    if not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6):
        return None
    return T


def _interpolate(a: _PoseSample, b: _PoseSample, time_s: float) -> np.ndarray:
    """The pose at `time_s` between two samples: constant linear and angular velocity between them."""
    s = (time_s - a.time_s) / (b.time_s - a.time_s)
    R0, R1 = a.T[:3, :3], b.T[:3, :3]
    T = np.eye(4)
    T[:3, :3] = R0 @ pin.exp3(s * pin.log3(R0.T @ R1))
    T[:3, 3] = (1.0 - s) * a.T[:3, 3] + s * b.T[:3, 3]
    return T


class ValvePerception:
    """The valve as the robot sees it: `estimate(now_s)` in the odometry frame, or None."""

    name = "perception"

    def __init__(
        self,
        namespace: Any,
        target: ValveTarget,
        camera_pose: Callable[[], np.ndarray | None],
        period_s: float = 0.2,
        body: Callable[[], BodyCapsules | None] | None = None,
    ):
        if not isinstance(target, ValveTarget):
            raise ValueError(f"perception: target must be a ValveTarget, got {target!r}")
        if not callable(camera_pose):
            raise ValueError(f"perception: camera_pose must be a callable returning T_odom_camera, got {camera_pose!r}")
        if not (isinstance(period_s, (int, float)) and math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"perception: period_s must be a positive number of seconds, got {period_s!r}")
        self.namespace = namespace
        self.target = target
        self.period_s = float(period_s)
        self.gate = EstimateGate()
        self.enabled = True
        if body is not None and not callable(body):
            raise ValueError(f"perception: body must be a callable returning the robot's BodyCapsules, got {body!r}")
        self._camera_pose = camera_pose
        self._body = body
        self.obstacles = ObstacleMap()
        self._detector = ValveDetector(target, DetectorConfig())
        self.tracker = ValveTracker(TrackerConfig())
        self._frames = None
        self._requests = None
        self._request_seq = 0
        self.reset()

    def reset(self) -> None:
        """Forget the valve and every count, as if just built (the channels stay open)."""
        self.tracker.reset()
        self.obstacles.reset()
        self._poses: deque[_PoseSample] = deque(maxlen=POSE_HISTORY)
        self.last_detection: Detection | None = None
        self.last_frame: CameraFrame | None = None
        self.last_pose: np.ndarray | None = None  # T_odom_camera of last_frame
        self.last_update_s = -math.inf
        self.frames_processed = 0
        self.frames_skipped = 0
        self.detections = 0
        self.skip_reason = ""
        if self._frames is not None:
            self._frames.flush()  # a frame asked for before the reset is not one of this run's

    # ------------------------------------------------------------------ the runner component

    def step(self, now_s: float) -> None:
        if not self.enabled:
            return
        if not self._open_channels():
            return
        self._poses.append(
            _PoseSample(now_s, _valid_pose(self._camera_pose()), None if self._body is None else self._body())
        )
        got = self._frames.get(last=True)
        if got.status in (AchStatus.OK, AchStatus.MISSED_FRAME) and got.data is not None:
            self._process(got.data)
        self._request_seq += 1
        status = self._requests.put(request_bytes(self._request_seq, now_s))
        if status is not AchStatus.OK:
            raise RuntimeError(f"{CAMERA_REQUESTS}: put failed with {status.name}")

    def estimate(self, now_s: float) -> ValveEstimate | None:
        """The tracked valve (odometry frame) if it passes `self.gate` at `now_s`, else None."""
        est = self.tracker.estimate(now_s)
        g = self.gate
        if est is None or est.detections < g.min_detections or est.age_s > g.max_age_s:
            return None
        if est.centre_sigma_m > g.max_centre_sigma_m:
            return None
        return est

    # ------------------------------------------------------------------ internals

    def _open_channels(self) -> bool:
        """Open the camera's channels once they exist (in real time the camera may start later)."""
        if self._frames is not None:
            return True
        try:
            frames, requests = self.namespace.open(CAMERA_FRAMES), self.namespace.open(CAMERA_REQUESTS)
        except ChannelError as err:
            self.skip_reason = f"camera channels not there yet: {err}"
            return False
        self._frames, self._requests = frames, requests
        self._frames.flush()
        return True

    def _pose_at(self, time_s: float) -> tuple[np.ndarray | None, BodyCapsules | None]:
        """T_odom_camera and the robot's body at a frame's time, from the samples around it; None
        for what cannot be known."""
        samples = list(self._poses)
        for s in samples:
            if abs(s.time_s - time_s) <= POSE_MATCH_S:
                return s.T, s.body
        for a, b in zip(samples, samples[1:]):
            if a.time_s < time_s < b.time_s:
                T = None if a.T is None or b.T is None else _interpolate(a, b, time_s)
                body = (
                    None
                    if a.body is None or b.body is None
                    else a.body.interpolated(b.body, (time_s - a.time_s) / (b.time_s - a.time_s))
                )
                return T, body
        return None, None

    def _process(self, data: bytes) -> None:
        try:
            frame = CameraFrame.from_bytes(data)
        except CameraFrameError as err:
            self._skip(f"bad camera frame: {err}")
            return
        T_odom_camera, body = self._pose_at(frame.time_s)
        if T_odom_camera is None:
            self._skip(f"no valid camera pose at the frame's time {frame.time_s:.3f} s")
            return
        self.obstacles.integrate(frame, T_odom_camera, body)
        detection = self._detector.detect(frame, T_odom_camera)
        self.last_frame, self.last_pose, self.last_detection = frame, T_odom_camera, detection
        self.frames_processed += 1
        if isinstance(detection, NotFound):
            self.tracker.update(detection)
            return
        self.detections += 1
        if self.tracker.update(detection).accepted:
            self.last_update_s = frame.time_s

    def _skip(self, reason: str) -> None:
        self.frames_skipped += 1
        self.skip_reason = reason
