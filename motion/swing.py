"""Swing-foot trajectories: the path of the moving foot from lift-off to touch-down.

The foot rises and descends on a curve with zero velocity and acceleration at both ends, so a
stiff position-controlled leg neither kicks the floor at lift-off nor slams it at touch-down; it
moves across the floor (x, y, yaw) on a minimum-jerk profile that starts only once the sole has
lifted a little and ends before it comes down, so the sole never scuffs. The foot stays level
(the floor is flat). It only evaluates poses: it decides no timing and commands nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from motion.footsteps import Footstep, wrap_angle


def min_jerk(s: float) -> float:
    """0 -> 1 on s in [0, 1] with zero velocity and acceleration at both ends."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


def min_jerk_acc(s: np.ndarray) -> np.ndarray:
    """d2 min_jerk / ds2 (zero outside [0, 1])."""
    s = np.asarray(s, dtype=float)
    inside = (s > 0.0) & (s < 1.0)
    return np.where(inside, 60.0 * s - 180.0 * s**2 + 120.0 * s**3, 0.0)


def lift(s: float) -> float:
    """0 -> 1 -> 0 on s in [0, 1], peak at 0.5, zero velocity and acceleration at both ends."""
    s = min(max(s, 0.0), 1.0)
    return 64.0 * (s * (1.0 - s)) ** 3


def lift_acc(s: np.ndarray) -> np.ndarray:
    """d2 lift / ds2 (zero outside [0, 1])."""
    s = np.asarray(s, dtype=float)
    inside = (s > 0.0) & (s < 1.0)
    u = s * (1.0 - s)
    return np.where(inside, 64.0 * (6.0 * u * (1.0 - 2.0 * s) ** 2 - 6.0 * u**2), 0.0)


@dataclass(frozen=True)
class SwingProfile:
    """Shape of a swing.

    height_m: apex clearance of the sole. 0.04 m clears the floor with margin for the stance leg's
      sag under load (about a centimetre at the ankle) without lifting the heavy leg (10 kg) more
      than it must.
    travel_start / travel_end: the fraction of the swing over which the foot moves across the
      floor; outside it the foot only lifts or lowers. At 0.15 the sole is already ~1 cm up.
    """

    height_m: float = 0.04
    travel_start: float = 0.15
    travel_end: float = 0.85

    def __post_init__(self) -> None:
        if not (math.isfinite(self.height_m) and 0.0 < self.height_m <= 0.15):
            raise ValueError(f"swing height_m must be in (0, 0.15] m, got {self.height_m}")
        if not (0.0 <= self.travel_start < self.travel_end <= 1.0):
            raise ValueError(
                f"swing travel window must satisfy 0 <= start < end <= 1, got [{self.travel_start}, {self.travel_end}]"
            )


def swing_pose(start: Footstep, end: Footstep, s: float, profile: SwingProfile = SwingProfile()) -> pin.SE3:
    """The swing foot's frame (world) at phase s in [0, 1] of its swing from `start` to `end`."""
    if start.side != end.side:
        raise ValueError(f"swing from a {start.side} foot placement to a {end.side} one")
    if not math.isfinite(s):
        raise ValueError(f"swing phase must be finite, got {s}")
    travel = min_jerk((s - profile.travel_start) / (profile.travel_end - profile.travel_start))
    x = start.x + travel * (end.x - start.x)
    y = start.y + travel * (end.y - start.y)
    yaw = start.yaw + travel * wrap_angle(end.yaw - start.yaw)
    z = profile.height_m * lift(s)
    return pin.SE3(pin.utils.rpyToMatrix(0.0, 0.0, yaw), np.array([x, y, z]))


def swing_acceleration(
    start: Footstep, end: Footstep, s: np.ndarray, duration_s: float, profile: SwingProfile = SwingProfile()
) -> np.ndarray:
    """The swing foot's linear acceleration (world, m/s^2), (n, 3), at phases s of a swing lasting `duration_s`."""
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise ValueError(f"swing duration must be positive, got {duration_s}")
    s = np.atleast_1d(np.asarray(s, dtype=float))
    window = profile.travel_end - profile.travel_start
    travel = min_jerk_acc((s - profile.travel_start) / window) / (window * duration_s) ** 2
    acc = np.empty((len(s), 3))
    acc[:, 0] = travel * (end.x - start.x)
    acc[:, 1] = travel * (end.y - start.y)
    acc[:, 2] = profile.height_m * lift_acc(s) / duration_s**2
    return acc


def placed_pose(foot: Footstep) -> pin.SE3:
    """A placed foot's frame on the floor (world)."""
    return pin.SE3(pin.utils.rpyToMatrix(0.0, 0.0, foot.yaw), np.array([foot.x, foot.y, 0.0]))
