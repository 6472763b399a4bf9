"""Walking in simulation: each of the issue's scenarios walked by the MuJoCo robot through the whole low level.

Scenarios: 2 m forward; 0.5 m sideways (left); 90 deg turn in place (left); a target changed
mid-walk (2 m forward, changed after 4 s to 1 m forward, 0.4 m left, 45 deg); stopping on request
(2 m forward, stop after 4 s). For each: whether the robot fell (a count), the final stance error
against the target (the true stance, midway between the soles' middles, from the physics), the
dead-reckoning error (where the controller believes it stands against where it does), the speed
(distance or turn over the time from the request to STOPPED, the start hold and the final settle
included), the steps, and the least margin of the true centre of pressure, the foot-sensor ZMP and
the planned ZMP inside the support polygon. The controller's cost is given as its share of the
run's wall time (the simulated low level and physics are the rest, measured in the same run).
The harness that stands in for the supervisor is the tests' (tests/test_walking.py).
Run from the repository root: `python -m benchmarks.bench_walking`.
"""

from __future__ import annotations

import math
import sys

from benchmarks.results import Report, Table
from tests.test_walking import WalkResult, ahead, walk

SCENARIOS = {
    "2 m forward": dict(target_of=ahead(2.0), max_s=30.0),
    "0.5 m sideways": dict(target_of=ahead(0.0, 0.5), max_s=45.0),
    "90 deg turn in place": dict(target_of=ahead(0.0, 0.0, 90.0), max_s=25.0),
    "target changed mid-walk": dict(target_of=ahead(2.0), retarget=(4.0, ahead(1.0, 0.4, 45.0)), max_s=40.0),
    "stop on request": dict(target_of=ahead(2.0), stop_after_s=4.0, max_s=20.0),
}


def cells(name: str, r: WalkResult) -> tuple[str, ...]:
    dead_reckoning = math.hypot(r.dead_reckoned.x - r.reached.x, r.dead_reckoned.y - r.reached.y)
    turned = math.degrees(abs(r.reached.yaw - r.start.yaw))
    pace = f"{r.speed_m_s:.3f} m/s" if r.distance_m > 0.05 else f"{r.turn_rate_deg_s:.1f} deg/s"
    return (
        name,
        f"yes: {r.fall}" if r.fell else "no",
        f"{1000 * r.position_error_m:.1f} mm, {r.yaw_error_deg:.2f} deg",
        f"{1000 * dead_reckoning:.1f} mm",
        f"{r.distance_m:.3f} m, {turned:.1f} deg in {r.walk_time_s:.1f} s",
        pace,
        str(r.steps),
        f"{1000 * r.min_cop_margin_m:.1f} / {1000 * r.min_sensed_zmp_margin_m:.1f} / "
        f"{1000 * r.min_planned_zmp_margin_m:.1f}",
        f"{r.controller_wall_s / r.wall_s:.1%}",
    )


def main() -> int:
    report = Report(
        "bench_walking",
        "Walking in simulation (`python -m benchmarks.bench_walking`): the walking "
        "controller alone (a harness writes its leg targets to hubo-ref) walks the MuJoCo robot "
        "through the whole low level.",
    )
    falls = 0
    rows = []
    for name, kwargs in SCENARIOS.items():
        r = walk(**kwargs)
        falls += r.fell
        rows.append(cells(name, r))
        print(" | ".join(rows[-1]), flush=True)
        for e in r.events:
            print(f"      {e}")
    report.add(
        Table(
            f"Walking scenarios ({falls} falls of {len(SCENARIOS)})",
            (
                "scenario",
                "fell",
                "stance error",
                "dead reckoning off",
                "moved",
                "speed",
                "steps",
                "least margin mm: CoP / FT ZMP / planned ZMP",
                "controller share of the run",
            ),
            rows,
            "Stance error: the true stance (midway between the soles, from the physics) against the target; speed "
            "over the time from the request to STOPPED, start hold and settle included; margins inside the support "
            "polygon. The controller's share is against the whole run's wall time (low level and physics the rest).",
        )
    )
    report.write()
    return 1 if falls else 0


if __name__ == "__main__":
    sys.exit(main())
