"""Real time: sim and hubo-daemon as separate processes on shared memory, driven from the console."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import can
import pytest

from executive.cli import main
from executive.launch_cli import restore_sigint
from lowlevel.ach_status import ChannelError
from lowlevel.channel import ShmNamespace
from lowlevel.joints import JOINT_SLOTS
from lowlevel.messages import HUBO_STATE, HUBO_STATE_DTYPE, JointStatus, from_bytes

REPO = Path(__file__).resolve().parents[1]


def _spawn(args: list[str], out: Path) -> subprocess.Popen:
    env = dict(os.environ, MUJOCO_GL="egl")
    return subprocess.Popen(
        [sys.executable, "-m", "executive.cli", *args],
        cwd=REPO,
        env=env,
        stdout=out.open("w"),
        stderr=subprocess.STDOUT,
        preexec_fn=restore_sigint,
    )


def _cleanup(prefix: str) -> None:
    for f in Path("/dev/shm").glob(f"{prefix}*"):
        f.unlink()


def _wait_for_channel(prefix: str, name: str, timeout_s: float = 30.0) -> None:
    """Until `name` holds a message (a process's start-up takes seconds on a loaded machine)."""
    ns = ShmNamespace(prefix=prefix)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with ns.open(name) as ch:
                if ch.get(last=True, copy=True).data is not None:
                    return
        except ChannelError:
            pass
        time.sleep(0.1)
    raise AssertionError(f"nothing published on {name} within {timeout_s} s")


def _wait_for_state(prefix: str, timeout_s: float = 60.0) -> None:
    """Until hubo-state shows the boards answering (the knee homed), past the daemon's start-up hold."""
    _wait_for_channel(prefix, HUBO_STATE, timeout_s)
    deadline = time.monotonic() + timeout_s
    with ShmNamespace(prefix=prefix).open(HUBO_STATE) as ch:
        while time.monotonic() < deadline:
            got = ch.get(last=True, copy=True)
            if got.data is not None:
                state = from_bytes(got.data, HUBO_STATE_DTYPE)
                if state["joint"]["status"][JOINT_SLOTS["RKN"]] & JointStatus.HOME_FLAG:
                    time.sleep(1.0)  # past the daemon's 0.8 s start-up hold
                    return
            time.sleep(0.1)
    raise AssertionError("the boards never answered the daemon")


def _wait_for_file(path: Path, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not path.exists():
        if time.monotonic() > deadline:
            raise AssertionError(f"{path} did not appear within {timeout_s} s")
        time.sleep(0.1)


def run_stack(tmp_path: Path, seconds: float, during=None) -> tuple[dict, dict]:
    prefix = f"rt-{uuid.uuid4().hex[:8]}-"
    sim_out, daemon_out = tmp_path / "sim.json", tmp_path / "daemon.json"
    try:
        sim = _spawn(
            ["sim", "--prefix", prefix, "--duration", str(seconds + 2), "--out", str(sim_out)], tmp_path / "sim.log"
        )
        _wait_for_file(Path("/dev/shm") / f"{prefix}simcan-hubo-lower")  # the sim's boards are on the bus
        daemon = _spawn(
            ["daemon", "--prefix", prefix, "--duration", str(seconds), "--stats", str(daemon_out)],
            tmp_path / "daemon.log",
        )
        if during is not None:
            _wait_for_state(prefix)
            during(prefix)
        assert daemon.wait(timeout=seconds + 60) == 0, (tmp_path / "daemon.log").read_text()
        sim.wait(timeout=seconds + 60)
        return json.loads(sim_out.read_text()), json.loads(daemon_out.read_text())
    finally:
        for p in (locals().get("sim"), locals().get("daemon")):
            if p is not None and p.poll() is None:
                p.kill()
        _cleanup(prefix)


def test_sim_and_daemon_processes_keep_the_robot_standing_and_obey_the_console(tmp_path, capsys):
    def console(prefix: str) -> None:
        assert main(["console", "--prefix", prefix, "status", "RKN"]) == 0
        out = capsys.readouterr().out
        assert "RKN" in out and "home_flag" in out
        assert main(["console", "--prefix", prefix, "beep", "RSP"]) == 0
        assert main(["console", "--prefix", prefix, "frobnicate"]) == 2
        assert "unknown command 'frobnicate'" in capsys.readouterr().err
        assert main(["console", "--prefix", prefix, "goto", "LWZ", "0.1"]) == 2

    sim, daemon = run_stack(tmp_path, 8.0, console)
    assert not sim["fell"], sim
    assert sim["max_tilt_deg"] < 5.0
    # The rate itself is a benchmark figure (benchmarks/bench_daemon.py); here: the loop keeps running.
    assert daemon["cycles"] > 0.25 * 8.0 * 200
    # The deadline figures are consistent (their values are bench_daemon's, on an idle machine).
    assert daemon["cycles"] + daemon["missed_deadlines"] == daemon["expected_cycles"] >= 8.0 * 200
    assert 0 <= daemon["late_cycles"] <= daemon["cycles"]
    assert 0 <= daemon["jitter_p99_ms"] <= daemon["jitter_max_ms"]
    assert [c["command"] for c in daemon["commands"]] == ["BEEP"]


def test_can_logger_records_the_running_stack_to_a_standard_log(tmp_path):
    log = tmp_path / "lower.asc"

    def record(prefix: str) -> None:
        logger = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "can.logger",
                "-i",
                "hubosim",
                "-c",
                "hubo-lower",
                "-f",
                str(log),
                "--bus-kwargs",
                f"shm_prefix={prefix}",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            preexec_fn=restore_sigint,
        )
        # python-can's logger takes seconds to start on a loaded machine: record until it has
        # written frames, not for a fixed time.
        _wait_for_file(log, timeout_s=30.0)
        deadline = time.monotonic() + 10.0
        while log.stat().st_size < 20_000 and time.monotonic() < deadline:
            time.sleep(0.2)
        logger.send_signal(signal.SIGINT)
        logger.wait(timeout=20)

    run_stack(tmp_path, 15.0, record)
    frames = list(can.LogReader(str(log)))
    ids = {m.arbitration_id for m in frames}
    assert 0x10 + 0x02 in ids  # the reference frame of JMC2 (right knee)
    assert 0x60 + 0x02 in ids  # its encoder reply
    assert len(frames) > 100


def test_console_without_a_running_daemon_says_so(capsys):
    assert main(["console", "--prefix", f"none-{uuid.uuid4().hex[:6]}-", "status"]) == 2
    assert "is `hubo-drc daemon` running" in capsys.readouterr().err


REQUESTER = """
import sys, time
from lowlevel.channel import ShmNamespace
from lowlevel.joints import HOME_POSTURE
from supervisor.client import SupervisorClient
c = SupervisorClient.open("doomed", ShmNamespace(prefix=sys.argv[1]))
arm = {j: HOME_POSTURE.get(j, 0.0) for j in ("RSP", "RSR", "RSY", "REB", "RWY", "RWP")}
arm["RSP"] = -1.2
while True:  # a skill streaming its target at 20 Hz until it is killed
    c.target("right_arm", arm, speed_scale=0.3, lease_s=0.3)
    print("streaming", flush=True)
    time.sleep(0.05)
"""


@pytest.mark.slow
def test_killing_the_requester_leaves_the_robot_standing(tmp_path):
    def kill_requester(prefix: str) -> None:
        sup = _spawn(
            ["supervisor", "--prefix", prefix, "--duration", "14", "--stats", str(tmp_path / "sup.json")],
            tmp_path / "sup.log",
        )
        _wait_for_channel(prefix, "supervisor-status", timeout_s=90.0)
        req = subprocess.Popen([sys.executable, "-c", REQUESTER, prefix], cwd=REPO, stdout=subprocess.PIPE, text=True)
        assert req.stdout is not None and req.stdout.readline() == "streaming\n"  # its start can take seconds
        time.sleep(1.0)
        req.kill()  # SIGKILL mid-motion: its lease runs out, the supervisor holds the arm
        assert sup.wait(timeout=60) == 0, (tmp_path / "sup.log").read_text()

    sim, daemon = run_stack(tmp_path, 18.0, kill_requester)
    stats = json.loads((tmp_path / "sup.json").read_text())
    assert not sim["fell"], sim
    assert stats["held_stale"] >= 1
    assert stats["vetoed_references"] == 0


@pytest.mark.slow
def test_launch_restarts_a_killed_executive_and_stops_everything_cleanly(tmp_path):
    """`hubo-drc launch`: four processes; the executive SIGKILLed mid-mission is restarted, resumes
    from its checkpoint and finishes."""
    mission = tmp_path / "stand.yaml"
    mission.write_text(
        f"schema_version: 1\nname: stand\nworld: {REPO}/sim_worlds/worlds/valve_wheel.yaml\n"
        "budget: 1 min\ntree:\n  action: {wait: , params: {duration: 6 s}}\n"
    )
    out = tmp_path / "launch"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "executive.cli",
            "launch",
            str(mission),
            "--out",
            str(out),
            "--kill",
            "executive@2",
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=240,
        env=dict(os.environ, MUJOCO_GL="egl"),
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr + (out / "executive.log").read_text()
    summary = json.loads((out / "launch.json").read_text())
    assert summary["outcome"] == "success" and summary["fell"] is False
    assert summary["executive_starts"] == 2 and summary["executive_exits"][0] == -signal.SIGKILL
    assert all(code is not None for code in summary["exit_codes"].values())
    d = summary["daemon"]
    assert set(d) == {"cycles", "expected_cycles", "late_cycles", "jitter_p99_ms", "missed_deadlines", "scheduling"}
    assert d["scheduling"]["policy"] in ("SCHED_FIFO", "SCHED_OTHER")
    assert d["scheduling"]["policy"] == "SCHED_FIFO" or d["scheduling"]["refused"]  # granted, or says why not
    assert 0 < d["cycles"] <= d["expected_cycles"] and 0 <= d["late_cycles"] <= d["cycles"]
    assert d["expected_cycles"] >= 6.0 * 200 and d["jitter_p99_ms"] >= 0
    result = json.loads((out / "result.json").read_text())
    assert result["outcome"] == "success" and result["nodes"]
    assert result["resumed"]["starts"] == 2 and result["resumed"]["spent_before_s"] >= 2.0
    assert summary["kills"][0]["process"] == "executive" and summary["deaths"][0]["exit_code"] == -signal.SIGKILL
    assert not list(Path("/dev/shm").glob(f"{summary['prefix']}*")), "channel files left behind"
