"""Robust geometric fits on point sets: planes and rings (circles in space) in 3D, circles in 2D.

Vectorised RANSAC (all hypotheses scored in one array operation) and least-squares refinements,
so a fit costs a millisecond or two on a few thousand points. Plain geometry on numpy arrays, in
a frame whose origin is the viewpoint and whose z axis is the viewing direction where that
matters (inverse-depth fits): it must not know about images, valves or the simulator.

No fit raises on what a sensor can give it: too few points, NaN or inf coordinates, repeated or
collinear points, zero weights, coordinates so large their squares overflow; each answers
`NoFit` with the reason instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ARC_SECTORS = 36  # sectors of a ring hypothesis whose inlier counts are capped separately
#: A point set whose second principal spread is below this share of its first is a line (or a
#: point): no plane or circle is determined by it.
_FLAT = 1e-9
#: Beyond this (m) coordinates' squares and products leave float range: no metric fit is sensible.
_MAX_COORD = 1e100


@dataclass(frozen=True)
class NoFit:
    """No fit from the points given, and why."""

    reason: str


def _unusable(points: np.ndarray, needed: int, what: str = "points") -> NoFit | None:
    """Why (N, d) points cannot be fitted at all (too few, non-finite, huge), or None."""
    if len(points) < needed:
        return NoFit(f"{len(points)} {what}, at least {needed} needed")
    if not np.all(np.isfinite(points)):
        return NoFit(f"{int((~np.isfinite(points)).any(axis=1).sum())} of the {what} are NaN or inf")
    if np.abs(points).max() > _MAX_COORD:
        return NoFit(f"{what} beyond {_MAX_COORD:g} m from the origin")
    return None


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis (one 3-vector, or rows of them, broadcast), with the products and
    differences np.cross forms, so to the last bit its result: np.cross's set-up costs some 15x
    this arithmetic on one pair of 3-vectors, and a fit takes several per frame."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def _finite_rows(points: np.ndarray) -> np.ndarray:
    """Indices of the rows of `points` that are finite and within float range for a fit."""
    p = np.asarray(points, dtype=float)
    return np.flatnonzero(np.all(np.isfinite(p), axis=1) & (np.abs(p).max(axis=1, initial=0.0) <= _MAX_COORD))


@dataclass(frozen=True)
class PlaneFit:
    normal: np.ndarray  # (3,) unit
    point: np.ndarray  # (3,) a point on the plane (the inliers' centroid)
    inliers: np.ndarray  # (N,) bool over the input points


def plane_lstsq(points: np.ndarray, weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray] | NoFit:
    """(unit normal, centroid) of the total-least-squares plane through (N >= 3, 3) points, or
    NoFit when no plane is determined (repeated or collinear points, no weight)."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    w = np.ones(len(points)) if weights is None else np.asarray(weights, dtype=float)
    bad = _unusable(points, 3)
    if bad is not None:
        return bad
    if w.shape != (len(points),) or not np.all(np.isfinite(w)) or np.any(w < 0.0):
        return NoFit("weights must be one finite, non-negative value per point")
    if np.count_nonzero(w) < 3:
        return NoFit(f"{np.count_nonzero(w)} points with weight, at least 3 needed")
    centroid = (points * w[:, None]).sum(0) / w.sum()
    q = (points - centroid) * np.sqrt(w)[:, None]
    _, sv, vt = np.linalg.svd(q.T @ q)
    if not sv[1] > _FLAT * sv[0]:
        return NoFit("the points are repeated or on one line: no plane through them")
    return vt[2], centroid


def plane_inverse_depth(points: np.ndarray) -> tuple[np.ndarray, float] | NoFit:
    """(unit normal, offset d: normal . p = d) of the plane through camera-frame points whose
    error is depth noise along the lines of sight, growing as depth squared.

    On a plane n . p = d, inverse depth is linear in the normalised image coordinates:
    1 / z = (n . (x/z, y/z, 1)) / d. Depth noise of sigma ~ z^2 is noise of constant sigma in
    1 / z, so ordinary least squares there is unbiased, where a total-least-squares fit in 3D
    (noise assumed the same in all directions) tilts an oblique plane towards the view. For flat
    surfaces: the visible half of a tube has depth structure of its own, better left to 3D.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    bad = _unusable(points, 3)
    if bad is not None:
        return bad
    if not np.all(points[:, 2] > 0.0):
        return NoFit(f"{int((points[:, 2] <= 0.0).sum())} points at or behind the viewpoint (z <= 0)")
    z = points[:, 2]
    A = np.stack([points[:, 0] / z, points[:, 1] / z, np.ones_like(z)], axis=1)
    if not np.all(np.isfinite(A)):
        return NoFit("points too close to the viewpoint's plane for their lines of sight")
    abc, _, rank, _ = np.linalg.lstsq(A, 1.0 / z, rcond=None)
    norm = float(np.linalg.norm(abc))
    if rank < 3 or not (np.isfinite(norm) and norm > 0.0):
        return NoFit("the points are repeated or on one line of sight's plane: no plane through them")
    return abc / norm, 1.0 / norm


def _scoring_subset(n: int, rng: np.random.Generator, size: int) -> np.ndarray:
    """Indices of the points hypotheses are scored on: a few hundred rank them as well as all."""
    return np.arange(n) if n <= size else rng.choice(n, size=size, replace=False)


def fit_plane_ransac(
    points: np.ndarray,
    threshold_m: float,
    rng: np.random.Generator,
    hypotheses: int = 96,
    scoring_points: int = 500,
    containing: np.ndarray | None = None,
    max_tilt_deg: float = 10.0,
) -> PlaneFit | NoFit:
    """The plane most points lie within `threshold_m` of, refined by least squares; NoFit if
    degenerate. Non-finite points are left out (never inliers).

    `containing`: a direction the plane is known to contain (within `max_tilt_deg`); hypotheses
    that do not are dropped, the refinement is left free.
    """
    all_points = np.asarray(points, dtype=float).reshape(-1, 3)
    keep = _finite_rows(all_points)
    points = all_points[keep]
    n = len(points)
    if n < 3:
        return NoFit(f"{n} usable points, at least 3 needed")
    idx = rng.integers(0, n, size=(hypotheses, 3))
    a, b, c = points[idx[:, 0]], points[idx[:, 1]], points[idx[:, 2]]
    normals = cross(b - a, c - a)
    norms = np.linalg.norm(normals, axis=1)
    ok = norms > 1e-9
    if containing is not None:
        ok &= np.abs(normals @ containing) <= np.sin(np.radians(max_tilt_deg)) * np.maximum(norms, 1e-12)
    if not ok.any():
        return NoFit("no three points span a plane" + ("" if containing is None else " containing the direction given"))
    normals, a = normals[ok] / norms[ok, None], a[ok]
    sub = points[_scoring_subset(n, rng, scoring_points)]
    dist = np.abs(sub @ normals.T - np.einsum("ij,ij->i", a, normals)[None, :])
    best = int(np.argmax((dist < threshold_m).sum(0)))
    inliers = np.abs((points - a[best]) @ normals[best]) < threshold_m
    if inliers.sum() < 3:
        return NoFit(f"the best plane has {int(inliers.sum())} inliers, at least 3 needed")
    # Two refinement rounds: the first least-squares plane can pick up a few more inliers.
    for _ in range(2):
        fit = plane_lstsq(points[inliers])
        if isinstance(fit, NoFit):
            return fit
        normal, centroid = fit
        d = np.abs((points - centroid) @ normal)
        refined = d < threshold_m
        if refined.sum() < 3:
            break
        inliers = refined
    fit = plane_lstsq(points[inliers])
    if isinstance(fit, NoFit):
        return fit
    mask = np.zeros(len(all_points), dtype=bool)
    mask[keep[inliers]] = True
    return PlaneFit(fit[0], fit[1], mask)


def plane_basis(normal: np.ndarray, up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(right, up') unit vectors spanning the plane: up' is `up` projected into it, right = up' x normal.

    With the normal towards the viewer, (right, up') is the viewer's right and up, so angles
    measured from right towards up' are counter-clockwise as the viewer sees them.
    """
    u = up - (up @ normal) * normal
    nu = np.linalg.norm(u)
    if nu < 1e-6:  # the plane faces straight up or down: any in-plane direction will do
        u = cross(normal, [1.0, 0.0, 0.0])
        if np.linalg.norm(u) < 1e-6:
            u = cross(normal, [0.0, 1.0, 0.0])
        nu = np.linalg.norm(u)
    u = u / nu
    return cross(u, normal), u


def circle_geometric(
    xy: np.ndarray, centre: np.ndarray, radius: float, weights: np.ndarray | None = None, iterations: int = 5
) -> tuple[np.ndarray, float] | NoFit:
    """Gauss-Newton on the (weighted) geometric residuals |p - c| - r, from an initial circle;
    NoFit when the points do not determine a circle (fewer than 3 with weight, repeated or
    collinear points) or the iteration leaves the finite numbers."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    c, r = np.asarray(centre, dtype=float).reshape(2).copy(), float(radius)
    w = np.ones(len(xy)) if weights is None else np.asarray(weights, dtype=float)
    bad = _unusable(xy, 3)
    if bad is not None:
        return bad
    if not (np.all(np.isfinite(c)) and np.isfinite(r)):
        return NoFit("the initial circle is not finite")
    if w.shape != (len(xy),) or not np.all(np.isfinite(w)) or np.any(w < 0.0):
        return NoFit("weights must be one finite, non-negative value per point")
    used = xy[w > 0.0]
    if len(used) < 3:
        return NoFit(f"{len(used)} points with weight, at least 3 needed")
    spread = np.linalg.svd(used - used.mean(0), compute_uv=False)
    if not spread[1] > _FLAT * spread[0]:
        return NoFit("the points are repeated or on one line: no circle through them")
    for _ in range(iterations):
        d = xy - c
        dist = np.maximum(np.linalg.norm(d, axis=1), 1e-12)
        J = np.column_stack([-d[:, 0] / dist, -d[:, 1] / dist, -np.ones_like(dist)])
        Jw = J * w[:, None]
        try:
            step = np.linalg.solve(Jw.T @ J + 1e-12 * np.eye(3), -Jw.T @ (dist - r))
        except np.linalg.LinAlgError:
            return NoFit("the circle is not determined from here (a singular step)")
        c += step[:2]
        r += step[2]
        if not (np.all(np.isfinite(c)) and np.isfinite(r)):
            return NoFit("the circle fit diverged")
        if np.abs(step).max() < 1e-7:
            break
    return c, r


def sector_weights(angles: np.ndarray, expected_per_sector: float) -> np.ndarray:
    """Weights that let no sector of a ring count for more than `expected_per_sector` points."""
    sector = ((angles + np.pi) * (ARC_SECTORS / (2 * np.pi))).astype(int) % ARC_SECTORS
    counts = np.bincount(sector, minlength=ARC_SECTORS)
    return np.minimum(1.0, expected_per_sector / np.maximum(counts[sector], 1))


def _spread_triples(
    points: np.ndarray, rng: np.random.Generator, count: int, min_spread: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Up to `count` random point triples whose points are pairwise at least `min_spread` apart
    (close triples give wild circles)."""
    idx = rng.integers(0, len(points), size=(3 * count, 3))
    a, b, c = points[idx[:, 0]], points[idx[:, 1]], points[idx[:, 2]]
    spread = np.minimum(
        np.minimum(np.linalg.norm(a - b, axis=1), np.linalg.norm(b - c, axis=1)), np.linalg.norm(c - a, axis=1)
    )
    keep = np.flatnonzero(spread >= min_spread)[:count]
    return a[keep], b[keep], c[keep]


@dataclass(frozen=True)
class RingFit:
    centre: np.ndarray  # (3,)
    normal: np.ndarray  # (3,) unit, sign arbitrary
    radius: float
    inliers: np.ndarray  # (N,) bool over the input points


def fit_ring_ransac(
    points: np.ndarray,
    plane_threshold: float,
    radial_threshold: float,
    radius_range: tuple[float, float],
    rng: np.random.Generator,
    view: np.ndarray,
    facing_points_per_m: float,
    hypotheses: int = 128,
    scoring_points: int = 250,
    max_rounds: int = 5,
) -> RingFit | NoFit:
    """The 3D circle (a ring: plane and circle at once) that most of (N, 3) points lie on.

    Three points fix a hypothesis; a point is an inlier within `plane_threshold` of its plane
    and `radial_threshold` of its circle. Inliers are counted sector by sector, at most as many
    as a ring of that radius holds there (`facing_points_per_m` per metre when facing the
    viewer, who looks along `view`; cos(tilt) as many when tilted): a large circle grazing a
    dense bar, or a small one crossing a ring's spokes, cannot then beat the ring itself.
    Rounds of `hypotheses` continue (up to `max_rounds`) until, at the best inlier ratio seen,
    an all-inlier triple has been drawn with 99 % probability: when other things of the same
    colour outnumber the ring, it takes more draws to hit it.
    Unrefined: the caller refines with the model it knows (the winner's inliers are returned).
    Non-finite points are left out (never inliers); NoFit says why there is no ring.
    """
    all_points = np.asarray(points, dtype=float).reshape(-1, 3)
    keep = _finite_rows(all_points)
    points = all_points[keep]
    n = len(points)
    if n < 3:
        return NoFit(f"{n} usable points, at least 3 needed")
    sub = points[_scoring_subset(n, rng, scoring_points)]
    best: tuple[float, np.ndarray, np.ndarray, float] | None = None
    best_ratio, drawn = 0.0, 0
    for _ in range(max_rounds):
        found = _ring_round(
            sub,
            points,
            plane_threshold,
            radial_threshold,
            radius_range,
            rng,
            view,
            facing_points_per_m * len(sub) / n,
            hypotheses,
        )
        drawn += hypotheses
        if found is not None and (best is None or found[0] > best[0]):
            best, best_ratio = found[:4], found[4]
        if 1.0 - (1.0 - best_ratio**3) ** drawn >= 0.99:
            break
    if best is None:
        return NoFit(f"no three points span a ring of radius {radius_range[0]:g}-{radius_range[1]:g} m")
    score, centre, normal, radius = best
    if not score > 0.0:
        return NoFit("no ring hypothesis faces the viewer (every one is seen edge-on)")
    q = points - centre
    along = q @ normal
    radial = np.linalg.norm(q - along[:, None] * normal, axis=1)
    inliers = (np.abs(along) < plane_threshold) & (np.abs(radial - radius) < radial_threshold)
    if inliers.sum() < 3:
        return NoFit(f"the best ring has {int(inliers.sum())} inliers, at least 3 needed")
    mask = np.zeros(len(all_points), dtype=bool)
    mask[keep[inliers]] = True
    return RingFit(centre, normal, radius, mask)


def _ring_round(
    sub: np.ndarray,
    points: np.ndarray,
    plane_threshold: float,
    radial_threshold: float,
    radius_range: tuple[float, float],
    rng: np.random.Generator,
    view: np.ndarray,
    sub_points_per_m: float,
    hypotheses: int,
) -> tuple[float, np.ndarray, np.ndarray, float, float] | None:
    """One round of ring hypotheses scored on `sub`: (score, centre, normal, radius, inlier ratio)."""
    a, b, c = _spread_triples(points, rng, hypotheses, 0.5 * radius_range[0])
    if len(a) == 0:
        return None
    u, v = b - a, c - a
    w = cross(u, v)
    w2 = (w * w).sum(1)
    ok = w2 > 1e-12
    a, u, v, w, w2 = a[ok], u[ok], v[ok], w[ok], w2[ok]
    # Circumcentre of the triangle (a, a + u, a + v).
    centres = a + ((u * u).sum(1)[:, None] * cross(v, w) + (v * v).sum(1)[:, None] * cross(w, u)) / (2.0 * w2[:, None])
    radii = np.linalg.norm(a - centres, axis=1)
    plausible = (radii >= radius_range[0]) & (radii <= radius_range[1])
    if not plausible.any():
        return None
    centres, radii, a = centres[plausible], radii[plausible], a[plausible]
    normals = w[plausible] / np.sqrt(w2[plausible])[:, None]
    e1 = (a - centres) / radii[:, None]
    e2 = cross(normals, e1)
    # Coordinates of every point in every hypothesis' frame, as three matrix products.
    along = sub @ normals.T - (centres * normals).sum(1)[None, :]
    x = sub @ e1.T - (centres * e1).sum(1)[None, :]
    y = sub @ e2.T - (centres * e2).sum(1)[None, :]
    near = (np.abs(along) < plane_threshold) & (np.abs(np.sqrt(x * x + y * y) - radii[None, :]) < radial_threshold)
    # the sector of each point near each hypothesis only: the others count for nothing
    _, hyp = np.nonzero(near)
    sector = ((np.arctan2(y[near], x[near]) + np.pi) * (ARC_SECTORS / (2 * np.pi))).astype(int) % ARC_SECTORS
    counts = np.bincount(hyp * ARC_SECTORS + sector, minlength=len(radii) * ARC_SECTORS)
    cap = sub_points_per_m * np.abs(normals @ view) * 2.0 * np.pi * radii / ARC_SECTORS
    score = np.minimum(counts.reshape(len(radii), ARC_SECTORS), cap[:, None]).sum(1)
    best = int(np.argmax(score))
    return float(score[best]), centres[best], normals[best], float(radii[best]), float(near[:, best].mean())


def wrap_angle(angle: np.ndarray | float, period: float = 2.0 * np.pi) -> np.ndarray | float:
    """Wrap into [-period/2, period/2)."""
    return (np.asarray(angle) + period / 2.0) % period - period / 2.0
