"""`hubo-drc daemon`: hubo-daemon as its own real-time process on the shared-memory channels and buses.

It creates `hubo-ref`, `hubo-state` and `hubo-board-cmd` (owner-only) if they are missing, joins the
two CAN buses (`hubosim` over shared memory, or any python-can interface by configuration), runs
the 200 Hz loop with absolute-deadline sleeps until SIGINT/SIGTERM or `--duration`, then prints
its figures as JSON (and to `--stats` FILE): cycles against the 200 Hz deadlines, late cycles (woke
over 1 ms after the deadline), missed deadlines, wake-up jitter p99/max, lost replies, commands.
It only parses arguments and wires; the loop is `lowlevel.daemon`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from lowlevel.channel import ShmNamespace
from lowlevel.cli_args import (
    add_duration_argument,
    add_model_argument,
    add_prefix_argument,
    add_rt_priority_argument,
    add_stats_argument,
    channel_errors,
)
from lowlevel.errors import UserError
from lowlevel.realtime import DAEMON_PRIORITY, enter_realtime

#: The daemon's real-time figures a launcher reports (`launch.json` under `daemon`).
SUMMARY_FIELDS = ("cycles", "expected_cycles", "late_cycles", "jitter_p99_ms", "missed_deadlines", "scheduling")


def daemon_summary(stats_file: Path) -> dict[str, object] | None:
    """The daemon's deadline figures from the file its `--stats` wrote when it stopped; None when it
    wrote none (it was killed, or never started)."""
    try:
        figures = json.loads(stats_file.read_text())
    except (OSError, ValueError):
        return None
    return {k: figures[k] for k in SUMMARY_FIELDS if k in figures}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "daemon",
        help="run hubo-daemon (real time, its own process)",
        description="Run hubo-daemon on the shared-memory channels until stopped.",
    )
    add_prefix_argument(p)
    p.add_argument("--interface", default="hubosim", help="python-can interface of the buses (default hubosim)")
    add_duration_argument(p)
    add_model_argument(p)
    add_rt_priority_argument(p, DAEMON_PRIORITY)
    add_stats_argument(p)
    p.set_defaults(handler=daemon_command)


def daemon_command(args: argparse.Namespace) -> int:
    from lowlevel.joint_limits import read_joint_limits

    limits = read_joint_limits(args.model)

    import can

    from lowlevel import board_map as bm
    from lowlevel.daemon import DaemonConfig, HuboDaemon, create_channels
    from lowlevel.periodic import report_figures, stop_on_signals

    if args.interface not in can.interfaces.VALID_INTERFACES:
        raise UserError(
            f"daemon: --interface {args.interface!r} is not a python-can interface; known: "
            f"{', '.join(sorted(can.interfaces.VALID_INTERFACES))}"
        )
    with channel_errors("daemon"):
        ref, state, cmd = create_channels(ShmNamespace(prefix=args.prefix))
    kwargs = {"shm_prefix": args.prefix} if args.interface == "hubosim" else {}
    try:
        buses = {i: can.Bus(interface=args.interface, channel=name, **kwargs) for i, name in enumerate(bm.BUS_NAMES)}
    except (can.CanError, ValueError, ImportError, OSError) as err:
        raise UserError(f"daemon: cannot open the CAN buses with interface {args.interface!r}: {err}") from None
    try:
        daemon = HuboDaemon(buses, ref, state, cmd, limits, DaemonConfig())
        stop = stop_on_signals()
        scheduling = enter_realtime(args.rt_priority, lock_memory=True)
        daemon.run(stop, duration_s=args.duration)
    finally:
        for bus in buses.values():
            bus.shutdown()
    figures = {
        **daemon.loop.figures(),
        "cycles": daemon.cycles,
        "lost_replies": {f"0x{n:02X}": h.lost_replies for n, h in daemon.health.items() if h.lost_replies},
        "silent_boards": [f"0x{n:02X}" for n, h in daemon.health.items() if h.silent],
        "stale_ref_cycles": daemon.filter.stats.stale_cycles,
        "commands": [vars(c) for c in daemon.commands],
        "scheduling": scheduling.figures(),
    }
    report_figures(figures, args.stats)
    return 0
