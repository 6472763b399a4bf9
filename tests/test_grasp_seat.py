"""The hand's seat on the rim, as grasp measures it and turn_valve's arcs command it: wherever the
closed fingers put the hand against the grasp pose, every arc pose holds it seated the same way at
its own rim angle (the seat turns with the hand), on wheels of any size, height and facing."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from skills.grasp import seat_on, seated_pose
from skills.hand import Rim


@pytest.mark.parametrize("seed", range(6))
def test_an_arc_holds_the_hand_seated_as_the_grasp_left_it(seed):
    rng = np.random.default_rng(seed)
    yaw = math.radians(180.0 + rng.uniform(-30.0, 30.0))
    rim = Rim.of(
        [rng.uniform(0.4, 0.6), rng.uniform(-0.3, 0.3), rng.uniform(0.8, 1.2)],
        [math.cos(yaw), math.sin(yaw), 0.0],  # out of the face, towards the robot
        rng.uniform(0.10, 0.20),
    )
    phi = rng.uniform(-1.5, 0.5)
    standoff, radial = rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01)
    twist = pin.exp3(rng.uniform(-0.1, 0.1, 3))
    pose = rim.grasp_pose(phi, radial, standoff)
    held = seat_on(rim, pin.SE3(pose.rotation @ twist, pose.translation), phi)
    assert held["seat_standoff_m"] == pytest.approx(standoff, abs=1e-9)
    assert held["seat_radial_m"] == pytest.approx(radial, abs=1e-9)
    for turned in (0.0, 0.5, 1.4):
        want = rim.grasp_pose(phi + turned, radial, standoff)
        got = seated_pose(rim, phi + turned, held)
        np.testing.assert_allclose(got.translation, want.translation, atol=1e-9)
        np.testing.assert_allclose(got.rotation, want.rotation @ twist, atol=1e-9)


def test_a_grasp_without_a_seat_holds_the_grasp_pose():
    rim = Rim.of([0.5, 0.0, 1.0], [-1.0, 0.0, 0.0], 0.19)
    got, want = seated_pose(rim, -0.8, {}), rim.grasp_pose(-0.8)
    np.testing.assert_allclose(got.homogeneous, want.homogeneous, atol=1e-12)
