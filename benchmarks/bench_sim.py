"""Simulation throughput: the lock-step stack against a bare `mj_step` loop on the same model.

Prints real-time factors and ratios measured in one run: bare physics (baseline), physics with the
robot's contacts switched off (what the contacts cost), and the full default run (posture hold,
fall detection, rerun logging) through the lock-step runner.
Run: `python -m benchmarks.bench_sim`.
"""
from __future__ import annotations

import platform
import tempfile
import time
from pathlib import Path

import mujoco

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
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}, "
          f"mujoco {mujoco.__version__}")
    print(f"{'configuration':44s} {'x real time':>11s} {'us/step':>8s} {'vs bare':>8s}")
    for label, t in (("bare mj_step, standing robot (baseline)", bare),
                     ("bare mj_step, contacts disabled", no_contact),
                     ("lock-step run: hold + fall check + rerun", full)):
        print(f"{label:44s} {SIM_SECONDS / t:11.2f} {t / steps * 1e6:8.1f} {t / bare:8.2f}")


if __name__ == "__main__":
    main()
