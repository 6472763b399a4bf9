"""The commands that only read and print answer at once: they never import the simulator or the robot model.

Each runs `executive.cli.main` in a fresh interpreter and lists the modules it loaded. Wall time is
not asserted (the machine is shared); the imports are what makes these commands slow or fast.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PROBE = """
import contextlib, io, json, sys
from executive.cli import main
with contextlib.redirect_stdout(io.StringIO()):
    code = main(sys.argv[1:])
print(json.dumps({"code": code, "modules": sorted(sys.modules)}))
"""
# MuJoCo, Pinocchio (and coal), rerun, OpenCV, SciPy: each takes hundreds of ms to import.
HEAVY = {"mujoco", "pinocchio", "coal", "rerun", "cv2", "scipy"}
WORLD = str(REPO / "sim_worlds/worlds/valve_wheel.yaml")


@pytest.mark.parametrize(
    "argv, allowed",
    [
        (["validate", str(REPO / "missions/valve_wheel.yaml")], set()),
        (["nodes"], set()),
        (["schema", "--out", "-"], set()),
        (["world", "show", WORLD], {"mujoco"}),  # it compiles the world to count bodies and joints
        (["ach", "ls", "--prefix", f"imports-{uuid.uuid4().hex[:8]}-"], set()),
    ],
    ids=["validate", "nodes", "schema", "world show", "ach ls"],
)
def test_a_reading_command_loads_no_heavy_library(argv: list[str], allowed: set[str]) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": "egl"}
    done = subprocess.run(
        [sys.executable, "-c", PROBE, *argv], env=env, capture_output=True, text=True, timeout=120, cwd=REPO
    )
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout.splitlines()[-1])
    assert report["code"] == 0, done.stderr
    loaded = {name.split(".")[0] for name in report["modules"]}
    assert loaded & (HEAVY - allowed) == set()
