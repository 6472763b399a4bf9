"""The first pitch over seeds: how close the released ball comes to the request, and the guarantees.

Each throw is the `throw` skill on the whole lock-step stack in the pitch world with another seed
(each seed draws other sensor noise: IMU, FT, encoders), judged by the referee's ground truth: the
ball's release speed, elevation and direction against the request (the baseline, the same in every
throw), the throws with no actuator at its force limit (the thesis lost one throw in ten to
over-torque; the goal is all of them), falls, and the throws whose ball left during the pitch
(not dropped before it). Run: `python -m benchmarks.bench_throw [--throws N] [--method keyframe|srm]
[--workers K]` (or `python -m benchmarks bench_throw`); the throws are independent, so K processes
share them (the figures are the same for any K: each throw is deterministic for its seed).
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import math  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from benchmarks.results import Report, Table  # noqa: E402
from executive.pytest_plugin import SkillSim  # noqa: E402
from sim_worlds.lockstep import ORDER_OBSERVER  # noqa: E402
from sim_worlds.referee import Referee  # noqa: E402
from sim_worlds.world_file import load_world  # noqa: E402
from skills.throw import Throw  # noqa: E402

WORLD = Path(__file__).resolve().parents[1] / "sim_worlds" / "worlds" / "pitch.yaml"
#: The thesis's figures for each method (0.7): release speed (m/s) and elevation (deg).
THESIS = {"keyframe": (4.8, 40.0), "srm": (4.9, 60.0)}
#: A ball that leaves this long before the planned release was dropped, not thrown.
DROPPED_BEFORE_S = 0.1


def one_throw(seed: int, method: str, speed: float, elevation: float) -> dict[str, object]:
    world = load_world(WORLD).model_copy(update={"seed": seed})
    sim = SkillSim(world, settle_s=0.05)
    try:
        referee = Referee(sim.session.physics)
        sim.session.runner.add(referee, 0.005, ORDER_OBSERVER)
        run = sim.run(Throw(sim.ctx, {"method": method, "speed": speed, "elevation": elevation}), timeout_s=15.0)
        sim.advance(0.5)
        rel = referee.ball_release
        planned = run.figures.get("planned_release_s")
        return {
            "seed": seed,
            "outcome": run.status.value,
            "reason": run.reason,
            "fell": run.fell,
            "over_torque": referee.torque_limit_cycles > 0,
            "released": rel is not None,
            "in_pitch": rel is not None and planned is not None and rel.time_s >= float(planned) - DROPPED_BEFORE_S,
            "speed": rel.speed_m_s if rel else math.nan,
            "elevation": rel.elevation_deg if rel else math.nan,
            "direction": rel.direction_deg(world.robot.start.yaw_deg) if rel else math.nan,
            "distance": (rel.distance_m or math.nan) if rel else math.nan,
            "peak": referee.peak_torque()[0],
        }
    finally:
        sim.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--throws", type=int, default=20, help="how many throws (seeds 0..N-1)")
    ap.add_argument("--method", choices=sorted(THESIS), default="keyframe")
    ap.add_argument("--workers", type=int, default=2, help="processes sharing the throws")
    args = ap.parse_args()
    speed, elevation = THESIS[args.method]
    report = Report(
        "bench_throw",
        f"{args.throws} throws by `{args.method}` at the thesis's {speed} m/s and {elevation:g} deg, one seed each "
        "(sensor noise differs), on the lock-step stack; every figure from the simulator's ground truth.",
    )
    seeds = range(args.throws)
    with ProcessPoolExecutor(max_workers=max(1, args.workers)) as pool:
        rows = list(
            pool.map(one_throw, seeds, [args.method] * len(seeds), [speed] * len(seeds), [elevation] * len(seeds))
        )
    for r in rows:
        print(
            f"seed {r['seed']}: {r['outcome']}, {r['speed']:.2f} m/s, {r['elevation']:.1f} deg, "
            f"{r['direction']:.1f} deg, {r['distance']:.2f} m, peak {r['peak']:.2f}",
            flush=True,
        )
    released = [r for r in rows if r["released"]]
    speeds = np.array([r["speed"] for r in released])
    elevations = np.array([r["elevation"] for r in released])
    n = len(rows)

    def stat(x: np.ndarray) -> str:
        return f"{np.mean(x):.2f} ± {np.std(x):.2f}" if len(x) else "-"

    report.add(
        Table(
            "Release against the request",
            (
                "throws",
                "released",
                "released in the pitch",
                "speed m/s (mean ± sd)",
                "speed / requested",
                "elevation deg (mean ± sd)",
                "elevation - requested deg",
                "direction deg (mean ± sd)",
                "distance m (mean)",
            ),
            [
                (
                    n,
                    len(released),
                    sum(bool(r["in_pitch"]) for r in rows),
                    stat(speeds),
                    f"{np.mean(speeds) / speed:.3f}" if len(speeds) else "-",
                    stat(elevations),
                    f"{np.mean(elevations) - elevation:+.1f}" if len(elevations) else "-",
                    stat(np.array([r["direction"] for r in released])),
                    f"{np.nanmean([r['distance'] for r in released]):.2f}" if released else "-",
                )
            ],
            f"The request is the baseline: {speed} m/s at {elevation:g} deg, straight ahead. 'Released in the "
            f"pitch': the ball left no earlier than {DROPPED_BEFORE_S} s before the planned release.",
        )
    )
    report.add(
        Table(
            "Guarantees",
            ("throws", "without over-torque", "share", "falls", "skill succeeded", "peak force share (max)"),
            [
                (
                    n,
                    sum(not r["over_torque"] for r in rows),
                    f"{sum(not r['over_torque'] for r in rows) / n:.0%}",
                    sum(bool(r["fell"]) for r in rows),
                    sum(r["outcome"] == "success" for r in rows),
                    f"{max(float(r['peak']) for r in rows):.2f}",
                )
            ],
            "Over-torque: any actuator at 99.9 % of its force limit in any cycle (the referee's count); the thesis's "
            "automatic throw lost about one in ten so.",
        )
    )
    report.write()


if __name__ == "__main__":
    main()
