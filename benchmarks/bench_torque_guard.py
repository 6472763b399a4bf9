"""Cost of the torque guard against a bare Pinocchio RNEA call measured in the same run.

`TorqueGuard.torques` runs in every 5 ms supervisor cycle: its time per call (mean, p99) in double
support, single support and flight, beside `pin.rnea` on the same model and state (the ratio is the
figure to compare; the RNEA is what any inverse-dynamics check must pay). `time_scale_for` runs once
per requested motion: its time on a 100-sample segment (a fast arm swing), beside 100 `torques`
calls. Absolute times hold for the machine its RESULTS.md section names.
Run: `python -m benchmarks.bench_torque_guard`.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable

import numpy as np
import pinocchio as pin

from benchmarks.results import Report, Table
from lowlevel.joints import HOME_POSTURE
from sim_worlds.scene import ROBOT_MJCF
from supervisor.robot_model import RobotModel
from supervisor.torque_guard import TorqueGuard

CALLS = 5000
WARMUP = 200
SEGMENT_SAMPLES = 100
SEGMENT_RUNS = 50
CYCLE_BUDGET_US = 500.0


def _timed(call: Callable[[], object], runs: int, warmup: int = WARMUP) -> np.ndarray:
    """µs per call after a warm-up, with the garbage collector off."""
    for _ in range(warmup):
        call()
    out = np.empty(runs)
    gc.disable()
    try:
        for k in range(runs):
            t0 = time.perf_counter_ns()
            call()
            out[k] = (time.perf_counter_ns() - t0) / 1000.0
    finally:
        gc.enable()
    return out


def _arm_swing(robot: RobotModel, q0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RSP -1.5 -> 0 rad in 0.15 s on a minimum-jerk profile, 100 samples."""
    x = np.linspace(0.0, 1.0, SEGMENT_SAMPLES)
    span, duration = 1.5, 0.15
    info = robot.joints["RSP"]
    qs = np.tile(q0, (SEGMENT_SAMPLES, 1))
    vs = np.zeros((SEGMENT_SAMPLES, robot.model.nv))
    accs = np.zeros_like(vs)
    qs[:, info.q_indices[0]] = -1.5 + span * (10 * x**3 - 15 * x**4 + 6 * x**5)
    vs[:, info.v_indices[0]] = span / duration * (30 * x**2 - 60 * x**3 + 30 * x**4)
    accs[:, info.v_indices[0]] = span / duration**2 * (60 * x - 180 * x**2 + 120 * x**3)
    return qs, vs, accs


def main() -> None:
    robot = RobotModel(ROBOT_MJCF)
    guard = TorqueGuard(robot)
    model, data = robot.model, robot.model.createData()
    rng = np.random.default_rng(0)
    q = robot.configuration(HOME_POSTURE, base_position=(0.0, 0.0, 0.816))
    v = np.zeros(model.nv)
    v[6:] = rng.normal(scale=0.2, size=model.nv - 6)
    a = np.zeros(model.nv)
    a[6:] = rng.normal(scale=2.0, size=model.nv - 6)

    report = Report(
        "bench_torque_guard",
        "The supervisor's torque guard (`python -m benchmarks.bench_torque_guard`): "
        f"floating-base joint torques against a bare Pinocchio RNEA; Pinocchio {pin.__version__}, "
        f"nv = {model.nv}.",
    )
    rnea = _timed(lambda: pin.rnea(model, data, q, v, a), CALLS)
    rows = [("bare pin.rnea (baseline)", f"{rnea.mean():.1f}", f"{np.percentile(rnea, 99):.1f}", "1.0", "")]
    for label, feet in (
        ("double support", ("rightFoot", "leftFoot")),
        ("single support", ("rightFoot",)),
        ("flight", ()),
    ):
        t = _timed(lambda feet=feet: guard.torques(q, v, a, feet), CALLS)
        rows.append(
            (
                f"torques, {label}",
                f"{t.mean():.1f}",
                f"{np.percentile(t, 99):.1f}",
                f"{t.mean() / rnea.mean():.1f}",
                f"{np.percentile(t, 99) / CYCLE_BUDGET_US:.1%}",
            )
        )
    report.add(
        Table(
            "Torques per supervisor cycle (µs per call)",
            ("call", "mean µs", "p99 µs", "mean vs rnea", f"p99 of the {CYCLE_BUDGET_US:.0f} µs budget"),
            rows,
            f"`TorqueGuard.torques` (RNEA with minimum-norm contact wrenches) on one random moving state, {CALLS} calls "
            f"after {WARMUP} of warm-up; the baseline is `pin.rnea` on the same model and state in the same run.",
        )
    )

    qs, vs, accs = _arm_swing(robot, q)
    feet = ("rightFoot", "leftFoot")
    per_call = _timed(lambda: guard.torques(qs[0], vs[0], accs[0], feet), CALLS)
    segment = _timed(lambda: guard.time_scale_for(qs, vs, accs, feet), SEGMENT_RUNS, warmup=3)
    s = guard.time_scale_for(qs, vs, accs, feet)
    report.add(
        Table(
            f"Time scaling of a requested motion ({SEGMENT_SAMPLES} samples)",
            ("call", "mean ms", "p99 ms", f"vs {SEGMENT_SAMPLES} torques calls", "time scale found"),
            [
                (
                    "time_scale_for, fast arm swing",
                    f"{segment.mean() / 1000:.2f}",
                    f"{np.percentile(segment, 99) / 1000:.2f}",
                    f"{segment.mean() / (SEGMENT_SAMPLES * per_call.mean()):.2f}",
                    f"{s:.3f}",
                )
            ],
            "Once per requested motion: RSP -1.5 -> 0 rad in 0.15 s on a minimum-jerk profile, double support; "
            f"the baseline is {SEGMENT_SAMPLES} `torques` calls on its samples in the same run.",
        )
    )
    report.write()


if __name__ == "__main__":
    main()
