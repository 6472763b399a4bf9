"""What push_lever measures of the lever and of itself while it pushes: the wrist's push force, the
pelvis's lowest point, and the lever's angle as perception sees it and as the hand's arc gives it.

It keeps the readings and says which angle counts; it sends nothing and reads neither hubo-state's
channel nor perception itself: the skill hands it each tick's values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from motion.lever_plan import PUSH_AXIS_SIGN
from perception.tracker import ValveEstimate
from skills.push_lever_config import FORCE_FILTER, FRESH_S, FZ_SIGN


@dataclass
class LeverSenses:
    """The push's readings, from the skill's start."""

    fz_tare: float = 0.0  # the wrist's fz with the hand above the handle, untouched
    force: float = 0.0  # the filtered push force, N, positive pressing the handle
    force_sum: float = 0.0  # over the push's ticks: its mean and peak
    force_n: int = 0
    force_max: float = 0.0
    pelvis_z0: float = math.nan  # the pelvis's height as the push was planned
    pelvis_min: float = math.inf
    angle_seen: float = math.nan  # the lever's angle, perception's
    angle_arc: float = math.nan  # the lever's angle, the hand's
    seen_fresh: bool = False  # perception's estimate is a look at the lever now
    seen_s: float = -math.inf  # when perception's angle was last taken in
    seen_at_s: float = -math.inf  # when the frame behind it was taken

    def feel(self, fz: float, hand_tilt_rad: float) -> None:
        """One wrist FT reading of fz into the filtered push force."""
        push = -PUSH_AXIS_SIGN * (fz - self.fz_tare) / math.cos(hand_tilt_rad) * FZ_SIGN
        self.force += FORCE_FILTER * (push - self.force)

    def look(self, est: ValveEstimate | None, now_s: float) -> None:
        """Perception's estimate now: its angle counts while it is a fresh look at a lever."""
        self.seen_fresh = est is not None and est.kind == "lever" and est.age_s < FRESH_S
        if self.seen_fresh:
            self.angle_seen, self.seen_s = est.angle_rad, now_s
            self.seen_at_s = self.seen_s - est.age_s

    def count_push(self) -> None:
        """One tick of the push: the force into its mean and peak."""
        self.force_sum += self.force
        self.force_n += 1
        self.force_max = max(self.force_max, self.force)

    def angle(self, angle_start: float) -> float:
        """The lever's angle: perception's while it sees the lever, else the hand's arc (the hand
        hides the handle from the head camera for much of the push)."""
        if self.seen_fresh or not math.isfinite(self.angle_arc):
            return self.angle_seen if math.isfinite(self.angle_seen) else angle_start
        return self.angle_arc

    def figures(self, angle_start: float, push_end_s: float, force_reached: float) -> dict[str, float]:
        """The push's figures: the lever's final angle is perception's look after the hand let go
        (nothing hides the handle then), else the last measure during the push."""
        final = self.angle_seen if self.seen_s >= push_end_s else self.angle(angle_start)
        out = {"lever_angle_deg": math.degrees(final)}
        if math.isfinite(self.angle_seen):
            out["lever_angle_seen_deg"] = math.degrees(self.angle_seen)
        if math.isfinite(self.angle_arc):
            out["lever_angle_arc_deg"] = math.degrees(self.angle_arc)
        if self.force_n:
            out["push_force_mean_n"] = self.force_sum / self.force_n
            out["push_force_max_n"] = self.force_max
        out["force_reached_n"] = force_reached
        if math.isfinite(self.pelvis_z0) and math.isfinite(self.pelvis_min):
            out["pelvis_drop_mm"] = 1000.0 * (self.pelvis_z0 - self.pelvis_min)
        return out
