"""The sparse reachable map: determinism, what it stores, coverage, queries, the cache, and stance selection."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from lowlevel.joints import HOME_POSTURE
from sim_worlds.scene import ROBOT_MJCF
from motion.ik import WholeBodyIK, robot_frame_configuration
from motion.srm import (
    SparseReachableMap,
    build_srm,
    choose_stance,
    lever_arc_path,
    stance_score,
    to_robot_frame,
    wheel_rim_path,
)
from motion.srm_cache import CACHE_ENV
from supervisor import self_collision
from supervisor.robot_model import RobotModel
from supervisor.self_collision import SelfCollisionGuard

SAMPLES = 3000


@pytest.fixture(scope="module")
def srm(robot, guard) -> SparseReachableMap:
    return build_srm(robot, "right_arm", SAMPLES, seed=0, guard=guard, use_cache=False)


@pytest.fixture(scope="module")
def grasp_srm(robot, guard) -> SparseReachableMap:
    return build_srm(robot, "right_arm", 5000, seed=1, frame="rightGrasp", guard=guard, use_cache=False)


def random_reachable(robot, guard, joints, n, seed, frame="rightPalm") -> np.ndarray:
    rng = np.random.default_rng(seed)
    q0 = robot_frame_configuration(robot, HOME_POSTURE)
    out = []
    while len(out) < n:
        q = q0.copy()
        for j in joints:
            q[robot.joints[j].q_indices[0]] = rng.uniform(robot.joints[j].lower, robot.joints[j].upper)
        if guard.first_collision(q) is None:
            robot.forward(q)
            out.append(robot.frame_placement(frame).translation.copy())
    return np.array(out)


def test_the_same_seed_gives_the_same_map_and_another_seed_another(robot, guard, srm):
    again = build_srm(robot, "right_arm", SAMPLES, seed=0, guard=guard, use_cache=False)
    assert np.array_equal(again.joint_values, srm.joint_values)
    assert np.array_equal(again.positions, srm.positions)
    other = build_srm(robot, "right_arm", SAMPLES, seed=1, guard=guard, use_cache=False)
    assert not np.array_equal(other.positions[:100], srm.positions[:100])


def test_samples_are_within_limits_collision_free_and_store_their_forward_kinematics(robot, guard, srm):
    assert 0.5 * SAMPLES < len(srm) < SAMPLES  # the guard rejected some draws, kept most
    lower = np.array([robot.joints[j].lower for j in srm.joint_names])
    upper = np.array([robot.joints[j].upper for j in srm.joint_names])
    assert np.all(srm.joint_values >= lower) and np.all(srm.joint_values <= upper)
    for k in range(0, len(srm), 97):
        q = srm.configuration(k)
        assert guard.first_collision(q) is None
        robot.forward(q)
        oMf = robot.frame_placement("rightPalm")
        assert np.allclose(oMf.translation, srm.positions[k], atol=1e-12)
        assert np.allclose(oMf.rotation, srm.rotation(k), atol=1e-9)
        # The static joints sit at the home posture, in the robot frame.
        assert q[robot.joints["LEB"].q_indices[0]] == HOME_POSTURE["LEB"]


def test_the_map_covers_where_the_hand_can_go(robot, guard, srm):
    """Fresh reachable hand positions (other draws) lie within 5 cm of a stored one."""
    fresh = random_reachable(robot, guard, srm.joint_names, 300, seed=99)
    assert srm.within(fresh, 0.05).mean() >= 0.95
    # ... and places the hand cannot reach are not in it.
    assert not srm.within(np.array([[1.5, 0.0, 1.0], [0.0, 0.0, 0.1], [0.0, 1.0, 1.0]]), 0.05).any()


def test_nearest_is_the_brute_force_nearest_within_d(srm):
    rng = np.random.default_rng(5)
    lo, hi = srm.positions.min(axis=0), srm.positions.max(axis=0)
    for p in rng.uniform(lo - 0.1, hi + 0.1, size=(200, 3)):
        dist = np.linalg.norm(srm.positions - p, axis=1)
        hit = srm.nearest(p, d=0.04)
        if dist.min() >= 0.04:
            assert hit is None
        else:
            assert hit.index == int(np.argmin(dist)) and hit.distance_m == pytest.approx(dist.min())
            assert hit.joints == srm.posture(hit.index)


def test_an_oriented_query_returns_the_best_turned_sample_within_d(srm):
    rng = np.random.default_rng(6)
    for k in rng.integers(len(srm), size=30):
        p = srm.positions[k] + rng.normal(0, 0.01, 3)
        wanted = pin.exp3(rng.normal(0, 1.0, 3))
        hit = srm.nearest(p, d=0.05, rotation=wanted)
        near = np.flatnonzero(np.linalg.norm(srm.positions - p, axis=1) <= 0.05)
        angles = [np.linalg.norm(pin.log3(wanted.T @ srm.rotation(i))) for i in near]
        assert hit.distance_m <= 0.05
        assert np.linalg.norm(pin.log3(wanted.T @ hit.rotation)) == pytest.approx(min(angles), abs=1e-9)


def test_seeding_the_ik_from_the_map_reaches_hard_targets(robot, guard, srm):
    """Targets behind the body defeat an IK started from home; from the map's posture they do not."""
    targets = random_reachable(robot, guard, srm.joint_names, 40, seed=11)
    ik = WholeBodyIK(robot, groups=("right_arm",), floating_base=False, dt=0.01)
    from_home = from_map = 0
    for x in targets:
        ik.reset(HOME_POSTURE)
        ik.set_hand_target("right", x)
        from_home += ik.reach(max_iterations=100).converged
        ik.reset({**HOME_POSTURE, **srm.nearest(x).joints})
        from_map += ik.reach(max_iterations=100).converged
    assert from_map == len(targets) and from_map > from_home


def test_the_cache_is_keyed_by_model_chain_seed_and_samples(robot, guard, tmp_path, monkeypatch):
    a = build_srm(robot, "right_arm", 400, seed=3, guard=guard, cache=tmp_path)
    files = list(tmp_path.glob("*.npz"))
    assert len(files) == 1
    loaded = build_srm(robot, "right_arm", 400, seed=3, guard=guard, cache=tmp_path)
    assert loaded.key == a.key and np.array_equal(loaded.joint_values, a.joint_values)
    keys = {
        a.key,
        build_srm(robot, "right_arm", 400, seed=4, guard=guard, cache=tmp_path).key,
        build_srm(robot, "right_arm", 401, seed=3, guard=guard, cache=tmp_path).key,
        build_srm(robot, "left_arm", 400, seed=3, guard=guard, cache=tmp_path).key,
    }
    assert len(keys) == 4 and len(list(tmp_path.glob("*.npz"))) == 4
    # A changed model file (same joints, one more comment) is another key: no stale map is loaded.
    changed = tmp_path / "hubo_changed.xml"
    changed.write_text(ROBOT_MJCF.read_text() + "\n<!-- changed -->\n")
    other_robot = RobotModel(changed)
    assert build_srm(other_robot, "right_arm", 400, seed=3, cache=tmp_path).key != a.key
    # A damaged cache file is rebuilt, not trusted.
    files[0].write_bytes(b"not a map")
    rebuilt = build_srm(robot, "right_arm", 400, seed=3, guard=guard, cache=tmp_path)
    assert np.array_equal(rebuilt.joint_values, a.joint_values)
    assert np.load(files[0])["key"] == a.key
    # The environment variable moves the default cache.
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "env"))
    build_srm(robot, "right_arm", 300, seed=3, guard=guard)
    assert len(list((tmp_path / "env").glob("*.npz"))) == 1


def guard_from_source(robot: RobotModel, source: str, name: str, tmp_path, monkeypatch) -> SelfCollisionGuard:
    """A self-collision guard whose module is `source`, imported from a file of its own."""
    path = tmp_path / f"{name}.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, name, module)  # dataclasses look their module up while it loads
    spec.loader.exec_module(module)
    return module.SelfCollisionGuard(robot)


def test_a_changed_guard_cannot_load_a_map_the_old_one_built(robot, guard, tmp_path, monkeypatch):
    """The key holds the guard's source: the same code files the same map, an edited guard another."""
    source = Path(self_collision.__file__).read_text()
    edited = source.replace(
        "_HAND_PARTS = (", "_HAND_PARTS = (  # any edit, even one the verdicts may not show, is a new key\n    "
    )
    assert edited != source
    a = build_srm(robot, "right_arm", 200, seed=3, guard=guard, cache=tmp_path)
    same = build_srm(
        robot,
        "right_arm",
        200,
        seed=3,
        guard=guard_from_source(robot, source, "guard_copy", tmp_path, monkeypatch),
        cache=tmp_path,
    )
    assert same.key == a.key and len(list(tmp_path.glob("srm-*.npz"))) == 1
    changed = build_srm(
        robot,
        "right_arm",
        200,
        seed=3,
        guard=guard_from_source(robot, edited, "guard_edited", tmp_path, monkeypatch),
        cache=tmp_path,
    )
    assert changed.key != a.key and len(list(tmp_path.glob("srm-*.npz"))) == 2


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"chain": "tail"}, "unknown joint group 'tail'"),
        ({"chain": ("RSP", "XYZ"), "frame": "rightPalm"}, "XYZ"),
        ({"chain": ("RSP", "REB")}, "no default end-effector frame"),
        ({"frame": "noSuchFrame"}, "noSuchFrame"),
        ({"samples": 0}, "positive integer"),
    ],
)
def test_bad_build_arguments_are_value_errors(robot, guard, kwargs, message):
    with pytest.raises(ValueError, match=message):
        build_srm(robot, **{"samples": 10, "guard": guard, "use_cache": False, **kwargs})


def test_bad_queries_are_value_errors(srm):
    with pytest.raises(ValueError, match="finite"):
        srm.nearest(np.array([0.1, np.nan, 1.0]))
    with pytest.raises(ValueError, match="finite"):
        srm.within(np.array([[0.1, 0.2]]), 0.05)


# --- stance selection --------------------------------------------------------------------------


def box_map(lo, hi, step=0.01) -> SparseReachableMap:
    """A synthetic map: a dense grid of points filling a box, to test the scoring rules exactly."""
    axes = [np.arange(a, b + 1e-9, step) for a, b in zip(lo, hi)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    n = len(pts)
    quats = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    return SparseReachableMap(
        "box", ("RSP",), "rightPalm", np.zeros(65), pts, quats, np.zeros((n, 1)), n, 0, "synthetic", [8]
    )


def test_a_path_point_counts_only_with_its_margin_inside_the_map():
    box = box_map((0.0, -0.3, 0.8), (0.4, 0.0, 1.2))
    inside_deep = np.array([[0.2, -0.15, 1.0]])
    near_edge = np.array([[0.39, -0.15, 1.0]])  # 1 cm from the box's +x face
    for path, margin, expected in ((inside_deep, 0.05, 1.0), (near_edge, 0.0, 1.0), (near_edge, 0.05, 0.0)):
        assert stance_score(path, [box], 0.0, 0.0, 0.0, d=0.015, margin=margin) == expected
    # The stance moves the robot: the same world point seen from a robot 1 m back is out of reach.
    assert stance_score(inside_deep + [1.0, 0.0, 0.0], [box], 1.0, 0.0, 0.0, d=0.015, margin=0.05) == 1.0
    assert stance_score(inside_deep, [box], -1.0, 0.0, 0.0, d=0.015, margin=0.0) == 0.0


def test_require_all_needs_every_map():
    right = box_map((0.0, -0.4, 0.8), (0.4, 0.0, 1.2))
    left = box_map((0.0, 0.0, 0.8), (0.4, 0.4, 1.2))
    path = np.array([[0.2, -0.2, 1.0], [0.2, 0.2, 1.0]])
    assert stance_score(path, [right, left], 0, 0, 0, d=0.015, margin=0.03, require="any") == 1.0
    assert stance_score(path, [right, left], 0, 0, 0, d=0.015, margin=0.03, require="all") == 0.0


def test_robot_frame_transform_matches_the_stance():
    p = to_robot_frame(np.array([[2.0, 1.0, 1.0]]), 1.0, 1.0, math.pi / 2)
    assert np.allclose(p, [[0.0, -1.0, 1.0]])


def test_the_wheel_rim_path_lies_on_the_rim_counter_clockwise_from_the_right():
    c, n = np.array([1.5, 0.2, 1.0]), np.array([-1.0, 0.0, 0.0])
    rim = wheel_rim_path(c, n, 0.2, points=8)
    assert np.allclose(np.linalg.norm(rim - c, axis=1), 0.2) and np.allclose((rim - c) @ n, 0.0)
    # Facing the valve (looking along +x), the right is -y; a quarter turn on is the top.
    assert np.allclose(rim[0], c + [0, -0.2, 0]) and np.allclose(rim[2], c + [0, 0, 0.2])


def test_the_lever_arc_starts_along_the_handle_and_goes_down():
    pivot, n = np.array([1.5, 0.0, 1.0]), np.array([-1.0, 0.0, 0.0])
    arc = lever_arc_path(pivot, n, np.array([0.0, -1.0, 0.0]), 0.33, points=3)
    assert np.allclose(arc[0], pivot + [0, -0.8 * 0.33, 0]) and np.allclose(arc[-1], pivot + [0, 0, -0.8 * 0.33])


# A 5000-sample map is sparser than the default 20000: it takes a d of 4 cm, not 3, to be continuous.
D_SMALL_MAP = 0.04


def test_the_chosen_stance_reaches_the_whole_rim(robot, grasp_srm):
    centre, normal = np.array([1.4, 0.3, 1.0]), np.array([-1.0, 0.0, 0.0])
    rim = wheel_rim_path(centre, normal, 0.19, points=24)
    stance = choose_stance(rim, normal, [grasp_srm], d=D_SMALL_MAP)
    assert stance.score == 1.0
    assert abs(math.remainder(stance.yaw - 0.0, 2 * math.pi)) <= math.pi / 6 + 1e-9  # it faces the valve
    assert 0.3 - 1e-9 <= centre[0] - stance.x <= 0.9 + 1e-9
    assert stance_score(rim, [grasp_srm], stance.x, stance.y, stance.yaw, d=D_SMALL_MAP) == stance.score
    assert stance_score(rim, [grasp_srm], stance.x - 1.0, stance.y, stance.yaw, d=D_SMALL_MAP) == 0.0  # too far
    # From there the IK, seeded by the map, puts the grasp frame on every rim point.
    ik = WholeBodyIK(robot, groups=("right_arm",), floating_base=False)
    for p in to_robot_frame(rim[::3], stance.x, stance.y, stance.yaw):
        ik.reset({**HOME_POSTURE, **grasp_srm.nearest(p).joints})
        ik.set_hand_target("right", p, frame="rightGrasp")
        assert ik.reach(tolerance_m=1e-3, max_iterations=100).converged


def test_a_lever_stance_covers_its_arc(grasp_srm):
    pivot, normal = np.array([1.2, -0.2, 1.0]), np.array([-1.0, 0.0, 0.0])
    arc = lever_arc_path(pivot, normal, np.array([0.0, -1.0, 0.0]), 0.33)
    stance = choose_stance(arc, normal, [grasp_srm], d=D_SMALL_MAP)
    assert stance.score == 1.0


def test_bad_stance_arguments_are_value_errors(srm):
    rim = wheel_rim_path(np.array([1.0, 0, 1.0]), np.array([-1.0, 0, 0]), 0.2)
    with pytest.raises(ValueError, match="vertical"):
        choose_stance(rim, np.array([0.0, 0.0, 1.0]), [srm])
    with pytest.raises(ValueError, match="no reachable map"):
        choose_stance(rim, np.array([-1.0, 0.0, 0.0]), [])
    with pytest.raises(ValueError, match="require"):
        stance_score(rim, [srm], 0, 0, 0, require="both")
    with pytest.raises(ValueError, match="radius"):
        wheel_rim_path(np.array([1.0, 0, 1.0]), np.array([-1.0, 0, 0]), math.nan)
