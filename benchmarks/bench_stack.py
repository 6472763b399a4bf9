"""Lock-step stack cost: the standing robot with skills attached, per component, against bare physics.

Builds the `skill_sim` stack (physics, boards, CAN buses, hubo-daemon, supervisor, head camera,
perception, walker) on `valve_wheel.yaml`, lets it settle, then times every scheduled component's
`step` over SIM_SECONDS of standing. Reports (benchmarks/RESULTS.md) wall seconds per simulated second per component and
the whole stack's wall time as a ratio to bare `mj_step` on a copy of the same settled state,
measured in the same process. It changes nothing in the stack; it only wraps `step` with a timer.
Run: `python -m benchmarks.bench_stack`.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import time  # noqa: E402
from collections import Counter  # noqa: E402
from collections.abc import Callable  # noqa: E402

import mujoco  # noqa: E402

from benchmarks.bench_sim import mj_step_seconds  # noqa: E402
from benchmarks.results import Report, Table  # noqa: E402
from executive.pytest_plugin import SkillSim  # noqa: E402
from sim_worlds.world_file import load_world  # noqa: E402

WORLD = "sim_worlds/worlds/valve_wheel.yaml"
SIM_SECONDS = 5.0


def _timed(step: Callable[[float], None], name: str, spent: Counter) -> Callable[[float], None]:
    def run(now_s: float) -> None:
        t0 = time.perf_counter()
        step(now_s)
        spent[name] += time.perf_counter() - t0

    return run


def _bare_physics(sim: SkillSim, seconds: float) -> float:
    """Wall time of mj_step alone from the settled state, controls held (a copy; the stack is untouched)."""
    m = sim.session.physics.model
    d = mujoco.MjData(m)
    mujoco.mj_copyData(d, m, sim.session.physics.data)
    return mj_step_seconds(m, d, seconds)


def main() -> None:
    report = Report(
        "bench_stack",
        "The lock-step stack's cost per component (`python -m benchmarks.bench_stack`): the "
        "`skill_sim` stack (physics, boards, CAN buses, hubo-daemon, supervisor, head camera, perception, "
        f"walker) standing on {WORLD}; MuJoCo {mujoco.__version__}.",
    )
    sim = SkillSim(load_world(WORLD))
    spent: Counter = Counter()
    for entry in sim.session.runner._entries:
        c = entry.component
        c.step = _timed(c.step, getattr(c, "name", type(c).__name__), spent)
    t0 = time.perf_counter()
    sim.advance(SIM_SECONDS)
    stack = time.perf_counter() - t0
    bare = _bare_physics(sim, SIM_SECONDS)
    sim.close()
    other = stack - sum(spent.values())
    rows = [(name, f"{t / SIM_SECONDS:.3f}", f"{t / stack:.1%}") for name, t in spent.most_common()]
    rows.append(("(runner, scheduling)", f"{other / SIM_SECONDS:.3f}", f"{other / stack:.1%}"))
    rows.append(("**whole stack**", f"**{stack / SIM_SECONDS:.3f}** ({SIM_SECONDS / stack:.2f}x real time)", "100 %"))
    rows.append(
        ("bare `mj_step` (baseline)", f"{bare / SIM_SECONDS:.3f}", f"stack = {stack / bare:.2f}x physics alone")
    )
    report.add(
        Table(
            f"Standing {SIM_SECONDS:g} s simulated: wall seconds per simulated second, per component",
            ("component", "wall s / sim s", "share"),
            rows,
            "Every scheduled component's `step` timed in the lock-step runner after the stack settles; the baseline "
            "is bare `mj_step` from a copy of the same settled state, in the same process.",
        )
    )
    report.write()


if __name__ == "__main__":
    main()
