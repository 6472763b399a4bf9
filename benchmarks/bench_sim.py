"""Simulation throughput: the lock-step stack against a bare `mj_step` loop on the same model.

Reports (benchmarks/RESULTS.md) real-time factors and ratios measured in one run: bare physics (baseline), physics with the
robot's contacts switched off (what the contacts cost), and the full default run (posture hold,
fall detection, rerun logging) through the lock-step runner.
Run: `python -m benchmarks.bench_sim`.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import mujoco

from benchmarks.results import Report, Table
from executive.recording import Recording
from executive.sim_session import SimSession
from sim_worlds.world_file import DEFAULT_WORLD_PATH, load_world

SIM_SECONDS = 10.0


def mj_step_seconds(m: mujoco.MjModel, d: mujoco.MjData, seconds: float) -> float:
    """Wall time of `seconds` of bare mj_step on (m, d): the baseline every stack is measured against."""
    n = round(seconds / m.opt.timestep)
    t0 = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(m, d)
    return time.perf_counter() - t0


def _bare(session: SimSession, seconds: float) -> float:
    return mj_step_seconds(session.physics.model, session.physics.data, seconds)


def main() -> None:
    report = Report(
        "bench_sim",
        "Simulation throughput (`python -m benchmarks.bench_sim`): the lock-step run against "
        f"a bare `mj_step` loop on the same model; MuJoCo {mujoco.__version__}.",
    )
    world = load_world(DEFAULT_WORLD_PATH)
    bare = _bare(SimSession(world), SIM_SECONDS)
    nocontact = SimSession(world)
    nocontact.physics.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    no_contact = _bare(nocontact, SIM_SECONDS)
    with tempfile.TemporaryDirectory() as tmp:
        s = SimSession(world, Recording(Path(tmp) / "r.rrd"))
        s.hold_home_posture()
        t0 = time.perf_counter()
        s.run(SIM_SECONDS)
        s.close()
        full = time.perf_counter() - t0
    steps = SIM_SECONDS / 0.001
    report.add(
        Table(
            f"{SIM_SECONDS:g} s simulated, default world, standing robot",
            ("configuration", "x real time", "µs/step", "vs bare"),
            [
                (label, f"{SIM_SECONDS / t:.2f}", f"{t / steps * 1e6:.1f}", f"{t / bare:.2f}")
                for label, t in (
                    ("bare mj_step, standing robot (baseline)", bare),
                    ("bare mj_step, contacts disabled", no_contact),
                    ("lock-step run: hold + fall check + rerun logging", full),
                )
            ],
            "Wall time of 1 ms physics steps; the baseline is bare `mj_step` on the standing robot in the same run; "
            "contacts disabled shows what the floor contacts cost; the lock-step run holds the home posture, checks "
            "for falls and writes a rerun recording.",
        )
    )
    report.write()


if __name__ == "__main__":
    main()
