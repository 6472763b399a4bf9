"""The valve task end to end: the shipped missions on 10 fixed random worlds, judged by the simulator.

For seeds 0-9 of `sim_worlds.random_world` (wheels and levers, varied distance, height, yaw,
resistance, colour, lighting and distractors) it runs `missions/valve_wheel.yaml` or
`missions/valve_lever.yaml` (whichever fits the world's valve) in lock-step, and reports per world:
the outcome, the valve angle turned by ground truth against the requested one, falls,
self-collision and torque-limit events (the referee's), supervisor refusals, simulated and wall
time. Then per skill: attempts, successes, and the median simulated time of a successful run.
Counts and ratios only; wall times are for the machine named at the top.
Run from the repository root: `python -m benchmarks.bench_missions [SEED ...]`.
"""
from __future__ import annotations

import os
import platform
import statistics
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from executive.mission_run import RunOptions, run_mission  # noqa: E402
from executive.run_cli import load_checked  # noqa: E402
from sim_worlds.random_world import random_world  # noqa: E402

SEEDS = tuple(range(10))
MISSIONS = {"wheel": Path("missions/valve_wheel.yaml"), "lever": Path("missions/valve_lever.yaml")}


def main(argv: list[str]) -> int:
    seeds = tuple(int(a) for a in argv) or SEEDS
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"python {platform.python_version()}, load {os.getloadavg()[0]:.1f}")
    attempts: dict[str, list[dict]] = {}
    succeeded = 0
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            world = random_world(seed)
            mission, registry = load_checked(MISSIONS[world.valve.type])
            result = run_mission(mission, registry, world, f"random_world({seed})",
                                 RunOptions(Path(tmp) / f"seed{seed}"))
            r = result.to_json()
            valve, ref, sup = r["valve"], r["referee"], r["supervisor"]
            turned, requested = valve["turned_deg"], valve["requested_deg"] or 0.0
            ok = (result.outcome == "success" and not result.fell and abs(abs(turned) - requested) <= 10.0
                  and ref["self_collision_cycles"] == 0 and ref["torque_limit_cycles"] == 0)
            succeeded += ok
            print(f"seed {seed} {world.valve.type:5} d={world.valve.position[0]:.2f} m z={world.valve.position[2]:.2f} m "
                  f"R={world.valve.resistance_n:4.1f} N: {result.outcome:8} turned {turned:7.1f}/{requested:.0f} deg "
                  f"fell {int(result.fell)} self-collision cycles {ref['self_collision_cycles']} torque-limit cycles "
                  f"{ref['torque_limit_cycles']} refusals {sum(sup['refusals'].values())} "
                  f"sim {result.sim_time_s:6.1f} s wall {result.wall_time_s:6.1f} s  {'OK' if ok else 'FAIL'}"
                  + ("" if ok else f"  ({result.reason})"), flush=True)
            for a in r["attempts"]:
                attempts.setdefault(a["kind"], []).append(a)
    print(f"\nworlds done within 10 deg, no fall, no self-collision, no torque-limit event: {succeeded}/{len(seeds)}")
    print("per skill: attempts, successes, median simulated time of a success")
    for kind, runs in sorted(attempts.items()):
        wins = [a["duration_s"] for a in runs if a["outcome"] == "success"]
        median = f"{statistics.median(wins):6.1f} s" if wins else "     -"
        print(f"  {kind:<12} {len(runs):3d} attempts {len(wins):3d} successes  median {median}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
