"""The ankle balance controller (thesis eq. 25): the law itself, then the robot it keeps standing.

The system tests run the whole lock-step stack (hubo-ref -> hubo-daemon -> CAN -> boards ->
MuJoCo) with a small 200 Hz writer in the supervisor's place: it reads hubo-state and writes
HOME_POSTURE plus the controller's offsets in REF mode (REF_FILTER's 0.2 s lag would sit inside
the balance loop).

What pushes mean here: the joints are stiff position servos, so the issue's 40 N for 0.1 s on
the torso does not knock the standing robot over even with the controller off (it tilts 0.8 deg).
Measured without the controller (seed 0; falls start at): 0.1 s pushes of 140 N forward or 122 N
backward; 40 N held 0.87 s forward or 0.48 s backward; 45 N held 0.55 s forward. With it: 0.1 s
pushes of 153 N forward or 125 N backward; 40 N backward held 0.565 s, 45 N forward 0.75 s, and
40 N forward held 1.5 s is survived. The pushes below use the issue's 40 N and sit in those
windows, 0.04 s or more from either edge (seeds 1 and 2 agree).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from executive.sim_session import SimSession
from lowlevel.joints import HOME_POSTURE, JOINT_SLOTS
from lowlevel.messages import HUBO_REF_DTYPE, IMU_BODY, REF, to_bytes
from sim_worlds.lockstep import ORDER_SUPERVISOR
from sim_worlds.physics import Push
from lowlevel.messages import read_state
from sim_worlds.robot_stack import CONTROL_PERIOD_S, SimulatedLowLevel
from sim_worlds.scene import ROBOT_MJCF
from sim_worlds.world_file import world_from_text
from supervisor.ankle_balance import AnkleBalanceController, AnkleGains, AnkleOffsets, reference_tilt
from supervisor.robot_model import RobotModel

ANKLES = {"RAP": -0.25, "LAP": -0.25, "RAR": 0.0, "LAR": 0.0}
PUSH_START_S = 1.0  # after hubo-daemon's 0.8 s startup hold


def controller(**gains) -> AnkleBalanceController:
    return AnkleBalanceController(AnkleGains(**gains), CONTROL_PERIOD_S)


# --- the control law -------------------------------------------------------------------------------


def test_offsets_are_pd_on_the_tilt_error_with_the_measured_rate():
    c = controller(kp_pitch=0.5, kd_pitch=0.02, kp_roll=2.0, kd_roll=0.05, max_rate_rad_s=100.0)
    o = c.offsets(tilt_x=0.01, tilt_y=0.02, rate_x=-0.1, rate_y=0.3)
    assert o.pitch_rad == pytest.approx(0.5 * 0.02 + 0.02 * 0.3)
    assert o.roll_rad == pytest.approx(2.0 * 0.01 + 0.05 * -0.1)


def test_leaning_forward_or_right_turns_the_ankles_to_bring_the_body_back():
    c = controller()
    assert c.offsets(0.0, 0.03, 0.0, 0.0).pitch_rad > 0.0  # +ankle pitch turns the body backwards
    c.reset()
    assert c.offsets(0.03, 0.0, 0.0, 0.0).roll_rad > 0.0  # +ankle roll leans the body left
    c.reset()
    falling_back = c.offsets(0.0, 0.0, 0.0, -0.5)
    assert falling_back.pitch_rad < 0.0 and falling_back.roll_rad == 0.0


def test_no_offset_at_the_desired_tilt_and_no_kick_when_it_changes():
    c = controller(max_rate_rad_s=100.0)
    assert c.offsets(0.01, -0.05, 0.0, 0.0, desired_tilt=(0.01, -0.05)) == AnkleOffsets(0.0, 0.0)
    # The tilt jumps between two cycles with no measured rate: only the proportional part answers,
    # the derivative comes from the gyro, not from differencing the angles.
    jumped = c.offsets(0.01, -0.03, 0.0, 0.0, desired_tilt=(0.01, -0.05))
    assert jumped.pitch_rad == pytest.approx(c.gains.kp_pitch * 0.02)


def test_offsets_saturate_and_ramp_at_the_rate_limit():
    c = controller(max_offset_rad=0.15, max_rate_rad_s=3.0)
    first = c.offsets(0.0, 1.0, 0.0, 0.0)  # a huge lean
    assert first.pitch_rad == pytest.approx(3.0 * CONTROL_PERIOD_S)
    for _ in range(20):
        last = c.offsets(0.0, 1.0, 0.0, 0.0)
    assert last.pitch_rad == pytest.approx(0.15)
    c.reset()
    assert c.offsets(0.0, -1.0, 0.0, 0.0).pitch_rad == pytest.approx(-3.0 * CONTROL_PERIOD_S)


def test_apply_adds_the_same_offsets_to_both_ankles_and_nothing_else():
    c = controller()
    refs = dict(HOME_POSTURE, **ANKLES)
    out = c.apply(refs, AnkleOffsets(pitch_rad=0.04, roll_rad=-0.02))
    assert out["RAP"] == pytest.approx(-0.21) and out["LAP"] == pytest.approx(-0.21)
    assert out["RAR"] == pytest.approx(-0.02) and out["LAR"] == pytest.approx(-0.02)
    assert {k: v for k, v in out.items() if k not in ANKLES} == {k: v for k, v in refs.items() if k not in ANKLES}
    c.offsets(0.0, 0.02, 0.0, 0.0)
    assert c.apply(refs)["LAP"] == pytest.approx(-0.25 + c.last.pitch_rad)  # default: this cycle's


def test_bad_input_is_named():
    c = controller()
    with pytest.raises(ValueError, match="rate_y"):
        c.offsets(0.0, 0.0, 0.0, math.nan)
    with pytest.raises(ValueError, match="desired_tilt"):
        c.offsets(0.0, 0.0, 0.0, 0.0, desired_tilt=(math.inf, 0.0))
    with pytest.raises(ValueError, match="LAR"):
        c.apply({"RAP": 0.0, "LAP": 0.0, "RAR": 0.0})
    with pytest.raises(ValueError, match="RKN"):
        c.apply(dict(ANKLES, RKN=math.nan))
    with pytest.raises(ValueError, match="kd_pitch"):
        AnkleGains(kd_pitch=-0.1)
    with pytest.raises(ValueError, match="period_s"):
        AnkleBalanceController(AnkleGains(), 0.0)


def test_reference_tilt_is_the_pelvis_tilt_the_leg_references_put_over_flat_feet():
    robot = RobotModel(ROBOT_MJCF)
    assert reference_tilt(HOME_POSTURE) == pytest.approx((0.0, 0.0), abs=1e-12)
    crouch = dict(HOME_POSTURE, RHP=-0.45, LHP=-0.45, RHR=0.03, LHR=0.03)  # leaning 0.2 rad forward
    roll, pitch = reference_tilt(crouch)
    q = robot.configuration(crouch)
    robot.forward(q)
    pelvis_in_foot = robot.frame_placement("rightFoot").rotation.T  # the pelvis frame is the base
    true_roll, true_pitch, _ = pin.rpy.matrixToRpy(pelvis_in_foot)
    assert pitch == pytest.approx(true_pitch, abs=2e-3) and pitch == pytest.approx(0.2)
    assert roll == pytest.approx(true_roll, abs=2e-3)


# --- the standing robot in the lock-step stack ----------------------------------------------------


class AnkleBalanceWriter:
    """The supervisor's place at 200 Hz: HOME_POSTURE, plus the ankle offsets when a controller is given."""

    name = "ankle_balance_writer"

    def __init__(
        self,
        low_level: SimulatedLowLevel,
        control: AnkleBalanceController | None,
        desired_tilt: tuple[float, float] = (0.0, 0.0),
    ):
        self._ref = low_level.channels.ref
        self._state = low_level.open_channels().state
        self._control, self._desired = control, desired_tilt
        self._msg = np.zeros((), dtype=HUBO_REF_DTYPE)
        self._msg["mode"][:] = REF
        self.tilts: list[tuple[float, float, float, float]] = []  # (tilt_x, tilt_y, rate_x, rate_y)

    def step(self, now_s: float) -> None:
        refs = dict(HOME_POSTURE, **{j: HOME_POSTURE.get(j, 0.0) for j in ANKLES})
        state = read_state(self._state)
        if state is not None:
            imu = state["imu"][IMU_BODY]
            reading = (float(imu["ax"]), float(imu["ay"]), float(imu["wx"]), float(imu["wy"]))
            self.tilts.append(reading)
            if self._control is not None:
                self._control.offsets(*reading, desired_tilt=self._desired)
                refs = self._control.apply(refs)
        self._msg["ref"][:] = 0.0
        for joint, value in refs.items():
            self._msg["ref"][JOINT_SLOTS[joint]] = value
        self._msg["seq"] += 1
        self._msg["time"] = now_s
        self._ref.put(to_bytes(self._msg))


def run_standing(
    control: AnkleBalanceController | None,
    duration_s: float,
    push: Push | None = None,
    desired_tilt: tuple[float, float] = (0.0, 0.0),
) -> tuple[SimSession, AnkleBalanceWriter]:
    session = SimSession(world_from_text("seed: 0\n"))
    writer = AnkleBalanceWriter(session.attach_low_level(), control, desired_tilt)
    session.runner.add(writer, CONTROL_PERIOD_S, ORDER_SUPERVISOR)
    if push is not None:
        session.physics.apply_push(push)
    try:
        session.run(duration_s)
    finally:
        session.close()
    return session, writer


def test_the_controller_leans_the_standing_robot_towards_the_desired_tilt():
    """The offsets' signs, in the simulation: a desired lean back and to the left is obeyed."""
    want_roll, want_pitch = 0.04, -0.05
    session, writer = run_standing(controller(), 2.5, desired_tilt=(want_roll, want_pitch))
    tilt = np.array(writer.tilts[-100:])  # the last 0.5 s
    roll, pitch = tilt[:, 0].mean(), tilt[:, 1].mean()
    assert not session.falls.fell
    # Steady state of the P loop over stiff servos: pitch obeys 1.1 rad of tilt per rad of offset,
    # roll (the legs' parallelogram in double support) 0.19; a wrong sign would lean the other way.
    assert 0.25 * want_pitch > pitch > 0.55 * want_pitch  # measured: 0.40
    assert 0.25 * want_roll < roll < 0.6 * want_roll  # measured: 0.43


def test_the_controller_keeps_quiet_standing_quiet():
    """Gains past the loop's margins (Kp 2 or Kd 0.1 s in pitch) rock the robot in a limit cycle."""
    session, writer = run_standing(controller(), 2.5)
    imu = np.array(writer.tilts[200:])  # after the startup hold
    assert not session.falls.fell
    # Measured: 1.5 mrad and 9 mrad/s at most (8 mrad/s without the controller); Kp 2 gives 13 and
    # 385, Kd 0.1 s gives 5 and 230.
    assert np.abs(imu[:, 1]).max() < 0.004 and np.abs(imu[:, 3]).max() < 0.02


PUSHES = {
    "backward 40 N for 0.52 s": Push("Body_Torso", (-40.0, 0.0, 0.0), PUSH_START_S, 0.52),
    "forward 40 N for 1.0 s": Push("Body_Torso", (40.0, 0.0, 0.0), PUSH_START_S, 1.0),
}


@pytest.mark.parametrize("name", PUSHES)
def test_the_push_knocks_the_robot_over_without_the_controller(name):
    session, _ = run_standing(None, PUSH_START_S + PUSHES[name].duration_s + 1.5, PUSHES[name])
    assert session.falls.fell


@pytest.mark.parametrize("name", PUSHES)
def test_with_the_ankle_controller_the_robot_survives_the_push(name):
    push = PUSHES[name]
    session, writer = run_standing(controller(), PUSH_START_S + push.duration_s + 2.5, push)
    assert not session.falls.fell
    assert abs(writer.tilts[-1][1]) < math.radians(0.5)  # and upright again (it rocks heel-toe for ~2 s)
