"""turn_valve's count of the turn at rest: the arm's lag it calibrates on each arc plans the next."""

from __future__ import annotations

import math

import pytest

from skills.turn_count import LAG_MAX_RAD, TurnCount


def counted_arc(planned_deg: float, wheel_deg: float) -> TurnCount:
    """An arc planned `planned_deg` from the first reading at rest (spoke angle 0) that turned the
    wheel `wheel_deg`, the hand travelling as far, read at rest."""
    count = TurnCount(spokes=3)
    count.origin = 0.0
    count.hand_moved(math.radians(wheel_deg), math.radians(planned_deg))
    reading = count.count(math.radians(wheel_deg), held=False, slip_ratio=0.5)
    assert reading.read and not reading.slipped
    return count


def test_before_any_arc_no_lag_is_assumed():
    assert TurnCount().lag == 0.0


@pytest.mark.parametrize("planned, wheel", [(60.0, 57.0), (60.0, 63.0)])
def test_the_lag_is_what_the_wheel_fell_short_of_the_plan_either_way(planned, wheel):
    count = counted_arc(planned, wheel)
    assert math.degrees(count.lag) == pytest.approx(planned - wheel, abs=1e-6)
    assert math.degrees(count.turned) == pytest.approx(wheel, abs=1e-6)


def test_one_reading_far_off_moves_the_lag_by_at_most_its_bound():
    assert counted_arc(60.0, 40.0).lag == pytest.approx(LAG_MAX_RAD)
    assert counted_arc(60.0, 70.0).lag == pytest.approx(-math.radians(10.0))
    assert counted_arc(20.0, 38.0).lag == pytest.approx(-LAG_MAX_RAD)
