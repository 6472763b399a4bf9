"""Fuses valve detections over time, in the world frame, into one estimate that knows its age.

Each detection is moved to the world with the pose of the camera frame it came from, so the
estimate survives the robot (and its head) moving. The valve's position is a Kalman filter on a
static point, with a measurement covariance from the RGB-D sensor's error model (lateral error
growing with range, depth error with its square, both widened by a low detection confidence);
the face normal, size and lever direction are information-weighted means; the wheel's spoke angle
or the lever's angle is a Kalman filter that lets the valve turn. A detection whose position does
not fit the estimate (Mahalanobis gate) is rejected as an outlier; if several in a row agree with
each other instead, the estimate was the mistake and restarts from them.

This module only combines detections: it must not read images or the simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from perception.detections import Detection, LeverDetection, NotFound, WheelDetection
from perception.geometry import wrap_angle


@dataclass(frozen=True)
class TrackerConfig:
    """Sensor error model and filter settings (camera-frame sigmas at range z, in metres)."""

    lateral_sigma_m: tuple[float, float] = (0.002, 0.002)  # a + b z
    depth_sigma_m: tuple[float, float] = (0.003, 0.003)  # a + b z^2
    angle_sigma_rad: float = math.radians(1.0)
    position_drift_m_per_sqrt_s: float = 0.002  # the valve is fixed; this absorbs odometry drift
    turn_rate_rad_s: float = 1.0  # how fast the valve may be turned between detections
    gate_chi2: float = 16.3  # 3 degrees of freedom, 99.9 %
    normal_gate_deg: float = 15.0
    restart_after: int = 3  # consecutive outliers that agree with each other
    max_weight: float = 50.0  # detections' worth of memory for normal, size, direction
    confidence_half_life_s: float = 2.0

    def measurement_cov(self, centre_cam: np.ndarray, confidence: float) -> np.ndarray:
        """Camera-frame covariance of a detected centre: lateral across the line of sight, depth along it."""
        z = float(np.linalg.norm(centre_cam))
        lat = self.lateral_sigma_m[0] + self.lateral_sigma_m[1] * z
        dep = self.depth_sigma_m[0] + self.depth_sigma_m[1] * z * z
        ray = centre_cam / z
        scale = 1.0 / max(confidence, 0.25) ** 2
        return scale * (lat * lat * (np.eye(3) - np.outer(ray, ray)) + dep * dep * np.outer(ray, ray))


@dataclass(frozen=True)
class ValveEstimate:
    """The fused valve, world frame. Angles are as in the detections (see `valve_detector`)."""

    kind: str  # "wheel" or "lever"
    centre: np.ndarray  # wheel centre or lever pivot
    covariance: np.ndarray  # (3, 3) of the centre
    normal: np.ndarray
    size_m: float  # wheel radius or lever length
    angle_rad: float  # spoke angle (mod 2 pi / spokes) or handle angle
    angle_sigma_rad: float
    spoke_count: int | None  # wheels
    direction: np.ndarray | None  # levers: unit vector from the pivot along the handle
    detections: int  # detections fused since the track (re)started
    last_update_s: float
    age_s: float  # since the last fused detection
    confidence: float  # 0-1: grows with detections fused, halves every half-life without one

    @property
    def centre_sigma_m(self) -> float:
        return float(math.sqrt(np.trace(self.covariance)))


@dataclass(frozen=True)
class TrackUpdate:
    """What the tracker did with one detection."""

    accepted: bool
    reason: str
    mahalanobis2: float = float("nan")


@dataclass
class _Track:
    kind: str
    centre: np.ndarray
    cov: np.ndarray
    normal_sum: np.ndarray
    size_sum: float
    weight: float
    angle: float
    angle_var: float
    period: float
    spoke_count: int | None
    direction_sum: np.ndarray | None
    detections: int
    last_s: float


@dataclass
class _World:
    """A detection moved to the world frame."""

    kind: str
    time_s: float
    centre: np.ndarray
    cov: np.ndarray
    normal: np.ndarray
    size: float
    angle: float
    period: float
    spoke_count: int | None
    direction: np.ndarray | None
    confidence: float


def _unusable(det: WheelDetection | LeverDetection) -> str | None:
    """Why a detection cannot be fused (a non-finite value, a centre at the camera), or None."""
    values = [
        det.centre,
        det.normal,
        det.T_world_camera,
        det.confidence,
        det.radius_m if isinstance(det, WheelDetection) else det.length_m,
        det.spoke_angle_rad if isinstance(det, WheelDetection) else det.angle_rad,
    ]
    if isinstance(det, LeverDetection):
        values.append(det.direction)
    if not all(np.all(np.isfinite(v)) for v in values):
        return "a value of the detection is NaN or inf"
    if not np.linalg.norm(det.centre) > 1e-6 or not np.linalg.norm(det.normal) > 1e-6:
        return "its centre is at the camera, or its normal is zero"
    return None


class ValveTracker:
    """`update(detection)` after every detection; `estimate(now_s)` whenever the estimate is needed."""

    def __init__(self, config: TrackerConfig | None = None):
        self.config = config or TrackerConfig()
        self._track: _Track | None = None
        self._outliers: list[_World] = []
        self.misses = 0  # consecutive frames without a detection

    def reset(self) -> None:
        self._track = None
        self._outliers = []
        self.misses = 0

    def update(self, detection: Detection) -> TrackUpdate:
        if isinstance(detection, NotFound):
            self.misses += 1
            return TrackUpdate(False, f"not found: {detection.reason}")
        self.misses = 0
        problem = _unusable(detection)
        if problem is not None:
            return TrackUpdate(False, f"rejected: {problem}")
        m = self._to_world(detection)
        t = self._track
        if t is None:
            self._start(m)
            return TrackUpdate(True, "new track")
        if m.time_s < t.last_s:
            return TrackUpdate(False, f"older ({m.time_s:.3f} s) than the estimate ({t.last_s:.3f} s)")
        dt = m.time_s - t.last_s
        cov = t.cov + (self.config.position_drift_m_per_sqrt_s**2) * dt * np.eye(3)
        innovation = m.centre - t.centre
        S = cov + m.cov
        d2 = float(innovation @ np.linalg.solve(S, innovation))
        normal = t.normal_sum / np.linalg.norm(t.normal_sum)
        tilt = math.degrees(math.acos(float(np.clip(normal @ m.normal, -1.0, 1.0))))
        problem = None
        if m.kind != t.kind:
            problem = f"a {m.kind}, the track is a {t.kind}"
        elif d2 > self.config.gate_chi2:
            problem = f"{np.linalg.norm(innovation) * 1e3:.0f} mm from the estimate (Mahalanobis^2 {d2:.1f})"
        elif tilt > self.config.normal_gate_deg:
            problem = f"face turned {tilt:.0f} deg from the estimate"
        if problem is not None:
            return self._outlier(m, problem, d2)
        self._outliers = []
        self._fuse(t, m)
        return TrackUpdate(True, "fused", d2)

    def estimate(self, now_s: float) -> ValveEstimate | None:
        t = self._track
        if t is None:
            return None
        age = max(now_s - t.last_s, 0.0)
        angle_var = t.angle_var + (self.config.turn_rate_rad_s**2) * age * age
        evidence = 1.0 - 1.0 / (1.0 + t.detections)
        confidence = evidence * 0.5 ** (age / self.config.confidence_half_life_s)
        direction = None if t.direction_sum is None else t.direction_sum / np.linalg.norm(t.direction_sum)
        return ValveEstimate(
            t.kind,
            t.centre.copy(),
            t.cov.copy(),
            t.normal_sum / np.linalg.norm(t.normal_sum),
            t.size_sum / t.weight,
            float(wrap_angle(t.angle, t.period)),
            math.sqrt(angle_var),
            t.spoke_count,
            direction,
            t.detections,
            t.last_s,
            age,
            confidence,
        )

    # ------------------------------------------------------------------ internals

    def _to_world(self, det: WheelDetection | LeverDetection) -> _World:
        R = det.T_world_camera[:3, :3]
        cov = R @ self.config.measurement_cov(det.centre, det.confidence) @ R.T
        if isinstance(det, WheelDetection):
            return _World(
                "wheel",
                det.time_s,
                det.centre_world(),
                cov,
                det.normal_world(),
                det.radius_m,
                det.spoke_angle_rad,
                2.0 * math.pi / det.spoke_count,
                det.spoke_count,
                None,
                det.confidence,
            )
        return _World(
            "lever",
            det.time_s,
            det.centre_world(),
            cov,
            det.normal_world(),
            det.length_m,
            det.angle_rad,
            2.0 * math.pi,
            None,
            det.direction_world(),
            det.confidence,
        )

    def _start(self, m: _World) -> _Track:
        self._track = _Track(
            m.kind,
            m.centre.copy(),
            m.cov.copy(),
            m.normal * m.confidence,
            m.size * m.confidence,
            m.confidence,
            m.angle,
            (self.config.angle_sigma_rad / max(m.confidence, 0.25)) ** 2,
            m.period,
            m.spoke_count,
            None if m.direction is None else m.direction * m.confidence,
            1,
            m.time_s,
        )
        self._outliers = []
        return self._track

    def _fuse(self, t: _Track, m: _World) -> None:
        """Kalman update of the centre (the valve is static, up to the drift allowance), then the rest."""
        dt = max(m.time_s - t.last_s, 0.0)
        cov = t.cov + (self.config.position_drift_m_per_sqrt_s**2) * dt * np.eye(3)
        K = cov @ np.linalg.inv(cov + m.cov)
        t.centre = t.centre + K @ (m.centre - t.centre)
        t.cov = (np.eye(3) - K) @ cov
        t.cov = 0.5 * (t.cov + t.cov.T)
        self._fuse_shape(t, m, dt)

    def _fuse_shape(self, t: _Track, m: _World, dt: float) -> None:
        # Bounded memory: past detections count for at most max_weight, so a slow change (the
        # lever's direction as it turns) still comes through.
        keep = min(1.0, self.config.max_weight / (t.weight + m.confidence))
        t.normal_sum = keep * t.normal_sum + m.confidence * m.normal
        t.size_sum = keep * t.size_sum + m.confidence * m.size
        if t.direction_sum is not None and m.direction is not None:
            t.direction_sum = keep * t.direction_sum + m.confidence * m.direction
        t.weight = keep * t.weight + m.confidence
        # The angle may change (the valve is being turned): a Kalman filter with the turn rate
        # as process noise, the innovation wrapped to the spoke symmetry.
        var = t.angle_var + (self.config.turn_rate_rad_s * dt) ** 2
        r = (self.config.angle_sigma_rad / max(m.confidence, 0.25)) ** 2
        gain = var / (var + r)
        t.angle = t.angle + gain * float(wrap_angle(m.angle - t.angle, t.period))
        t.angle_var = (1.0 - gain) * var
        t.detections += 1
        t.last_s = m.time_s

    def _outlier(self, m: _World, problem: str, d2: float) -> TrackUpdate:
        """Reject `m`; restart from the rejected ones if the last few all agree with each other."""
        self._outliers.append(m)
        recent = self._outliers[-self.config.restart_after :]
        if len(recent) == self.config.restart_after and all(self._agree(recent[0], o) for o in recent[1:]):
            track = self._start(recent[0])
            for o in recent[1:]:
                self._fuse(track, o)
            return TrackUpdate(True, f"restarted: {len(recent)} detections in a row agree elsewhere ({problem})", d2)
        return TrackUpdate(False, f"outlier: {problem}", d2)

    def _agree(self, a: _World, b: _World) -> bool:
        diff = a.centre - b.centre
        return a.kind == b.kind and float(diff @ np.linalg.solve(a.cov + b.cov, diff)) <= self.config.gate_chi2
