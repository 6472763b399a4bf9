"""The valve task end to end: the shipped missions on 10 fixed random worlds, judged by the simulator.

For seeds 0-9 of `sim_worlds.random_world` (wheels and levers, varied distance, height, yaw,
resistance, colour, lighting and distractors) it runs `missions/valve_wheel.yaml` or
`missions/valve_lever.yaml` (whichever fits the world's valve) in lock-step, and reports per world:
the outcome, the valve angle turned by ground truth against the requested one, falls,
self-collision and torque-limit events (the referee's), supervisor refusals, simulated and wall
time; each world's result.json and recording stay in runs/bench_missions/seedN. Then per skill:
the worlds it succeeded on of those it ran on, its attempts, and the median simulated time of a
successful run.
Counts and ratios only; wall times are for the machine named at the top.
Run from the repository root: `python -m benchmarks.bench_missions [--jobs N] [SEED ...]` (N worlds
at a time, each in its own process).
"""
from __future__ import annotations

import argparse
import multiprocessing
import os
import platform
import statistics
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from executive.mission_run import RunOptions, run_mission  # noqa: E402
from executive.run_cli import load_checked  # noqa: E402
from sim_worlds.random_world import random_world  # noqa: E402

SEEDS = tuple(range(10))
OUT = Path("runs/bench_missions")  # each world's result.json and recording, to look into a failure
MISSIONS = {"wheel": Path("missions/valve_wheel.yaml"), "lever": Path("missions/valve_lever.yaml")}
#: Skills of the valve task, in mission order, for the per-skill table.
SKILL_KINDS = ("find_valve", "approach", "grasp", "turn_valve", "push_lever", "release", "home", "retreat")


def run_world(seed: int) -> dict:
    """One world: its line of the report, whether it counts as done, and its skills' attempts."""
    world = random_world(seed)
    mission, registry = load_checked(MISSIONS[world.valve.type])
    result = run_mission(mission, registry, world, f"random_world({seed})", RunOptions(OUT / f"seed{seed}"))
    r = result.to_json()
    valve, ref, sup = r["valve"], r["referee"], r["supervisor"]
    turned, requested = valve["turned_deg"], valve["requested_deg"] or 0.0
    ok = (result.outcome == "success" and not result.fell and abs(abs(turned) - requested) <= 10.0
          and ref["self_collision_cycles"] == 0 and ref["torque_limit_cycles"] == 0)
    v = world.valve
    size = f"r {v.radius_m:.2f} m" if v.type == "wheel" else f"handle {v.handle_length_m:.2f} m"
    line = (f"seed {seed} {v.type:5} {size} d={v.position[0]:.2f} m z={v.position[2]:.2f} m R={v.resistance_n:4.1f} N: "
            f"{result.outcome:8} turned {turned:7.1f}/{requested:.0f} deg fell {int(result.fell)} "
            f"self-collision cycles {ref['self_collision_cycles']} torque-limit cycles {ref['torque_limit_cycles']} "
            f"refusals {sum(sup['refusals'].values())} sim {result.sim_time_s:6.1f} s wall {result.wall_time_s:6.1f} s  "
            + ("OK" if ok else f"FAIL ({result.reason})"))
    attempts = [{"kind": a["kind"], "outcome": a["outcome"], "duration_s": a["duration_s"]}
                for a in r["attempts"] if a["kind"] in SKILL_KINDS]
    return {"seed": seed, "line": line, "ok": ok, "attempts": attempts}


def skill_table(worlds: list[dict]) -> list[str]:
    """Per skill: worlds it ran on, worlds it succeeded on, attempts, median simulated time of a success."""
    rows = []
    for kind in SKILL_KINDS:
        ran = [w for w in worlds if any(a["kind"] == kind for a in w["attempts"])]
        if not ran:
            continue
        won = [w for w in ran if any(a["kind"] == kind and a["outcome"] == "success" for a in w["attempts"])]
        times = [a["duration_s"] for w in ran for a in w["attempts"] if a["kind"] == kind and a["outcome"] == "success"]
        tries = sum(a["kind"] == kind for w in ran for a in w["attempts"])
        median = f"{statistics.median(times):.1f} s" if times else "-"
        rows.append(f"| {kind} | {len(won)} of {len(ran)} | {tries} | {median} |")
    return rows


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_missions",
                                     description="The shipped missions on fixed random worlds, judged by the simulator.")
    parser.add_argument("--jobs", type=int, default=1, help="worlds run at a time, each in its own process")
    parser.add_argument("seeds", type=int, nargs="*", help=f"random_world seeds (default {SEEDS[0]}-{SEEDS[-1]})")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error(f"--jobs must be at least 1, got {args.jobs}")
    jobs, seeds = args.jobs, tuple(args.seeds) or SEEDS
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"python {platform.python_version()}, load {os.getloadavg()[0]:.1f}, {jobs} world(s) at a time", flush=True)
    worlds = []
    # Each world in its own process (spawned: a fresh MuJoCo and EGL context), `jobs` at a time.
    with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
        for w in pool.map(run_world, seeds):
            print(w["line"], flush=True)
            worlds.append(w)
    print(f"\nworlds done within 10 deg, no fall, no self-collision, no torque-limit event: "
          f"{sum(w['ok'] for w in worlds)}/{len(worlds)}")
    print("per skill: worlds it succeeded on of those it ran on, attempts, median simulated time of a success")
    print("| skill | worlds | attempts | median |\n|---|---|---|---|")
    print("\n".join(skill_table(worlds)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
