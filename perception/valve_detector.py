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
with the fit's reason, never an exception.

Everything is in the camera frame of the frame given (OpenCV: x right, y down, z forward). The
camera's pose comes with the frame as a separate argument, the pose the robot computed for it
(frames carry none); it gives the world's up direction and is kept with the detection so a
tracker can move it to the world. This module reads camera frames only: it must not import the
simulator or read any ground truth.
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass, field
from typing import ClassVar, Literal

import cv2
import numpy as np

from lowlevel.camera_frame import CameraFrame
from perception.geometry import (
    ARC_SECTORS,
    NoFit,
    circle_geometric,
    fit_plane_ransac,
    fit_ring_ransac,
    plane_basis,
    plane_inverse_depth,
    plane_lstsq,
    sector_weights,
    wrap_angle,
)


@dataclass(frozen=True)
class ValveTarget:
    """Which valve to look for (the mission names it) and the valve model's fixed dimensions.

    `kind` None accepts either kind; `spokes` None estimates the spoke count from the image.
    The dimensions are those of the valve drawings (the simulator's valve model): the rim's
    tube radius; for a lever, how far in front of the hinge the handle bar's centre line runs,
    the bar's cross-section (width in the face, depth along the normal), and the grip's end cap
    beyond the handle's nominal length.
    """

    color_rgb: tuple[float, float, float]
    kind: Literal["wheel", "lever"] | None = None
    spokes: int | None = None
    wheel_radius_range_m: tuple[float, float] = (0.10, 0.20)
    lever_length_range_m: tuple[float, float] = (0.15, 0.50)
    rim_tube_radius_m: float = 0.014
    handle_axis_offset_m: float = 0.030
    grip_cap_m: float = 0.02
    handle_width_m: float = 0.030
    handle_depth_m: float = 0.024

    def __post_init__(self) -> None:
        if len(self.color_rgb) != 3 or not all(0.0 <= c <= 1.0 for c in self.color_rgb):
            raise ValueError(f"color_rgb must be three values in 0-1, got {self.color_rgb!r}")
        if self.spokes is not None and not 2 <= self.spokes <= 6:
            raise ValueError(f"spokes must be 2-6 or None, got {self.spokes}")
        s = colorsys.rgb_to_hsv(*self.color_rgb)[1]
        if s < 0.4:
            raise ValueError(f"colour {self.color_rgb} is too grey (saturation {s:.2f}) to segment by hue")


@dataclass(frozen=True)
class DetectorConfig:
    """Thresholds of the detector; the defaults are tuned on renders of the valve worlds."""

    hue_tolerance_deg: float = 12.0
    min_saturation: int = 110  # of 255
    min_value: int = 18  # of 255: darker pixels have no usable hue
    exposure_gain_range: tuple[float, float] = (0.25, 3.0)
    min_candidate_px: int = 120
    max_candidates: int = 6
    max_fit_points: int = 1500
    min_confidence: float = 0.5
    seed: int = 0


@dataclass(frozen=True)
class WheelDetection:
    """A handwheel, in the camera frame of frame `seq`, placed by `T_world_camera`: the camera pose
    perception gave with the frame (its odometry frame as the world).

    `normal` points out of the face towards the camera. `spoke_angle_rad` is the angle of the
    spoke nearest to 'up', counter-clockwise as seen from the front, from the face's up direction
    (world up projected into the face), in [-pi/n, pi/n) for n spokes: the wheel's angle modulo
    its spoke symmetry.
    """

    kind: ClassVar[str] = "wheel"
    seq: int
    time_s: float
    T_world_camera: np.ndarray = field(repr=False)
    centre: np.ndarray
    normal: np.ndarray
    radius_m: float
    spoke_angle_rad: float
    spoke_count: int
    confidence: float
    rim_coverage: float  # fraction of the rim's angle seen
    pixels: int

    def centre_world(self) -> np.ndarray:
        return self.T_world_camera[:3, :3] @ self.centre + self.T_world_camera[:3, 3]

    def normal_world(self) -> np.ndarray:
        return self.T_world_camera[:3, :3] @ self.normal


@dataclass(frozen=True)
class LeverDetection:
    """A lever (ball valve handle), in the camera frame of frame `seq` (placed as a wheel is).

    `pivot` is on the hinge axis; `direction` is the unit vector from the pivot to the handle's
    end; `angle_rad` is the handle's angle below the face's horizontal, positive pushing the
    handle down (0 = handle horizontal to the right as seen from the front, pi/2 = straight down).
    `normal` points out of the face towards the camera.
    """

    kind: ClassVar[str] = "lever"
    seq: int
    time_s: float
    T_world_camera: np.ndarray = field(repr=False)
    pivot: np.ndarray
    direction: np.ndarray
    normal: np.ndarray
    angle_rad: float
    length_m: float
    confidence: float
    pixels: int

    @property
    def centre(self) -> np.ndarray:
        return self.pivot

    def centre_world(self) -> np.ndarray:
        return self.T_world_camera[:3, :3] @ self.pivot + self.T_world_camera[:3, 3]

    def normal_world(self) -> np.ndarray:
        return self.T_world_camera[:3, :3] @ self.normal

    def direction_world(self) -> np.ndarray:
        return self.T_world_camera[:3, :3] @ self.direction


@dataclass(frozen=True)
class NotFound:
    """No valve of the target in this frame; `reason` says what was seen instead."""

    kind: ClassVar[str] = "none"
    seq: int
    time_s: float
    reason: str
    candidates: int = 0
    confidence: float = 0.0


Detection = WheelDetection | LeverDetection | NotFound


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


@dataclass(frozen=True)
class _Rejected:
    kind: str
    score: float
    reason: str


@dataclass(frozen=True)
class _FrameContext:
    frame: CameraFrame
    T_world_camera: np.ndarray  # the camera pose given with the frame
    mask: np.ndarray  # the target-colour mask, as used for the candidates
    up: np.ndarray  # world up in the camera frame
    rng: np.random.Generator


@dataclass
class _Candidate:
    u: np.ndarray
    v: np.ndarray
    points: np.ndarray  # (N, 3) camera frame
    area_px: int
    stride: int  # each point stands for this many mask pixels
    touches_border: bool
    all_u: np.ndarray  # every mask pixel of the candidate (the points are a subsample)
    all_v: np.ndarray


def _depth_noise_at_1m(depth: np.ndarray, uu: np.ndarray, vv: np.ndarray) -> float:
    """Per-pixel depth noise (m, one sigma, scaled to 1 m range as noise ~ range^2) around the
    pixels given, from second differences along rows: on a smooth surface z[i-1] - 2 z[i] +
    z[i+1] is noise of variance 6 sigma^2; the median ignores the depth edges."""
    patch = depth[vv.min() : vv.max() + 1, uu.min() : uu.max() + 1].astype(float)
    d2 = (patch[:, :-2] - 2.0 * patch[:, 1:-1] + patch[:, 2:]) / patch[:, 1:-1] ** 2
    d2 = d2[np.isfinite(d2)]
    if len(d2) < 20:
        return 0.0
    return float(np.median(np.abs(d2)) / 0.6745 / math.sqrt(6.0))


def _distance_to_polyline(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Distance of each of (N, 2) points to the nearest segment of an (M, 2) polyline."""
    a, b = polyline[:-1], polyline[1:]
    ab = b - a
    t = np.clip(((points[:, None, :] - a[None]) * ab[None]).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)
    nearest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - nearest, axis=-1).min(1)


def _ramp(x: float, lo: float, hi: float) -> float:
    """0 at or below lo, 1 at or above hi, linear between."""
    return float(np.clip((x - lo) / (hi - lo), 0.0, 1.0))


def _weakest(scores: dict[str, float]) -> tuple[float, str]:
    name = min(scores, key=scores.__getitem__)
    return scores[name], name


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
        ctx = _FrameContext(frame, T.copy(), mask, up, rng)
        k = frame.intrinsics
        best: Detection | None = None
        rejected: list[_Rejected] = []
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
            cand = _Candidate(uu, vv, pts, len(all_u), stride, border, all_u, all_v)
            for result in self._try_candidate(cand, ctx):
                if isinstance(result, _Rejected):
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

    def _try_candidate(self, cand: _Candidate, ctx: _FrameContext) -> list[Detection | _Rejected]:
        kinds = [self.target.kind] if self.target.kind else ["wheel", "lever"]
        xy = np.stack([cand.u, cand.v], axis=1).astype(float)
        evals = np.linalg.eigvalsh(np.cov(xy.T))
        elongation = math.sqrt(evals[1] / max(evals[0], 1e-9))
        out: list[Detection | _Rejected] = []
        # A wheel seen up to 60 deg off its axis is at most 2:1 in the image; a lever is 6:1 or more.
        if "wheel" in kinds and elongation < 4.0:
            hull = cv2.convexHull(xy.astype(np.float32))
            solidity = cand.area_px / max(cv2.contourArea(hull), 1.0)
            # A rim with spokes covers at most ~3/4 of its outline (the smallest wheels); a disk,
            # ball or box face covers all of it: no need to fit those.
            if solidity > 0.88:
                out.append(_Rejected("wheel", 0.0, f"solid blob ({solidity:.2f} of its outline filled)"))
            else:
                out.append(self._fit_wheel(cand, ctx))
        if "lever" in kinds and elongation >= 2.5:
            out.append(self._fit_lever(cand, ctx))
        if not out:
            out.append(_Rejected(kinds[0], 0.0, f"image shape {elongation:.1f}:1 does not fit a {'/'.join(kinds)}"))
        return out

    # ------------------------------------------------------------------ wheel

    def _fit_wheel(self, cand: _Candidate, ctx: _FrameContext) -> WheelDetection | _Rejected:
        t, frame, up, rng = self.target, ctx.frame, ctx.up, ctx.rng
        tube = t.rim_tube_radius_m
        pts = cand.points
        z = float(np.median(pts[:, 2]))
        noise = 0.003 * z * z  # allowance for depth noise, which grows with the square of range
        r_lo, r_hi = t.wheel_radius_range_m
        circle_thr = tube + 0.004 + 0.5 * noise
        plane_thr = tube + 0.004 + 2.0 * noise
        view = pts.mean(0) / np.linalg.norm(pts.mean(0))
        facing_points_per_m2 = (frame.intrinsics.fx / z) ** 2 / cand.stride
        # A rim seen face on holds about two tube radii x points_per_m2 per metre of its length.
        ring = fit_ring_ransac(
            pts, plane_thr, circle_thr, (r_lo - 0.03, r_hi + 0.03), rng, view, 1.2 * 2.0 * tube * facing_points_per_m2
        )
        if isinstance(ring, NoFit):
            return _Rejected("wheel", 0.0, f"no ring: {ring.reason}")
        rim = ring.inliers
        n = ring.normal if ring.normal @ view < 0 else -ring.normal
        radius = ring.radius
        centre3 = ring.centre
        # Three rounds: the plane refitted to the rim alone (spokes and hub sit at other depths
        # than the rim's front), then the circle in that plane, then the rim points again.
        # Rim points are weighted so that no sector counts for more than a rim puts there: where
        # something else of the colour crosses the rim, its many points do not pull the fit.
        for _ in range(3):
            if rim.sum() < 20:
                return _Rejected("wheel", 0.0, "too few rim points")
            per_sector = 1.2 * 2.0 * tube * facing_points_per_m2 * abs(n @ view) * 2.0 * math.pi * radius / ARC_SECTORS
            e_r, e_u = plane_basis(n, up)
            rel = pts[rim] - centre3
            weights = sector_weights(np.arctan2(rel @ e_u, rel @ e_r), per_sector)
            plane = plane_lstsq(pts[rim], weights)
            if isinstance(plane, NoFit):
                return _Rejected("wheel", 0.0, f"no plane through the rim: {plane.reason}")
            n_new, point = plane
            n = n_new if n_new @ view < 0 else -n_new
            e_r, e_u = plane_basis(n, up)
            xy = np.stack([(pts - point) @ e_r, (pts - point) @ e_u], axis=1)
            c2 = np.array([(centre3 - point) @ e_r, (centre3 - point) @ e_u])
            circle = circle_geometric(xy[rim], c2, radius, weights, iterations=3)
            if isinstance(circle, NoFit):
                return _Rejected("wheel", 0.0, f"no circle through the rim: {circle.reason}")
            c2, radius = circle
            centre3 = point + c2[0] * e_r + c2[1] * e_u
            radial = np.linalg.norm(xy - c2, axis=1)
            rim = (np.abs(radial - radius) < circle_thr) & (np.abs((pts - point) @ n) < plane_thr)
        if rim.sum() < 20:
            return _Rejected("wheel", 0.0, "too few rim points")
        rim_rms = float(np.sqrt(np.mean((radial[rim] - radius) ** 2)))
        on_plane = np.abs((pts - point) @ n) < plane_thr
        e_r, e_u = plane_basis(n, up)
        xy = np.stack([(pts - centre3) @ e_r, (pts - centre3) @ e_u], axis=1)
        radial = np.linalg.norm(xy, axis=1)
        ang = np.arctan2(xy[:, 1], xy[:, 0])

        rim_bins = np.bincount(
            ((ang[rim] + np.pi) / (2 * np.pi) * ARC_SECTORS).astype(int) % ARC_SECTORS, minlength=ARC_SECTORS
        )
        # A sector counts as seen when it holds a third of what a rim puts there: a circle that
        # only grazes or crosses straight things of the colour fills a few sectors, not half.
        per_sector = 2.0 * tube * facing_points_per_m2 * abs(n @ view) * 2.0 * math.pi * radius / ARC_SECTORS
        coverage = float((rim_bins >= max(2.0, 0.33 * per_sector)).mean())
        # Across the rim the points spread evenly over the tube's width (sd = tube / sqrt 3), plus
        # the depth noise that an oblique view turns into the wheel's plane; a band of something
        # wider (a pipe) fills the whole inlier threshold instead.
        sigma_z = _depth_noise_at_1m(frame.depth_m, cand.u, cand.v) * z * z
        oblique = math.sqrt(max(1.0 - (n @ view) ** 2, 0.0))
        expected_rms = math.hypot(tube / math.sqrt(3.0), sigma_z * oblique)
        inner = radius - tube - 0.006
        spoke_zone = on_plane & (radial < inner) & (radial > 0.045)
        points_per_m2 = facing_points_per_m2 * abs(n @ view)
        spoke_count, spoke_angle, support, whole_spokes, flanks = self._spokes(xy[spoke_zone], inner, points_per_m2)
        # Depth sees the tube's front half: its visible surface lies on average pi/4 tube radii
        # in front of the tube's axis, along the line of sight. Move the centre back along it.
        # The lines of sight to the rim lean outwards by radius/range, so the visible half is
        # turned inwards as well and the fitted radius is short by pi/4 tube x radius/range.
        distance = float(np.linalg.norm(centre3))
        radius += (math.pi / 4.0) * tube * radius / distance
        scores = {
            "radius": 1.0 if r_lo - 0.012 <= radius <= r_hi + 0.012 else 0.0,
            "rim coverage": _ramp(coverage, 0.25, 0.45),
            "rim thickness": _ramp(1.45 - rim_rms / expected_rms, 0.0, 0.15),
            # A rim seen all round shows its spokes too (all but one, for an edge-on one).
            "spokes": _ramp(support, 0.2, 0.35)
            * float(whole_spokes >= (max(1, spoke_count - 1) if coverage >= 0.8 else 1)),
            "nothing beside the spokes": _ramp(0.45 - flanks, 0.0, 0.15),
        }
        details = (
            f"radius {radius:.3f} m, rim coverage {coverage:.2f}, rim spread {rim_rms / expected_rms:.2f} x a "
            f"tube's, spoke support {support:.2f}, beside the spokes {flanks:.2f}, "
            f"{whole_spokes} whole spoke(s)"
        )
        conf, weakest = _weakest(scores)
        if conf >= self.config.min_confidence:
            # The look between the spokes samples the image again: only for what is a wheel so far.
            fill, blocked = self._inside_census(ctx, centre3, n, e_r, e_u, radius, plane_thr)
            scores["open between spokes"] = _ramp(fill, 0.02, 0.04) * _ramp(0.55 - fill, 0.0, 0.1)
            scores["nothing in the rim's plane"] = _ramp(0.3 - blocked, 0.0, 0.1)
            details += f", fill {fill:.2f}, in the plane {blocked:.2f}"
            conf, weakest = _weakest(scores)
        if conf < self.config.min_confidence:
            return _Rejected("wheel", conf, f"weakest evidence: {weakest} ({details})")
        centre3 = centre3 + (math.pi / 4.0) * tube * centre3 / distance
        return WheelDetection(
            frame.seq,
            frame.time_s,
            ctx.T_world_camera.copy(),
            centre3,
            n,
            float(radius),
            spoke_angle,
            spoke_count,
            conf,
            coverage,
            cand.area_px,
        )

    def _inside_census(
        self,
        ctx: _FrameContext,
        centre: np.ndarray,
        n: np.ndarray,
        e_r: np.ndarray,
        e_u: np.ndarray,
        radius: float,
        plane_thr: float,
    ) -> tuple[float, float]:
        """What the pixels between hub and rim see: (fill, blocked).

        Each sampled pixel's ray is cut with the wheel's plane to know where in the wheel it looks;
        its depth then says what it sees there: target colour on the plane (a spoke: fill),
        something behind the plane or no return (the wall through the wheel), or something else
        on the plane (blocked: a disk, a box face; a wheel has nothing there). Pixels showing
        something in front of the plane are occluded and not counted.
        """
        k = ctx.frame.intrinsics
        inner = radius - self.target.rim_tube_radius_m - 0.008
        corners = centre + inner * np.array([e_r + e_u, e_r - e_u, -e_r + e_u, -e_r - e_u])
        uv = k.project(corners)
        if not np.all(np.isfinite(uv)):
            return 0.0, 1.0
        x0, y0 = np.maximum(np.floor(uv.min(0)).astype(int), 0)
        x1, y1 = np.minimum(np.ceil(uv.max(0)).astype(int) + 1, [k.width, k.height])
        if x1 - x0 < 4 or y1 - y0 < 4:
            return 0.0, 1.0
        step = max(1, max(x1 - x0, y1 - y0) // 36)
        vv, uu = np.mgrid[y0:y1:step, x0:x1:step]
        uu, vv = uu.ravel(), vv.ravel()
        rays = k.backproject(uu, vv, np.ones(len(uu)))
        t_hit = (centre @ n) / (rays @ n)
        hit = rays * t_hit[:, None] - centre
        r = np.linalg.norm(hit - (hit @ n)[:, None] * n, axis=1)
        zone = (r > 0.05) & (r < inner)
        if zone.sum() < 10:
            return 0.0, 1.0
        z = ctx.frame.depth_m[vv[zone], uu[zone]]
        seen_at = np.where(z > 0.0, z, np.inf) / rays[zone, 2]  # distance along the ray, inf for no return
        offset = t_hit[zone] - seen_at  # > 0: the surface seen is in front of the plane
        target = ctx.mask[vv[zone], uu[zone]] > 0
        on_plane = np.abs(offset) < plane_thr
        behind = offset < -0.03
        solid = target & on_plane
        blocked = ~target & on_plane
        counted = solid.sum() + blocked.sum() + behind.sum()
        if counted < 10:
            return 0.0, 1.0
        return float(solid.sum() / counted), float(blocked.sum() / counted)

    def _spokes(self, xy: np.ndarray, inner: float, points_per_m2: float) -> tuple[int, float, float, int, float]:
        """(count, angle, support, whole, flanks) of the spokes, from the plane points between hub and rim.

        The angle is that of the spoke nearest to 'up', from up, wrapped to +-pi/n. Support is the
        share of the points n whole spokes would give that lie on the spoke lines (half or less
        when occluded); whole is the number of spokes seen from hub to rim; flanks is the ratio
        of points just beside the lines to points on them (about 0 for spokes). Other things of
        the target colour across the wheel (a pipe, a ball) add points off the lines, which the
        first two figures do not count and the last one does, near the lines.
        """
        t = self.target
        ang = np.arctan2(xy[:, 1], xy[:, 0])
        r = np.linalg.norm(xy, axis=1)
        if len(ang) < 8:
            return t.spokes or 3, 0.0, 0.0, 0, 1.0
        if t.spokes is not None:
            n = t.spokes
        else:
            orders = {k: float(np.abs(np.exp(1j * k * ang).mean())) for k in range(2, 7)}
            top = max(orders.values())
            # n spokes also look ordered at every multiple of n: the fundamental is the smallest.
            n = min(k for k, order in orders.items() if order >= 0.8 * top)
        half_width = 0.7 * t.rim_tube_radius_m + 0.004
        # n-fold circular mean of the angles about the centre, weighted by radius (an error of
        # the centre or a pixel turns the angle by error / radius); then again on the points on
        # the spoke lines only, so that anything else across the wheel drops out.
        theta = float(np.angle((r * np.exp(1j * n * ang)).sum())) / n
        for _ in range(2):
            k = np.round((ang - theta) * n / (2 * np.pi)).astype(int) % n
            on_line = np.abs(r * np.sin(ang - theta - 2 * np.pi * k / n)) < half_width
            if on_line.sum() < 6:
                break
            theta = float(np.angle((r[on_line] * np.exp(1j * n * ang[on_line])).sum())) / n
        k = np.round((ang - theta) * n / (2 * np.pi)).astype(int) % n
        across = np.abs(r * np.sin(ang - theta - 2 * np.pi * k / n))
        on_line = across < half_width
        # A spoke is a thin tube with nothing beside it; a pipe or a disk reaching into a ring
        # fills the flanks of any line drawn through it too.
        flanks = float(((across >= half_width) & (across < 2.5 * half_width)).sum() / max(on_line.sum(), 1))
        expected = n * max(inner - 0.045, 0.01) * 1.4 * t.rim_tube_radius_m * points_per_m2
        # A spoke runs all the way from the hub to the rim: count the spokes whose line starts at
        # the hub and is populated along at least 70 % of that length (in 1 cm steps).
        steps = max(int((inner - 0.045) / 0.01), 1)
        whole = 0
        for spoke in range(n):
            filled = np.unique(np.clip(((r[on_line & (k == spoke)] - 0.045) / 0.01).astype(int), 0, steps - 1))
            whole += filled.size >= 0.7 * steps and filled.size > 0 and filled[0] == 0
        spoke = float(wrap_angle(theta - math.pi / 2.0, 2.0 * math.pi / n))
        return n, spoke, float(on_line.sum() / max(expected, 1.0)), whole, flanks

    # ------------------------------------------------------------------ lever

    def _fit_lever(self, cand: _Candidate, ctx: _FrameContext) -> LeverDetection | _Rejected:
        t, frame = self.target, ctx.frame
        if cand.touches_border:
            return _Rejected("lever", 0.0, "runs out of the image")
        pts = cand.points
        c = pts.mean(0)
        q = pts - c
        evals, evecs = np.linalg.eigh(q.T @ q / len(q))
        axis = evecs[:, 2]
        view = c / np.linalg.norm(c)
        w = np.cross(axis, view)
        if not np.linalg.norm(w) > 1e-6:
            return _Rejected("lever", 0.0, "seen end-on (its axis along the line of sight)")
        w /= np.linalg.norm(w)
        along, across = q @ axis, q @ w
        flat, round_ = self._ends_along(cand, c, axis, frame)
        t_lo, t_hi = flat
        if t_hi - t_lo < 0.08:
            return _Rejected("lever", 0.0, f"{t_hi - t_lo:.2f} m long")
        # The hub sits at the pivot end, a little behind the handle; the grip end stands clear of
        # the wall. Which end has it decides the direction (a pipe has it at neither end).
        hubs = [
            self._hub_evidence(ctx, c + t_lo * axis, -axis, w, view),
            self._hub_evidence(ctx, c + t_hi * axis, axis, w, view),
        ]
        if abs(hubs[0] - hubs[1]) < 0.3:
            # Something else touches the grip end: the thinner end (the bar, not the grip) decides.
            lo_end = across[along < t_lo + 0.3 * (t_hi - t_lo)].std()
            hi_end = across[along > t_hi - 0.3 * (t_hi - t_lo)].std()
            pivot_low = bool(lo_end <= hi_end)
        else:
            pivot_low = hubs[0] > hubs[1]
        # The pivot end is the bar's flat end; the other is the grip's round tip.
        near, far, hub, d = (t_lo, round_[1], hubs[0], axis) if pivot_low else (t_hi, round_[0], hubs[1], -axis)
        rel = (along - near) * (1.0 if d is axis else -1.0)
        # The last pixel centres at the round tip lie about half a pixel inside it. At the pivot
        # end they reach the bar's end (its end face shows beside the hub): measured on renders
        # at 0.8-2.5 m, a push there would put the pivot half a pixel too far out.
        span = abs(far - near) + 0.5 * float(c[2]) / frame.intrinsics.fx
        length = span - t.grip_cap_m
        bar = (rel > 0.1 * span) & (rel < 0.5 * span)
        if bar.sum() < 6:
            return _Rejected("lever", 0.0, "no handle bar")
        # The bar's width from its pixels (square to the view, so not foreshortened) and their own
        # principal axis: depth noise blurs neither (a 3D axis a degree off would widen the bar).
        uv = np.stack([cand.u[bar], cand.v[bar]], axis=1).astype(float)
        _, _, vt = np.linalg.svd(uv - uv.mean(0), full_matrices=False)
        thin = (
            math.sqrt(12.0)
            * float(((uv - uv.mean(0)) @ vt[1]).std())
            * float(np.median(pts[bar, 2]))
            / frame.intrinsics.fx
        )
        l_lo, l_hi = t.lever_length_range_m
        if not l_lo - 0.02 <= length <= l_hi + 0.02 or hub < 0.08:
            # Cheap evidence first: a pipe or a box fails here, before the mount is fitted.
            return _Rejected("lever", 0.0, f"length {length:.3f} m, hub {hub:.2f}")
        bar_mean = pts[bar].mean(0)
        to_end = (near - (bar_mean - c) @ axis) * (1.0 if d is axis else -1.0)  # from the bar's middle, along d
        normal, mount_score = self._mount_normal(ctx, bar_mean + to_end * d, d, view)
        # The handle turns in the face plane. The mount plane gives the face better than the
        # handle's axis does (the grip's rounder surface stands closer to the camera than the
        # bar's and tilts the axis a degree or two towards it), so the axis goes into the plane,
        # and the bar's end is found along that.
        d = d - (d @ normal) * normal
        if not np.linalg.norm(d) > 1e-6:
            return _Rejected("lever", 0.0, "its axis is square to the mount plane")
        d /= np.linalg.norm(d)
        end_point = bar_mean + to_end * d
        # The bar's visible surface (its front face, and the side face turned to the camera) lies
        # in front of and beside the bar's centre line, in proportion to the faces' image widths.
        side = np.cross(normal, d)
        if side @ view > 0:
            side = -side
        a_front, a_side = t.handle_width_m * abs(side @ w), t.handle_depth_m * abs(normal @ w)
        seen = (0.5 * t.handle_depth_m * a_front * normal + 0.5 * t.handle_width_m * a_side * side) / (a_front + a_side)
        pivot = end_point - seen - t.handle_axis_offset_m * normal
        right, up_face = plane_basis(normal, ctx.up)
        angle = math.atan2(-(d @ up_face), d @ right)
        expected = a_front + a_side
        scores = {
            "handle width": _ramp(0.008 - abs(thin - expected), 0.0, 0.003),
            "hub": _ramp(hub, 0.08, 0.18),
            "elongation": _ramp(math.sqrt(evals[2] / max(evals[1], 1e-12)), 3.0, 5.0),
            "mount": mount_score,
        }
        conf, weakest = _weakest(scores)
        if conf < self.config.min_confidence:
            return _Rejected(
                "lever",
                conf,
                f"weakest evidence: {weakest} (length {length:.3f} m, "
                f"width {thin:.3f} m for {expected:.3f}, hub {hub:.2f})",
            )
        return LeverDetection(
            frame.seq,
            frame.time_s,
            ctx.T_world_camera.copy(),
            pivot,
            d,
            normal,
            float(angle),
            float(length),
            conf,
            cand.area_px,
        )

    @staticmethod
    def _ends_along(
        cand: _Candidate, c: np.ndarray, axis: np.ndarray, frame: CameraFrame
    ) -> tuple[tuple[float, float], tuple[float, float]]:
        """Where the handle's ends are along its 3D axis (c + t axis), robust to depth noise:
        ((low, high) if the ends are flat, (low, high) if they are round).

        Noise-free, an end is the extreme point along the axis. Depth noise moves points along
        the axis too (by the axis's share of the line of sight), and the extreme of many noisy
        points is biased outwards. Along a flat-ended bar the points are uniform; blurred by
        noise of sigma, their quantile p = 0.4 sigma / length falls on the true end (for uniform
        * Gaussian, the CDF at the edge is sigma phi(0) / length). A round tip has only a few
        points at its apex, which a quantile would trim: there the end is the extreme point,
        less the sigma by which the largest of a few noisy points overshoots.
        """
        # All the candidate's pixels, not the fit's subsample: the few at a round tip matter here.
        points = frame.intrinsics.backproject(cand.all_u, cand.all_v, frame.depth_m[cand.all_v, cand.all_u])
        along = (points - c) @ axis
        z = float(c[2])
        view = c / np.linalg.norm(c)
        sigma = _depth_noise_at_1m(frame.depth_m, cand.u, cand.v) * z * z * abs(axis @ view)
        span = max(float(along.max() - along.min()), 1e-3)
        p = min(0.4 * sigma / span, 0.2)
        lo, hi = np.quantile(along, [p, 1.0 - p])
        return (float(lo), float(hi)), (float(along.min()) + sigma, float(along.max()) - sigma)

    @staticmethod
    def _window(
        ctx: _FrameContext, centre: np.ndarray, radius_m: float, max_samples: int = 40
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(u, v, camera points) of valid-depth pixels of a square image window around a 3D point."""
        k = ctx.frame.intrinsics
        u0, v0 = k.project(centre[None])[0]
        if not (np.isfinite(u0) and np.isfinite(v0) and abs(u0) < 1e6 and abs(v0) < 1e6):
            return None  # behind the camera, or nowhere near the image
        half = int(min(radius_m * k.fx / float(centre[2]), max(k.width, k.height))) + 1
        x0, x1 = max(int(u0) - half, 0), min(int(u0) + half + 1, k.width)
        y0, y1 = max(int(v0) - half, 0), min(int(v0) + half + 1, k.height)
        if x1 - x0 < 3 or y1 - y0 < 3:
            return None
        step = max(1, (2 * half) // max_samples)
        vv, uu = np.mgrid[y0:y1:step, x0:x1:step]
        zz = ctx.frame.depth_m[vv, uu]
        ok = zz > 0.0
        uu, vv = uu[ok], vv[ok]
        return uu, vv, k.backproject(uu, vv, zz[ok])

    def _hub_evidence(
        self, ctx: _FrameContext, end: np.ndarray, outward: np.ndarray, across: np.ndarray, view: np.ndarray
    ) -> float:
        """How much of the patch just beyond a handle end is filled by something at the handle's
        depth, as the hub's face is at the pivot end; the grip end has only the mount far behind."""
        win = self._window(ctx, end, 0.04)
        if win is None:
            return 0.0
        uu, vv, p = win
        rel = p - end
        behind = rel @ view
        ahead = rel @ outward
        patch = (ahead > 0.006) & (ahead < 0.022) & (np.abs(rel @ across) < 0.015) & (ctx.mask[vv, uu] == 0)
        if patch.sum() < 4:
            return 0.0
        return float(((behind[patch] > -0.01) & (behind[patch] < 0.045)).mean())

    def _mount_normal(
        self, ctx: _FrameContext, face_point: np.ndarray, d: np.ndarray, view: np.ndarray
    ) -> tuple[np.ndarray, float]:
        """Face normal from the plane the lever is mounted on (the wall, or the stand's plate).

        Fitted twice: the stem, from the hub back to the mount, stands in front of the mount
        and shows from above or aside; the second fit leaves out the pixels near where the first
        puts it (by image distance, which depth noise does not move).
        """
        fallback = -view - (-view @ d) * d
        if not np.linalg.norm(fallback) > 1e-6:
            fallback = -view  # a handle along the line of sight: the face is the one seen
        fallback = fallback / np.linalg.norm(fallback)
        win = self._window(ctx, face_point, 0.11, max_samples=50)
        if win is None:
            return fallback, 0.0
        uu, vv, p = win
        k = ctx.frame.intrinsics
        rel = p - face_point
        behind = rel @ view
        side = rel - behind[:, None] * view
        lateral = np.linalg.norm(side, axis=1)
        below = -(side @ ctx.up) > 0.64 * lateral  # within 50 deg of straight down
        # The mount is a stem's length (12 cm) behind the face; the stand plate is 0.24 m square:
        # stay inside it, clear of its side faces, off the handle and the hub, and off the
        # sector below the pivot where the stand's post (a face 2 cm behind the plate) shows.
        base = (
            (lateral > 0.045) & (lateral < 0.11) & (behind > 0.03) & (behind < 0.4) & ~below & (ctx.mask[vv, uu] == 0)
        )
        if base.sum() < 30:
            return fallback, 0.0
        z = float(np.median(p[base, 2]))
        # As tight as the depth noise allows.
        threshold = 0.002 + 3.0 * _depth_noise_at_1m(ctx.frame.depth_m, uu, vv) * z * z
        keep, plane, n = base, None, fallback
        pixels = np.stack([uu, vv], axis=1).astype(float)
        for _ in range(2):
            # The handle turns in the face: the mount's plane contains its direction.
            plane = fit_plane_ransac(p[keep], threshold, ctx.rng, containing=d)
            if isinstance(plane, NoFit):
                return fallback, 0.0
            inverse = plane_inverse_depth(p[keep][plane.inliers])
            if isinstance(inverse, NoFit):
                return fallback, 0.0
            n, _ = inverse
            n = n if n @ view < 0 else -n
            stem = k.project(np.stack([face_point, face_point - 0.18 * n]))  # a straight segment in the image too
            keep = base & (_distance_to_polyline(pixels, stem) > 0.035 * k.fx / z)
            if keep.sum() < 30:
                return fallback, 0.0
        return n, _ramp(float(plane.inliers.mean()), 0.3, 0.5)
