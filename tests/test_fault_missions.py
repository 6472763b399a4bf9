"""Whole missions under faults, in lock-step, judged by the simulator's ground truth (executive.judge).

The shipped wheel and lever missions on their own worlds under the fault campaign's faults
(benchmarks/faults.yaml: a lossy bus on both buses and a 40 N push on the torso as the hand starts
turning the valve) are OK by the judge, every lost frame counted and the push applied. A wheel mission whose process is SIGKILLed mid-turn and resumed with `hubo-drc run --resume`
turns the wheel the whole request in total, within the judge's 5 deg, without a fall. The
short runs check what the longer ones (and `benchmarks/bench_faults.py`, the fault campaign) rely
on: a lossy bus counted frame by frame in result.json, and a push applied when its node starts.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from benchmarks.bench_faults import FAULTS
from executive.campaign_worlds import load_faults
from executive.checkpoint import load_checkpoint
from executive.judge import judge
from executive.mission_run import RunOptions, run_mission
from executive.run_cli import load_checked, resolve_world
from lowlevel.errors import UserError
from sim_worlds.world_file import Bus, Disturbance

REPO = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(REPO), MUJOCO_GL="egl")


def _stand_mission(tmp_path: Path, seconds: float) -> Path:
    mission = tmp_path / "stand.yaml"
    mission.write_text(
        f"schema_version: 1\nname: stand\nworld: {REPO}/sim_worlds/worlds/valve_wheel.yaml\nbudget: 1 min\n"
        f"tree:\n  action: {{wait: , name: stand_still, params: {{duration: {seconds:g} s}}}}\n"
    )
    return mission


def _run(mission_file: Path, tmp_path: Path, **world_update) -> dict:
    mission, registry = load_checked(mission_file)
    world, source = resolve_world(mission, None, None)
    world = world.model_copy(update=world_update)
    run_mission(mission, registry, world, source, RunOptions(tmp_path))
    return json.loads((tmp_path / "result.json").read_text())


def test_a_lossy_bus_counts_every_lost_frame_in_the_result(tmp_path):
    result = _run(_stand_mission(tmp_path, 2.0), tmp_path, bus=Bus(drop_rate=0.01, corrupt_rate=0.001))
    assert result["outcome"] == "success" and not result["fell"]
    for name in ("lower", "upper"):
        bus = result["bus"][name]
        sent, dropped, corrupt = bus["frames_sent"], bus["frames_dropped"], bus["frames_corrupt"]
        # binomial counts: within 5 sigma of 1 % and 0.1 % of the frames on the wire
        assert abs(dropped - 0.01 * sent) < 5 * (0.01 * sent) ** 0.5, bus
        assert 0 < corrupt < 0.001 * sent + 5 * (0.001 * sent) ** 0.5, bus
        assert bus["frames_lost"] == dropped + corrupt
    lost = result["bus"]["lost_replies"]
    assert sum(lost.values()) > 0  # the daemon noticed the replies that never came


def test_a_push_at_a_nodes_start_is_applied_then(tmp_path):
    push = Disturbance(at_node="stand_still", body="Body_Torso", force_n=[40.0, 0.0, 0.0], duration_s=0.2)
    late = Disturbance(at_s=1.5, body="Body_Torso", force_n=[0.0, 40.0, 0.0], duration_s=0.2)
    result = _run(_stand_mission(tmp_path, 2.0), tmp_path, disturbances=[push, late])
    assert result["outcome"] == "success" and not result["fell"]
    applied = result["disturbances"]
    assert [a["force_n"] for a in applied] == [[0.0, 40.0, 0.0], [40.0, 0.0, 0.0]]
    assert applied[0]["start_s"] == pytest.approx(1.5) and applied[1]["start_s"] < 0.1  # the node's first tick
    assert result["max_tilt_deg"] > 0.2  # the pushes moved the robot (standing still tilts less)


@pytest.mark.slow
@pytest.mark.parametrize(("mission", "hand_node"), [("valve_wheel", "turn"), ("valve_lever", "push_down")])
def test_the_shipped_missions_come_through_a_lossy_bus_and_a_push_on_the_valve(tmp_path, mission, hand_node):
    mission_file = REPO / "missions" / f"{mission}.yaml"
    loaded, registry = load_checked(mission_file)
    world, source = resolve_world(loaded, None, None)
    run_mission(loaded, registry, load_faults(FAULTS).apply(world), source, RunOptions(tmp_path))
    result = json.loads((tmp_path / "result.json").read_text())
    verdict = judge(result)
    assert verdict.ok, verdict.reasons
    for name in ("lower", "upper"):
        bus = result["bus"][name]
        assert bus["frames_dropped"] > 0.005 * bus["frames_sent"] and bus["frames_corrupt"] > 0, bus
        assert bus["frames_lost"] == bus["frames_dropped"] + bus["frames_corrupt"]
    (push,) = result["disturbances"]  # the other push's node is not in this mission
    hand_on_valve = next(h["t"] for h in result["history"] if h["node"] == hand_node and h["to"] == "running")
    assert push["force_n"] == [40.0, 0.0, 0.0] and push["start_s"] == pytest.approx(hand_on_valve, abs=0.1)


def _wheel_mission(tmp_path: Path, turn_deg: float) -> Path:
    """The shipped wheel mission with its `turn` parameter set, on the default world with the
    robot already standing where walk_up would put it (the walk is the wheel mission test's)."""
    world = (REPO / "sim_worlds" / "worlds" / "valve_wheel.yaml").read_text()
    assert "start: {x: 0.0, y: 0.0, yaw_deg: 0.0}" in world
    (tmp_path / "near_wheel.yaml").write_text(world.replace("start: {x: 0.0,", "start: {x: 1.1,"))
    text = (REPO / "missions" / "valve_wheel.yaml").read_text()
    text = text.replace("world: ../sim_worlds/worlds/valve_wheel.yaml", f"world: {tmp_path / 'near_wheel.yaml'}")
    text = text.replace("value: 360,", f"value: {turn_deg:g},")
    mission = tmp_path / "valve_wheel.yaml"
    mission.write_text(text)
    return mission


@pytest.mark.slow
def test_a_wheel_mission_killed_mid_turn_and_resumed_turns_the_full_request(tmp_path):
    """The shipped wheel mission, asked for 150 deg (two grasps' worth) to keep it short."""
    out = tmp_path / "run"
    request = 150.0
    proc = subprocess.Popen(
        [sys.executable, "-m", "executive.cli", "run", str(_wheel_mission(tmp_path, request)), "--out", str(out)],
        env=ENV,
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 1800
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                saved = load_checkpoint(out)
                if saved.nodes["turn"].status == "RUNNING" and saved.turned_deg >= 60.0:
                    break  # a cycle or more turned: the hand is on the rim or about to be
            except UserError:
                pass
            time.sleep(0.05)  # the kill lands within a tick or two of the turn passing 60 deg
        assert proc.poll() is None, "the run ended before the turn got going"
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    killed = load_checkpoint(out)
    assert killed.nodes["turn"].status == "RUNNING" and 60.0 <= killed.turned_deg < request
    done = subprocess.run(
        [sys.executable, "-m", "executive.cli", "run", "--resume", str(out)],
        env=ENV,
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=1800,
    )
    result = json.loads((out / "result.json").read_text())
    verdict = judge(result)
    assert verdict.ok, (verdict.reasons, done.stdout[-2000:])
    assert abs(result["valve"]["turned_deg"] - request) <= 5.0  # ground truth, over both runs
    assert not result["fell"] and result["resumed"]["starts"] == 2
    # the nodes that had finished were not run again: after the restart only the turn and what follows it ran
    restart = result["resumed"]["spent_before_s"]
    again = {h["node"] for h in result["history"] if h["t"] >= restart and h["to"] == "running"}
    assert again.isdisjoint({"find", "walk_up", "find_again", "still_seen", "grasp_rim"}), again
    assert "turn" in again
