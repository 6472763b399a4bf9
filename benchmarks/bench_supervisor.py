"""The supervisor's costs in one run: self-collision per posture, ruckig vs the TMP, the whole cycle.

- a full self-collision check of a posture (broad phase + pairs) beside testing every pair, on
  random arm and waist postures; the smallest self-distance (the status figure) by the bounded
  search beside computing every pair;
- one limiter cycle for all 38 joints, ruckig beside the thesis's TMP (new goal every cycle);
- the whole supervisor cycle in lock-step with the low level under it, standing and while the
  right arm plays a trajectory, as a share of its 5 ms (= wall s per simulated s).
Run: `python -m benchmarks.bench_supervisor`.
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from benchmarks.results import Report, Table
from executive.sim_session import SimSession
from lowlevel.joints import HOME_POSTURE, HUBO2PLUS_JOINTS
from sim_worlds.lockstep import ORDER_SUPERVISOR
from sim_worlds.scene import ROBOT_MJCF
from sim_worlds.world_file import world_from_text
from supervisor.client import SupervisorClient
from supervisor.limiters import make_limiter
from supervisor.loop import SupervisorConfig
from supervisor.otg import limits_from_mjcf
from supervisor.requests import Verdict
from supervisor.robot_model import RobotModel
from supervisor.self_collision import SelfCollisionGuard


def _stats(samples: list[float]) -> tuple[float, float]:
    a = np.asarray(samples) * 1e6
    return float(a.mean()), float(np.percentile(a, 99))


def collision_figures(n: int = 2000) -> list[tuple[str, float, float]]:
    robot = RobotModel(ROBOT_MJCF)
    guard = SelfCollisionGuard(robot)
    rng = np.random.default_rng(0)
    moving = [j for j in HUBO2PLUS_JOINTS if j[1:3] in ("SP", "SR", "SY", "EB", "WY", "WP")] + ["WST"]
    postures = []
    for _ in range(n):
        joints = dict(HOME_POSTURE)
        for j in moving:
            info = robot.joints[j]
            joints[j] = rng.uniform(info.lower, info.upper)
        postures.append(robot.configuration(joints))
    data = robot.model.createData()
    broad, pairs, every_distance, bounded_distance = [], [], [], []
    for k, q in enumerate(postures):
        t = time.perf_counter()
        guard.first_collision(q)
        broad.append(time.perf_counter() - t)
        t = time.perf_counter()
        pin.computeCollisions(robot.model, data, guard.geometry_model, guard.geometry_data, q, True)
        pairs.append(time.perf_counter() - t)
        if k % 10 == 0:
            t = time.perf_counter()
            pin.computeDistances(robot.model, data, guard.geometry_model, guard.geometry_data, q)
            min(r.min_distance for r in guard.geometry_data.distanceResults)
            every_distance.append(time.perf_counter() - t)
            t = time.perf_counter()
            guard.min_distance(q)
            bounded_distance.append(time.perf_counter() - t)
    return [
        ("self-collision, every pair tested (baseline)", *_stats(pairs)),
        (f"self-collision, broad phase + pairs ({guard.pair_count} pairs)", *_stats(broad)),
        ("smallest self-distance, every pair computed", *_stats(every_distance)),
        ("smallest self-distance, bounded search (status)", *_stats(bounded_distance)),
    ]


def limiter_figures(cycles: int = 3000) -> list[tuple[str, float, float]]:
    limits = limits_from_mjcf(ROBOT_MJCF, HUBO2PLUS_JOINTS)
    rng = np.random.default_rng(1)
    lo, hi = np.asarray(limits.q_min), np.asarray(limits.q_max)
    goals = rng.uniform(lo * 0.5 + hi * 0.5 - 0.2, lo * 0.5 + hi * 0.5 + 0.2, size=(cycles, len(lo)))
    rows = []
    for kind in ("tmp", "ruckig"):
        lim = make_limiter(kind, limits, cycle_s=0.005)
        lim.reset(np.clip(np.zeros(len(lo)), lo, hi))
        times = []
        for g in goals:
            t = time.perf_counter()
            lim.step(np.clip(g, lo, hi))
            times.append(time.perf_counter() - t)
        rows.append((f"limiter cycle, 38 joints, new goal each cycle: {kind}", *_stats(times)))
    return rows


def cycle_figures(seconds: float = 4.0) -> list[tuple[str, float, float]]:
    s = SimSession(world_from_text("seed: 0\n"))
    sup = s.attach_supervisor(SupervisorConfig())
    s.runner.remove(sup)
    times: list[float] = []

    class Timed:
        name = "timed_supervisor"

        def step(self, now_s: float) -> None:
            t = time.perf_counter()
            sup.step(now_s)
            times.append(time.perf_counter() - t)

    s.runner.add(Timed(), 0.005, ORDER_SUPERVISOR)
    client = SupervisorClient.open("bench", s.namespace, clock=lambda: s.runner.now_s)
    s.run(1.0)
    times.clear()
    s.run(seconds)
    standing = _stats(times)
    # The right arm out and back (shoulder pitch to -0.6 rad, elbow to -0.9 rad) over `seconds`.
    arm = ("RSP", "RSR", "RSY", "REB", "RWY", "RWP")
    at = np.linspace(seconds / 12, seconds, 12)
    swing = np.sin(np.pi * at / seconds)
    points = [{j: HOME_POSTURE.get(j, 0.0) for j in arm} | {"RSP": -0.6 * w, "REB": -0.3 - 0.6 * w} for w in swing]
    client.trajectory("right_arm", list(at), points, lease_s=2 * seconds)
    s.run(0.01)
    times.clear()
    s.run(seconds)
    moving = _stats(times)
    refused = [a for a in sup.stats.history if a.verdict is Verdict.REFUSED]
    s.close()
    if refused:
        raise RuntimeError(f"the benchmark's arm motion was refused: {refused[0]}")
    return [
        ("whole supervisor cycle (standing, ankle balance on)", *standing),
        ("whole supervisor cycle (right arm trajectory, ankle balance on)", *moving),
    ]


def main() -> None:
    report = Report(
        "bench_supervisor",
        "The supervisor's costs in one run (`python -m benchmarks.bench_supervisor`): "
        "self-collision per posture, one limiter cycle, the whole 200 Hz cycle.",
    )
    rows = [*collision_figures(), *limiter_figures(), *cycle_figures()]
    base = rows[0][1]
    report.add(
        Table(
            "Supervisor costs (µs)",
            ("what", "mean µs", "p99 µs", "vs first", "of the 5 ms cycle"),
            [
                (label, f"{mean:.1f}", f"{p99:.1f}", f"{mean / base:.2f}", f"{mean / 5000:.1%}")
                for label, mean, p99 in rows
            ],
            "Self-collision on 2000 random arm and waist postures (about a third colliding), the smallest "
            "self-distance on 200 of them; limiter cycles for all 38 joints with a new goal every cycle; the "
            "whole cycle in lock-step with the low level under it, standing, then with the right arm out and "
            "back in 4 s (its share of the 5 ms cycle is the supervisor's wall s per simulated s). The baseline "
            "is the first row, testing every pair, in the same run.",
        )
    )
    report.write()


if __name__ == "__main__":
    main()
