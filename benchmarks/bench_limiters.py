"""Per-cycle cost of the supervisor's joint limiters on all 38 Hubo2+ joints: ruckig against the TMP.

The TMP (the thesis's trapezoidal profile, numpy) is the baseline, measured in the same run. Two
regimes: steady cycles, where ruckig only samples the trajectory it already has (moves between
two postures, the goal still between them), and new-trajectory cycles, where the goal moves every
cycle (a streamed motion) and ruckig replans each time. ruckig's bare `update` on the same inputs
shows what the limiter's own work (input checks, range extrema, clamping, array copies) adds.
Absolute times hold for the machine its RESULTS.md section names; the ratios are the figures to compare.
Run: `python -m benchmarks.bench_limiters`.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable

import numpy as np
import ruckig

from benchmarks.results import Report, Table
from lowlevel.joints import HUBO2PLUS_JOINTS
from sim_worlds.scene import ROBOT_MJCF
from supervisor.limiters import make_limiter
from supervisor.otg import JointLimits, RuckigLimiter, limits_from_mjcf

CYCLE = 0.005
SAMPLES = 5000
WARMUP = 200


def _timed(cycle: Callable[[int], bool], samples: int) -> tuple[np.ndarray, np.ndarray]:
    """Run `cycle(k)` for `samples` cycles after a warm-up, with the garbage collector off.

    `cycle` returns whether it computed a new trajectory; returns (µs per cycle, that flag).
    """
    dts, flags = [], []
    gc.disable()
    try:
        for k in range(WARMUP + samples):
            t0 = time.perf_counter_ns()
            new = cycle(k)
            dt = time.perf_counter_ns() - t0
            if k >= WARMUP:
                dts.append(dt / 1000.0)
                flags.append(new)
    finally:
        gc.enable()
    return np.array(dts), np.array(flags, dtype=bool)


def _postures(lim: JointLimits) -> tuple[np.ndarray, np.ndarray]:
    mid = (lim.q_min + lim.q_max) / 2
    half = np.minimum((lim.q_max - lim.q_min) / 4, 0.5)
    return mid - half, mid + half


def _stream(lim: JointLimits, samples: int) -> np.ndarray:
    """A goal per cycle: every joint on its own 0.5 Hz sinusoid about mid-range."""
    t = np.arange(WARMUP + samples + 1)[:, None] * CYCLE
    mid = (lim.q_min + lim.q_max) / 2
    amp = np.minimum((lim.q_max - lim.q_min) / 4, 0.3)
    return mid + amp * np.sin(2 * np.pi * 0.5 * t + np.arange(lim.dofs))


def _limiter_runs(kind: str, lim: JointLimits, goals: np.ndarray) -> dict[str, np.ndarray]:
    limiter = make_limiter(kind, lim, CYCLE)
    a, b = _postures(lim)
    target = [b]

    def posture_cycle(k: int) -> bool:
        limiter.step(target[0])
        if limiter.is_settled:
            target[0] = a if target[0] is b else b
        return isinstance(limiter, RuckigLimiter) and limiter.replanned

    def stream_cycle(k: int) -> bool:
        limiter.step(goals[k + 1])
        return True

    limiter.reset(a)
    dt, new = _timed(posture_cycle, SAMPLES)
    limiter.reset(goals[0])
    dt_stream, _ = _timed(stream_cycle, SAMPLES)
    if isinstance(limiter, RuckigLimiter):
        assert limiter.replanned, "a streamed goal must make ruckig replan every cycle"
    return {"steady": dt[~new], "new trajectory": dt_stream}


def _bare_ruckig_runs(lim: JointLimits, goals: np.ndarray) -> dict[str, np.ndarray]:
    n = lim.dofs
    otg, inp, out = ruckig.Ruckig(n, CYCLE), ruckig.InputParameter(n), ruckig.OutputParameter(n)
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = (lim.v_max.tolist(), lim.a_max.tolist(), lim.j_max.tolist())
    a, b = _postures(lim)
    target = [b]

    def start(q: np.ndarray) -> None:
        inp.current_position = q.tolist()
        inp.current_velocity = inp.current_acceleration = [0.0] * n

    def posture_cycle(k: int) -> bool:
        inp.target_position = target[0].tolist()
        result = otg.update(inp, out)
        out.pass_to_input(inp)
        if result == ruckig.Result.Finished:
            target[0] = a if target[0] is b else b
        return out.new_calculation

    def stream_cycle(k: int) -> bool:
        inp.target_position = goals[k + 1].tolist()
        otg.update(inp, out)
        out.pass_to_input(inp)
        return out.new_calculation

    start(a)
    dt, new = _timed(posture_cycle, SAMPLES)
    start(goals[0])
    dt_stream, _ = _timed(stream_cycle, SAMPLES)
    return {"steady": dt[~new], "new trajectory": dt_stream}


def main() -> None:
    lim = limits_from_mjcf(ROBOT_MJCF, HUBO2PLUS_JOINTS)
    goals = _stream(lim, SAMPLES)
    runs = {
        "TMP limiter (baseline)": _limiter_runs("tmp", lim, goals),
        "ruckig limiter": _limiter_runs("ruckig", lim, goals),
        "bare ruckig update": _bare_ruckig_runs(lim, goals),
    }
    report = Report(
        "bench_limiters",
        "The supervisor's joint limiters (`python -m benchmarks.bench_limiters`): "
        f"per-cycle cost on all {lim.dofs} joints, ruckig against the thesis's TMP; numpy {np.__version__}, "
        f"ruckig {ruckig.__version__}.",
    )
    rows = []
    for regime in ("steady", "new trajectory"):
        base = runs["TMP limiter (baseline)"][regime]
        base_mean, base_p99 = base.mean(), np.percentile(base, 99)
        for label, by_regime in runs.items():
            dt = by_regime[regime]
            mean, p99 = dt.mean(), np.percentile(dt, 99)
            rows.append(
                (
                    regime,
                    label,
                    dt.size,
                    f"{mean:.1f}",
                    f"{p99:.1f}",
                    f"{mean / base_mean:.2f}",
                    f"{p99 / base_p99:.2f}",
                    f"{p99 / (CYCLE * 1e6):.2%}",
                )
            )
    report.add(
        Table(
            f"Limiter cycle, {lim.dofs} joints, {CYCLE * 1e3:g} ms cycle (µs per cycle)",
            ("regime", "limiter", "cycles", "mean µs", "p99 µs", "mean vs TMP", "p99 vs TMP", "p99 of the cycle"),
            rows,
            f"{SAMPLES} cycles per run after {WARMUP} of warm-up. Steady: moves between two postures, ruckig only "
            "samples its trajectory; new trajectory: the goal moves every cycle (a streamed motion) and ruckig "
            "replans. The baseline is the TMP limiter in the same run; bare ruckig `update` shows what the "
            "limiter's own checks and copies add.",
        )
    )
    report.write()


if __name__ == "__main__":
    main()
