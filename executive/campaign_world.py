"""One campaign world in its own process: the job it is given, the process's main, and its launcher.

`python -m executive.campaign_world` reads a `WorldJob` (JSON) on standard input and runs its
mission on its world in lock-step, leaving `result.json` and the recording in the job's directory,
exactly as `hubo-drc run` does. `run_world_process` starts that process from a campaign (the local
pool's threads and a Ray task alike), waits for it, and returns what it left, including how it
died when it crashed. Neither judges the run (see executive.judge) nor knows about the others.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict

from sim_worlds.world_file import World

STDERR_TAIL_LINES = 40
STOP_GRACE_S = 5.0  # a stopped world process gets this long to end before it is killed
_POLL_S = 0.5


class WorldJob(BaseModel):
    """What a world process needs: crosses the process (and, with Ray, the machine) boundary as JSON."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    id: str
    source: str
    world: World
    mission: str  # absolute path of the mission file (the same checkout on every machine)
    out_dir: str


@dataclass(frozen=True)
class WorldRun:
    """What a world process left: its exit code, its stderr's tail, its result (None when it crashed)."""

    returncode: int | None
    stderr_tail: str
    result: dict[str, Any] | None
    host: str
    wall_s: float


class WorldStopped(Exception):
    """The campaign stopped this world before it ended (Ctrl-C): it is not judged, and runs again on resume."""


def run_world_process(
    job: WorldJob, stop: threading.Event | None = None, on_start: Callable[[int], None] | None = None
) -> WorldRun:
    """Run the job in a fresh Python process (in its own session: a Ctrl-C reaches the campaign only)."""
    out = Path(job.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stderr_path = out / "stderr.txt"
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    t0 = time.monotonic()
    with stderr_path.open("wb") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "executive.campaign_world"],
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            stderr=err,
            env=env,
            start_new_session=True,
        )
        try:
            if on_start is not None:
                on_start(proc.pid)
            try:
                proc.stdin.write(job.model_dump_json().encode())
                proc.stdin.close()
            except BrokenPipeError:
                pass  # it died before reading its job: its exit code below says how
            while True:
                try:
                    proc.wait(timeout=_POLL_S)
                    break
                except subprocess.TimeoutExpired:
                    if stop is not None and stop.is_set():
                        raise WorldStopped(job.id) from None
        except BaseException:
            _end(proc)
            raise
    tail = "\n".join(stderr_path.read_text(errors="replace").splitlines()[-STDERR_TAIL_LINES:])
    result_path = out / "result.json"
    result = json.loads(result_path.read_text()) if proc.returncode == 0 and result_path.exists() else None
    if result is not None and result.get("interrupted"):
        raise WorldStopped(job.id)  # someone else's Ctrl-C reached it: a stopped run, not a judged one
    return WorldRun(proc.returncode, tail, result, socket.gethostname(), round(time.monotonic() - t0, 2))


def _end(proc: subprocess.Popen) -> None:
    if proc.poll() is not None:
        return
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=STOP_GRACE_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def main() -> int:
    from executive.mission_run import RunOptions, run_mission
    from executive.run_cli import load_checked
    from lowlevel.errors import UserError

    job = WorldJob.model_validate_json(sys.stdin.read())
    try:
        mission, registry = load_checked(Path(job.mission))
    except UserError as err:
        print(f"hubo-drc campaign world {job.id}: error: {err}", file=sys.stderr)
        return 2
    run_mission(mission, registry, job.world, job.source, RunOptions(Path(job.out_dir)))
    return 0


if __name__ == "__main__":
    os.environ.setdefault("MUJOCO_GL", "egl")
    sys.exit(main())
