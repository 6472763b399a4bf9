"""`hubo-drc sim`: the simulated robot as its own real-time process, on the wall clock.

Physics at 1 kHz with the motor and sensor boards on the shared-memory CAN buses, so hubo-daemon,
in its own process, drives it exactly as it would drive the robot; the head camera answers frame
requests on its shared-memory channels, rendering a copy of the state on its own thread (tens of
ms on the CPU) while the physics thread, real-time where the kernel allows, goes on. Ticks run on absolute
deadlines; when a tick is late the physics catches up (the world does not wait), at most a few
steps at a time, and the late ticks are counted. At the end it writes a result (fall or not).
The world's disturbances follow the mission: with `--mission-clock FILE` (the executive's
checkpoint, which `hubo-drc launch` passes) it reads the file twice a second for the mission time
and the nodes that have started, so a push comes up to about 0.5 s after its time or its node's
start; without it, `at_s` counts from the sim's start and `at_node` never fires. It parses
arguments and runs the loop; the parts are `sim_worlds.scene/physics/boards`.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from lowlevel.channel import ShmNamespace
from lowlevel.cli_args import (
    add_duration_argument,
    add_prefix_argument,
    add_rt_priority_argument,
    channel_errors,
    existing_file,
    output_file,
)
from lowlevel.realtime import SIM_PRIORITY, enter_realtime
from sim_worlds.world_file import DEFAULT_WORLD_PATH, load_world

MAX_CATCH_UP_STEPS = 5
MISSION_CLOCK_PERIOD_S = 0.5


class MissionClock:
    """The mission's time and started nodes, as the executive's checkpoint file last said."""

    def __init__(self, path: Path):
        self.path = path
        self.spent_s: float | None = None
        self.started: set[str] = set()

    def poll(self) -> None:
        try:
            data = json.loads(self.path.read_text())
        except (OSError, ValueError):  # not written yet (it is replaced whole, never torn)
            return
        self.spent_s = float(data.get("spent_s", 0.0))
        self.started |= {t["node"] for t in data.get("history", []) if t.get("new") == "RUNNING"}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sim",
        help="run the simulated robot (real time, its own process)",
        description="Run the simulated world and robot on the wall clock, its boards on "
        "the shared-memory CAN buses, until stopped.",
    )
    p.add_argument("--world", type=existing_file, default=DEFAULT_WORLD_PATH, help="world file")
    add_prefix_argument(p)
    add_duration_argument(p)
    add_rt_priority_argument(p, SIM_PRIORITY)
    p.add_argument("--out", type=output_file, help="write the result here as JSON")
    p.add_argument(
        "--mission-clock",
        type=Path,
        metavar="FILE",
        help="the executive's checkpoint: the world's disturbances follow its mission time and node starts",
    )
    p.set_defaults(handler=sim_command)


def sim_command(args: argparse.Namespace) -> int:
    world = load_world(args.world)  # a bad world file is reported before the simulator loads

    import numpy as np

    from lowlevel import board_map as bm
    from lowlevel.periodic import report_figures, stop_on_signals
    from lowlevel.simcan import SimCanBus
    from sim_worlds.boards import BoardRack
    from sim_worlds.camera import CAMERA_FRAME_PERIOD_S
    from sim_worlds.camera_worker import CameraWorker
    from sim_worlds.fall_detector import FallDetector
    from sim_worlds.physics import DisturbanceSchedule, Physics
    from sim_worlds.robot_stack import bus_faults
    from sim_worlds.scene import build_scene
    from sim_worlds.sensors import SensorSuite

    scene = build_scene(world)
    physics = Physics(scene)
    sensors = SensorSuite(physics.model, physics.data, world.sensors, seed=world.seed)
    # Across processes each node applies faults to what it sends: the world's bus faults act on
    # the boards' replies, so drops, corruption and silent boards look the same to the daemon.
    with channel_errors("sim"):
        racks = [
            BoardRack(SimCanBus(channel=name, shm_prefix=args.prefix, faults=bus_faults(world, i)), i, physics, sensors)
            for i, name in enumerate(bm.BUS_NAMES)
        ]
    falls = FallDetector(physics)
    clock = MissionClock(args.mission_clock) if args.mission_clock is not None else None
    # following the mission, a push at a time waits for the mission's clock; alone, the sim's own
    timed = [d for d in world.disturbances if d.at_s is not None and clock is not None]
    pushes = DisturbanceSchedule(physics, [d for d in world.disturbances if d not in timed])
    with channel_errors("sim"):
        camera = CameraWorker(
            physics.model,
            physics.data,
            world.sensors,
            np.random.default_rng(world.seed + 1000),
            ShmNamespace(prefix=args.prefix),
        )
    stop = stop_on_signals()
    # The camera's worker thread was made first, so it stays an ordinary task.
    scheduling = enter_realtime(args.rt_priority)
    dt = physics.timestep_s
    camera_every = round(CAMERA_FRAME_PERIOD_S / dt)
    clock_every = round(MISSION_CLOCK_PERIOD_S / dt)
    start = time.monotonic()
    steps = late = 0
    try:
        while not stop.is_set():
            now = time.monotonic() - start
            if args.duration is not None and now >= args.duration:
                break
            due = min(int(now / dt) + 1 - steps, MAX_CATCH_UP_STEPS)
            if due > 1:
                late += 1
            for _ in range(max(due, 0)):
                t = steps * dt
                for rack in racks:
                    rack.service(t)
                    rack.actuate(t)
                physics.step(t)
                if steps % 5 == 0:
                    falls.step(t)
                if steps % camera_every == 0:
                    camera.step(t)
                if clock is not None and steps % clock_every == 0:
                    clock.poll()
                    for node in clock.started & pushes.node_names():
                        pushes.node_started(node, t)
                    for d in [d for d in timed if clock.spent_s is not None and clock.spent_s >= d.at_s]:
                        timed.remove(d)
                        pushes.push_now(d, t)
                steps += 1
            next_tick = start + steps * dt
            pause = next_tick - time.monotonic()
            if pause > 0:
                time.sleep(pause)
    finally:
        for rack in racks:
            rack.bus.shutdown()
        camera.close()
    wall = time.monotonic() - start
    fall = falls.fall
    result = {
        "outcome": "failure" if fall else "success",
        "fell": fall is not None,
        "fall": {"time_s": fall.time_s, "reason": fall.reason} if fall else None,
        "sim_time_s": round(steps * dt, 3),
        "wall_time_s": round(wall, 3),
        "late_ticks": late,
        "max_tilt_deg": round(falls.max_tilt_seen_deg, 3),
        "camera_frames": camera.captures,
        "disturbances": pushes.applied,
        "scheduling": scheduling.figures(),
    }
    report_figures(result, args.out)
    return 1 if fall else 0
