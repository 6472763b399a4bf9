"""Faults injected by `hubo-drc launch --kill`: a killed supervisor, a dead daemon or sim; the mission clock the sim and the launcher follow.

The killed executive is in test_realtime. These run the four real processes on the wall clock of a
shared, loaded machine: they judge outcomes (who died, who was restarted, fell or not), with
generous timeouts, never timings.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from executive.checkpoint import CHECKPOINT_FILE, Checkpoint, write_checkpoint
from executive.launch_cli import Kill, kill_due, kill_spec
from sim_worlds.realtime_sim import MissionClock

REPO = Path(__file__).resolve().parents[1]
WORLD = REPO / "sim_worlds" / "worlds" / "valve_wheel.yaml"


def _stand(tmp_path: Path, seconds: float) -> Path:
    mission = tmp_path / "stand.yaml"
    mission.write_text(
        f"schema_version: 1\nname: stand\nworld: {WORLD}\nbudget: 3 min\n"
        f"tree:\n  action: {{wait: , name: stand_still, params: {{duration: {seconds:g} s}}}}\n"
    )
    return mission


def _launch(mission: Path, out: Path, *flags: str) -> tuple[subprocess.CompletedProcess, dict]:
    proc = subprocess.run(
        [sys.executable, "-m", "executive.cli", "launch", str(mission), "--out", str(out), *flags],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=400,
        env=dict(os.environ, MUJOCO_GL="egl", PYTHONPATH=str(REPO)),
    )
    return proc, json.loads((out / "launch.json").read_text())


def _logs(out: Path) -> str:
    return "\n".join(f"--- {p.name}\n{p.read_text()[-3000:]}" for p in sorted(out.glob("*.log")))


@pytest.mark.slow
def test_a_killed_supervisor_leaves_the_daemon_holding_and_its_restart_takes_over(tmp_path):
    """Supervisor SIGKILLed 2 s in, restarted 30 s later: hubo-daemon alone holds the robot standing
    those 30 s; the new supervisor starts from the measured posture (its first reference is
    hubo-state) and the mission ends as planned."""
    out = tmp_path / "launch"
    proc, summary = _launch(_stand(tmp_path, 36.0), out, "--kill", "supervisor@2", "--restart-delay", "30")
    assert proc.returncode == 0, proc.stdout + proc.stderr + _logs(out)
    assert summary["outcome"] == "success" and not summary["fell"] and not summary["sim"]["fell"]
    assert summary["kills"][0]["process"] == "supervisor" and summary["supervisor_starts"] == 2
    (death,) = summary["deaths"]
    assert death["process"] == "supervisor" and death["exit_code"] == -signal.SIGKILL
    assert death["restarted_s"] - death["time_s"] >= 30.0  # so long without a supervisor, and standing
    daemon = json.loads((out / "daemon.json").read_text())
    assert daemon["stale_ref_cycles"] > 0  # hubo-daemon held the last reference meanwhile
    # a jump in the reference at the takeover would rock the robot; standing, it stays within a few deg
    assert summary["sim"]["max_tilt_deg"] < 5.0
    assert summary["executive_starts"] == 1
    assert not list(Path("/dev/shm").glob(f"{summary['prefix']}*")), "channel files left behind"


@pytest.mark.slow
@pytest.mark.parametrize("victim", ["daemon", "sim"])
def test_a_dead_daemon_or_sim_stops_everything_and_launch_json_says_who_and_when(tmp_path, victim):
    out = tmp_path / "launch"
    proc, summary = _launch(_stand(tmp_path, 60.0), out, "--kill", f"{victim}@2")
    assert proc.returncode == 1
    assert summary["outcome"] == "failure" and f"{victim} exited with -9" in summary["reason"]
    failed = summary["failed_process"]
    assert failed["process"] == victim and failed["exit_code"] == -signal.SIGKILL
    assert failed["time_s"] >= summary["kills"][0]["time_s"]
    assert summary["wall_time_s"] < 120  # stopped, not waited out to the mission's end
    assert all(code is not None for code in summary["exit_codes"].values())  # every process was stopped
    assert not list(Path("/dev/shm").glob(f"{summary['prefix']}*")), "channel files left behind"


def test_kill_specs_name_a_process_and_a_time_or_a_node():
    assert kill_spec("executive@30") == Kill("executive", at_s=30.0)
    assert kill_spec("sim@turn") == Kill("sim", at_node="turn")
    assert str(kill_spec("supervisor@2.5")) == "supervisor@2.5"


def test_the_launcher_and_the_sim_follow_the_mission_clock_of_the_checkpoint(tmp_path):
    """A kill or a push at a node fires once the executive's checkpoint shows the node started."""
    watch = MissionClock(tmp_path / CHECKPOINT_FILE)
    watch.poll()  # no checkpoint yet: nothing has started
    assert watch.spent_s is None and not kill_due(Kill("sim", at_s=0.0), watch)
    history = [
        {"time_s": 0.0, "node": "first", "old": "INVALID", "new": "RUNNING", "message": "", "figures": None},
        {"time_s": 1.0, "node": "first", "old": "RUNNING", "new": "SUCCESS", "message": "", "figures": None},
        {"time_s": 1.0, "node": "second", "old": "INVALID", "new": "RUNNING", "message": "", "figures": None},
    ]
    saved = Checkpoint(
        mission="m",
        mission_file="m.yaml",
        mission_digest="0",
        world={},
        world_source="test",
        spent_s=1.2,
        starts=1,
        nodes={},
        history=history,
        blackboard={},
        turned_deg=0.0,
        odometry=None,
    )
    write_checkpoint(tmp_path / CHECKPOINT_FILE, saved)
    watch.poll()
    assert watch.spent_s == pytest.approx(1.2) and watch.started == {"first", "second"}
    assert kill_due(Kill("sim", at_node="second"), watch) and not kill_due(Kill("sim", at_node="third"), watch)
    assert kill_due(Kill("sim", at_s=1.0), watch) and not kill_due(Kill("sim", at_s=2.0), watch)
