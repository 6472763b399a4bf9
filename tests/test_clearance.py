"""The valve's solid as release judges the arm against it: distances, and what counts as its mount."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import pytest

from lowlevel.joints import HOME_POSTURE
from motion.clearance import ValveShape, sweep
from motion.ik import WholeBodyIK

# a 0.14 m wheel 0.48 m ahead of the robot, facing it (-x), as perception places one
WHEEL = ValveShape("wheel", np.array([0.483, 0.011, 0.848]), np.array([-1.0, 0.0, 0.0]), 0.14, 0.02)


def test_the_wheel_s_solid_measures_from_its_rim_and_faces():
    d = WHEEL.distance(np.array([[0.40, 0.011, 0.848], [0.483, 0.011, 1.088], [0.483, 0.011, 0.848]]))
    assert np.allclose(d, [0.063, 0.1, -0.02])


def test_a_wheel_s_mount_and_the_space_it_was_turned_in_are_about_its_axis():
    # WHEEL faces the robot (-x): a wall 8 cm behind it, the hand's place 15 cm in front of the rim,
    # a box 0.5 m beside it on its plane, the robot's chest 0.45 m in front
    wall_near, wall_far = [0.56, 0.1, 0.85], [0.56, 0.5, 0.85]
    worked, beside, chest = [0.33, -0.2, 0.85], [0.48, -0.49, 0.81], [0.03, 0.0, 0.85]
    around = WHEEL.around(np.array([wall_near, wall_far, worked, beside, chest]), beyond_rim_m=0.15, in_front_m=0.25)
    assert around.tolist() == [True, False, True, False, False]
    lever = ValveShape("lever", WHEEL.centre, np.array([0.0, -1.0, 0.0]), 0.3, 0.025)
    assert not lever.around(np.array([wall_near]), 0.15, 0.25).any()


@dataclass(frozen=True)
class Ball:
    centre: np.ndarray
    radius_m: float

    def distance(self, points: np.ndarray) -> np.ndarray:
        return np.linalg.norm(np.atleast_2d(points) - self.centre, axis=1) - self.radius_m


@pytest.mark.parametrize(
    "between, near",
    [
        (("rightPalm", "rightIndexTip"), "Medial"),  # a rim tube inside the open hand: a finger's middle
        (("Body_RSY", "Body_REP"), "upper arm 2/4"),  # a box's corner at the upper arm's middle
        (("Body_REP", "Body_RWP"), "forearm 2/4"),
    ],
)
def test_the_arm_is_judged_along_its_links_and_at_its_fingers(robot, between, near):
    """A 1.5 cm ball halfway between two of the arm's points, farther than the way home's 3 cm
    clearance from both: the sweep finds it touching the arm, and names where."""
    ik = WholeBodyIK(robot, ("waist", "right_arm", "head"), floating_base=False)
    home = {j: HOME_POSTURE.get(j, 0.0) for j in robot.joints}
    ik.reset(home)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, ik.model.full_configuration(ik.model.configuration(home)))
    a, b = (data.oMf[robot.frame_id(f)].translation for f in between)
    ball = Ball((a + b) / 2.0, 0.015)
    assert min(ball.distance(a)[0], ball.distance(b)[0]) > 0.03
    seen = sweep(robot, ik.model, home, home, ball, samples=1)
    assert seen.clearance_m < 0.01, seen
    assert near in seen.frame, seen
