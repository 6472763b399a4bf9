"""The valve detector's thresholds: colour segmentation, candidates, the shape tests that decide which
fit a candidate gets, and the confidence a detection needs. Data only; the defaults are tuned on
renders of the valve worlds.
"""

from __future__ import annotations

from dataclasses import dataclass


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
    # A wheel seen up to 60 deg off its axis is at most 2:1 in the image; a lever is 6:1 or more.
    wheel_max_elongation: float = 4.0  # image shape (principal axes' ratio) a wheel fit is tried below
    lever_min_elongation: float = 2.5  # and a lever fit at or above
    # A rim with spokes covers at most ~3/4 of its outline (the smallest wheels); a disk, ball or
    # box face covers all of it: no need to fit those.
    max_wheel_solidity: float = 0.88
    min_rim_points: int = 20  # rim inliers a wheel's plane and circle are fitted to
    min_lever_length_m: float = 0.08  # a handle shorter along its axis is no lever
