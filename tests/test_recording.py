"""The run's recording: small per simulated second, loadable by rerun, and still holding what a person
looks at (JPEG camera frames, the tree, the bodies, the balance and the figures); body poses never
further from the truth than their deadband; the obstacle map logged block by block, whole at any time;
the tree laid out one readable row per node; the blueprint hiding the obstacle map in the 3D view.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import py_trees
import pytest
import rerun.chunk as rc

from executive.cli import main
from executive.recording import OBSTACLES, Recording
from executive.run_views import TREE_CHAR, ObstacleView, TreeView
from executive.sim_session import CONTROL_PERIOD_S, LOG_PERIOD_S, SimSession
from lowlevel.joints import HOME_POSTURE
from lowlevel.camera_frame import CameraFrame, Intrinsics
from perception.obstacle_map import BodyCapsules, ObstacleMap
from sim_worlds.lockstep import ORDER_ACTUATION, ORDER_OBSERVER
from sim_worlds.physics import PostureHold
from sim_worlds.rerun_bodies import body_reach
from sim_worlds.world_file import load_world

REPO = Path(__file__).resolve().parents[1]
WORLD = REPO / "sim_worlds" / "worlds" / "valve_wheel.yaml"
# A recording's size at most: a fixed part (the world's geometry, the blueprint, a chunk and its
# schema per entity, the file's chunk index: about 1 MB) and a part per simulated second that keeps
# `make run`'s mission (about 100 s simulated) under 40 MB. Raw RGB frames alone were 4.6 MB per
# simulated second.
FIXED_BYTES = 1_500_000
MAX_BYTES_PER_SIM_S = 300_000


def _chunks(rrd: Path, blueprint: bool = False) -> list[rc.Chunk]:
    reader = rc.RrdReader(rrd)
    return list(reader.stream(store=reader.blueprints()[0] if blueprint else None))


def _column(chunks: list[rc.Chunk], entity: str, component: str) -> tuple[np.ndarray, list]:
    """Every row of `component` at `entity` on the run's clock: times (s) and values, in time order."""
    times, values = [], []
    for c in chunks:
        if c.entity_path != entity or c.is_static:
            continue
        rb = c.to_record_batch()
        if component in rb.schema.names:
            times += [t / 1e9 for t in rb.column("sim_time").cast("int64").to_pylist()]
            values += rb.column(component).to_pylist()
    order = np.argsort(times, kind="stable")
    return np.asarray(times)[order], [values[i] for i in order]


@pytest.fixture(scope="module")
def short_run(tmp_path_factory) -> tuple[Path, dict]:
    """A 2 s stand through `hubo-drc run` (then the 1 s hold): the whole stack, the real recording."""
    tmp = tmp_path_factory.mktemp("short_run")
    mission = tmp / "stand.yaml"
    mission.write_text(
        f"schema_version: 1\nname: short\nworld: {WORLD}\nbudget: 1 min\n"
        "tree:\n  action: {wait: , params: {duration: 2 s}}\n"
    )
    assert main(["run", str(mission), "--out", str(tmp / "run")]) == 0
    return tmp / "run" / "recording.rrd", json.loads((tmp / "run" / "result.json").read_text())


@pytest.mark.slow
def test_a_short_run_is_small_loads_in_rerun_and_holds_every_view(short_run):
    rrd, result = short_run
    size = rrd.stat().st_size
    assert size < FIXED_BYTES + MAX_BYTES_PER_SIM_S * result["sim_time_s"], f"{size} B, {result['sim_time_s']} s"
    verify = subprocess.run(
        [sys.executable, "-m", "rerun_cli", "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120
    )
    assert verify.returncode == 0, verify.stderr[-2000:]
    chunks = _chunks(rrd)
    times, media = _column(chunks, "/camera/image", "EncodedImage:media_type")
    _, blobs = _column(chunks, "/camera/image", "EncodedImage:blob")
    assert media and all(m == ["image/jpeg"] for m in media)
    # perception takes a frame every 0.2 s once the camera is up; each is a real JPEG
    assert len(times) >= 2.0 / 0.2 and all(bytes(b[0][:2]) == b"\xff\xd8" for b in blobs)
    entities = {c.entity_path for c in chunks}
    for needed in (
        "/tree",
        "/log/tree",
        "/camera/image/detection",
        "/camera/verdict",
        "/world/balance/com",
        "/world/balance/zmp",
        "/world/balance/support",
        "/world/bodies/Body_Hip",
        "/world/bodies/valve/capsules",
        "/metrics/tilt_deg/torso",
        "/metrics/margin_m/com",
        "/metrics/tracking_error_deg/legs",
        "/metrics/bus_utilisation_pct/lower",
        "/log",
    ):
        assert needed in entities, needed
    assert any(e.startswith(f"/{OBSTACLES}/") for e in entities)  # the head saw the valve's wall
    # compacted: about a chunk per entity, not one per few samples as the SDK wrote them
    assert len(chunks) < 1.2 * len(entities)


@pytest.mark.slow
def test_the_blueprint_opens_on_the_run_clock_with_the_obstacle_map_switched_off(short_run):
    rrd, _ = short_run
    found = {}
    for c in _chunks(rrd, blueprint=True):
        rb = c.to_record_batch()
        for name in rb.schema.names:
            if name in ("EntityBehavior:visible", "TimePanelBlueprint:timeline"):
                found[(c.entity_path.split("/overrides/")[-1], name)] = rb.column(name).to_pylist()[-1]
    assert found[(f"{OBSTACLES}/visualizers", "EntityBehavior:visible")] == [False]
    assert found[("/time_panel", "TimePanelBlueprint:timeline")] == ["sim_time"]


def _turn(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    return 2.0 * np.arccos(np.minimum(np.abs(np.sum(q1 * q2, axis=-1)), 1.0))


def test_no_body_is_drawn_further_than_the_deadband_from_the_truth_and_a_body_at_rest_costs_one_pose(tmp_path):
    """The arms swing up and the waist turns (the robot rocks on its feet); the valve stays put."""
    rrd = tmp_path / "swing.rrd"
    session = SimSession(load_world(WORLD), Recording(rrd))
    session.runner.add(
        PostureHold(session.physics, dict(HOME_POSTURE, RSP=-1.4, LSP=-1.0, REB=-1.2, WST=0.5)),
        CONTROL_PERIOD_S,
        ORDER_ACTUATION,
    )
    model, data = session.physics.model, session.physics.data
    moving = [b for b in range(1, model.nbody) if model.body_weldid[b] != 0]
    truth: list[tuple[float, np.ndarray, np.ndarray]] = []

    class Truth:
        name = "truth"

        def step(self, now_s: float) -> None:
            q = data.xquat[moving]
            truth.append((now_s, data.xpos[moving].copy(), np.c_[q[:, 1:], q[:, :1]]))

    session.runner.add(Truth(), LOG_PERIOD_S, ORDER_OBSERVER)
    session.run(1.5)
    session.close()
    chunks = _chunks(rrd)
    kept = {}
    for i, b in enumerate(moving):
        name = model.body(b).name
        times, pos = _column(chunks, f"/world/bodies/{name}", "Transform3D:translation")
        _, quat = _column(chunks, f"/world/bodies/{name}", "Transform3D:quaternion")
        pos, quat = np.array([row[0] for row in pos]), np.array([row[0] for row in quat])
        kept[name] = len(times)
        for now, true_pos, true_quat in truth:
            j = np.searchsorted(times, now + 1e-9) - 1  # rerun draws the latest pose at or before now
            off = np.linalg.norm(pos[j] - true_pos[i]) + body_reach(model, b) * _turn(quat[j], true_quat[i])
            assert off <= 0.005 + 1e-4, (name, now, off)
    assert kept["valve"] == 1
    assert kept["rightPalm"] > 0.5 * len(truth)  # the swinging hand: a pose each tick until it arrives
    assert sum(kept.values()) < 0.6 * len(moving) * len(truth)


K = Intrinsics.from_fovy(58.0, 64, 48)
# The OpenCV camera looking along +x from 1 m up (x right = -y, y down = -z), as in the map's tests.
T_LOOK_AHEAD = np.array([[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0]])
# ... and the other way, along -x (x right = +y, y down = -z): the wall ahead is behind it.
T_LOOK_BACK = np.array([[0.0, 0.0, -1.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0]])
FAR_BODY = BodyCapsules(np.array([[-5.0, 0.0, 0.0]]), np.array([[-5.0, 0.0, 1.0]]), np.array([0.1]))


def _wall(depth_m: float, seq: int) -> CameraFrame:
    return CameraFrame(
        0.1 * seq,
        seq,
        np.zeros((K.height, K.width, 3), np.uint8),
        np.full((K.height, K.width), depth_m, np.float32),
        K,
    )


def _shown_map(chunks: list[rc.Chunk], at_s: float) -> np.ndarray:
    """What the 3D view draws of the obstacle map at `at_s`: every block's latest points."""
    blocks = {c.entity_path for c in chunks if c.entity_path.startswith(f"/{OBSTACLES}/")}
    shown = []
    for block in blocks:
        times, pts = _column(chunks, block, "Points3D:positions")
        clears, _ = _column(chunks, block, "Clear:is_recursive")
        t_pts = max((t for t in times if t <= at_s), default=None)
        t_clear = max((t for t in clears if t <= at_s), default=None)
        if t_pts is not None and (t_clear is None or t_pts > t_clear):
            shown.append(np.asarray(pts[list(times).index(t_pts)]))
    return np.vstack(shown) if shown else np.zeros((0, 3))


def _same_points(a: np.ndarray, b: np.ndarray) -> bool:
    key = lambda p: np.round(p, 4)[np.lexsort(np.round(p, 4).T[::-1])]  # noqa: E731
    return a.shape == b.shape and np.allclose(key(a), key(b), atol=1e-4)


def test_the_obstacle_map_is_shown_whole_while_only_the_blocks_that_change_are_logged(tmp_path):
    rrd = tmp_path / "map.rrd"
    recording = Recording(rrd)
    perception = SimpleNamespace(obstacles=ObstacleMap())
    T_world_odom = np.eye(4)
    T_world_odom[:3, 3] = [0.5, -0.2, 0.0]
    view = ObstacleView(recording, perception, T_world_odom)
    m = perception.obstacles
    m.integrate(_wall(1.0, 0), T_LOOK_AHEAD, FAR_BODY)
    m.integrate(_wall(1.0, 1), T_LOOK_AHEAD, FAR_BODY)
    view.step(1.0)
    first = m.occupied() + T_world_odom[:3, 3]
    m.integrate(_wall(1.5, 2), T_LOOK_BACK, FAR_BODY)  # a second wall behind: new blocks, the first wall's unchanged
    m.integrate(_wall(1.5, 3), T_LOOK_BACK, FAR_BODY)
    view.step(2.0)
    second = m.occupied() + T_world_odom[:3, 3]
    # the robot's arm sweeps through the near wall: the map forgets the voxels inside it
    arm = BodyCapsules(np.array([[1.0, -1.0, 0.4]]), np.array([[1.0, 1.0, 1.6]]), np.array([0.12]))
    m.integrate(_wall(1.5, 4), T_LOOK_BACK, arm)
    view.step(3.0)
    third = m.occupied() + T_world_odom[:3, 3]
    recording.close()
    chunks = _chunks(rrd)
    assert len(first) < len(second) and len(third) < len(second)
    for at_s, expected in ((1.0, first), (2.0, second), (3.0, third)):
        assert _same_points(_shown_map(chunks, at_s), expected), at_s
    # at 2 s only the far wall's blocks went out: the near wall's blocks were not logged again
    logged_at_2 = [
        c
        for c in chunks
        if c.entity_path.startswith(f"/{OBSTACLES}/") and 2.0 in _column([c], c.entity_path, "Points3D:positions")[0]
    ]
    near_blocks = {
        c.entity_path
        for c in chunks
        if c.entity_path.startswith(f"/{OBSTACLES}/") and 1.0 in _column([c], c.entity_path, "Points3D:positions")[0]
    }
    assert logged_at_2 and not near_blocks & {c.entity_path for c in logged_at_2}


def test_the_tree_view_puts_each_node_on_its_own_row_indented_under_its_parent(tmp_path):
    leaves = [py_trees.behaviours.Success(name) for name in ("find", "walk_up", "grasp_rim", "turn")]
    inner = py_trees.composites.Sequence("find_then_walk", memory=True, children=leaves[:2])
    root = py_trees.composites.Sequence("valve_task", memory=True, children=[inner, *leaves[2:]])
    rrd = tmp_path / "tree.rrd"
    recording = Recording(rrd)
    TreeView(recording, root)
    recording.close()
    _, nodes = _column(_chunks(rrd), "/tree", "GraphNodes:node_ids")
    _, positions = _column(_chunks(rrd), "/tree", "GraphNodes:positions")
    _, labels = _column(_chunks(rrd), "/tree", "GraphNodes:labels")
    names = nodes[-1]
    assert names == ["valve_task", "find_then_walk", "find", "walk_up", "grasp_rim", "turn"]  # depth first
    assert labels[-1][0] == "valve_task: invalid"
    xy = dict(zip(names, positions[-1], strict=True))
    assert len({y for _, y in xy.values()}) == len(names)  # a row per node: no label over another
    # where each label starts: the viewer centres a label on its node
    start = {n: xy[n][0] - 0.5 * TREE_CHAR * len(f"{n}: invalid") for n in names}
    assert start["find"] == pytest.approx(start["walk_up"]) and start["grasp_rim"] == pytest.approx(start["turn"])
    assert start["find_then_walk"] == pytest.approx(start["turn"])
    assert start["valve_task"] < start["find_then_walk"] < start["find"]
