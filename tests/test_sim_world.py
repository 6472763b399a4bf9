"""The simulated world behaves physically: the robot stands, valves resist, falls are detected."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from executive.sim_session import SimSession
from sim_worlds.fall_detector import tilt_deg
from sim_worlds.physics import Push
from sim_worlds.scene import VALVE_BODY, VALVE_JOINT
from sim_worlds.world_file import World, world_from_text


def _world(valve_yaml: str = "", extra: str = "") -> World:
    return world_from_text(f"valve:\n{valve_yaml}\n{extra}" if valve_yaml else extra or "seed: 0\n")


def _standing_session(world: World) -> SimSession:
    s = SimSession(world)
    s.hold_home_posture()
    return s


def test_robot_stands_60_s_with_torso_tilt_below_5_deg():
    s = _standing_session(_world())
    torso = s.physics.model.body("Body_Torso").id
    worst = [0.0]

    class TiltProbe:
        name = "tilt_probe"

        def step(self, now_s: float) -> None:
            worst[0] = max(worst[0], tilt_deg(s.physics.data.xmat[torso]))

    s.runner.add(TiltProbe(), 0.01, 99)
    reached = s.run(60.0)
    assert reached == pytest.approx(60.0)
    assert not s.falls.fell
    assert worst[0] < 5.0


class _RimPush:
    """A force tangent to the valve's rim (or perpendicular to the lever at its end), every step."""

    name = "rim_push"

    def __init__(self, s: SimSession, force_n: float, lever_arm_m: float):
        self.s, self.force, self.arm = s, force_n, lever_arm_m
        m = s.physics.model
        self.body = m.body(VALVE_BODY).id
        self.axis = m.jnt_axis[m.joint(VALVE_JOINT).id]

    def step(self, now_s: float) -> None:
        d = self.s.physics.data
        R = d.xmat[self.body].reshape(3, 3)
        axis_w = R @ self.axis
        arm_w = R @ np.array([0.0, self.arm, 0.0])  # local +y: rim point, or the lever's handle
        tangent = np.cross(axis_w, arm_w) / self.arm
        point = d.xpos[self.body] + arm_w
        d.xfrc_applied[self.body] = 0.0
        mujoco.mj_applyFT(self.s.physics.model, d, self.force * tangent, np.zeros(3), point, self.body, d.qfrc_applied)


def _turn_with(world: World, force_n: float, arm_m: float, seconds: float) -> float:
    s = _standing_session(world)
    push = _RimPush(s, force_n, arm_m)

    class ClearApplied:
        name = "clear"

        def step(self, now_s: float) -> None:
            s.physics.data.qfrc_applied[:] = 0.0

    s.runner.add(ClearApplied(), 0.001, 44)
    s.runner.add(push, 0.001, 45)
    s.run(seconds)
    return math.degrees(float(s.physics.data.joint(VALVE_JOINT).qpos[0]))


WHEEL = "  type: wheel\n  radius_m: 0.15\n  resistance_n: 20\n"


def test_wheel_does_not_move_under_a_force_below_its_resistance():
    angle = _turn_with(_world(WHEEL), force_n=0.8 * 20, arm_m=0.15, seconds=2.0)
    assert abs(angle) < 0.2


def test_wheel_turns_under_a_force_above_its_resistance():
    angle = _turn_with(_world(WHEEL), force_n=1.5 * 20, arm_m=0.15, seconds=2.0)
    assert angle > 20.0  # counter-clockwise seen from the front is positive


LEVER = "  type: lever\n  handle_length_m: 0.33\n  resistance_n: 10\n  mount: stand\n"


def test_lever_stops_at_90_deg():
    angle = _turn_with(_world(LEVER), force_n=40.0, arm_m=0.33, seconds=3.0)
    assert 88.0 < angle < 90.5


def test_lever_holds_at_0_against_its_own_weight():
    angle = _turn_with(_world(LEVER), force_n=0.0, arm_m=0.33, seconds=2.0)
    assert abs(angle) < 0.2


def test_a_hard_push_makes_a_fall_that_is_detected_and_explained():
    s = _standing_session(_world())
    s.physics.apply_push(Push("Body_Torso", (250.0, 0.0, 0.0), start_s=0.5, duration_s=0.3))
    s.run(6.0)
    assert s.falls.fell
    assert s.falls.fall.time_s > 0.5
    assert any(word in s.falls.fall.reason for word in ("tilt", "pelvis", "floor"))


def test_runs_are_deterministic_for_a_seed():
    def final_qpos() -> np.ndarray:
        s = _standing_session(_world())
        s.physics.apply_push(Push("Body_Torso", (20.0, 5.0, 0.0), start_s=0.2, duration_s=0.1))
        s.run(1.5)
        return s.physics.data.qpos.copy()

    assert np.array_equal(final_qpos(), final_qpos())
