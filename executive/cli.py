"""The `hubo-drc` command line: one argparse tree whose subcommands each layer contributes.

Each subcommand module exposes `register(subparsers)`; this module only wires them and turns
`UserError` into a one-line message with exit code 2. It must not hold any command's logic.
"""
from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from lowlevel.errors import UserError

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2


def build_parser() -> argparse.ArgumentParser:
    from executive import campaign_cli, launch_cli, run_cli, validate_cli
    from executive import process as executive_process
    from lowlevel import ach_cli, console, daemon_cli
    from sim_worlds import realtime_sim, world_cli
    from supervisor import process as supervisor_process

    parser = argparse.ArgumentParser(
        prog="hubo-drc",
        description="Autonomous DRC valve task on a simulated Hubo2+ humanoid.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    run_cli.register(sub)
    validate_cli.register(sub)
    launch_cli.register(sub)
    executive_process.register(sub)
    world_cli.register(sub)
    ach_cli.register(sub)
    realtime_sim.register(sub)
    daemon_cli.register(sub)
    console.register(sub)
    supervisor_process.register(sub)
    campaign_cli.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    # Off-screen CPU rendering unless the user chose otherwise: the camera must work headless.
    os.environ.setdefault("MUJOCO_GL", "egl")
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args))
    except UserError as err:
        print(f"hubo-drc: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("hubo-drc: interrupted", file=sys.stderr)
        return EXIT_FAILURE


if __name__ == "__main__":
    sys.exit(main())
