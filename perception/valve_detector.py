"""Finds the valve to turn in one RGB-D camera frame and measures its pose, or says why it cannot.

Model fitting, no learned model and no fiducial: pixels of the target valve's colour (a hue band
that allows for over-exposure, see `hue_band_deg`) are grouped into candidates and back-projected
with the depth. Each candidate is tried as a handwheel (a RANSAC ring in 3D for the rim, refined
by plane and circle least squares; the spokes on lines through its centre; a look through the
wheel between them) or as a lever (principal axis, the hub at its pivot end, the bar's width,
the plane of the wall or plate it is mounted on). A candidate is accepted only when every piece
of geometric evidence is plausible; the weakest piece is the detection's confidence, and the
reason of a "not found". Whatever the frame shows (holes, NaN or inf depth, a valve seen edge-on
or end-on, a few pixels), `detect` answers; a fit that cannot be made is a rejected candidate
with the fit's reason, never an exception. The parts: `perception.detections` (the target and the
answers), `perception.detector_config` (the thresholds), `perception.candidates` (a candidate and
the shared scoring), `perception.wheel_fit` and `perception.lever_fit`; this module segments the
frame into candidates and keeps the best fit.

Everything is in the camera frame of the frame given (OpenCV: x right, y down, z forward). The
camera's pose comes with the frame as a separate argument, the pose the robot computed for it
(frames carry none); it gives the world's up direction and is kept with the detection so a
tracker can move it to the world. This module reads camera frames only: it must not import the
simulator or read any ground truth.
"""

from __future__ import annotations

import colorsys
import math

import cv2
import numpy as np

from lowlevel.camera_frame import CameraFrame
from perception.candidates import Candidate, FrameContext, Rejected
from perception.detections import Detection, LeverDetection, NotFound, ValveTarget, WheelDetection
from perception.detector_config import DetectorConfig
from perception.lever_fit import fit_lever
from perception.wheel_fit import fit_wheel

__all__ = [
    "Detection",
    "DetectorConfig",
    "LeverDetection",
    "NotFound",
    "ValveDetector",
    "ValveTarget",
    "WheelDetection",
    "hue_band_deg",
]


def hue_band_deg(rgb: tuple[float, float, float], gains: tuple[float, float]) -> tuple[float, float]:
    """The hues (deg, lo <= hi, lo may be negative) a surface of this colour shows between the gains.

    Brighter light scales the colour until channels clip at white, which moves the hue (orange
    turns yellow): sweeping the gain and clipping predicts that shift.
    """
    c = np.asarray(rgb, dtype=float)
    hues = []
    for g in np.geomspace(gains[0], gains[1], 24):
        r, gg, b = np.clip(g * c, 0.0, 1.0)
        hues.append(colorsys.rgb_to_hsv(r, gg, b)[0] * 360.0)
    h = np.unwrap(np.radians(hues))
    return float(np.degrees(h.min())), float(np.degrees(h.max()))


class ValveDetector:
    """Detects one target valve per frame: `detect(frame)` -> WheelDetection | LeverDetection | NotFound."""

    def __init__(self, target: ValveTarget, config: DetectorConfig | None = None):
        self.target = target
        self.config = config or DetectorConfig()
        lo, hi = hue_band_deg(target.color_rgb, self.config.exposure_gain_range)
        tol = self.config.hue_tolerance_deg
        self._hue_ranges = self._hue_ranges_255(lo - tol, hi + tol)
        self._open = np.ones((3, 3), np.uint8)
        self._group = np.ones((5, 5), np.uint8)

    @staticmethod
    def _hue_ranges_255(lo_deg: float, hi_deg: float) -> list[tuple[int, int]]:
        """The band as inclusive ranges of OpenCV's full-range hue (0-255), split at the wrap."""
        lo, hi = lo_deg * 256.0 / 360.0, hi_deg * 256.0 / 360.0
        ranges = []
        for shift in (-256.0, 0.0, 256.0):
            a, b = max(lo + shift, 0.0), min(hi + shift, 255.0)
            if a <= b:
                ranges.append((int(math.floor(a)), int(math.ceil(b))))
        return ranges

    def colour_mask(self, rgb: np.ndarray) -> np.ndarray:
        """uint8 mask (255 = target colour) of an RGB image."""
        hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV_FULL)
        c = self.config
        mask = None
        for a, b in self._hue_ranges:
            m = cv2.inRange(hsv, (a, c.min_saturation, c.min_value), (b, 255, 255))
            mask = m if mask is None else cv2.bitwise_or(mask, m)
        return mask

    def detect(self, frame: CameraFrame, T_world_camera: np.ndarray) -> Detection:
        """The target valve in `frame`, the camera at `T_world_camera` (4x4, camera to world), or
        NotFound with the reason."""
        T = np.asarray(T_world_camera, dtype=float)
        if (
            T.shape != (4, 4)
            or not np.all(np.isfinite(T))
            or not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6)
        ):
            return NotFound(frame.seq, frame.time_s, "no valid camera pose given with the frame")
        cfg = self.config
        rng = np.random.default_rng(cfg.seed)
        depth = frame.depth_m
        mask = self.colour_mask(frame.rgb)
        # Depth holes (NaN, or 0 from a real sensor) and non-returns read as inf cannot be fitted:
        # drop them from the mask.
        mask[~((depth > 0.0) & np.isfinite(depth))] = 0
        # Opening removes single-pixel colour noise; the thinnest valve part (a spoke at 2.5 m)
        # is still 3 px wide. Grouping dilates, so a rim cut by an occluder stays one candidate.
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._open)
        if cv2.countNonZero(mask) < cfg.min_candidate_px:
            return NotFound(frame.seq, frame.time_s, "no pixels of the target colour")
        # Candidates are grouped on a half-resolution copy (a quarter of the pixels to label);
        # their pixels are then taken at full resolution for the fits.
        small = cv2.resize(mask, (mask.shape[1] // 2, mask.shape[0] // 2), interpolation=cv2.INTER_AREA)
        _, labels, stats, _ = cv2.connectedComponentsWithStats(cv2.dilate(small, self._group), connectivity=8)
        order = [i for i in np.argsort(-stats[1:, cv2.CC_STAT_AREA]) + 1][: cfg.max_candidates]
        up = T[:3, :3].T @ np.array([0.0, 0.0, 1.0])
        ctx = FrameContext(frame, T.copy(), mask, up, rng)
        k = frame.intrinsics
        best: Detection | None = None
        rejected: list[Rejected] = []
        for label in order:
            x0, y0, w, h = (int(v) for v in stats[label, :4])
            group = np.repeat(np.repeat(labels[y0 : y0 + h, x0 : x0 + w] == label, 2, axis=0), 2, axis=1)
            X0, Y0 = 2 * x0, 2 * y0
            sub = group & (mask[Y0 : Y0 + 2 * h, X0 : X0 + 2 * w] > 0)
            vv, uu = np.nonzero(sub)
            if len(uu) < cfg.min_candidate_px:
                continue
            stride = max(1, int(math.ceil(len(uu) / cfg.max_fit_points)))
            all_u, all_v = uu + X0, vv + Y0
            uu, vv = all_u[::stride], all_v[::stride]
            pts = k.backproject(uu, vv, depth[vv, uu])
            border = X0 <= 2 or Y0 <= 2 or X0 + 2 * w >= k.width - 2 or Y0 + 2 * h >= k.height - 2
            cand = Candidate(uu, vv, pts, len(all_u), stride, border, all_u, all_v)
            for result in self._try_candidate(cand, ctx):
                if isinstance(result, Rejected):
                    rejected.append(result)
                elif best is None or result.confidence > best.confidence:
                    best = result
        if best is not None:
            return best
        if not rejected:
            return NotFound(frame.seq, frame.time_s, "target-coloured regions too small to be a valve")
        closest = max(rejected, key=lambda r: r.score)
        return NotFound(
            frame.seq,
            frame.time_s,
            f"{len(rejected)} candidate fit(s) rejected; closest: {closest.kind} ({closest.reason})",
            candidates=len(order),
            confidence=closest.score,
        )

    def _try_candidate(self, cand: Candidate, ctx: FrameContext) -> list[Detection | Rejected]:
        kinds = [self.target.kind] if self.target.kind else ["wheel", "lever"]
        xy = np.stack([cand.u, cand.v], axis=1).astype(float)
        evals = np.linalg.eigvalsh(np.cov(xy.T))
        elongation = math.sqrt(evals[1] / max(evals[0], 1e-9))
        out: list[Detection | Rejected] = []
        # the shape tests and their reasons: DetectorConfig
        if "wheel" in kinds and elongation < self.config.wheel_max_elongation:
            hull = cv2.convexHull(xy.astype(np.float32))
            solidity = cand.area_px / max(cv2.contourArea(hull), 1.0)
            if solidity > self.config.max_wheel_solidity:
                out.append(Rejected("wheel", 0.0, f"solid blob ({solidity:.2f} of its outline filled)"))
            else:
                out.append(fit_wheel(cand, ctx, self.target, self.config))
        if "lever" in kinds and elongation >= self.config.lever_min_elongation:
            out.append(fit_lever(cand, ctx, self.target, self.config))
        if not out:
            out.append(Rejected(kinds[0], 0.0, f"image shape {elongation:.1f}:1 does not fit a {'/'.join(kinds)}"))
        return out
