"""The handwheel's turn as turn_valve counts it: perception's spoke angle read at rest, unwrapped against
the hand's travel along the rim, and the arm's lag and the wheel's turn per hand travel it calibrates.

The spoke angle is known only modulo the spoke pitch, so a reading at rest is unwrapped against the
hand's travel since the last one (scaled by the turn per hand travel measured in earlier arcs); of
the turns a reading allows, only those the hand can have pushed count. Without a reading the hand's
travel counts. It keeps the count; it moves nothing and reads neither hubo-state nor perception
itself: the skill hands it each estimate and each arc's travel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from perception.tracker import ValveEstimate

#: Fresh detections at rest agree when their spoke angles lie within this of each other: at rest the
#: tracker settles to well under a degree, and one still converging after the arm moved does not.
REST_SPREAD_RAD = math.radians(1.5)
#: The wheel turns only as the hand pushes it: between two readings at rest it turned no further back
#: than the hand's travel (a check pull against the turn) less this, and no further on than the
#: hand's travel plus this (the grasp's check pull and the fingers opening move it a few degrees).
#: Of the turns a reading allows modulo the spoke pitch, only those in that window are the wheel's;
#: a slipping hand's travel would otherwise pick a pitch too many.
REST_MARGIN_RAD = math.radians(12.0)
#: The arm's and the grip's compliance: the hand ends an arc off the posture it was sent to, by the
#: deflection that holds the wheel's resistance (the wheel stops when the push drops below its
#: friction), whatever the arc's length: short of it on most arcs and past it on some. The planned
#: arc is what is left plus that lag, read at rest after each arc, of either sign, within LAG_MAX_RAD: one
#: reading a few degrees off must not make the last arc overshoot. Before the first reading there
#: is no telling which way the arm errs: no lag.
LAG_PRIOR_RAD = 0.0
LAG_MAX_RAD = math.radians(15.0)
#: Arcs shorter than this do not recalibrate the lag and the turn per hand travel: a few degrees of
#: travel are the grip's compliance more than the wheel's turn.
CALIBRATION_ARC_RAD = math.radians(5.0)


def wrap(angle: float, period: float) -> float:
    """`angle` into [-period/2, period/2)."""
    return (angle + period / 2.0) % period - period / 2.0


@dataclass(frozen=True)
class RestCount:
    """What one reading at rest (or its absence) made of the turn since the last one."""

    read: bool  # a reading at rest, not the hand's travel, counted
    wheel_rad: float  # the wheel's turn since the last reading at rest
    hand_rad: float  # the hand's travel along the rim meanwhile
    slipped: bool  # the wheel turned less than the slip share of the hand's travel


@dataclass
class TurnCount:
    """The turn in rad from the first reading at rest: the last reading at rest, and since then the
    hand's travel and what it predicts."""

    spokes: int = 1
    last_update_s: float = -math.inf  # perception's last fused estimate taken in
    last_angle: float | None = None  # its spoke angle
    unwrapped: float = 0.0  # the spoke angle unwrapped across every estimate (while moving: lags)
    fresh: list[float] = field(default_factory=list)  # spoke angles fused since the current rest began
    origin: float | None = None  # the first reading at rest
    at_rest: float = 0.0  # the turn at the last reading at rest
    hand_since_rest: float = 0.0  # the hand's travel along the rim since
    arc_since_rest: float = 0.0  # the arcs planned since
    turned: float = 0.0  # best estimate: the last reading at rest plus the predicted turn since
    hand_turned: float = 0.0
    confirmed: bool = False  # `turned` is a reading at rest (not a prediction)
    lag: float = LAG_PRIOR_RAD  # the planned arc the wheel did not turn (the arm's and grip's compliance)
    hand_ratio: float = 0.95  # the wheel's turn per rad of the hand's travel

    @property
    def period(self) -> float:
        return 2.0 * math.pi / max(self.spokes, 1)

    def track(self, est: ValveEstimate | None) -> None:
        """Follow the spoke angle: unwrapped over the spoke symmetry (for the motion's cross-check)
        and kept as fresh readings for the rest phase."""
        if est is None or est.kind != "wheel" or est.last_update_s <= self.last_update_s:
            return
        self.last_update_s = est.last_update_s
        self.spokes = est.spoke_count or 1
        if self.last_angle is not None:
            self.unwrapped += wrap(est.angle_rad - self.last_angle, self.period)
        self.last_angle = est.angle_rad
        self.fresh.append(est.angle_rad)

    def begin_rest(self) -> None:
        """Only what perception fuses from now on counts: the arm has stopped moving."""
        self.fresh = []

    def rest_reading(self, detections: int) -> float | None:
        """The spoke angle at rest, once the last `detections` fresh ones agree, else None."""
        if len(self.fresh) < detections:
            return None
        last = self.fresh[-1]
        if max(abs(wrap(a - last, self.period)) for a in self.fresh[-detections:]) > REST_SPREAD_RAD:
            return None
        return last

    def hand_moved(self, hand_rad: float, arc_rad: float) -> None:
        """The hand travelled `hand_rad` along the rim on an arc (or a pull) of `arc_rad`."""
        self.hand_since_rest += hand_rad
        self.arc_since_rest += arc_rad
        self.hand_turned += hand_rad
        self.turned = self.at_rest + self.hand_ratio * self.hand_since_rest

    def unwrap(self, reading: float, predicted: float) -> float:
        """The turn since the origin that `reading` (modulo the spoke pitch) gives: of the turns the
        wheel can have made since the last reading at rest, the one nearest the prediction."""
        nearest = predicted + wrap(reading - self.origin - predicted, self.period)
        lo = self.at_rest + min(self.hand_since_rest, 0.0) - REST_MARGIN_RAD  # a pull against the turn
        hi = self.at_rest + max(self.hand_since_rest, 0.0) + REST_MARGIN_RAD
        k_lo, k_hi = math.ceil((lo - nearest) / self.period), math.floor((hi - nearest) / self.period)
        possible = [nearest + k * self.period for k in range(k_lo, k_hi + 1)]
        return min(possible, key=lambda c: abs(c - predicted)) if possible else nearest

    def count(self, reading: float | None, held: bool, slip_ratio: float) -> RestCount:
        """Take a reading at rest (unwrapped against the hand's travel) or, without one, the hand's
        travel; after an arc (not `held`, the reading after a grasp's pull) judge slip and
        recalibrate the arc's lag and the hand's ratio."""
        predicted = self.at_rest + self.hand_ratio * self.hand_since_rest
        total = None if reading is None else self.unwrap(reading, predicted)
        wheel = self.hand_ratio * self.hand_since_rest if total is None else total - self.at_rest
        # a pull's few degrees of hand travel the grip's compliance may take up whole: not a slip
        slipped = not held and total is not None and wheel < slip_ratio * self.hand_since_rest
        result = RestCount(total is not None, wheel, self.hand_since_rest, slipped)
        if total is not None:
            if not held and not slipped and self.arc_since_rest > CALIBRATION_ARC_RAD:
                self.lag = min(max(self.arc_since_rest - wheel, -LAG_MAX_RAD), LAG_MAX_RAD)
                self.hand_ratio = min(max(wheel / self.hand_since_rest, 0.5), 1.1)
            self.at_rest, self.turned, self.confirmed = total, total, True
        else:
            self.at_rest = self.turned = self.at_rest + wheel
            self.confirmed = False
        self.hand_since_rest = self.arc_since_rest = 0.0
        return result
