"""`hubo-drc launch MISSION`: the Hubo-Ach shape, each part its own process on the wall clock.

It starts the simulated robot (`hubo-drc sim`), hubo-daemon, the supervisor and the executive on
one fresh channel prefix, in that order (each waits for what it needs), watches them, restarts
the executive if it dies (up to `--restarts` times; meanwhile the supervisor holds the robot
standing), and when the executive finishes, the budget is spent, the user presses Ctrl-C or the
launcher gets SIGTERM, stops them all cleanly (SIGINT, then SIGKILL after a grace period) and
removes the channel files. launch.json names a process that failed, its exit code and the last
line of its log (a Python error's `Type: message`), and carries hubo-daemon's deadline figures under `daemon`.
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

from executive.run_args import add_mission_arguments, default_out_dir, load_checked, resolve_world
from lowlevel.cli_args import integer, non_negative_seconds
from lowlevel.daemon_cli import daemon_summary
from lowlevel.errors import UserError

GRACE_S = 5.0
START_TIMEOUT_S = 60.0
_BOOT_ORDER = ("sim", "daemon", "supervisor", "executive")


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
        "--restarts", type=integer(0, 1000), default=3, help="how often a dead executive is restarted (default 3)"
    )
    p.add_argument(
        "--kill-executive-after",
        type=non_negative_seconds,
        metavar="S",
        help="fault injection: SIGKILL the executive once, S s after it started",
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
    restarts = getattr(args, "restarts", 3)  # `hubo-drc run --realtime` has no launcher options
    kill_after = getattr(args, "kill_executive_after", None)
    out = args.out or default_out_dir()
    out.mkdir(parents=True, exist_ok=True)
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
        exec_started, killed_once = time.monotonic(), False
        print(f"launch: {mission.name} in {world.name} ({source}); logs in {out}", file=sys.stderr)
        while True:
            time.sleep(0.2)
            now = time.monotonic() - started
            ex = procs["executive"]
            if (
                kill_after is not None
                and not killed_once
                and time.monotonic() - exec_started >= kill_after
                and ex.alive()
            ):
                ex.popen.kill()
                killed_once = True
            if stop_requested[0]:
                outcome, reason = "aborted", f"interrupted ({stop_requested[0]})"
                break
            if now > budget + 30.0:
                outcome, reason = "aborted", f"the mission's budget of {budget:g} s is spent"
                break
            others = [p for n, p in procs.items() if n != "executive" and not p.alive()]
            if others:
                dead = others[0]
                failed = {"process": dead.name, "exit_code": dead.popen.returncode, "error": last_log_line(dead.log)}
                outcome, reason = (
                    "failure",
                    f"{dead.name} exited with {dead.popen.returncode}: {failed['error']} (see {dead.log})",
                )
                break
            if not ex.alive():
                code = ex.popen.returncode
                ex.exits.append(code)
                if code in (0, 1):
                    outcome = "success" if code == 0 else "failure"
                    reason = "the executive finished"
                    break
                if ex.starts > restarts:
                    failed = {"process": ex.name, "exit_code": code, "error": last_log_line(ex.log)}
                    outcome, reason = (
                        "failure",
                        f"the executive died {ex.starts} times (last exit {code}: {failed['error']})",
                    )
                    break
                print(f"launch: executive exited with {code}: restarting it", file=sys.stderr)
                ex.start(env)
                exec_started = time.monotonic()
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
        "exit_codes": codes,
        "failed_process": failed,
        "prefix": prefix,
        "sim": sim,
        "daemon": daemon_summary(out / "daemon.json"),
    }
    (out / "launch.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"{outcome}: {summary['reason']} (executive started {procs['executive'].starts}x); see {out}")
    return 0 if outcome == "success" else 1
