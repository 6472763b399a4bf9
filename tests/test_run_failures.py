"""A run is never lost: whatever raises inside a lock-step run, or stops it (SIGTERM), the mission
ends `aborted` with a reason naming the component and the error, the robot is held standing,
and result.json, error.txt and a recording `rerun rrd verify` accepts are written.

Faults are injected into the real components of a real run (a method of one part made to raise
after some calls), not mocked.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from executive.executive import Executive
from executive.mission import mission_from_text
from executive.mission_run import HOLD_AFTER_STOP_S, RunOptions, run_mission
from executive.run_cli import resolve_world
from executive.run_views import StateView
from executive.validate_cli import default_registry
from perception.valve_detector import ValveDetector
from sim_worlds.boards import BoardRack
from skills.find_valve import FindValve
from supervisor.loop import Supervisor

REPO = Path(__file__).resolve().parents[1]
RERUN = Path(sys.executable).parent / "rerun"
STAND = "  action: {wait: , name: stand_still, params: {duration: 3 s}}\n"
LOOK = "  skill: {find_valve: , name: look}\n"


def _mission(tree: str):
    registry = default_registry()
    text = (
        f"schema_version: 1\nname: t\nworld: {REPO}/sim_worlds/worlds/valve_wheel.yaml\ntick_hz: 20\n"
        f"budget: 1 min\nblackboard:\n  valve: {{type: valve_estimate, doc: the valve found}}\ntree:\n{tree}"
    )
    return mission_from_text(text, registry), registry


def raise_after(monkeypatch, cls: type, method: str, calls: int, error: Exception) -> None:
    """Fault injection: `cls.method` works `calls` times, then raises `error` every time."""
    real = getattr(cls, method)
    count = [0]

    def faulty(self, *args, **kwargs):
        count[0] += 1
        if count[0] > calls:
            raise error
        return real(self, *args, **kwargs)

    monkeypatch.setattr(cls, method, faulty)


def verify_recording(path: Path) -> None:
    done = subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr


LAYERS = {
    # layer: (class, method, calls before it raises, tree, what the reason names)
    "perception": (ValveDetector, "detect", 2, STAND, "perception failed at"),
    "skill": (FindValve, "on_tick", 5, LOOK, "look (find_valve) raised"),
    "supervisor": (Supervisor, "step", 200, STAND, "supervisor failed at"),
    "board": (BoardRack, "service", 1500, STAND, "boards-"),
    "recorder": (StateView, "step", 20, STAND, "state_view failed at"),
    "executive": (Executive, "_record", 15, STAND, "executive failed at"),
}


@pytest.mark.parametrize("layer", list(LAYERS))
def test_an_exception_in_any_layer_aborts_the_run_safely_and_keeps_everything(layer, monkeypatch, tmp_path):
    cls, method, calls, tree, names = LAYERS[layer]
    raise_after(monkeypatch, cls, method, calls, np.linalg.LinAlgError(f"Singular matrix (injected in {layer})"))
    mission, registry = _mission(tree)
    world, source = resolve_world(mission, None, None)
    returned = run_mission(mission, registry, world, source, RunOptions(tmp_path))
    monkeypatch.undo()
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["outcome"] == "aborted" == returned.outcome
    assert names in result["reason"] and f"LinAlgError: Singular matrix (injected in {layer})" in result["reason"]
    failure = result["failures"][0]
    assert failure["error"] == f"LinAlgError: Singular matrix (injected in {layer})"
    errors = (tmp_path / "error.txt").read_text()
    assert errors.startswith(f"{failure['component']} failed at") and "Traceback (most recent call last)" in errors
    assert errors.rstrip().endswith(f"LinAlgError: Singular matrix (injected in {layer})")
    # Held standing for the hold period after the failure (the physics never failed here).
    assert result["fell"] is False
    assert result["sim_time_s"] >= failure["time_s"] + HOLD_AFTER_STOP_S - 0.01
    verify_recording(tmp_path / "recording.rrd")


def test_a_run_stopped_by_sigterm_leaves_its_result_and_recording(tmp_path):
    out = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.Popen(
        [sys.executable, "-m", "executive.cli", "run", str(REPO / "missions/stand.yaml"), "--out", str(out)],
        env=env,
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while not (out / "recording.rrd").exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
        time.sleep(3.0)  # into the run
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, stderr
    assert "Traceback" not in stderr
    result = json.loads((out / "result.json").read_text())
    assert result["outcome"] == "aborted" and result["reason"] == "interrupted (SIGTERM)"
    assert result["interrupted"] is True and result["fell"] is False
    assert "aborted: interrupted (SIGTERM)" in stdout
    verify_recording(out / "recording.rrd")


@pytest.mark.slow
def test_sigterm_to_launch_stops_every_process_and_says_so(tmp_path):
    """`hubo-drc launch` sent SIGTERM (as a service manager stops it): every process stopped, the
    channels removed, launch.json and the executive's result written, the robot standing."""
    mission = tmp_path / "stand.yaml"
    mission.write_text(
        f"schema_version: 1\nname: stand\nworld: {REPO}/sim_worlds/worlds/valve_wheel.yaml\n"
        "budget: 1 min\ntree:\n  action: {wait: , params: {duration: 60 s}}\n"
    )
    out = tmp_path / "launch"
    proc = subprocess.Popen(
        [sys.executable, "-m", "executive.cli", "launch", str(mission), "--out", str(out)],
        cwd=REPO,
        env=dict(os.environ, MUJOCO_GL="egl"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 180
        log = out / "executive.log"
        while (
            time.monotonic() < deadline
            and proc.poll() is None
            and not (log.exists() and "mission 'stand'" in log.read_text())
        ):
            time.sleep(0.5)
        time.sleep(2.0)
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, stdout + stderr
    summary = json.loads((out / "launch.json").read_text())
    assert summary["outcome"] == "aborted" and summary["reason"] == "interrupted (SIGTERM)"
    assert summary["fell"] is False and summary["failed_process"] is None
    assert all(code is not None for code in summary["exit_codes"].values())  # every process ended
    result = json.loads((out / "result.json").read_text())
    assert result["outcome"] == "aborted" and result["reason"] == "stopped by a signal"
    assert not list(Path("/dev/shm").glob(f"{summary['prefix']}*")), "channel files left behind"
