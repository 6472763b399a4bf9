"""The `hubo-drc` commands as a user runs them: exit codes, messages, and what a run leaves behind."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import rerun.chunk as rc

from executive.cli import main

REPO = Path(__file__).resolve().parents[1]


def test_help_lists_the_subcommands(capsys):
    try:
        main(["--help"])
    except SystemExit as e:
        assert e.code == 0
    out = capsys.readouterr().out
    for cmd in ("run", "world", "ach"):
        assert cmd in out


def test_world_show_describes_a_good_file(capsys):
    assert main(["world", "show", str(REPO / "sim_worlds/worlds/valve_lever.yaml")]) == 0
    out = capsys.readouterr().out
    assert "valve: lever" in out and "on a stand" in out and "38 actuators" in out


def test_world_show_bad_file_exits_2_with_file_line_and_key(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("valve:\n  type: wheel\n  radius_m: 0.9\n")
    assert main(["world", "show", str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}:3:13: valve.radius_m:" in err
    assert "Traceback" not in err


def test_run_with_a_bad_world_moves_nothing_and_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("lighting: {scale: 7}\n")
    out = tmp_path / "out"
    assert main(["run", str(REPO / "missions/stand.yaml"), "--world", str(bad), "--out", str(out)]) == 2
    assert not out.exists()
    assert "lighting.scale" in capsys.readouterr().err


def _short_stand(tmp_path: Path, seconds: float = 2.0, tree: str | None = None) -> Path:
    mission = tmp_path / "short.yaml"
    tree = tree or f"  action: {{wait: , params: {{duration: {seconds} s}}}}\n"
    mission.write_text(
        f"schema_version: 1\nname: short\nworld: {REPO}/sim_worlds/worlds/valve_wheel.yaml\n"
        f"budget: 1 min\ntree:\n{tree}"
    )
    return mission


def test_run_leaves_a_recording_and_a_result(tmp_path):
    out = tmp_path / "run"
    code = subprocess.run(
        [sys.executable, "-m", "executive.cli", "run", str(_short_stand(tmp_path)), "--out", str(out)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert code.returncode == 0, code.stderr
    result = json.loads((out / "result.json").read_text())
    assert result["outcome"] == "success" and result["fell"] is False
    assert abs(result["sim_time_s"] - 3.0) < 0.1 and result["wall_time_s"] > 0
    entities = {chunk.entity_path for chunk in rc.RrdReader(out / "recording.rrd").stream()}
    for needed in (
        "/world/bodies/Body_Hip",
        "/world/bodies/Body_Hip/boxes",
        "/world/bodies/rightFoot/boxes",
        "/world/bodies/valve/capsules",
        "/world/bodies/Body_RHP/capsules",
        "/metrics/tilt_deg/torso",
        "/log",
    ):
        assert needed in entities, needed
    assert "recording.rrd" in code.stdout


def test_a_random_world_run_by_seed(tmp_path):
    out = tmp_path / "seeded"
    assert main(["run", str(_short_stand(tmp_path, 0.5)), "--seed", "3", "--out", str(out)]) == 0
    result = json.loads((out / "result.json").read_text())
    assert result["world"] == "random_world(3)" and result["seed"] == 3


def test_a_failed_mission_exits_1_and_says_which_node(tmp_path, capsys):
    mission = _short_stand(
        tmp_path,
        tree="  sequence:\n    children:\n      - action: {succeed: }\n      - action: {fail: , name: gives_up}\n",
    )
    out = tmp_path / "failed"
    assert main(["run", str(mission), "--out", str(out)]) == 1
    result = json.loads((out / "result.json").read_text())
    assert result["outcome"] == "failure" and result["nodes"]["gives_up"]["final_status"] == "failure"
    assert "failure" in capsys.readouterr().out


def test_an_invalid_mission_exits_2_before_anything_runs(tmp_path, capsys):
    mission = tmp_path / "bad.yaml"
    mission.write_text("schema_version: 1\nname: bad\ntree:\n  action: {wait: , params: {duration: 3 m}}\n")
    out = tmp_path / "never"
    assert main(["run", str(mission), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{mission}:4:" in err and "length" in err and "Traceback" not in err
    assert not out.exists()
    assert main(["run", str(tmp_path / "missing.yaml")]) == 2
