"""The supervisor's 200 Hz loop: motion requests in, a guaranteed-safe `hubo-ref` out, every cycle.

Each cycle it reads the newest `hubo-state`, marks the joints of silent motor boards (they hold),
answers every new request (accepted, shaped or refused, with the guarantee, the joint or body pair
and by how much), expires the leases of requesters that went quiet (their groups hold where they
are), plays trajectories, runs the joint limiter (ruckig or the thesis's TMP: position, velocity,
acceleration, jerk), puts streamed postures in, checks the new reference and the motion to it
against self-collision, balance (COM, ZMP, capture point) and torque, adds the ankle balance
controller's offsets, writes `hubo-ref` and publishes its status. A reference that fails a check
is not sent: the robot holds the last good one and the motion that caused it is stopped.

The parts, each its own module: `arbitration` (owners, leases, validation, the one refusal path),
`streams` (streamed groups: a walk), `reference_guard` (the checks), `output` (the channels it
writes), `board_watch` (silent boards in hubo-state). This module only runs them in order.
A walking stream's balance is judged as a walk (see `streams`); the ankle balance controller then
holds the pelvis tilt the walk plans, not the one the (sag-corrected) leg references imply.
Nothing raises out of `step`: a hubo-state with NaN or inf in what the loop reads, a limiter that
cannot plan, a check that cannot be computed (a singular matrix, a coal error) or any other error
holds the last reference sent, stops every motion and refuses it to its owner, naming the
guarantee (or the input) and the error; the next cycle starts again from the held reference.
The same object runs in lock-step (`step`) and in its own process (`supervisor.process`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lowlevel.ach_status import AchStatus
from lowlevel.channel import Channel
from lowlevel.joints import HUBO2PLUS_JOINTS
from lowlevel.messages import FT_LEFT_FOOT, FT_RIGHT_FOOT, HUBO_STATE_DTYPE, IMU_BODY, MessageError, from_bytes
from supervisor.ankle_balance import AnkleBalanceController, AnkleGains, reference_tilt
from supervisor.arbitration import INDEX, SLOTS, Arbiter, Breach, Stop
from supervisor.balance import BalanceConfig, BalanceGuard
from supervisor.board_watch import silent_joints
from supervisor.finger_drive import FINGER_INDEX, finger_duties
from supervisor.limiters import LimiterKind, make_limiter
from supervisor.otg import LimiterError, limits_from_mjcf
from supervisor.output import Output, SupervisorStats
from supervisor.reference_guard import Inputs, ReferenceGuard
from supervisor.requests import GROUPS, Answer, Guarantee, MotionRequest, RequestKind, Verdict
from supervisor.robot_model import RobotModel
from supervisor.self_collision import SelfCollisionGuard
from supervisor.streams import Measured, Streams
from supervisor.torque_guard import TorqueGuard

_LEGS = GROUPS["legs"]
_ANKLES = ("RAP", "LAP", "RAR", "LAR")
_IMU_KEYS = ("ax", "ay", "wx", "wy")
_FT_KEYS = ("mx", "my", "fz")


def _state_problem(state: np.ndarray) -> str | None:
    """What in a hubo-state the loop cannot use (a NaN or inf joint position, IMU or foot FT
    reading, naming the first), or None."""
    pos = np.asarray(state["joint"]["pos"])[SLOTS]
    bad = np.flatnonzero(~np.isfinite(pos))
    if bad.size:
        return f"{HUBO2PLUS_JOINTS[int(bad[0])]} position is {float(pos[bad[0]])}"
    imu = state["imu"][IMU_BODY]
    for key in _IMU_KEYS:
        if not math.isfinite(float(imu[key])):
            return f"IMU {key} is {float(imu[key])}"
    for name, slot in (("right foot", FT_RIGHT_FOOT), ("left foot", FT_LEFT_FOOT)):
        for key in _FT_KEYS:
            value = float(state["ft"][slot][key])
            if not math.isfinite(value):
                return f"{name} FT {key} is {value}"
    return None


@dataclass(frozen=True)
class SupervisorConfig:
    period_s: float = 0.005
    limiter: LimiterKind = "ruckig"
    ankle_balance: bool = True
    distance_every: int = 10  # cycles between status refreshes of what the checks do not need (self-distance)
    motion_check_step_rad: float = 0.02
    # A stream shapes its own motion and the torque check judges its dynamics, so its acceleration
    # bound is a jump guard, not the limiter's comfort limits (4 rad/s^2 for legs): a walk peaks at
    # 35 rad/s^2 (hip roll as the weight shifts onto the stance foot).
    stream_accel_max_rad_s2: float = 60.0
    # How far the foot-FT ZMP may be outside the soles in contact: sensor noise and the landing
    # impact's transient; beyond it the foot is rolling over its edge.
    measured_zmp_tolerance_m: float = 0.015
    # A walk's references carry its servo-sag correction (joint += load torque / servo stiffness),
    # which switches within a cycle as a foot lands or lifts: a step of an offset the servo absorbs,
    # not a motion of the limb. Judged cycle by cycle it reads as hundreds of rad/s^2 of the whole
    # body pivoting on the stance ankle (8x the ankle's torque in the torque check). The torque
    # check of a walking stream takes the reference's acceleration over this window instead: the
    # walk's own motion (0.8 s swings, the COM's preview) counts in full, a one-cycle offset step at
    # 1/16 (the 0.5 m walk then peaks at 0.57 of the allowed torque, against 0.91 over 40 ms).
    walk_torque_window_s: float = 0.08


@dataclass
class SupervisorChannels:
    ref: Channel
    state: Channel
    requests: Channel
    answers: Channel
    status: Channel


class Supervisor:
    name = "supervisor"

    def __init__(self, robot: RobotModel, channels: SupervisorChannels, config: SupervisorConfig = SupervisorConfig()):
        self.robot, self.ch, self.config = robot, channels, config
        self.collision = SelfCollisionGuard(robot)
        self.balance = BalanceGuard(robot, BalanceConfig())
        self.torque = TorqueGuard(robot)
        self.ankle = AnkleBalanceController(AnkleGains(), config.period_s) if config.ankle_balance else None
        self.limits = limits_from_mjcf(robot.mjcf_path, HUBO2PLUS_JOINTS)
        self.limiter = make_limiter(config.limiter, self.limits, cycle_s=config.period_s)
        self.arbiter = Arbiter(np.asarray(self.limits.q_min), np.asarray(self.limits.q_max))
        self.guard = ReferenceGuard(
            robot,
            self.collision,
            self.balance,
            self.torque,
            config.motion_check_step_rad,
            config.period_s,
            config.walk_torque_window_s,
            config.distance_every,
        )
        self.streams = Streams(
            self.arbiter,
            self.guard,
            np.asarray(self.limits.v_max),
            config.period_s,
            config.stream_accel_max_rad_s2,
            config.measured_zmp_tolerance_m,
        )
        self.output = Output(channels.ref, channels.answers, channels.status)
        self.feet: tuple[str, ...] = ("rightFoot", "leftFoot")
        n = len(HUBO2PLUS_JOINTS)
        self._v, self._a = np.zeros(n), np.zeros(n)  # of the reference last sent
        self._tilt = (0.0, 0.0)
        self._measured = Measured(robot.neutral(), None)
        self._cycle = 0

    @property
    def stats(self) -> SupervisorStats:
        return self.output.stats

    @property
    def status(self) -> np.ndarray:
        """The status it last published (what `supervisor-status` carries)."""
        return self.output.status.copy()

    @property
    def reference(self) -> np.ndarray | None:
        """The last reference sent (HUBO2PLUS order, before the ankle offsets), None before the first."""
        return self.arbiter.reference.copy() if self.arbiter.started else None

    _cmd = reference  # the name tests outside the supervisor read it by

    @property
    def estop(self) -> bool:
        return self.arbiter.estop

    def configuration(self, joints: np.ndarray) -> np.ndarray:
        """Pinocchio q for a 38-joint posture, the base tilted as the IMU says (yaw 0, at the origin)."""
        return self.guard.configuration(joints, self._tilt)

    # --- one cycle ---------------------------------------------------------------------------------

    def step(self, now_s: float) -> None:
        """One cycle; never raises (see the module's docstring)."""
        try:
            self._step(now_s)
        except Exception as err:  # the safety layer holds rather than dies, whatever failed
            self._hold(now_s, Breach(Guarantee.NONE, f"{type(err).__name__}: {err}", "supervisor"))

    def _step(self, now_s: float) -> None:
        state = self._read_state()
        if state is None:
            return
        problem = _state_problem(state)
        if problem is not None:
            self._hold(now_s, Breach(Guarantee.INPUT, problem, "hubo-state"))
            return
        arb, out_ch = self.arbiter, self.output
        measured = np.asarray(state["joint"]["pos"])[SLOTS]
        imu = state["imu"][IMU_BODY]
        ft = state["ft"]
        self._tilt = (float(imu["ax"]), float(imu["ay"]))
        right = [float(ft[FT_RIGHT_FOOT][k]) for k in _FT_KEYS]
        left = [float(ft[FT_LEFT_FOOT][k]) for k in _FT_KEYS]
        self.feet = self.balance.feet_in_contact(right[2], left[2])
        if not arb.started:
            arb.start(measured)
            self.limiter.reset(arb.reference)
        q_measured = self.configuration(measured)
        zmp = self.balance.measured_zmp(q_measured, right, left)
        self._measured = Measured(q_measured, zmp)
        out_ch.set_measured_zmp(zmp)
        out_ch.answer_all(now_s, arb.set_silent(silent_joints(state)))
        self._take_requests(now_s)
        expired = arb.expire(now_s)
        self.stats.held_stale += len(expired)
        out_ch.answer_all(now_s, expired)
        arb.play(now_s)
        held = arb.reference
        if arb.estop:
            q_next, v, a = held.copy(), np.zeros_like(self._v), np.zeros_like(self._a)
        else:
            try:
                q_next, v, a = self.limiter.step(arb.goal, time_scale=arb.time_scale())
            except LimiterError as err:
                self._hold(now_s, Breach(Guarantee.JOINT_LIMITS, f"joint limiter: {err}", err.joint or ""))
                return
            q_next, v, a, shaped, rest = self.streams.apply(q_next, v, a, self._v)
            out_ch.answer_all(now_s, shaped)
            if rest is not None:
                self.limiter.reset(q_next, *rest)
            veto = self.guard.check_reference(
                q_next, v, a, held, self._inputs(), self.streams.walk_plan(), self.streams.walk_zmp_margin
            )
            out_ch.set_figures(self.guard.figures)
            if veto is not None:
                self._veto(now_s, veto)
                q_next, v, a = held.copy(), np.zeros_like(v), np.zeros_like(a)
                self.limiter.reset(held)
        arb.reference = np.asarray(q_next, float)
        self._v, self._a = np.asarray(v, float), np.asarray(a, float)
        out = arb.reference.copy()
        if self.ankle is not None and not arb.estop:
            # The tilt the leg references mean to hold: the controller must not fight a lean or crouch.
            # A walk's references carry its servo-sag correction, so it says the tilt it plans.
            walk = self.streams.walk_plan()
            desired = walk.tilt if walk is not None else reference_tilt({j: out[INDEX[j]] for j in _LEGS})
            offsets = self.ankle.offsets(
                float(imu["ax"]), float(imu["ay"]), float(imu["wx"]), float(imu["wy"]), desired_tilt=desired
            )
            adjusted = self.ankle.apply({j: out[INDEX[j]] for j in _ANKLES}, offsets)
            out_ch.status["ankle_offset_rad"] = (offsets.pitch_rad, offsets.roll_rad)
            for j, value in adjusted.items():
                out[INDEX[j]] = value
        # The hand boards take duties: the fingers' position references become the duty that drives them there.
        out[FINGER_INDEX] = finger_duties(arb.reference[FINGER_INDEX], measured[FINGER_INDEX])
        out_ch.write_ref(now_s, out)
        self._publish_status(now_s)
        self._cycle += 1

    def _inputs(self) -> Inputs:
        return Inputs(self._tilt, self.feet)

    def _hold(self, now_s: float, breach: Breach) -> None:
        """Hold the last reference sent and stop every motion, telling each owner why.

        The limiter restarts at rest on the held reference. Before any reference was sent there is
        nothing to hold: the daemon holds its own last one. Should holding itself fail (a channel
        gone), the daemon's stale-reference hold keeps the robot where it was.
        """
        stats = self.stats
        stats.faults += 1
        stats.last_fault = f"{breach.subject + ': ' if breach.subject else ''}{breach.detail}"
        if not self.arbiter.started:
            return
        try:
            self._veto(now_s, Breach(breach.guarantee, f"held: {stats.last_fault}", breach.subject), count=False)
            self._v, self._a = np.zeros_like(self._v), np.zeros_like(self._a)
            self.limiter.reset(self.arbiter.reference)
            self.output.write_ref(now_s, self.arbiter.reference)
            self._publish_status(now_s)
        except Exception as err:
            stats.last_fault += f"; holding failed too ({type(err).__name__}: {err})"

    def _veto(self, now_s: float, breach: Breach, count: bool = True) -> None:
        """A reference failed a check (or the cycle could not run): hold, stop every moving group,
        tell its owners why."""
        if count:
            self.stats.vetoed_references += 1
        self.stats.last_veto = breach.detail
        self.output.answer_all(now_s, self.arbiter.stop_all(breach, self._v))

    def _read_state(self) -> np.ndarray | None:
        got = self.ch.state.get(last=True, copy=True)
        if got.data is None:
            return None
        try:
            return from_bytes(got.data, HUBO_STATE_DTYPE)
        except MessageError:
            return None

    def _publish_status(self, now_s: float) -> None:
        arb = self.arbiter
        distance = None
        if self._cycle % self.config.distance_every == 0:
            distance = self.guard.self_distance(arb.reference)
        self.output.publish_status(
            now_s, arb.reference, arb.groups, arb.estop, self.config.ankle_balance, self.feet, distance
        )

    # --- requests --------------------------------------------------------------------------------

    def _take_requests(self, now_s: float) -> None:
        while True:
            got = self.ch.requests.get()
            if got.status not in (AchStatus.OK, AchStatus.MISSED_FRAME) or got.data is None:
                return
            try:
                req = MotionRequest.from_bytes(got.data)
            except MessageError as err:
                self.output.answer(now_s, self.arbiter.refuse(0, "?", Breach(Guarantee.INPUT, str(err))))
                continue
            self.guard.checking = Guarantee.NONE
            try:
                answer = self._decide(now_s, req)
            except Exception as err:  # a check that cannot be computed refuses the request
                breach = self.guard.uncomputable(err)
                answer = self.arbiter.refuse(req.seq, req.requester, breach, req.group, Stop.STREAM)
            if answer is not None:
                self.output.answer(now_s, answer)

    def _decide(self, now_s: float, req: MotionRequest) -> Answer | None:
        arb = self.arbiter
        admitted = arb.admit(now_s, req)
        if req.kind is RequestKind.RESET:
            self.limiter.reset(arb.reference)
        if admitted is not None or req.group is None:
            return admitted
        group = req.group
        if req.kind is RequestKind.STREAM:
            return self.streams.take(now_s, req, group, self._inputs(), self._measured)
        # A trajectory's companions move with it: their path is judged and played as one.
        moving = (group, *(g for g in dict.fromkeys(req.with_groups) if g != group))
        path = arb.postures_of(req, moving)
        static_balance = self.streams.walk_plan() is None
        held = arb.reference
        breach = self.guard.check_path([held, *path], self._inputs(), static_balance)
        if breach is not None:
            return arb.refuse(req.seq, req.requester, breach, group)
        if req.kind is RequestKind.TARGET:
            arb.take_target(now_s, req, group, path[-1])
            return Answer(
                req.seq, req.requester, Verdict.ACCEPTED, detail=f"{group} to target at {req.speed_scale:.2f}x speed"
            )
        assert req.times is not None  # validated by the arbiter
        scale = self.guard.trajectory_time_scale(held, req.times, np.array(path), self._inputs())
        if isinstance(scale, Breach):
            return arb.refuse(req.seq, req.requester, scale, group)
        for g in moving:
            arb.take_trajectory(now_s, req, g, path, scale)
        detail = f"{' + '.join(moving)}: {len(path)} points over {req.times[-1]:.2f} s"
        if scale < 1.0:
            return Answer(
                req.seq,
                req.requester,
                Verdict.SHAPED,
                Guarantee.TORQUE,
                amount=scale,
                detail=f"{detail}, slowed to {scale:.2f}x to keep the torques within the motors' limits",
            )
        return Answer(req.seq, req.requester, Verdict.ACCEPTED, detail=detail)
