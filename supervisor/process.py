"""`hubo-drc supervisor`: the supervisor as its own real-time process between the requesters and hubo-daemon.

It opens (creating if missing) `hubo-ref`, `hubo-state` and its own request, answer and status
channels in shared memory, builds the robot model from the MJCF, and runs the 200 Hz loop on
absolute deadlines until SIGINT/SIGTERM or `--duration`, then prints its figures. A requester
process that dies only stops renewing its leases: its groups hold, and the robot stands.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from lowlevel.channel import DEFAULT_PREFIX, ShmNamespace
from lowlevel.daemon import create_channels as create_lowlevel_channels
from lowlevel.errors import UserError
from lowlevel.periodic import LoopStats, report_figures, run_periodic, stop_on_signals
from supervisor.loop import Supervisor, SupervisorChannels, SupervisorConfig
from supervisor.requests import ANSWERS, REQUESTS, STATUS, create_channels
from supervisor.robot_model import RobotModel

DEFAULT_MODEL = Path(__file__).resolve().parents[1] / "sim_worlds" / "robots" / "hubo2plus.xml"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("supervisor", help="run the supervisor (real time, its own process)",
                       description="Run the safety supervisor between motion requests and hubo-ref.")
    p.add_argument("--prefix", default=DEFAULT_PREFIX, help=f"channel file prefix (default {DEFAULT_PREFIX})")
    p.add_argument("--limiter", choices=("ruckig", "tmp"), default="ruckig",
                   help="joint limiter: ruckig (jerk-limited) or the thesis's trapezoidal profile")
    p.add_argument("--no-ankle-balance", action="store_true", help="switch the ankle balance controller off")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    p.add_argument("--model", type=Path, default=DEFAULT_MODEL, help="robot MJCF")
    p.add_argument("--stats", type=Path, help="also write the figures as JSON to this file")
    p.set_defaults(handler=supervisor_command)


def supervisor_command(args: argparse.Namespace) -> int:
    if args.duration is not None and args.duration <= 0:
        raise UserError(f"--duration must be positive, got {args.duration}")
    if not args.model.is_file():
        raise UserError(f"--model {args.model}: no such file")
    ns = ShmNamespace(prefix=args.prefix)
    ref, state, _ = create_lowlevel_channels(ns)
    create_channels(ns)
    channels = SupervisorChannels(ref, state, ns.open(REQUESTS), ns.open(ANSWERS), ns.open(STATUS))
    config = SupervisorConfig(limiter=args.limiter, ankle_balance=not args.no_ankle_balance)
    supervisor = Supervisor(RobotModel(args.model), channels, config)
    stop = stop_on_signals()
    loop = run_periodic(supervisor.step, config.period_s, stop, args.duration, stats=LoopStats())
    report_figures({**loop.figures(), "refusals": supervisor.stats.refusals,
                    "vetoed_references": supervisor.stats.vetoed_references,
                    "held_stale": supervisor.stats.held_stale, "faults": supervisor.stats.faults,
                    "last_fault": supervisor.stats.last_fault, "last_refusal": supervisor.stats.last_refusal,
                    "last_veto": supervisor.stats.last_veto}, args.stats)
    return 0
