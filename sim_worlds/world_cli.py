"""`hubo-drc world show FILE`: validate a world file and print what it builds.

Bad files get the loader's one clear message per problem and exit code 2. It reports only.
"""

from __future__ import annotations

import argparse

from lowlevel.cli_args import SEED_MAX, existing_file, integer
from sim_worlds.random_world import random_world
from sim_worlds.world_file import World, load_world


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("world", help="inspect world files", description="Inspect world files.")
    wsub = p.add_subparsers(dest="world_command", metavar="ACTION", required=True)
    show = wsub.add_parser("show", help="validate a world file and print what it builds")
    show.add_argument("file", type=existing_file, nargs="?", help="world file (YAML)")
    show.add_argument("--random", type=integer(0, SEED_MAX), metavar="SEED", help="show random_world(SEED) instead")
    show.set_defaults(handler=show_command)


def describe(world: World) -> str:
    from sim_worlds.scene import build_scene

    scene = build_scene(world)
    m = scene.model
    lines = [f"world {world.name!r} (seed {world.seed})"]
    v = world.valve
    if v is None:
        lines.append("  valve: none")
    else:
        size = f"radius {v.radius_m:.3f} m" if v.type == "wheel" else f"handle {v.handle_length_m:.3f} m"
        lines.append(
            f"  valve: {v.type} at ({v.position[0]:.3f}, {v.position[1]:.3f}, {v.position[2]:.3f}) m, "
            f"face yaw {v.yaw_deg:.1f} deg, {size}, resistance {v.resistance_n:.1f} N, "
            f"on a {v.mount}"
        )
    s = world.robot.start
    lines.append(
        f"  robot: Hubo2+ at ({s.x:.3f}, {s.y:.3f}) m, yaw {s.yaw_deg:.1f} deg, pelvis {scene.home_qpos[2]:.3f} m high"
    )
    lines.append(f"  lighting: x{world.lighting.scale:.2f}")
    lines.append(
        f"  distractors: {len(world.distractors)}"
        + "".join(
            f"\n    - {d.kind} at ({d.position[0]:.2f}, {d.position[1]:.2f}, {d.position[2]:.2f})"
            for d in world.distractors
        )
    )
    b = world.bus
    lines.append(
        f"  bus faults: drop {b.drop_rate:g}, corrupt {b.corrupt_rate:g}, "
        f"silent boards {b.silent_boards or 'none'}, bus-off {b.bus_off}"
    )
    lines.append(
        f"  model: {m.nbody} bodies, {m.ngeom} geoms, {m.njnt} joints, {m.nu} actuators, "
        f"{m.nsensor} sensors, timestep {m.opt.timestep * 1000:g} ms"
    )
    return "\n".join(lines)


def show_command(args: argparse.Namespace) -> int:
    from lowlevel.errors import UserError

    if (args.file is None) == (args.random is None):
        raise UserError("world show: give a FILE or --random SEED (one of them)")
    world = random_world(args.random) if args.random is not None else load_world(args.file)
    print(describe(world))
    return 0
