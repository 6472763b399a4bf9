"""Lock-step stack cost: the standing robot with skills attached, per component, against its floor.

Builds the `skill_sim` stack (physics, boards, CAN buses, hubo-daemon, supervisor, head camera,
perception, walker) on `valve_wheel.yaml`, lets it settle, then times every scheduled component's
`step` over SIM_SECONDS of standing, in wall time and in CPU time (the process's, render threads
included: on a shared machine wall time counts the other processes too). The floor it is measured
against, in the same process: bare `mj_step` at 1 kHz on a copy of the settled state plus the head
camera's RGB and depth renders, as many as the stack's camera made (the rate perception asks for).
Reports (benchmarks/RESULTS.md) seconds per simulated second per component and the stack's ratio
to the floor, and the top entries of a cProfile of more standing. It changes nothing in the stack;
it only wraps `step` with timers.
Run: `python -m benchmarks.bench_stack`.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import cProfile  # noqa: E402
import pstats  # noqa: E402
import time  # noqa: E402
from collections import Counter  # noqa: E402
from collections.abc import Callable  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.results import Report, Table  # noqa: E402
from executive.pytest_plugin import SkillSim  # noqa: E402
from sim_worlds.camera import HEAD_CAMERA  # noqa: E402
from sim_worlds.world_file import load_world  # noqa: E402

WORLD = "sim_worlds/worlds/valve_wheel.yaml"
SIM_SECONDS = 5.0
PROFILE_SECONDS = 1.0  # of standing under cProfile, after the timed run
PROFILE_TOP = 15


class _Clock:
    """Wall (perf_counter) and CPU (process_time) seconds spent, by name."""

    def __init__(self) -> None:
        self.wall: Counter = Counter()
        self.cpu: Counter = Counter()

    def timed(self, step: Callable[[float], None], name: str) -> Callable[[float], None]:
        wall, cpu = self.wall, self.cpu

        def run(now_s: float) -> None:
            w0, c0 = time.perf_counter(), time.process_time()
            step(now_s)
            cpu[name] += time.process_time() - c0
            wall[name] += time.perf_counter() - w0

        return run


def _floor(sim: SkillSim, seconds: float, renders: int) -> tuple[tuple[float, float], tuple[float, float]]:
    """(wall, CPU) of bare mj_step for `seconds` from the settled state (a copy: the stack is
    untouched), and of `renders` RGB + depth renders of the head camera from it."""
    m = sim.session.physics.model
    d = mujoco.MjData(m)
    mujoco.mj_copyData(d, m, sim.session.physics.data)
    n = round(seconds / m.opt.timestep)
    w0, c0 = time.perf_counter(), time.process_time()
    for _ in range(n):
        mujoco.mj_step(m, d)
    physics = (time.perf_counter() - w0, time.process_time() - c0)
    cam = m.camera(HEAD_CAMERA).id
    width, height = (int(x) for x in m.cam_resolution[cam])
    rgb, depth = np.empty((height, width, 3), np.uint8), np.empty((height, width), np.float32)
    with mujoco.Renderer(m, height, width) as r:
        r.update_scene(d, camera=cam)
        r.render(out=rgb)  # the first render sets the context up: not a frame perception waits for
        w0, c0 = time.perf_counter(), time.process_time()
        for _ in range(renders):
            r.update_scene(d, camera=cam)
            r.render(out=rgb)
            r.enable_depth_rendering()
            r.render(out=depth)
            r.disable_depth_rendering()
        camera = (time.perf_counter() - w0, time.process_time() - c0)
    return physics, camera


def main() -> None:
    report = Report(
        "bench_stack",
        "The lock-step stack's cost per component (`python -m benchmarks.bench_stack`): the "
        "`skill_sim` stack (physics, boards, CAN buses, hubo-daemon, supervisor, head camera, perception, "
        f"walker) standing on {WORLD}; MuJoCo {mujoco.__version__}.",
    )
    sim = SkillSim(load_world(WORLD))
    clock = _Clock()
    steps = [(entry.component, entry.component.step) for entry in sim.session.runner._entries]
    for c, step in steps:
        c.step = clock.timed(step, getattr(c, "name", type(c).__name__))
    captures0 = sim.session.camera.captures
    w0, c0 = time.perf_counter(), time.process_time()
    sim.advance(SIM_SECONDS)
    stack, stack_cpu = time.perf_counter() - w0, time.process_time() - c0
    renders = sim.session.camera.captures - captures0
    (bare, bare_cpu), (render, render_cpu) = _floor(sim, SIM_SECONDS, renders)
    for c, step in steps:
        c.step = step  # untimed again: the profile sees no timers
    profile = _profile(sim, PROFILE_SECONDS)
    sim.close()
    floor, floor_cpu = bare + render, bare_cpu + render_cpu
    s = SIM_SECONDS

    def row(name: str, wall: float, cpu: float) -> tuple[str, str, str, str]:
        return (name, f"{wall / s:.3f}", f"{cpu / s:.3f}", f"{cpu / stack_cpu:.1%}")

    rows = [row(name, clock.wall[name], cpu) for name, cpu in clock.cpu.most_common()]
    rows.append(row("(runner, scheduling)", stack - sum(clock.wall.values()), stack_cpu - sum(clock.cpu.values())))
    rows.append(
        (
            "**whole stack**",
            f"**{stack / s:.3f}** ({s / stack:.2f}x real time)",
            f"**{stack_cpu / s:.3f}** ({s / stack_cpu:.2f}x real time)",
            "100 %",
        )
    )
    rows.append(row("bare `mj_step` at 1 kHz", bare, bare_cpu))
    rows.append(row(f"bare head-camera renders, RGB + depth ({renders / s:g} Hz)", render, render_cpu))
    rows.append(
        (
            "**floor** (baseline: bare physics + renders)",
            f"{floor / s:.3f} (stack = {stack / floor:.2f}x floor)",
            f"{floor_cpu / s:.3f} (stack = {stack_cpu / floor_cpu:.2f}x floor)",
            f"{floor_cpu / stack_cpu:.1%}",
        )
    )
    report.add(
        Table(
            f"Standing {s:g} s simulated: seconds per simulated second, per component",
            ("component", "wall s / sim s", "CPU s / sim s", "share of the stack's CPU"),
            rows,
            "Every scheduled component's `step` timed in the lock-step runner after the stack settles, wall and "
            "CPU time (the process's); the baseline is the floor: bare `mj_step` from a copy of the same settled "
            "state plus as many head-camera renders (RGB and depth) as the stack's camera made, in the same process.",
        )
    )
    report.add(profile)
    report.write()


def _profile(sim: SkillSim, seconds: float) -> Table:
    """The functions the standing stack spends its CPU in: cProfile (on CPU time) over `seconds`."""
    profiler = cProfile.Profile(time.process_time)
    profiler.enable()
    sim.advance(seconds)
    profiler.disable()
    stats = pstats.Stats(profiler)
    entries = stats.stats  # type: ignore[attr-defined]
    total = sum(tt for _, _, tt, _, _ in entries.values())
    top = sorted(entries.items(), key=lambda e: e[1][2], reverse=True)[:PROFILE_TOP]
    rows = [
        (
            f"`{_where(file, line, name)}`",
            calls,
            f"{1e6 * tt / max(calls, 1):.1f}",
            f"{tt / total:.1%}",
            f"{cum / total:.1%}",
        )
        for (file, line, name), (_, calls, tt, cum, _) in top
    ]
    return Table(
        f"Where the CPU goes: cProfile of {seconds:g} s more standing, top {PROFILE_TOP} by own time",
        ("function", "calls", "own µs a call", "own share", "with callees"),
        rows,
        "Own time excludes the functions a function calls; shares are of the profiled CPU time (cProfile's "
        "per-call overhead inflates many small calls against few large ones, such as mj_step).",
    )


def _where(file: str, line: int, name: str) -> str:
    if file == "~":
        return name  # a built-in
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    return f"{os.path.relpath(file, root) if file.startswith(root) else os.path.basename(file)}:{line} {name}"


if __name__ == "__main__":
    main()
