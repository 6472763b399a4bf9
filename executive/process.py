"""`hubo-drc executive MISSION`: the executive as its own real-time process, joined to the rest by channels.

It checks the mission, opens the shared-memory channels the supervisor and the simulated camera
created (waiting for them a while), and runs one 200 Hz loop on the wall clock: the walker every
cycle, perception at its period, the tree at the mission's tick rate. SIGINT/SIGTERM, the
mission's budget or the end of the tree stop it; a stop halts the tree (the skills release their
groups) and the supervisor holds the robot. If this process dies instead, its leases expire and
the supervisor holds the robot standing just the same. It writes result.json when given --out.

With `--checkpoint FILE` it writes the checkpoint (executive.checkpoint) after every tick of the
tree, on a thread of its own so the 200 Hz loop never waits on the disk; with `--resume` too it
first carries on from that file when there is one and its mission had not ended (the finished
nodes not run again, the odometry and blackboard restored, the turn cut to what remains): what
`hubo-drc launch` does when it restarts a dead executive.

An exception in a part of the loop (walker, perception, the executive) stops the loop as a
signal would: the tree is halted, so the skills release their groups and the supervisor holds,
the outcome is `aborted` with the part and the error as the reason, and its traceback goes to
OUT/error.txt; the process exits 1 with a one-line message, not a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import traceback
from pathlib import Path

from executive.run_args import add_mission_arguments, load_checked, resolve_world
from lowlevel.channel import ShmNamespace
from lowlevel.cli_args import DEFAULT_MODEL, add_prefix_argument, output_file
from lowlevel.errors import UserError

CHANNEL_WAIT_S = 20.0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "executive",
        help="run a mission's executive (real time, its own process)",
        description="Run a mission's behaviour tree on the wall clock against the shared-memory "
        "channels of a running supervisor and simulated (or real) robot.",
    )
    add_mission_arguments(
        p,
        default_mission=False,
        recording=False,
        out_help="write result.json into this directory (default: none written)",
    )
    add_prefix_argument(p)
    p.add_argument("--checkpoint", type=output_file, metavar="FILE", help="write the checkpoint here every tick")
    p.add_argument(
        "--resume",
        action="store_true",
        help="carry on from --checkpoint FILE when it holds an unfinished run of this mission",
    )
    p.set_defaults(handler=executive_command)


def _resume_plan(args: argparse.Namespace, mission):
    """The plan to carry on from --checkpoint with --resume, or None (no checkpoint yet, or a finished one)."""
    from executive.checkpoint import load_checkpoint
    from executive.checkpoint_resume import resume_plan

    if not args.resume:
        return None
    if args.checkpoint is None:
        raise UserError("--resume needs --checkpoint FILE: the checkpoint to carry on from")
    if not args.checkpoint.exists():
        return None
    checkpoint = load_checkpoint(args.checkpoint)
    if checkpoint.done:
        return None
    return resume_plan(mission, Path(args.mission), checkpoint, str(args.checkpoint))


def wait_for_channels(ns: ShmNamespace, names: tuple[str, ...], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    missing = list(names)
    while missing and time.monotonic() < deadline:
        missing = [n for n in missing if not Path(ns.path(n)).exists()]
        if missing:
            time.sleep(0.1)
    if missing:
        raise UserError(
            f"channels {', '.join(missing)} do not exist after {timeout_s:g} s: "
            f"start the sim, daemon and supervisor first (or use `hubo-drc launch`)"
        )


def executive_command(args: argparse.Namespace) -> int:
    from executive.checkpoint_resume import Checkpointer, restore_blackboard
    from executive.executive import Executive, Transition
    from executive.sim_session import CONTROL_PERIOD_S, valve_target
    from executive.tree import BuildContext, build_tree
    from lowlevel.messages import HUBO_STATE
    from lowlevel.periodic import LoopStats, run_periodic, stop_on_signals
    from motion.footsteps import Stance
    from skills.context import build_context
    from supervisor.requests import REQUESTS
    from supervisor.robot_model import RobotModel

    mission, registry = load_checked(args.mission)
    world, source = resolve_world(mission, args.world, args.seed)
    plan = _resume_plan(args, mission)
    prior = plan.checkpoint if plan is not None else None
    ns = ShmNamespace(prefix=args.prefix)
    wait_for_channels(ns, (HUBO_STATE, REQUESTS, "camera-head", "camera-head-request"), CHANNEL_WAIT_S)
    start = time.monotonic()
    clock = lambda: time.monotonic() - start  # noqa: E731
    events: list[dict] = []

    def log(level: str, message: str) -> None:
        events.append({"t": round(clock(), 3), "level": level, "message": message})
        print(f"[{clock():7.2f} s] {level}: {message}", file=sys.stderr, flush=True)

    def on_transition(t: Transition) -> None:
        if t.new in ("SUCCESS", "FAILURE"):
            log("INFO", f"{t.node}: {t.new.lower()}" + (f" ({t.message})" if t.message else ""))

    ctx = build_context(RobotModel(DEFAULT_MODEL), ns, valve_target(world), clock, log)
    if prior is not None:
        restore_blackboard(mission, plan)
        if prior.odometry is not None:
            ctx.odometry.set_stance(Stance(*prior.odometry))
        log(
            "INFO",
            f"resuming from {args.checkpoint} (start {prior.starts + 1}): {prior.spent_s:.1f} s spent, "
            f"{prior.turned_deg:.0f} deg turned, finished: {', '.join(plan.finished) or 'nothing'}",
        )
    root = build_tree(mission, registry, BuildContext(clock=clock, services={"skills": ctx}), plan)
    executive = Executive(root, mission.budget_s, clock, on_transition=on_transition, prior=prior)
    checkpointer = None
    if args.checkpoint is not None:
        checkpointer = Checkpointer(
            args.checkpoint,
            mission,
            Path(args.mission),
            world.model_dump(mode="json"),
            source,
            executive,
            ctx.odometry,
            prior,
        )
    stop = stop_on_signals()
    perception_every = max(1, round(ctx.perception.period_s / CONTROL_PERIOD_S))
    tick_every = max(1, round(1.0 / mission.tick_hz / CONTROL_PERIOD_S))
    cycle = [0]
    failure: list[tuple[str, str]] = []  # (reason, traceback) of the part that raised

    def step(_: float) -> None:
        now = clock()
        part = "walker"
        try:
            ctx.walker.step(now)
            part = "stream player"
            ctx.player.step(now)
            if cycle[0] % perception_every == 0:
                part = "perception"
                ctx.perception.step(now)
            if cycle[0] % tick_every == 0:
                part = "executive"
                executive.step(now)
                if checkpointer is not None:
                    part = "checkpoint"
                    checkpointer.step(now)
        except Exception as err:  # the process stops safely, as on a signal, and says why
            failure.append((f"{part} failed at {now:.3f} s: {type(err).__name__}: {err}", traceback.format_exc()))
            stop.set()
            return
        cycle[0] += 1
        if executive.done:
            stop.set()

    log("INFO", f"mission {mission.name!r}: budget {mission.budget_s:g} s, {mission.tick_hz:g} Hz")
    loop = run_periodic(step, CONTROL_PERIOD_S, stop, stats=LoopStats())
    if failure and executive.tree_error is None:
        try:
            executive.stop(failure[0][0], clock())
        except Exception as err:
            failure.append(
                (f"executive failed at {clock():.3f} s: {type(err).__name__}: {err}", traceback.format_exc())
            )
    elif not executive.done:
        executive.stop("stopped by a signal", clock())
    if checkpointer is not None:
        # a run the tree or its budget ended is done; one stopped by a signal or a failure keeps its
        # last tick's checkpoint, to be resumed
        ended = not failure and executive.result.reason != "stopped by a signal"
        try:
            checkpointer.close(clock() if ended else None)
        except Exception as err:
            failure.append((f"checkpoint failed: {type(err).__name__}: {err}", traceback.format_exc()))
    if executive.tree_error is not None:
        e = executive.tree_error
        failure.append((f"{e.node} failed at {executive.result.end_s:.3f} s: {e.error}", e.traceback))
    outcome, reason = executive.result.outcome, executive.result.reason
    if failure and outcome != "aborted":
        outcome, reason = "aborted", failure[0][0]
    log("INFO" if outcome == "success" else "ERROR", f"{outcome}: {reason}")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        extra = {}
        if failure:
            (args.out / "error.txt").write_text("\n".join(f"{why}\n{tb}" for why, tb in failure))
            extra = {"failures": [why for why, _ in failure], "error_file": str(args.out / "error.txt")}
        (args.out / "result.json").write_text(
            json.dumps(
                {
                    "outcome": outcome,
                    "reason": reason,
                    "mission": mission.name,
                    "wall_time_s": round(clock(), 3),
                    "loop": loop.figures(),
                    "nodes": executive.node_report(),
                    "resumed": None
                    if prior is None
                    else {"starts": prior.starts + 1, "spent_before_s": round(prior.spent_s, 3)},
                    "history": executive.history_json(),
                    "events": events,
                    **extra,
                },
                indent=2,
            )
            + "\n"
        )
    return 0 if outcome == "success" else 1
