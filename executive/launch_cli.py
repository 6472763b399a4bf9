"""`hubo-drc launch MISSION`: the Hubo-Ach shape, each part its own process on the wall clock.

It starts the simulated robot (`hubo-drc sim`), hubo-daemon, the supervisor and the executive on
one fresh channel prefix, in that order (each waits for what it needs), watches them, restarts
the executive or the supervisor if it dies (each up to `--restarts` times, after
`--restart-delay`; meanwhile the supervisor, or failing it hubo-daemon, holds the robot standing),
and when the executive finishes, the budget is spent, the sim or the daemon dies, the user presses
Ctrl-C or the launcher gets SIGTERM, stops them all cleanly (SIGINT, then SIGKILL after a grace
period) and removes the channel files. launch.json names a process that failed, its exit code,
when it died and the last line of its log (a Python error's `Type: message`), and carries
hubo-daemon's deadline figures under `daemon`.

The executive writes OUT/checkpoint.json every tick; a restarted executive resumes from it. The
launcher reads it too (every watch cycle, 0.2 s) for the mission's clock and the nodes' starts:
`--kill NAME@WHEN` (repeatable) SIGKILLs process NAME once, WHEN seconds of mission time after the
executive first started or when node WHEN first starts; the simulated world follows the same file
for its disturbances (see `hubo-drc sim --mission-clock`).
Progress goes to the terminal; every process's output goes to OUT/<name>.log. It supervises
processes; it runs no robot code itself.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from executive.checkpoint import CHECKPOINT_FILE
from executive.run_args import (
    add_mission_arguments,
    check_disturbances,
    default_out_dir,
    load_checked,
    mission_node_names,
    resolve_world,
)
from lowlevel.cli_args import integer, non_negative_seconds
from lowlevel.daemon_cli import daemon_summary
from lowlevel.errors import UserError
from sim_worlds.realtime_sim import MissionClock

GRACE_S = 5.0
START_TIMEOUT_S = 60.0
WATCH_PERIOD_S = 0.2
_BOOT_ORDER = ("sim", "daemon", "supervisor", "executive")
_RESTARTED = ("supervisor", "executive")  # the sim and the daemon are the robot: without them the run ends


@dataclass(frozen=True)
class Kill:
    """Fault injection: SIGKILL `process` once, at `at_s` of mission time or when node `at_node` starts."""

    process: str
    at_s: float | None = None
    at_node: str | None = None

    def __str__(self) -> str:
        return f"{self.process}@{self.at_node if self.at_node is not None else f'{self.at_s:g}'}"


def kill_spec(text: str) -> Kill:
    """`NAME@WHEN`: NAME one of the launched processes, WHEN seconds (>= 0) or a node's name."""
    name, at, when = text.partition("@")
    if not at or not when:
        raise argparse.ArgumentTypeError(f"expected NAME@WHEN (e.g. executive@30 or supervisor@turn), got {text!r}")
    if name not in _BOOT_ORDER:
        raise argparse.ArgumentTypeError(f"{text!r}: no process {name!r}; the processes are {', '.join(_BOOT_ORDER)}")
    try:
        float(when)
    except ValueError:
        return Kill(name, at_node=when)
    return Kill(name, at_s=non_negative_seconds(when))


def kill_due(kill: Kill, clock: MissionClock) -> bool:
    if kill.at_node is not None:
        return kill.at_node in clock.started
    return clock.spent_s is not None and clock.spent_s >= kill.at_s


def restore_sigint() -> None:
    """In a child process: SIGINT back to its default action. A command started in the background of
    a shell without job control (nohup ... &, some CI runners) inherits SIGINT ignored, and Python
    then installs no KeyboardInterrupt: the child would never stop on the SIGINT it is sent."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@dataclass
class _Proc:
    name: str
    argv: list[str]
    log: Path
    popen: subprocess.Popen | None = None
    starts: int = 0
    exits: list[int] = field(default_factory=list)

    def start(self, env: dict) -> None:
        self.starts += 1
        mode = "a" if self.starts > 1 else "w"
        self.popen = subprocess.Popen(
            [sys.executable, "-m", "executive.cli", *self.argv],
            env=env,
            stdout=self.log.open(mode),
            stderr=subprocess.STDOUT,
            start_new_session=True,
            preexec_fn=restore_sigint,
        )

    def alive(self) -> bool:
        return self.popen is not None and self.popen.poll() is None

    def stop(self) -> int | None:
        if self.popen is None:
            return None
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)
            try:
                self.popen.wait(GRACE_S)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait()
        return self.popen.returncode


def last_log_line(log: Path) -> str:
    """The last non-empty line of a process's log: for a process that died of an exception, the
    error (`Type: message`) its traceback ends with."""
    try:
        with log.open("rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 4096))
            tail = f.read().decode(errors="replace")
    except OSError:
        return ""
    lines = [line.strip() for line in tail.splitlines() if line.strip()]
    return lines[-1][:300] if lines else ""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "launch",
        help="run a mission in real time: sim, daemon, supervisor, executive as processes",
        description="Start the simulated robot, hubo-daemon, the supervisor and the executive as "
        "processes on shared-memory channels; watch them; stop them cleanly.",
    )
    add_mission_arguments(p, recording=False)
    p.add_argument(
        "--restarts",
        type=integer(0, 1000),
        default=3,
        help="how often a dead executive or supervisor is restarted (default 3 each)",
    )
    p.add_argument(
        "--restart-delay",
        type=non_negative_seconds,
        default=0.5,
        metavar="S",
        help="wait S s before restarting a dead executive or supervisor (default 0.5)",
    )
    p.add_argument(
        "--kill",
        type=kill_spec,
        action="append",
        default=[],
        metavar="NAME@WHEN",
        help="fault injection, repeatable: SIGKILL NAME (executive, supervisor, daemon or sim) once, WHEN "
        "seconds of mission time after the executive first started, or when the node named WHEN starts",
    )
    p.set_defaults(handler=launch)


def _wait_for(path: Path, what: str, procs: list[_Proc]) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while not path.exists():
        dead = [p for p in procs if p.popen is not None and not p.alive()]
        if dead:
            raise UserError(f"{dead[0].name} exited with {dead[0].popen.returncode} while starting: see {dead[0].log}")
        if time.monotonic() > deadline:
            raise UserError(f"{what} did not appear within {START_TIMEOUT_S:g} s")
        time.sleep(0.1)


def launch(args: argparse.Namespace) -> int:
    if getattr(args, "rrd", None) is not None or getattr(args, "spawn", False):
        raise UserError(
            "--rrd and --spawn record a lock-step run; a real-time run writes OUT/*.log and OUT/*.json instead"
        )
    mission, _ = load_checked(args.mission)
    world, source = resolve_world(mission, args.world, args.seed)
    check_disturbances(world, mission, source)
    restarts = getattr(args, "restarts", 3)  # `hubo-drc run --realtime` has no launcher options
    restart_delay = getattr(args, "restart_delay", 0.5)
    kills: list[Kill] = list(getattr(args, "kill", []))
    nodes = mission_node_names(mission.root)
    for kill in kills:
        if kill.at_node is not None and kill.at_node not in nodes:
            raise UserError(
                f"--kill {kill}: the mission {mission.name!r} has no node {kill.at_node!r}; its nodes are {', '.join(nodes)}"
            )
    out = args.out or default_out_dir()
    out.mkdir(parents=True, exist_ok=True)
    checkpoint = out / CHECKPOINT_FILE
    checkpoint.unlink(missing_ok=True)  # a run of its own: never resumed from an earlier launch's
    world_file = out / "world.yaml"
    world_file.write_text(yaml.safe_dump(world.model_dump(mode="json"), sort_keys=False))
    prefix = f"hubo-{uuid.uuid4().hex[:8]}-"
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    budget = mission.budget_s
    argv = {
        "sim": [
            "sim",
            "--world",
            str(world_file),
            "--prefix",
            prefix,
            "--duration",
            f"{budget + 60:g}",
            "--out",
            str(out / "sim.json"),
            "--mission-clock",
            str(checkpoint),
        ],
        "daemon": ["daemon", "--prefix", prefix, "--duration", f"{budget + 60:g}", "--stats", str(out / "daemon.json")],
        "supervisor": [
            "supervisor",
            "--prefix",
            prefix,
            "--duration",
            f"{budget + 60:g}",
            "--stats",
            str(out / "supervisor.json"),
        ],
        "executive": [
            "executive",
            str(args.mission),
            "--world",
            str(world_file),
            "--prefix",
            prefix,
            "--out",
            str(out),
            "--checkpoint",
            str(checkpoint),
            "--resume",
        ],
    }
    procs = {name: _Proc(name, argv[name], out / f"{name}.log") for name in _BOOT_ORDER}
    shm = Path("/dev/shm")
    stop_requested: list[str | None] = [None]
    names = {signal.SIGINT: "Ctrl-C", signal.SIGTERM: "SIGTERM"}

    def on_signal(signum: int, _frame) -> None:
        stop_requested[0] = stop_requested[0] or names[signal.Signals(signum)]

    previous = {sig: signal.signal(sig, on_signal) for sig in names}
    failed: dict | None = None
    killed: list[dict] = []  # what --kill did
    deaths: list[dict] = []  # every death of a restarted process (killed or not)
    progress = sys.stderr.isatty()
    started = time.monotonic()
    outcome, reason = "aborted", ""
    try:
        procs["sim"].start(env)
        _wait_for(shm / f"{prefix}simcan-hubo-lower", "the simulated boards' bus", list(procs.values()))
        procs["daemon"].start(env)
        _wait_for(shm / f"{prefix}hubo-state", "hubo-state", list(procs.values()))
        procs["supervisor"].start(env)
        _wait_for(shm / f"{prefix}supervisor-requests", "the supervisor's channels", list(procs.values()))
        procs["executive"].start(env)
        watch = MissionClock(checkpoint)
        pending = list(kills)
        down_since: dict[str, float] = {}
        print(f"launch: {mission.name} in {world.name} ({source}); logs in {out}", file=sys.stderr)
        while True:
            time.sleep(WATCH_PERIOD_S)
            now = time.monotonic() - started
            watch.poll()
            for kill in [k for k in pending if kill_due(k, watch)]:
                pending.remove(kill)
                victim = procs[kill.process]
                if victim.alive():
                    victim.popen.kill()
                    killed.append({"process": kill.process, "when": str(kill), "time_s": round(now, 2)})
                    print(f"launch: --kill {kill}: SIGKILLed {kill.process} at {now:.1f} s", file=sys.stderr)
            if stop_requested[0]:
                outcome, reason = "aborted", f"interrupted ({stop_requested[0]})"
                break
            if now > budget + 30.0:
                outcome, reason = "aborted", f"the mission's budget of {budget:g} s is spent"
                break
            others = [p for n, p in procs.items() if n not in _RESTARTED and not p.alive()]
            if others:
                dead = others[0]
                failed = {
                    "process": dead.name,
                    "exit_code": dead.popen.returncode,
                    "time_s": round(now, 2),
                    "error": last_log_line(dead.log),
                }
                outcome, reason = (
                    "failure",
                    f"{dead.name} exited with {dead.popen.returncode} at {now:.1f} s: {failed['error']} "
                    f"(see {dead.log}); everything else was stopped",
                )
                break
            ex = procs["executive"]
            if not ex.alive() and ex.name not in down_since:
                code = ex.popen.returncode
                if code in (0, 1):
                    ex.exits.append(code)
                    outcome = "success" if code == 0 else "failure"
                    reason = "the executive finished"
                    break
            gave_up = None
            for name in _RESTARTED:
                proc = procs[name]
                if proc.alive():
                    continue
                if name not in down_since:
                    down_since[name] = now
                    proc.exits.append(proc.popen.returncode)
                    deaths.append({"process": name, "exit_code": proc.popen.returncode, "time_s": round(now, 2)})
                    if proc.starts > restarts:
                        gave_up = proc
                        break
                    print(f"launch: {name} exited with {proc.popen.returncode}: restarting it", file=sys.stderr)
                if now - down_since[name] >= restart_delay:
                    del down_since[name]
                    proc.start(env)
                    next(d for d in reversed(deaths) if d["process"] == name)["restarted_s"] = round(now, 2)
            if gave_up is not None:
                code = gave_up.exits[-1]
                failed = {
                    "process": gave_up.name,
                    "exit_code": code,
                    "time_s": round(now, 2),
                    "error": last_log_line(gave_up.log),
                }
                outcome, reason = (
                    "failure",
                    f"the {gave_up.name} died {gave_up.starts} times (last exit {code} at {now:.1f} s: {failed['error']})",
                )
                break
            if progress:
                states = " ".join(f"{n}:{'up' if p.alive() else 'down'}" for n, p in procs.items())
                sys.stderr.write(f"\rlaunch: {now:6.1f} s  {states}   ")
                sys.stderr.flush()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        codes = {name: procs[name].stop() for name in reversed(_BOOT_ORDER)}
        for f in shm.glob(f"{prefix}*"):
            f.unlink(missing_ok=True)
    if progress:
        sys.stderr.write("\n")
    executive_result = out / "result.json"
    detail = json.loads(executive_result.read_text()) if executive_result.exists() else {}
    sim = json.loads((out / "sim.json").read_text()) if (out / "sim.json").exists() else {}
    if detail.get("failures"):  # the executive stopped safely because one of its parts raised
        outcome = "aborted"
        failed = {
            "process": "executive",
            "exit_code": procs["executive"].exits[-1] if procs["executive"].exits else None,
            "error": detail["failures"][0],
        }
    if sim.get("fell"):
        outcome, reason = "failure", f"the robot fell: {sim.get('fall')}"
    # The executive's own account when it ended the run; the launcher's when it stopped it.
    own = detail.get("reason") or reason if reason == "the executive finished" else reason
    summary = {
        "outcome": outcome,
        "reason": own,
        "mission": mission.name,
        "world": source,
        "wall_time_s": round(time.monotonic() - started, 2),
        "fell": bool(sim.get("fell")),
        "executive_starts": procs["executive"].starts,
        "executive_exits": procs["executive"].exits,
        "supervisor_starts": procs["supervisor"].starts,
        "kills": killed,
        "deaths": deaths,
        "exit_codes": codes,
        "failed_process": failed,
        "prefix": prefix,
        "sim": sim,
        "daemon": daemon_summary(out / "daemon.json"),
    }
    (out / "launch.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"{outcome}: {summary['reason']} (executive started {procs['executive'].starts}x); see {out}")
    return 0 if outcome == "success" else 1
