"""Perception never raises on what a camera can show it: every fit answers with a fit or with
`NoFit`/`NotFound` and a reason, for any point set (0-3 points, repeated, collinear, NaN or inf,
tiny or huge coordinates, a rim seen edge-on) and for depth images full of holes, NaN and inf.

Property tests (hypothesis) over such inputs for every fit, and for the detector and the
obstacle map on frames of the head camera's shape (640 x 480, 58 deg).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from lowlevel.camera_frame import CameraFrame, Intrinsics
from perception.geometry import (
    NoFit,
    PlaneFit,
    RingFit,
    circle_geometric,
    cross,
    fit_plane_ransac,
    fit_ring_ransac,
    plane_inverse_depth,
    plane_lstsq,
)
from perception.obstacle_map import BodyCapsules, ObstacleMap
from perception.valve_detector import LeverDetection, NotFound, ValveDetector, ValveTarget, WheelDetection

HEAD = Intrinsics.from_fovy(58.0, 640, 480)
VIEW = np.array([0.0, 0.0, 1.0])
FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# Coordinates a sensor or a bad transform can produce: ordinary, tiny, huge, NaN, inf.
coordinate = st.one_of(
    st.floats(-5.0, 5.0),
    st.floats(-1e-300, 1e-300),
    st.floats(-1e200, 1e200),
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0]),
)


@st.composite
def point_sets(draw, dims: int = 3) -> np.ndarray:
    """Random, repeated, collinear or few points, some coordinates NaN/inf/tiny/huge."""
    n = draw(st.integers(0, 30))
    kind = draw(st.sampled_from(["random", "repeated", "collinear", "scaled"]))
    if kind == "random":
        return draw(hnp.arrays(float, (n, dims), elements=coordinate))
    base = draw(hnp.arrays(float, dims, elements=st.floats(-3.0, 3.0)))
    if kind == "repeated":
        return np.tile(base, (n, 1))
    direction = draw(hnp.arrays(float, dims, elements=st.floats(-1.0, 1.0)))
    t = draw(hnp.arrays(float, n, elements=st.floats(-2.0, 2.0)))
    points = base + t[:, None] * direction
    if kind == "scaled":  # a point set far off in scale: the same shape 1e-150 or 1e150 big
        points = draw(hnp.arrays(float, (n, dims), elements=st.floats(-1.0, 1.0))) * draw(
            st.sampled_from([1e-150, 1e150])
        )
    return points


def _degenerate(points: np.ndarray) -> bool:
    """Fewer than 3 finite points, or all of them on one line."""
    p = points[np.all(np.isfinite(points), axis=1)]
    if len(p) < 3 or np.abs(p).max() > 1e100:
        return True
    s = np.linalg.svd(p - p.mean(0), compute_uv=False)
    return not s[1] > 1e-9 * s[0]


@FAST
@given(point_sets(), st.booleans())
def test_plane_lstsq_answers_no_fit_for_degenerate_points(points, weighted):
    weights = np.linspace(0.0, 1.0, len(points)) if weighted else None
    fit = plane_lstsq(points, weights)
    if isinstance(fit, NoFit):
        assert fit.reason
    else:
        normal, centroid = fit
        assert np.isfinite(normal).all() and abs(np.linalg.norm(normal) - 1.0) < 1e-6
        assert not _degenerate(points) and np.all(np.isfinite(points))


@FAST
@given(point_sets())
def test_plane_inverse_depth_answers_no_fit_for_degenerate_points(points):
    fit = plane_inverse_depth(points)
    if isinstance(fit, NoFit):
        assert fit.reason
    else:
        normal, d = fit
        assert np.isfinite(normal).all() and math.isfinite(d) and np.all(points[:, 2] > 0)


@FAST
@given(point_sets(), st.integers(0, 3))
def test_plane_ransac_answers_no_fit_or_a_plane_over_the_points_given(points, seed):
    fit = fit_plane_ransac(points, 0.01, np.random.default_rng(seed))
    if isinstance(fit, NoFit):
        assert fit.reason
    else:
        assert isinstance(fit, PlaneFit) and fit.inliers.shape == (len(points),)
        assert np.all(np.isfinite(points[fit.inliers])) and not _degenerate(points[fit.inliers])
        assert np.isfinite(fit.normal).all() and abs(np.linalg.norm(fit.normal) - 1.0) < 1e-6


@FAST
@given(point_sets(dims=2), st.booleans())
def test_circle_fit_answers_no_fit_for_collinear_repeated_or_too_few_points(xy, weighted):
    weights = np.ones(len(xy)) if weighted else None
    fit = circle_geometric(xy, np.zeros(2), 0.15, weights)
    if _degenerate(xy) or not np.all(np.isfinite(xy)):
        assert isinstance(fit, NoFit) and fit.reason
    elif not isinstance(fit, NoFit):
        centre, radius = fit
        assert np.isfinite(centre).all() and math.isfinite(radius)


def test_circle_fit_through_repeated_points_is_no_fit_not_a_singular_matrix():
    """The issue's `LinAlgError: Singular matrix` from find_valve's wheel fit."""
    fit = circle_geometric(np.tile([0.3, -0.1], (40, 1)), np.array([0.3, -0.1]), 0.15)
    assert isinstance(fit, NoFit) and "repeated or on one line" in fit.reason


@FAST
@given(point_sets(), st.integers(0, 3))
def test_ring_ransac_answers_no_fit_or_a_ring_over_the_points_given(points, seed):
    fit = fit_ring_ransac(points, 0.02, 0.018, (0.07, 0.23), np.random.default_rng(seed), VIEW, 200.0)
    if isinstance(fit, NoFit):
        assert fit.reason
    else:
        assert isinstance(fit, RingFit) and fit.inliers.shape == (len(points),)
        assert np.isfinite(fit.centre).all() and 0.07 <= fit.radius <= 0.23


@FAST
@given(st.floats(0.0, 2.0 * math.pi), st.integers(3, 400), st.integers(0, 3))
def test_a_rim_seen_edge_on_is_no_ring(phase, n, seed):
    theta = phase + np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    rim = np.column_stack([0.17 * np.cos(theta), np.zeros(n), 1.6 + 0.17 * np.sin(theta)])  # its plane holds the view
    fit = fit_ring_ransac(rim, 0.02, 0.018, (0.07, 0.23), np.random.default_rng(seed), VIEW, 200.0)
    assert isinstance(fit, NoFit) and fit.reason


# --- the detector and the obstacle map on whole frames ------------------------------------------

depth_value = st.one_of(st.floats(0.05, 8.0), st.sampled_from([0.0, math.nan, math.inf, -1.0, 1e30]))


@st.composite
def frames(draw) -> CameraFrame:
    """A head-camera frame with something of the target's colour (a ring, a bar, a blob, a line)
    over random depth: a plane, holes, NaN, inf, zeros, negative or absurd values."""
    rgb = np.full((HEAD.height, HEAD.width, 3), 90, np.uint8)
    red = (205, 20, 15)
    cx, cy = draw(st.integers(-50, 690)), draw(st.integers(-50, 530))
    size = draw(st.integers(1, 200))
    shape = draw(st.sampled_from(["ring", "bar", "blob", "line", "none"]))
    if shape == "ring":
        cv2.circle(rgb, (cx, cy), size, red, thickness=max(1, size // 8))
        cv2.line(rgb, (cx - size, cy), (cx + size, cy), red, max(1, size // 10))
    elif shape == "bar":
        cv2.line(rgb, (cx, cy), (cx + 3 * size, cy + draw(st.integers(-size, size))), red, max(1, size // 6))
    elif shape == "blob":
        cv2.circle(rgb, (cx, cy), size, red, thickness=-1)
    elif shape == "line":
        cv2.line(rgb, (0, cy), (HEAD.width - 1, cy), red, 3)
    base = draw(st.sampled_from(["plane", "constant", "noise"]))
    vv, uu = np.mgrid[0 : HEAD.height, 0 : HEAD.width]
    if base == "plane":
        depth = 1.5 + draw(st.floats(-0.004, 0.004)) * (uu - 320) + draw(st.floats(-0.004, 0.004)) * (vv - 240)
    elif base == "constant":
        depth = np.full(uu.shape, draw(depth_value))
    else:
        depth = np.random.default_rng(draw(st.integers(0, 99))).uniform(0.1, 6.0, uu.shape)
    depth = depth.astype(np.float32)
    # Holes and bad values in rows, columns and blocks.
    for _ in range(draw(st.integers(0, 4))):
        y0, x0 = draw(st.integers(0, HEAD.height - 1)), draw(st.integers(0, HEAD.width - 1))
        depth[y0 : y0 + draw(st.integers(1, 240)), x0 : x0 + draw(st.integers(1, 320))] = draw(depth_value)
    return CameraFrame(0.0, 1, rgb, depth, HEAD)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(frames(), st.sampled_from(["wheel", "lever", None]))
def test_the_detector_answers_any_frame_with_a_detection_or_a_reason(frame, kind):
    detector = ValveDetector(ValveTarget((0.80, 0.08, 0.06), kind=kind))
    found = detector.detect(frame, np.eye(4))
    assert isinstance(found, (WheelDetection, LeverDetection, NotFound))
    if isinstance(found, NotFound):
        assert found.reason
    else:
        assert np.isfinite(found.centre).all() and np.isfinite(found.normal).all()


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(frames())
def test_the_obstacle_map_takes_any_frame(frame):
    body = BodyCapsules(np.array([[0.0, 0.0, -0.5]]), np.array([[0.0, 0.0, -0.2]]), np.array([0.1]))
    obstacles = ObstacleMap()
    marked = obstacles.integrate(frame, np.eye(4), body)
    assert marked >= 0 and np.isfinite(obstacles.occupied()).all()


@FAST
@given(
    st.sampled_from(["centre", "normal", "radius_m", "spoke_angle_rad", "confidence"]),
    st.sampled_from([math.nan, math.inf, -math.inf]),
)
def test_the_tracker_rejects_a_non_finite_detection_and_keeps_its_estimate(field, bad):
    from dataclasses import replace

    from perception.tracker import ValveTracker

    good = WheelDetection(
        1, 0.0, np.eye(4), np.array([0.0, 0.0, 1.5]), np.array([0.0, 0.0, -1.0]), 0.17, 0.1, 3, 0.9, 1.0, 2000
    )
    tracker = ValveTracker()
    assert tracker.update(good).accepted
    before = tracker.estimate(0.1)
    value = np.full(3, bad) if field in ("centre", "normal") else bad
    update = tracker.update(replace(good, seq=2, time_s=0.2, **{field: value}))
    assert not update.accepted and "NaN or inf" in update.reason
    after = tracker.estimate(0.1)
    np.testing.assert_array_equal(after.centre, before.centre)
    assert after.detections == before.detections


def test_the_fits_cross_product_is_numpy_s_to_the_last_bit():
    """The fits' own cross product (for speed) gives exactly what np.cross gives: one pair, rows,
    rows against one vector, and integer input."""
    rng = np.random.default_rng(7)
    a, b = rng.normal(size=(500, 3)) * 10.0 ** rng.integers(-6, 6, size=(500, 1)), rng.normal(size=(500, 3))
    assert np.array_equal(cross(a, b), np.cross(a, b))
    assert np.array_equal(cross(a, b[0]), np.cross(a, b[0]))
    assert np.array_equal(cross(a[3], b[4]), np.cross(a[3], b[4]))
    assert np.array_equal(cross(b[1], [1, 0, 0]), np.cross(b[1], [1, 0, 0]))
