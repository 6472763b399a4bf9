"""`hubo-drc supervisor`: the supervisor as its own real-time process between the requesters and hubo-daemon.

It opens (creating if missing) `hubo-ref`, `hubo-state` and its own request, answer and status
channels in shared memory, builds the robot model from the MJCF, and runs the 200 Hz loop on
absolute deadlines until SIGINT/SIGTERM or `--duration`, then prints its figures. A requester
process that dies only stops renewing its leases: its groups hold, and the robot stands.
"""

from __future__ import annotations

import argparse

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
from lowlevel.realtime import SUPERVISOR_PRIORITY, enter_realtime


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "supervisor",
        help="run the supervisor (real time, its own process)",
        description="Run the safety supervisor between motion requests and hubo-ref.",
    )
    add_prefix_argument(p)
    p.add_argument(
        "--limiter",
        choices=("ruckig", "tmp"),
        default="ruckig",
        help="joint limiter: ruckig (jerk-limited) or the thesis's trapezoidal profile",
    )
    p.add_argument("--no-ankle-balance", action="store_true", help="switch the ankle balance controller off")
    add_duration_argument(p)
    add_model_argument(p)
    add_rt_priority_argument(p, SUPERVISOR_PRIORITY)
    add_stats_argument(p)
    p.set_defaults(handler=supervisor_command)


def supervisor_command(args: argparse.Namespace) -> int:
    from lowlevel.joint_limits import read_joint_limits

    read_joint_limits(args.model)  # a file that is not the robot's MJCF is named here, before Pinocchio reads it

    from lowlevel.daemon import create_channels as create_lowlevel_channels
    from lowlevel.periodic import LoopStats, report_figures, run_periodic, stop_on_signals
    from supervisor.loop import Supervisor, SupervisorChannels, SupervisorConfig
    from supervisor.requests import ANSWERS, REQUESTS, STATUS, create_channels
    from supervisor.robot_model import RobotModel

    try:
        model = RobotModel(args.model)
    except (ValueError, RuntimeError) as err:
        raise UserError(f"--model {args.model}: Pinocchio cannot build the robot from it: {err}") from None
    ns = ShmNamespace(prefix=args.prefix)
    with channel_errors("supervisor"):
        ref, state, _ = create_lowlevel_channels(ns)
        create_channels(ns)
        channels = SupervisorChannels(ref, state, ns.open(REQUESTS), ns.open(ANSWERS), ns.open(STATUS))
    config = SupervisorConfig(limiter=args.limiter, ankle_balance=not args.no_ankle_balance)
    supervisor = Supervisor(model, channels, config)
    stop = stop_on_signals()
    scheduling = enter_realtime(args.rt_priority)
    loop = run_periodic(supervisor.step, config.period_s, stop, args.duration, stats=LoopStats())
    report_figures(
        {
            **loop.figures(),
            "refusals": supervisor.stats.refusals,
            "vetoed_references": supervisor.stats.vetoed_references,
            "held_stale": supervisor.stats.held_stale,
            "faults": supervisor.stats.faults,
            "last_fault": supervisor.stats.last_fault,
            "last_refusal": supervisor.stats.last_refusal,
            "last_veto": supervisor.stats.last_veto,
            "scheduling": scheduling.figures(),
        },
        args.stats,
    )
    return 0
