"""The `hubo-drc` command line: one argparse tree whose subcommands each layer contributes.

Each subcommand module exposes `register(subparsers)`; this module only wires them, imports just
the module of the command being run (so `hubo-drc ach ls` never loads the simulator), turns a
user's mistake (`UserError`, a bad argument) into one line and exit code 2, and ends quietly when
its output goes to a pipe that was closed. It must not hold any command's logic.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
from collections.abc import Sequence
from typing import NoReturn

from lowlevel.errors import UserError

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2
# What a shell reports for a process ended by SIGPIPE (128 + 13): the reader stopped reading.
EXIT_CLOSED_PIPE = 128 + signal.SIGPIPE

#: Each command and the module whose `register` adds it, in the order `--help` lists them.
COMMAND_MODULES: dict[str, str] = {
    "run": "executive.run_cli",
    "validate": "executive.validate_cli",
    "nodes": "executive.validate_cli",
    "schema": "executive.validate_cli",
    "launch": "executive.launch_cli",
    "campaign": "executive.campaign_cli",
    "executive": "executive.process",
    "world": "sim_worlds.world_cli",
    "ach": "lowlevel.ach_cli",
    "sim": "sim_worlds.realtime_sim",
    "daemon": "lowlevel.daemon_cli",
    "console": "lowlevel.console",
    "supervisor": "supervisor.process",
    "mocap": "executive.mocap_cli",
}


class CommandParser(argparse.ArgumentParser):
    """An argparse parser whose usage errors are one line naming the command, with exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def _command_of(argv: Sequence[str]) -> str | None:
    """The subcommand named on the command line (the first word that is not an option)."""
    return next((word for word in argv if not word.startswith("-")), None)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser with `command`'s subcommand only, or with every subcommand for help and typos."""
    parser = CommandParser(
        prog="hubo-drc",
        description="Autonomous DRC valve task on a simulated Hubo2+ humanoid.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    wanted = [COMMAND_MODULES[command]] if command in COMMAND_MODULES else COMMAND_MODULES.values()
    for module in dict.fromkeys(wanted):
        importlib.import_module(module).register(sub)
    return parser


def _print_user_error(err: UserError) -> None:
    # A config file's errors carry one line per problem; a single problem is shown as its line.
    problems = getattr(err, "problems", None)
    text = problems[0] if isinstance(problems, list) and len(problems) == 1 else str(err)
    print(f"hubo-drc: error: {text}", file=sys.stderr)


def _silence_closed_stdout() -> None:
    # Python would report the failed flush of the remaining output at exit: point stdout at
    # /dev/null so nothing more is written to the closed pipe.
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)


def main(argv: Sequence[str] | None = None) -> int:
    # Off-screen CPU rendering unless the user chose otherwise: the camera must work headless.
    os.environ.setdefault("MUJOCO_GL", "egl")
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        try:
            args = build_parser(_command_of(argv)).parse_args(argv)
        except SystemExit as done:  # --help, or a usage error argparse has already reported
            return int(done.code or 0)
        code = int(args.handler(args))
        sys.stdout.flush()
        return code
    except UserError as err:
        _print_user_error(err)
        return EXIT_USAGE
    except BrokenPipeError:
        _silence_closed_stdout()
        return EXIT_CLOSED_PIPE
    except KeyboardInterrupt:
        print("hubo-drc: interrupted", file=sys.stderr)
        return EXIT_FAILURE


if __name__ == "__main__":
    sys.exit(main())
