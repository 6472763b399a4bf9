"""The thesis's end-effector velocity line: it holds V_d, starts on the map, stays near it, within limits."""

from __future__ import annotations

import numpy as np
import pytest

from motion.srm import build_srm
from motion.velocity_line import NoVelocityLine, plan_velocity_line


@pytest.fixture(scope="module")
def srm(robot, guard):
    # The map the skills use (the thesis's density): a line must stay within d of it, which a
    # sparser map makes a matter of where its few samples fell.
    return build_srm(robot, "right_arm", guard=guard)


@pytest.mark.parametrize(
    "velocity, duration", [((1.0, 0.0, 0.5), 0.1), ((2.0, 0.0, 1.0), 0.06), ((0.0, 0.0, -1.2), 0.08)]
)
def test_the_line_holds_the_velocity_within_2_percent(robot, guard, srm, velocity, duration):
    v_d = np.array(velocity)
    line = plan_velocity_line(robot, srm, v_d, duration, guard=guard, seed=2)
    n = round(duration / 0.005)
    assert len(line.points) == n + 1 and np.allclose(line.times_s, 0.005 * np.arange(n + 1))
    # Eq. 7: L_d(n) = n T_r V_d + L_d(0), and the postures put the hand on it at V_d.
    assert np.allclose(line.points, line.points[0] + line.times_s[:, None] * v_d)
    error = np.linalg.norm(line.velocities() - v_d, axis=1) / np.linalg.norm(v_d)
    assert error.max() <= 0.02


def test_the_line_starts_on_a_map_sample_and_stays_near_the_map(robot, guard, srm):
    line = plan_velocity_line(robot, srm, np.array([1.0, 0.0, 0.5]), 0.1, d=0.02, guard=guard, seed=2)
    # Eqs. 9 and 15: L_d(0) is a sample's position and its posture is the sample's.
    assert np.array_equal(line.points[0], srm.positions[line.start_index])
    assert np.array_equal(line.postures[0], srm.joint_values[line.start_index])
    assert srm.within(line.points, 0.02).all()  # eq. 28


def test_every_posture_is_within_limits_collision_free_and_within_speed(robot, guard, srm):
    line = plan_velocity_line(robot, srm, np.array([2.0, 0.0, 1.0]), 0.06, guard=guard, seed=2)
    names = line.joint_names
    lower = np.array([robot.joints[j].lower for j in names])
    upper = np.array([robot.joints[j].upper for j in names])
    vmax = np.array([robot.joints[j].vmax for j in names])
    assert np.all(line.postures >= lower) and np.all(line.postures <= upper)
    assert np.all(np.abs(np.diff(line.postures, axis=0)) <= vmax * 0.005 + 1e-12)
    for row in line.postures:
        q = srm.static_q.copy()
        q[[robot.joints[j].q_indices[0] for j in names]] = row
        assert guard.first_collision(q) is None


def test_the_same_seed_gives_the_same_line(robot, guard, srm):
    a = plan_velocity_line(robot, srm, np.array([1.0, 0.0, 0.5]), 0.05, guard=guard, seed=4)
    b = plan_velocity_line(robot, srm, np.array([1.0, 0.0, 0.5]), 0.05, guard=guard, seed=4)
    assert a.start_index == b.start_index and np.array_equal(a.postures, b.postures)


def test_the_trajectory_is_ready_for_the_supervisor(robot, guard, srm):
    line = plan_velocity_line(robot, srm, np.array([1.0, 0.0, 0.5]), 0.05, guard=guard, seed=4)
    times, postures = line.trajectory(start_time_s=1.0)
    assert times[0] == 1.0 and np.all(np.diff(times) > 0)
    assert set(postures[0]) == set(srm.joint_names) and len(postures) == len(times)


def test_an_impossible_line_is_reported(robot, guard, srm):
    with pytest.raises(NoVelocityLine, match="no line"):
        plan_velocity_line(robot, srm, np.array([50.0, 0.0, 0.0]), 0.05, guard=guard, max_draws=20)


@pytest.mark.parametrize(
    "velocity, duration, period, message",
    [
        ((1.0, np.nan, 0.0), 0.1, 0.005, "V_d"),
        ((0.0, 0.0, 0.0), 0.1, 0.005, "V_d"),
        ((1.0, 0.0, 0.0), 0.0123, 0.005, "whole multiple"),
        ((1.0, 0.0, 0.0), 0.1, -0.005, "T_r"),
    ],
)
def test_bad_arguments_are_value_errors(robot, guard, srm, velocity, duration, period, message):
    with pytest.raises(ValueError, match=message):
        plan_velocity_line(robot, srm, np.array(velocity), duration, period_s=period, guard=guard)
