"""`hubo-drc sim`: the simulated robot as its own real-time process, on the wall clock.

Physics at 1 kHz with the motor and sensor boards on the shared-memory CAN buses, so hubo-daemon,
in its own process, drives it exactly as it would drive the robot; the head camera answers frame
requests on its shared-memory channels (rendering on the CPU takes tens of ms, which the physics
then catches up). Ticks run on absolute
deadlines; when a tick is late the physics catches up (the world does not wait), at most a few
steps at a time, and the late ticks are counted. At the end it writes a result (fall or not).
It parses arguments and runs the loop; the parts are `sim_worlds.scene/physics/boards`.
"""

from __future__ import annotations

import argparse
import time

from lowlevel.channel import ShmNamespace
from lowlevel.cli_args import add_duration_argument, add_prefix_argument, channel_errors, existing_file, output_file
from sim_worlds.world_file import DEFAULT_WORLD_PATH, load_world

MAX_CATCH_UP_STEPS = 5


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
    p.add_argument("--out", type=output_file, help="write the result here as JSON")
    p.set_defaults(handler=sim_command)


def sim_command(args: argparse.Namespace) -> int:
    world = load_world(args.world)  # a bad world file is reported before the simulator loads

    import numpy as np

    from lowlevel import board_map as bm
    from lowlevel.periodic import report_figures, stop_on_signals
    from lowlevel.simcan import SimCanBus
    from sim_worlds.boards import BoardRack
    from sim_worlds.camera import CAMERA_FRAME_PERIOD_S, CameraComponent, HeadCamera, create_camera_channels
    from sim_worlds.fall_detector import FallDetector
    from sim_worlds.physics import Physics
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
    camera = HeadCamera(physics.model, physics.data, world.sensors, np.random.default_rng(world.seed + 1000))
    with channel_errors("sim"):
        camera_component = CameraComponent(
            camera, *create_camera_channels(ShmNamespace(prefix=args.prefix), camera.intrinsics)
        )
    stop = stop_on_signals()
    dt = physics.timestep_s
    camera_every = round(CAMERA_FRAME_PERIOD_S / dt)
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
                    camera_component.step(t)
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
        "camera_frames": camera_component.captures,
    }
    report_figures(result, args.out)
    return 1 if fall else 0
