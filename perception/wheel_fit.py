"""A candidate fitted as a handwheel: a RANSAC ring in 3D for the rim, refined by plane and circle least
squares; the spokes on lines through its centre; a look through the wheel between them. Every piece
of geometric evidence is scored, the weakest is the confidence. It fits one candidate; it segments
nothing and never raises on a bad frame: a fit that cannot be made is a `Rejected` with the reason.
"""

from __future__ import annotations

import math

import numpy as np

from perception.candidates import Candidate, FrameContext, Rejected, depth_noise_at_1m, ramp, weakest_of
from perception.detections import ValveTarget, WheelDetection
from perception.detector_config import DetectorConfig
from perception.geometry import (
    ARC_SECTORS,
    NoFit,
    circle_geometric,
    fit_ring_ransac,
    plane_basis,
    plane_lstsq,
    sector_weights,
    wrap_angle,
)


def fit_wheel(cand: Candidate, ctx: FrameContext, t: ValveTarget, config: DetectorConfig) -> WheelDetection | Rejected:
    """The candidate as a handwheel: the rim's ring, the spokes, the look between them; or why not."""
    frame, up, rng = ctx.frame, ctx.up, ctx.rng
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
        return Rejected("wheel", 0.0, f"no ring: {ring.reason}")
    rim = ring.inliers
    n = ring.normal if ring.normal @ view < 0 else -ring.normal
    radius = ring.radius
    centre3 = ring.centre
    # Three rounds: the plane refitted to the rim alone (spokes and hub sit at other depths
    # than the rim's front), then the circle in that plane, then the rim points again.
    # Rim points are weighted so that no sector counts for more than a rim puts there: where
    # something else of the colour crosses the rim, its many points do not pull the fit.
    for _ in range(3):
        if rim.sum() < config.min_rim_points:
            return Rejected("wheel", 0.0, "too few rim points")
        per_sector = 1.2 * 2.0 * tube * facing_points_per_m2 * abs(n @ view) * 2.0 * math.pi * radius / ARC_SECTORS
        e_r, e_u = plane_basis(n, up)
        rel = pts[rim] - centre3
        weights = sector_weights(np.arctan2(rel @ e_u, rel @ e_r), per_sector)
        plane = plane_lstsq(pts[rim], weights)
        if isinstance(plane, NoFit):
            return Rejected("wheel", 0.0, f"no plane through the rim: {plane.reason}")
        n_new, point = plane
        n = n_new if n_new @ view < 0 else -n_new
        e_r, e_u = plane_basis(n, up)
        xy = np.stack([(pts - point) @ e_r, (pts - point) @ e_u], axis=1)
        c2 = np.array([(centre3 - point) @ e_r, (centre3 - point) @ e_u])
        circle = circle_geometric(xy[rim], c2, radius, weights, iterations=3)
        if isinstance(circle, NoFit):
            return Rejected("wheel", 0.0, f"no circle through the rim: {circle.reason}")
        c2, radius = circle
        centre3 = point + c2[0] * e_r + c2[1] * e_u
        radial = np.linalg.norm(xy - c2, axis=1)
        rim = (np.abs(radial - radius) < circle_thr) & (np.abs((pts - point) @ n) < plane_thr)
    if rim.sum() < config.min_rim_points:
        return Rejected("wheel", 0.0, "too few rim points")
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
    sigma_z = depth_noise_at_1m(frame.depth_m, cand.u, cand.v) * z * z
    oblique = math.sqrt(max(1.0 - (n @ view) ** 2, 0.0))
    expected_rms = math.hypot(tube / math.sqrt(3.0), sigma_z * oblique)
    inner = radius - tube - 0.006
    spoke_zone = on_plane & (radial < inner) & (radial > 0.045)
    points_per_m2 = facing_points_per_m2 * abs(n @ view)
    spoke_count, spoke_angle, support, whole_spokes, flanks = _spokes(t, xy[spoke_zone], inner, points_per_m2)
    # Depth sees the tube's front half: its visible surface lies on average pi/4 tube radii
    # in front of the tube's axis, along the line of sight. Move the centre back along it.
    # The lines of sight to the rim lean outwards by radius/range, so the visible half is
    # turned inwards as well and the fitted radius is short by pi/4 tube x radius/range.
    distance = float(np.linalg.norm(centre3))
    radius += (math.pi / 4.0) * tube * radius / distance
    scores = {
        "radius": 1.0 if r_lo - 0.012 <= radius <= r_hi + 0.012 else 0.0,
        "rim coverage": ramp(coverage, 0.25, 0.45),
        "rim thickness": ramp(1.45 - rim_rms / expected_rms, 0.0, 0.15),
        # A rim seen all round shows its spokes too (all but one, for an edge-on one).
        "spokes": ramp(support, 0.2, 0.35) * float(whole_spokes >= (max(1, spoke_count - 1) if coverage >= 0.8 else 1)),
        "nothing beside the spokes": ramp(0.45 - flanks, 0.0, 0.15),
    }
    details = (
        f"radius {radius:.3f} m, rim coverage {coverage:.2f}, rim spread {rim_rms / expected_rms:.2f} x a "
        f"tube's, spoke support {support:.2f}, beside the spokes {flanks:.2f}, "
        f"{whole_spokes} whole spoke(s)"
    )
    conf, weakest = weakest_of(scores)
    if conf >= config.min_confidence:
        # The look between the spokes samples the image again: only for what is a wheel so far.
        fill, blocked = _inside_census(ctx, t, centre3, n, e_r, e_u, radius, plane_thr)
        scores["open between spokes"] = ramp(fill, 0.02, 0.04) * ramp(0.55 - fill, 0.0, 0.1)
        scores["nothing in the rim's plane"] = ramp(0.3 - blocked, 0.0, 0.1)
        details += f", fill {fill:.2f}, in the plane {blocked:.2f}"
        conf, weakest = weakest_of(scores)
    if conf < config.min_confidence:
        return Rejected("wheel", conf, f"weakest evidence: {weakest} ({details})")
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
    ctx: FrameContext,
    t: ValveTarget,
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
    inner = radius - t.rim_tube_radius_m - 0.008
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


def _spokes(t: ValveTarget, xy: np.ndarray, inner: float, points_per_m2: float) -> tuple[int, float, float, int, float]:
    """(count, angle, support, whole, flanks) of the spokes, from the plane points between hub and rim.

    The angle is that of the spoke nearest to 'up', from up, wrapped to +-pi/n. Support is the
    share of the points n whole spokes would give that lie on the spoke lines (half or less
    when occluded); whole is the number of spokes seen from hub to rim; flanks is the ratio
    of points just beside the lines to points on them (about 0 for spokes). Other things of
    the target colour across the wheel (a pipe, a ball) add points off the lines, which the
    first two figures do not count and the last one does, near the lines.
    """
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
