"""A candidate fitted as a lever: the handle's principal axis and its ends, the hub at its pivot end, the
bar's width, and the plane of the wall or plate it is mounted on. Every piece of geometric evidence
is scored, the weakest is the confidence. It fits one candidate; it segments nothing and never
raises on a bad frame: a fit that cannot be made is a `Rejected` with the reason.
"""

from __future__ import annotations

import math

import numpy as np

from lowlevel.camera_frame import CameraFrame
from perception.candidates import (
    Candidate,
    FrameContext,
    Rejected,
    depth_noise_at_1m,
    distance_to_polyline,
    ramp,
    weakest_of,
)
from perception.detections import LeverDetection, ValveTarget
from perception.detector_config import DetectorConfig
from perception.geometry import (
    NoFit,
    cross,
    fit_plane_ransac,
    plane_basis,
    plane_inverse_depth,
)


def fit_lever(cand: Candidate, ctx: FrameContext, t: ValveTarget, config: DetectorConfig) -> LeverDetection | Rejected:
    """The candidate as a lever: the handle's axis and ends, the hub at its pivot, the mount's plane; or why not."""
    frame = ctx.frame
    if cand.touches_border:
        return Rejected("lever", 0.0, "runs out of the image")
    pts = cand.points
    c = pts.mean(0)
    q = pts - c
    evals, evecs = np.linalg.eigh(q.T @ q / len(q))
    axis = evecs[:, 2]
    view = c / np.linalg.norm(c)
    w = cross(axis, view)
    if not np.linalg.norm(w) > 1e-6:
        return Rejected("lever", 0.0, "seen end-on (its axis along the line of sight)")
    w /= np.linalg.norm(w)
    along, across = q @ axis, q @ w
    flat, round_ = _ends_along(cand, c, axis, frame)
    t_lo, t_hi = flat
    if t_hi - t_lo < config.min_lever_length_m:
        return Rejected("lever", 0.0, f"{t_hi - t_lo:.2f} m long")
    # The hub sits at the pivot end, a little behind the handle; the grip end stands clear of
    # the wall. Which end has it decides the direction (a pipe has it at neither end).
    hubs = [
        _hub_evidence(ctx, c + t_lo * axis, -axis, w, view),
        _hub_evidence(ctx, c + t_hi * axis, axis, w, view),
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
        return Rejected("lever", 0.0, "no handle bar")
    # The bar's width from its pixels (square to the view, so not foreshortened) and their own
    # principal axis: depth noise blurs neither (a 3D axis a degree off would widen the bar).
    uv = np.stack([cand.u[bar], cand.v[bar]], axis=1).astype(float)
    _, _, vt = np.linalg.svd(uv - uv.mean(0), full_matrices=False)
    thin = (
        math.sqrt(12.0) * float(((uv - uv.mean(0)) @ vt[1]).std()) * float(np.median(pts[bar, 2])) / frame.intrinsics.fx
    )
    l_lo, l_hi = t.lever_length_range_m
    if not l_lo - 0.02 <= length <= l_hi + 0.02 or hub < 0.08:
        # Cheap evidence first: a pipe or a box fails here, before the mount is fitted.
        return Rejected("lever", 0.0, f"length {length:.3f} m, hub {hub:.2f}")
    bar_mean = pts[bar].mean(0)
    to_end = (near - (bar_mean - c) @ axis) * (1.0 if d is axis else -1.0)  # from the bar's middle, along d
    normal, mount_score = _mount_normal(ctx, bar_mean + to_end * d, d, view)
    # The handle turns in the face plane. The mount plane gives the face better than the
    # handle's axis does (the grip's rounder surface stands closer to the camera than the
    # bar's and tilts the axis a degree or two towards it), so the axis goes into the plane,
    # and the bar's end is found along that.
    d = d - (d @ normal) * normal
    if not np.linalg.norm(d) > 1e-6:
        return Rejected("lever", 0.0, "its axis is square to the mount plane")
    d /= np.linalg.norm(d)
    end_point = bar_mean + to_end * d
    # The bar's visible surface (its front face, and the side face turned to the camera) lies
    # in front of and beside the bar's centre line, in proportion to the faces' image widths.
    side = cross(normal, d)
    if side @ view > 0:
        side = -side
    a_front, a_side = t.handle_width_m * abs(side @ w), t.handle_depth_m * abs(normal @ w)
    seen = (0.5 * t.handle_depth_m * a_front * normal + 0.5 * t.handle_width_m * a_side * side) / (a_front + a_side)
    pivot = end_point - seen - t.handle_axis_offset_m * normal
    right, up_face = plane_basis(normal, ctx.up)
    angle = math.atan2(-(d @ up_face), d @ right)
    expected = a_front + a_side
    scores = {
        "handle width": ramp(0.008 - abs(thin - expected), 0.0, 0.003),
        "hub": ramp(hub, 0.08, 0.18),
        "elongation": ramp(math.sqrt(evals[2] / max(evals[1], 1e-12)), 3.0, 5.0),
        "mount": mount_score,
    }
    conf, weakest = weakest_of(scores)
    if conf < config.min_confidence:
        return Rejected(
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


def _ends_along(
    cand: Candidate, c: np.ndarray, axis: np.ndarray, frame: CameraFrame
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
    sigma = depth_noise_at_1m(frame.depth_m, cand.u, cand.v) * z * z * abs(axis @ view)
    span = max(float(along.max() - along.min()), 1e-3)
    p = min(0.4 * sigma / span, 0.2)
    lo, hi = np.quantile(along, [p, 1.0 - p])
    return (float(lo), float(hi)), (float(along.min()) + sigma, float(along.max()) - sigma)


def _window(
    ctx: FrameContext, centre: np.ndarray, radius_m: float, max_samples: int = 40
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int] | None:
    """(u, v, camera points) of valid-depth pixels of a square image window around a 3D point,
    on a grid of at most `max_samples` a side, and the grid's step in pixels."""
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
    return uu, vv, k.backproject(uu, vv, zz[ok]), step


def _hub_evidence(
    ctx: FrameContext, end: np.ndarray, outward: np.ndarray, across: np.ndarray, view: np.ndarray
) -> float:
    """How much of the patch just beyond a handle end is filled by something at the handle's
    depth, as the hub's face is at the pivot end; the grip end has only the mount far behind."""
    win = _window(ctx, end, 0.04)
    if win is None:
        return 0.0
    uu, vv, p, _ = win
    rel = p - end
    behind = rel @ view
    ahead = rel @ outward
    patch = (ahead > 0.006) & (ahead < 0.022) & (np.abs(rel @ across) < 0.015) & (ctx.mask[vv, uu] == 0)
    if patch.sum() < 4:
        return 0.0
    return float(((behind[patch] > -0.01) & (behind[patch] < 0.045)).mean())


#: The mount's window, at most this many pixels a side: a coarse grid first (the image's own
#: pixels beyond about 1 m, every other one nearer), then, too few on the mount, the image's own
#: pixels down to about 0.25 m (the window is 2 x 0.11 m x fx / depth across, fx 433 px).
MOUNT_COARSE_SAMPLES = 50
MOUNT_FINE_SAMPLES = 200
#: Fewest mount pixels a plane is fitted to, at each pass: the plane is held to contain the
#: handle's direction, so it has two unknowns (its turn about the handle and its offset); the
#: coarse grid's 30 samples stand for 120 of the image's pixels at its step of 2.
MOUNT_MIN_PIXELS = {MOUNT_COARSE_SAMPLES: 30, MOUNT_FINE_SAMPLES: 15}


def _mount_normal(
    ctx: FrameContext, face_point: np.ndarray, d: np.ndarray, view: np.ndarray
) -> tuple[np.ndarray, float]:
    """Face normal from the plane the lever is mounted on (the wall, or the stand's plate).

    Fitted twice: the stem, from the hub back to the mount, stands in front of the mount
    and shows from above or aside; the second fit leaves out the pixels near where the first
    puts it (by image distance, which depth noise does not move). The window is read on a
    coarse grid first; where that leaves too few pixels on the mount for a plane, it is read
    again at full resolution: a mount seen edge-on (a stand's plate from well off its face)
    covers a sliver of the window, and the band left out around the stem takes most of it.
    """
    fallback = -view - (-view @ d) * d
    if not np.linalg.norm(fallback) > 1e-6:
        fallback = -view  # a handle along the line of sight: the face is the one seen
    fallback = fallback / np.linalg.norm(fallback)
    for samples in (MOUNT_COARSE_SAMPLES, MOUNT_FINE_SAMPLES):
        found, step = _fit_mount(ctx, face_point, d, view, samples)
        if found is not None:
            return found
        if step == 1:
            break  # the grid was the image's own pixels already
    return fallback, 0.0


def _fit_mount(
    ctx: FrameContext, face_point: np.ndarray, d: np.ndarray, view: np.ndarray, samples: int
) -> tuple[tuple[np.ndarray, float] | None, int]:
    """One pass of `_mount_normal` on a grid of at most `samples` pixels a side, and the grid's
    step; None when the mount shows too few pixels on that grid (or none of it fits a plane)."""
    win = _window(ctx, face_point, 0.11, max_samples=samples)
    if win is None:
        return None, 1  # the window is off the image: a finer grid sees no more of it
    uu, vv, p, step = win
    k = ctx.frame.intrinsics
    rel = p - face_point
    behind = rel @ view
    side = rel - behind[:, None] * view
    lateral = np.linalg.norm(side, axis=1)
    below = -(side @ ctx.up) > 0.64 * lateral  # within 50 deg of straight down
    # The mount is a stem's length (12 cm) behind the face; the stand plate is 0.24 m square:
    # stay inside it, clear of its side faces, off the handle and the hub, and off the
    # sector below the pivot where the stand's post (a face 2 cm behind the plate) shows.
    base = (lateral > 0.045) & (lateral < 0.11) & (behind > 0.03) & (behind < 0.4) & ~below & (ctx.mask[vv, uu] == 0)
    least = MOUNT_MIN_PIXELS[samples]
    if base.sum() < least:
        return None, step
    z = float(np.median(p[base, 2]))
    # As tight as the depth noise allows.
    threshold = 0.002 + 3.0 * depth_noise_at_1m(ctx.frame.depth_m, uu, vv) * z * z
    keep, plane = base, None
    pixels = np.stack([uu, vv], axis=1).astype(float)
    for _ in range(2):
        # The handle turns in the face: the mount's plane contains its direction.
        plane = fit_plane_ransac(p[keep], threshold, ctx.rng, containing=d)
        if isinstance(plane, NoFit):
            return None, step
        inverse = plane_inverse_depth(p[keep][plane.inliers])
        if isinstance(inverse, NoFit):
            return None, step
        n, _ = inverse
        n = n if n @ view < 0 else -n
        stem = k.project(np.stack([face_point, face_point - 0.18 * n]))  # a straight segment in the image too
        keep = base & (distance_to_polyline(pixels, stem) > 0.035 * k.fx / z)
        if keep.sum() < least:
            return None, step
    return (n, ramp(float(plane.inliers.mean()), 0.3, 0.5)), step
