"""The executive: ticking a mission's tree on the run's clock, its history, safe stops, result and recording."""

from __future__ import annotations

import json
import os
import signal
import threading
from pathlib import Path

import numpy as np
import py_trees
import pytest
import rerun.chunk as rc
from py_trees.common import Status

from executive import builtin_leaves
from executive.executive import Executive
from executive.mission import mission_from_text
from executive.mission_run import RunOptions, run_mission
from executive.registry import LeafSpec, Registry
from executive.run_cli import resolve_world
from executive.tree import BuildContext, build_tree
from sim_worlds.world_file import world_from_text

REPO = Path(__file__).resolve().parents[1]


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class Explodes(py_trees.behaviour.Behaviour):
    def update(self) -> Status:
        raise ZeroDivisionError("a bug in a leaf")


@pytest.fixture
def registry() -> Registry:
    r = Registry()
    builtin_leaves.register(r)
    r.register(LeafSpec("explode", "action", "raises", lambda n, p, c: Explodes(n)))
    return r


def _mission(registry: Registry, tree: str, budget: str = "1 min") -> object:
    text = (
        f"schema_version: 1\nname: t\nworld: {REPO}/sim_worlds/worlds/valve_wheel.yaml\ntick_hz: 20\n"
        f"budget: {budget}\ntree:\n{tree}"
    )
    return mission_from_text(text, registry)


def _executive(registry: Registry, tree: str, budget: str = "1 min") -> tuple[Executive, Clock]:
    clock = Clock()
    mission = _mission(registry, tree, budget)
    root = build_tree(mission, registry, BuildContext(clock=clock))
    return Executive(root, mission.budget_s, clock), clock


def _run(ex: Executive, clock: Clock, until_s: float, hz: float = 20.0) -> None:
    while not ex.done and clock.t <= until_s:
        ex.step(clock.t)
        clock.t = round(clock.t + 1.0 / hz, 9)


SEQ = """\
  sequence:
    name: main
    children:
      - action: {wait: , name: first, params: {duration: 1 s}}
      - action: {wait: , name: second, params: {duration: 500 ms}}
"""


def test_transitions_and_time_spent_are_recorded_per_node(registry):
    ex, clock = _executive(registry, SEQ)
    _run(ex, clock, 10.0)
    assert ex.result.outcome == "success"
    assert ex.result.end_s == pytest.approx(1.5, abs=0.06)
    nodes = ex.node_report()
    assert nodes["first"]["running_s"] == pytest.approx(1.0, abs=0.06)
    assert nodes["second"]["running_s"] == pytest.approx(0.5, abs=0.06)
    assert nodes["main"]["final_status"] == "success" and nodes["first"]["parent"] == "main"
    seen = [(h["node"], h["from"], h["to"]) for h in ex.history_json()]
    assert ("first", "running", "success") in seen and ("second", "invalid", "running") in seen
    assert seen.index(("first", "running", "success")) < seen.index(("second", "running", "success"))


def test_a_spent_budget_stops_the_tree_and_halts_the_running_leaf(registry):
    ex, clock = _executive(registry, SEQ, budget="700 ms")
    _run(ex, clock, 10.0)
    assert ex.result.outcome == "aborted"
    assert "budget of 0.7 s" in ex.result.reason
    assert ex.result.end_s == pytest.approx(0.7, abs=0.06)
    assert ex.root.status is Status.INVALID
    assert ex.nodes["first"].status == "INVALID" and ex.nodes["second"].status == "INVALID"


def test_a_failing_leaf_fails_the_mission_with_its_name(registry):
    tree = "  sequence:\n    name: main\n    children:\n      - action: {succeed: }\n      - action: {fail: , name: nope}\n"
    ex, clock = _executive(registry, tree)
    _run(ex, clock, 1.0)
    assert ex.result.outcome == "failure"
    assert ex.nodes["nope"].status == "FAILURE"


def test_an_exception_in_a_leaf_is_a_safe_stop_not_a_crash(registry):
    ex, clock = _executive(registry, "  action: {explode: , name: boom}\n")
    _run(ex, clock, 1.0)
    assert ex.result.outcome == "aborted"
    assert "ZeroDivisionError" in ex.result.reason and "a bug in a leaf" in ex.result.reason


# --- whole runs in the lock-step simulation ---------------------------------------------------------


def _sim_run(registry: Registry, tmp_path: Path, tree: str, budget: str = "1 min") -> dict:
    mission = _mission(registry, tree, budget)
    world, source = resolve_world(mission, None, None)
    run_mission(mission, registry, world, source, RunOptions(tmp_path))
    return json.loads((tmp_path / "result.json").read_text())


def test_a_run_writes_result_json_and_a_recording_with_every_view(registry, tmp_path):
    result = _sim_run(registry, tmp_path, "  action: {wait: , name: stand_still, params: {duration: 2 s}}\n")
    assert result["outcome"] == "success" and result["fell"] is False
    assert result["sim_time_s"] == pytest.approx(3.05, abs=0.1)  # 2 s of mission, then 1 s of hold
    assert result["valve"]["turned_deg"] == pytest.approx(0.0, abs=0.5) and result["valve"]["requested_deg"] is None
    assert result["referee"]["self_collision_cycles"] == 0 and result["referee"]["torque_limit_cycles"] == 0
    assert result["referee"]["min_cop_margin_m"] > 0.02
    assert result["supervisor"]["refusals"] == {} and result["supervisor"]["vetoed_references"] == 0
    for bus in ("lower", "upper"):
        assert result["bus"][bus]["frames_sent"] > 20000 and 50 < result["bus"][bus]["utilisation_mean_pct"] < 90
    assert result["nodes"]["stand_still"]["running_s"] == pytest.approx(2.0, abs=0.06)
    assert result["history"][0] == {"t": 0.0, "node": "stand_still", "from": "invalid", "to": "running"}
    entities = {chunk.entity_path for chunk in rc.RrdReader(tmp_path / "recording.rrd").stream()}
    for needed in (
        "/tree",
        "/log/tree",
        "/camera/image",
        "/camera/verdict",
        "/world/balance/com",
        "/world/balance/zmp",
        "/world/balance/support",
        "/metrics/tracking_error_deg/legs",
        "/metrics/bus_utilisation_pct/lower",
        "/metrics/margin_m/com",
        "/world/bodies/valve/capsules",
    ):
        assert needed in entities, needed


def test_a_budget_overrun_in_simulation_stops_safely_and_says_so(registry, tmp_path):
    result = _sim_run(registry, tmp_path, "  action: {wait: , params: {duration: 10 s}}\n", budget="1 s")
    assert result["outcome"] == "aborted" and "budget" in result["reason"]
    assert result["fell"] is False
    assert result["sim_time_s"] < 2.5


def test_ctrl_c_stops_the_run_safely(registry, tmp_path):
    timer = threading.Timer(4.0, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    try:
        result = _sim_run(registry, tmp_path, "  action: {wait: , params: {duration: 600 s}}\n", budget="20 min")
    finally:
        timer.cancel()
    assert result["outcome"] == "aborted" and result["interrupted"] is True
    assert "interrupted" in result["reason"]
    assert result["fell"] is False and result["sim_time_s"] < 590


def test_the_camera_view_draws_a_detection_and_names_a_miss():
    from executive.run_views import CameraView
    from lowlevel.camera_frame import CameraFrame, Intrinsics
    from perception.valve_detector import NotFound, WheelDetection

    k = Intrinsics.from_fovy(58.0, 640, 480)
    frame = CameraFrame(1.0, 7, np.zeros((480, 640, 3), np.uint8), np.ones((480, 640), np.float32), k)
    strips, label, _ = CameraView.outline(frame, np.eye(4), NotFound(7, 1.0, "no pixels of the target colour"))
    assert strips == [] and label == "not found: no pixels of the target colour"
    wheel = WheelDetection(
        7,
        1.0,
        np.eye(4),
        centre=np.array([0.0, 0.0, 1.5]),
        normal=np.array([0.0, 0.0, -1.0]),
        radius_m=0.19,
        spoke_angle_rad=0.0,
        spoke_count=3,
        confidence=0.9,
        rim_coverage=1.0,
        pixels=5000,
    )
    strips, label, _ = CameraView.outline(frame, np.eye(4), wheel)
    uv = strips[0]
    radius_px = np.hypot(uv[:, 0] - k.cx, uv[:, 1] - k.cy)
    assert np.allclose(radius_px, k.fx * 0.19 / 1.5, rtol=1e-6)  # the rim, projected where it is
    assert "r=19.0 cm" in label


def test_the_mission_target_names_the_wheel_s_spokes_never_its_pose():
    """What perception is told: colour, kind and a wheel's spoke count (its angle is known only modulo
    the spoke pitch, and from above the head often sees one spoke whole); never where the valve is."""
    from executive.sim_session import valve_target

    wheel = valve_target(
        world_from_text("valve: {type: wheel, position: [1.5, 0, 1], spokes: 4, color: [0.1, 0.2, 0.9]}")
    )
    assert (wheel.kind, wheel.spokes, wheel.color_rgb) == ("wheel", 4, (0.1, 0.2, 0.9))
    lever = valve_target(world_from_text("valve: {type: lever, position: [1.5, 0, 1]}"))
    assert lever.kind == "lever" and lever.spokes is None
    assert not any("position" in f or "yaw" in f for f in vars(wheel))
