"""The self-collision guard: free at home, names the pair it finds, sees collisions along a motion,
and has the hands in its model as the simulator has them against the body."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from lowlevel.joints import HOME_POSTURE
from sim_worlds.physics import Physics
from sim_worlds.referee import Referee
from sim_worlds.scene import ROBOT_MJCF, build_scene
from sim_worlds.world_file import world_from_text
from supervisor.robot_model import RobotModel
from supervisor.self_collision import SelfCollisionGuard, hand_of


@pytest.fixture(scope="module")
def guard() -> SelfCollisionGuard:
    return SelfCollisionGuard(RobotModel(ROBOT_MJCF))


def posture(**joints: float) -> dict[str, float]:
    return {**HOME_POSTURE, **joints}


def test_home_posture_is_free_with_margin(guard):
    q = guard.robot.configuration(HOME_POSTURE)
    assert guard.first_collision(q) is None
    report = guard.check(q)
    assert report.free and report.min_distance_m > 0.01


def test_shapes_are_inflated_by_5_percent_in_volume(guard):
    assert guard.scale**3 == pytest.approx(1.05)


def test_arm_swung_into_the_hip_is_named(guard):
    pair = guard.first_collision(guard.robot.configuration(posture(RSR=0.6)))
    assert pair is not None and "Body_Hip" in pair and any(p.startswith("Body_R") for p in pair)


def test_forearm_folded_across_the_chest_collides_with_the_torso(guard):
    report = guard.check(guard.robot.configuration(posture(RSP=-1.2, REB=-2.2, RSY=1.2)))
    assert not report.free
    assert any("Body_Torso" in pair for pair in report.colliding)
    assert report.min_distance_m < 0


def test_inflation_catches_what_the_bare_shapes_would_miss(guard):
    # Bring the right forearm towards the hip until the inflated model first reports contact:
    # at that angle the bare shapes are still apart, which is the safety margin of the thesis.
    bare = SelfCollisionGuard(guard.robot, inflation_volume=0.0)
    for i in range(200):
        rsr = 0.2 + i * 0.002
        if guard.first_collision(guard.robot.configuration(posture(RSR=rsr))) is not None:
            break
    else:
        pytest.fail("no contact found")
    assert bare.first_collision(bare.robot.configuration(posture(RSR=rsr))) is None


def test_motion_through_a_collision_is_caught_between_two_free_postures(guard):
    # Both ends free, but sweeping the arm across the body passes through the torso.
    q0 = guard.robot.configuration(posture(RSP=-1.4, RSY=0.0, REB=-0.3))
    q1 = guard.robot.configuration(posture(RSP=-1.4, RSY=1.5, REB=-2.0))
    q_end = guard.robot.configuration(posture(RSP=-0.2, REB=-0.3))
    assert guard.first_collision(q0) is None
    hit = guard.check_motion(q0, q1)
    assert hit is not None and 0 < hit[0] <= 1
    assert guard.check_motion(guard.robot.configuration(HOME_POSTURE), q_end) is None


def test_pair_list_excludes_adjacent_and_mjcf_excluded_bodies(guard):
    names = {frozenset(p) for p in guard.pair_names}
    assert frozenset(("Body_Hip", "Body_RHP")) not in names  # excluded in the MJCF
    assert frozenset(("Body_RKP", "Body_RHP")) not in names  # parent and child
    assert frozenset(("Body_Torso", "Body_RWY")) in names
    # the hands against the body and the other hand, never against themselves or their own wrist's links
    assert {
        frozenset(("Body_Torso", "rightPalm")),
        frozenset(("Body_Hip", "rightIndexDistal")),
        frozenset(("rightPalm", "leftPalm")),
        frozenset(("Body_LWY", "rightThumbDistal")),
    } <= names
    assert frozenset(("rightPalm", "rightIndexDistal")) not in names
    assert frozenset(("Body_RWP", "rightIndexDistal")) not in names
    assert frozenset(("Body_RWY", "rightThumbProximal")) not in names


def test_a_closed_hand_at_home_is_free(guard):
    closed = posture(**{f"{s}F{k}": 1.5 for s in "RL" for k in range(1, 6)})
    assert guard.first_collision(guard.robot.configuration(closed)) is None


def test_a_palm_against_the_torso_is_named(guard):
    # the forearm folded across the chest: the open hand reaches the torso before the wrist does
    for reb in np.linspace(-0.3, -2.3, 81):
        pair = guard.first_collision(guard.robot.configuration(posture(RSP=-0.8, RSY=1.4, REB=float(reb))))
        if pair is not None:
            break
    assert pair is not None and "Body_Torso" in pair and any(hand_of(b) == "right" for b in pair), pair


def random_arm_postures(robot, n: int, seed: int):
    """Both arms and the fingers anywhere within their limits, the rest at home."""
    rng = np.random.default_rng(seed)
    joints = [j for j in robot.joints if j[0] in "RL" and j[1:3] in ("SP", "SR", "SY", "EB", "WY", "WP")]
    fingers = [f"{s}F{k}" for s in "RL" for k in range(1, 6)]
    for _ in range(n):
        p = dict(HOME_POSTURE)
        for j in joints:
            p[j] = float(rng.uniform(robot.joints[j].lower, robot.joints[j].upper))
        p.update({f: float(rng.uniform(0.0, 1.55)) for f in fingers})
        yield p


def test_every_hand_contact_the_simulator_finds_the_guard_finds(guard):
    """The guard's hand capsules enclose the simulator's shapes: wherever MuJoCo puts a palm or a
    finger against the body or the other hand, the guard (inflated) sees a collision too."""
    m = mujoco.MjModel.from_xml_path(str(ROBOT_MJCF))
    d = mujoco.MjData(m)
    robot = guard.robot
    found = 0
    for p in random_arm_postures(robot, 400, seed=7):
        q = robot.configuration(p)
        d.qpos[:] = q[[0, 1, 2, 6, 3, 4, 5, *range(7, robot.model.nq)]]  # MuJoCo's quaternion is w first
        mujoco.mj_forward(m, d)
        hands = [
            c
            for c in d.contact[: d.ncon]
            if m.geom_bodyid[c.geom1]
            and m.geom_bodyid[c.geom2]  # not the floor
            and any(hand_of(m.body(m.geom_bodyid[g]).name) for g in (c.geom1, c.geom2))
        ]
        if hands:
            found += 1
            assert guard.first_collision(q) is not None, [
                (m.body(m.geom_bodyid[c.geom1]).name, m.body(m.geom_bodyid[c.geom2]).name) for c in hands
            ]
    assert found >= 10  # the sample does reach the body with the hands


def test_the_referee_counts_a_palm_against_the_torso(guard):
    scene = build_scene(world_from_text("valve: null\n"))
    physics = Physics(scene)
    referee = Referee(physics)
    referee.step(0.0)
    assert referee.self_collision_cycles == 0  # standing at home, hands open: no contact
    m, d = physics.model, physics.data
    for reb in np.linspace(-0.3, -2.3, 81):  # the forearm folded across the chest, as above
        for joint, value in (("RSP", -0.8), ("RSY", 1.4), ("REB", float(reb))):
            d.qpos[m.jnt_qposadr[m.joint(joint).id]] = value
        mujoco.mj_forward(m, d)
        referee.step(0.0)
        if referee.hand_contact_cycles:
            break
    figures = referee.figures()
    assert figures["hand_contact_cycles"] == 1 and figures["self_collision_cycles"] >= 1
    assert any("Body_Torso" in p and "right" in p for p in figures["self_collision_pairs"]), figures
