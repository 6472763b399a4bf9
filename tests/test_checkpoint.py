"""Checkpoint and resume: what the executive records every tick, and a restarted executive carrying on from it."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from executive import builtin_leaves
from executive.checkpoint import (
    CHECKPOINT_FILE,
    Checkpoint,
    NodeState,
    TurnRest,
    decode,
    encode,
    file_digest,
    load_checkpoint,
    write_checkpoint,
)
from executive.checkpoint_resume import Checkpointer, restore_blackboard, resume_plan, turned_by_spoke
from executive.executive import Executive
from executive.mission import load_mission
from executive.registry import LeafSpec, Registry
from executive.tree import BuildContext, build_tree
from executive.validate_cli import default_registry
from lowlevel.errors import UserError
from motion.footsteps import Stance
from motion.odometry import Odometry
from perception.tracker import ValveEstimate

REPO = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(REPO), MUJOCO_GL="egl")


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class Counted(py_trees.behaviour.Behaviour):
    """RUNNING for `ticks` ticks, then SUCCESS; counts its starts."""

    starts: dict[str, int] = {}

    def __init__(self, name: str, ticks: int):
        super().__init__(name)
        self._ticks, self._left = ticks, ticks

    def initialise(self) -> None:
        Counted.starts[self.name] = Counted.starts.get(self.name, 0) + 1
        self._left = self._ticks

    def update(self) -> Status:
        self._left -= 1
        return Status.SUCCESS if self._left <= 0 else Status.RUNNING


@pytest.fixture
def registry() -> Registry:
    r = Registry()
    builtin_leaves.register(r)
    r.register(LeafSpec("steps", "action", "RUNNING 20 ticks", lambda n, p, c: Counted(n, 20)))
    Counted.starts = {}
    return r


TREE = """\
schema_version: 1
name: three_steps
world: {repo}/sim_worlds/worlds/valve_wheel.yaml
tick_hz: 20
budget: {budget}
tree:
  sequence:
    name: main
    children:
      - action: {{steps: , name: first}}
      - action: {{steps: , name: second}}
      - action: {{steps: , name: third}}
"""


def _mission_file(tmp_path: Path, budget: str = "1 min") -> Path:
    path = tmp_path / "three_steps.yaml"
    path.write_text(TREE.format(repo=REPO, budget=budget))
    return path


def _start(registry, mission_file, out, robot, plan=None):
    mission = load_mission(mission_file, registry)
    clock = Clock()
    root = build_tree(mission, registry, BuildContext(clock=clock), plan)
    prior = plan.checkpoint if plan is not None else None
    ex = Executive(root, mission.budget_s, clock, prior=prior)
    cp = Checkpointer(out / CHECKPOINT_FILE, mission, mission_file, {}, "test", ex, Odometry(robot), prior)
    return mission, ex, cp, clock


def _tick(ex, cp, clock, seconds: float) -> None:
    end = clock.t + seconds
    while clock.t < end - 1e-9 and not ex.done:
        ex.step(clock.t)
        cp.step(clock.t)
        clock.t += 0.05


def test_every_tick_leaves_a_checkpoint_of_the_tree_and_the_time_spent(registry, tmp_path, robot):
    _, ex, cp, clock = _start(registry, _mission_file(tmp_path), tmp_path, robot)
    _tick(ex, cp, clock, 1.5)  # first done after 20 ticks (1 s), second running
    cp.close()
    saved = load_checkpoint(tmp_path)
    assert saved.nodes["first"].status == "SUCCESS" and saved.nodes["second"].status == "RUNNING"
    assert saved.nodes["third"].status == "INVALID" and not saved.done
    assert saved.spent_s == pytest.approx(1.45, abs=1e-6)
    assert saved.nodes["second"].running_s == pytest.approx(0.5, abs=1e-6)  # still running: counted to now


def test_a_resumed_executive_skips_finished_nodes_and_restarts_the_running_one(registry, tmp_path, robot):
    mission_file = _mission_file(tmp_path)
    mission, ex, cp, clock = _start(registry, mission_file, tmp_path, robot)
    _tick(ex, cp, clock, 1.5)
    cp.close()  # the process dies here: the new one knows only the checkpoint
    plan = resume_plan(mission, mission_file, load_checkpoint(tmp_path), "test")
    assert set(plan.finished) == {"first"}
    _, ex2, cp2, clock2 = _start(registry, mission_file, tmp_path, robot, plan)
    _tick(ex2, cp2, clock2, 10.0)
    cp2.close()
    assert ex2.result.outcome == "success"
    assert Counted.starts == {"first": 1, "second": 2, "third": 1}  # first never ran again
    # mission time goes on from the time spent: second restarted at 1.45 s; each step takes 20
    # ticks, the next starting on the tick the one before ends (19 x 0.05 s apart)
    assert ex2.result.end_s == pytest.approx(1.45 + 2 * 0.95, abs=1e-6)
    restarts = [t for t in ex2.history if t.message == "the executive restarted"]
    assert sorted((t.node, t.old, t.new) for t in restarts) == [
        ("main", "RUNNING", "INVALID"),
        ("second", "RUNNING", "INVALID"),
    ]
    assert ex2.nodes["first"].status == "SUCCESS" and ex2.nodes["first"].ticks == 19
    final = load_checkpoint(tmp_path)
    assert final.done and final.starts == 2
    with pytest.raises(UserError, match="already ended"):
        resume_plan(mission, mission_file, final, "test")


def test_the_budget_counts_the_time_spent_before_the_restart(registry, tmp_path, robot):
    mission_file = _mission_file(tmp_path, budget="2 s")
    mission, ex, cp, clock = _start(registry, mission_file, tmp_path, robot)
    _tick(ex, cp, clock, 1.5)
    cp.close()
    plan = resume_plan(mission, mission_file, load_checkpoint(tmp_path), "test")
    _, ex2, cp2, clock2 = _start(registry, mission_file, tmp_path, robot, plan)
    _tick(ex2, cp2, clock2, 5.0)
    cp2.close()
    assert ex2.result.outcome == "aborted" and "budget of 2 s" in ex2.result.reason
    assert clock2.t == pytest.approx(0.6, abs=0.06)


def test_a_changed_or_other_mission_is_not_resumed(registry, tmp_path, robot):
    mission_file = _mission_file(tmp_path)
    mission, ex, cp, clock = _start(registry, mission_file, tmp_path, robot)
    _tick(ex, cp, clock, 0.5)
    cp.close()
    saved = load_checkpoint(tmp_path)
    with pytest.raises(UserError, match="not of 'other'"):
        resume_plan(dataclasses.replace(mission, name="other"), mission_file, saved, "cp.json")
    mission_file.write_text(mission_file.read_text().replace("1 min", "2 min"))
    with pytest.raises(UserError, match="changed since the checkpoint"):
        resume_plan(mission, mission_file, saved, "cp.json")


def test_a_turn_resumes_with_what_remains_of_the_missions_angle_and_takes_the_rim_again():
    path = REPO / "missions" / "valve_wheel.yaml"
    registry = default_registry()
    mission = load_mission(path, registry)
    saved = Checkpoint(
        mission=mission.name,
        mission_file=str(path),
        mission_digest=file_digest(path),
        world={},
        world_source="test",
        spent_s=120.0,
        starts=1,
        nodes={"turn": NodeState(kind="turn_valve", parent="valve_task", status="RUNNING", running_s=30.0, ticks=600)},
        history=[],
        blackboard=encode({"stance": Stance(0.5, 0.0, 0.0), "grasp": {"hand": "right", "rim_angle_deg": -45.0}}),
        turned_deg=150.0,
        odometry=None,
    )
    plan = resume_plan(mission, path, saved, "test")
    # the hold of the rim the grasp left moved with the turn: the restarted turn takes the rim again
    assert plan.stale == {"grasp"}
    assert plan.let_go_first == {"turn"} and plan.totals == {"turn": 360.0}  # let go, measure, turn the rest
    restore_blackboard(mission, plan)
    reader = py_trees.blackboard.Client(name="reader")
    for key in ("stance", "grasp"):
        reader.register_key(key, access=py_trees.common.Access.READ)
    assert reader.stance == Stance(0.5, 0.0, 0.0) and not reader.exists("grasp")

    def turn(node):
        return node if node.leaf == "turn_valve" else next((t for c in node.children if (t := turn(c))), None)

    assert turn(mission.root).params["angle"] == 360.0
    assert turn(plan.mission.root).params["angle"] == pytest.approx(210.0)


def test_the_turn_since_the_last_reading_at_rest_is_unwrapped_against_the_skills_estimate():
    pitch = 2 * math.pi / 3
    rest = TurnRest(turned_deg=160.0, spoke_rad=0.5, pitch_rad=pitch)
    # the skill predicted 70 deg more since its reading; the spoke angle says 75 (or 75 - 120, 75 + 120)
    assert turned_by_spoke(rest, 230.0, 0.5 + math.radians(75.0)) == pytest.approx(235.0)
    assert turned_by_spoke(rest, 230.0, 0.5 + math.radians(75.0 - 360.0)) == pytest.approx(235.0)
    assert turned_by_spoke(rest, 160.0, 0.5 - math.radians(2.0)) == pytest.approx(158.0)


def test_blackboard_values_round_trip():
    est = ValveEstimate(
        kind="wheel",
        centre=np.array([1.2, 0.1, 1.0]),
        covariance=np.eye(3) * 1e-4,
        normal=np.array([-1.0, 0.0, 0.0]),
        size_m=0.19,
        angle_rad=0.3,
        angle_sigma_rad=0.01,
        spoke_count=3,
        direction=None,
        detections=12,
        last_update_s=3.5,
        age_s=0.1,
        confidence=0.9,
    )
    values = {"valve": est, "stance": Stance(0.5, -0.1, 0.2), "grasp": {"hand": "right", "offset": np.zeros(3)}}
    back = decode(json.loads(json.dumps(encode(values))))
    assert back["stance"] == values["stance"]
    assert np.array_equal(back["valve"].centre, est.centre) and back["valve"].spoke_count == 3
    assert back["grasp"]["hand"] == "right" and back["grasp"]["offset"].shape == (3,)
    with pytest.raises(TypeError, match="cannot be checkpointed"):
        encode({"x": object()})


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ('{"format": "hubo-drc checkpoint", "version": 1, "mis', "corrupt JSON at line 1"),
        ('{"something": "else"}', "not a hubo-drc checkpoint"),
        ('{"format": "hubo-drc checkpoint", "version": 7}', "checkpoint version 7"),
        ('{"format": "hubo-drc checkpoint", "version": 1, "mission": 3}', "corrupt checkpoint"),
        ("\xff\xfe", "corrupt JSON"),
    ],
)
def test_a_corrupt_or_foreign_checkpoint_is_a_clear_error_naming_the_file(tmp_path, text, says):
    path = tmp_path / CHECKPOINT_FILE
    path.write_text(text)
    with pytest.raises(UserError, match=says) as err:
        load_checkpoint(tmp_path)
    assert str(path) in str(err.value)


def test_a_missing_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(UserError, match="no checkpoint there"):
        load_checkpoint(tmp_path)


def test_a_write_replaces_the_file_whole_and_leaves_no_temp_file(tmp_path, registry, robot):
    _, ex, cp, clock = _start(registry, _mission_file(tmp_path), tmp_path, robot)
    _tick(ex, cp, clock, 0.2)
    cp.close()
    saved = load_checkpoint(tmp_path)
    write_checkpoint(tmp_path / CHECKPOINT_FILE, saved.model_copy(update={"spent_s": 9.0}))
    assert load_checkpoint(tmp_path).spent_s == 9.0
    assert sorted(p.name for p in tmp_path.iterdir()) == [CHECKPOINT_FILE, "three_steps.yaml"]


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "executive.cli", *args], env=ENV, cwd=REPO, capture_output=True, text=True, timeout=600
    )


def test_run_resume_of_a_bad_directory_is_a_one_line_error(tmp_path):
    (tmp_path / CHECKPOINT_FILE).write_text("{not json")
    done = _cli("run", "--resume", str(tmp_path))
    assert done.returncode == 2 and "corrupt JSON" in done.stderr and "Traceback" not in done.stderr


@pytest.mark.slow
def test_a_killed_lockstep_run_resumes_where_it_was(tmp_path):
    """SIGKILL a lock-step stand mid-wait; `run --resume` carries on in the same world and ends it."""
    mission = tmp_path / "stand.yaml"
    text = (REPO / "missions" / "stand.yaml").read_text()
    mission.write_text(text.replace("../sim_worlds", str(REPO / "sim_worlds")).replace("value: 10,", "value: 3,"))
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "executive.cli", "run", str(mission), "--out", str(out)],
        env=ENV,
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:
            try:
                if load_checkpoint(out).spent_s >= 1.5:
                    break
            except UserError:
                pass
            time.sleep(0.2)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    killed = load_checkpoint(out)
    assert not killed.done and killed.nodes["stand_still"].status == "RUNNING"
    done = _cli("run", "--resume", str(out))
    assert done.returncode == 0, done.stdout + done.stderr
    result = json.loads((out / "result.json").read_text())
    assert result["outcome"] == "success" and not result["fell"]
    assert result["resumed"]["starts"] == 2 and result["resumed"]["spent_before_s"] >= 1.5
    assert (out / "recording-2.rrd").exists()
    assert load_checkpoint(out).done
