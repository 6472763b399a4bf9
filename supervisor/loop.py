"""The supervisor's 200 Hz loop: motion requests in, a guaranteed-safe `hubo-ref` out, every cycle.

Each cycle it reads the newest `hubo-state`, answers every new request (accepted, shaped or refused,
with the guarantee, the joint or body pair and by how much), expires the leases of requesters that
went quiet (their groups hold where they are), plays trajectories, runs the joint limiter (ruckig
or the thesis's TMP: position, velocity, acceleration, jerk), checks the new reference and the
motion to it against self-collision, balance (COM, ZMP, capture point) and torque, adds the ankle
balance controller's offsets, writes `hubo-ref` and publishes its status. A reference that fails a
check is not sent: the robot holds the last good one and the motion that caused it is stopped.

A streamed group (a walk) skips the limiter: its posture is the next reference, its velocity and
acceleration clamped (SHAPED, naming the joint). A walking stream carries its plan, and balance is
then judged as a walk, not as a stance: the planned ZMP inside the planned support polygon shrunk
by the ZMP margin, and the measured (foot FT) ZMP inside the soles in contact, within a tolerance;
the static COM and capture-point margins, which normal single support breaks, are not applied. The
ankle balance controller then holds the pelvis tilt the walk plans, not the one the (sag-corrected)
leg references imply.
Nothing raises out of `step`: a hubo-state with NaN or inf in what the loop reads, a limiter that
cannot plan, a check that cannot be computed (a singular matrix, a coal error) or any other error
holds the last reference sent, stops every motion and refuses it to its owner, naming the
guarantee (or the input) and the error; the next cycle starts again from the held reference.
The same object runs in lock-step (`step`) and in its own process (`supervisor.process`).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from lowlevel.ach_status import AchStatus
from lowlevel.channel import Channel
from lowlevel.joints import HUBO2PLUS_JOINTS, HUBO_JOINT_COUNT, JOINT_SLOTS
from lowlevel.messages import (
    FT_LEFT_FOOT,
    FT_RIGHT_FOOT,
    HUBO_REF_DTYPE,
    HUBO_STATE_DTYPE,
    IMU_BODY,
    REF,
    MessageError,
    from_bytes,
    to_bytes,
)
from supervisor.ankle_balance import AnkleBalanceController, AnkleGains, reference_tilt
from supervisor.balance import BalanceConfig, BalanceGuard, signed_distance
from supervisor.finger_drive import FINGER_INDEX, finger_duties
from supervisor.limiters import make_limiter
from supervisor.otg import LimiterError, limits_from_mjcf
from supervisor.requests import (
    GROUP_NAMES,
    GROUPS,
    MAX_POINTS,
    STATUS_DTYPE,
    Answer,
    Guarantee,
    MotionRequest,
    RequestKind,
    StreamPlan,
    Verdict,
)
from supervisor.robot_model import RobotModel, shrink_polygon
from supervisor.self_collision import SelfCollisionGuard
from supervisor.torque_guard import TorqueGuard, TorqueRefusal

_SLOTS = np.array([JOINT_SLOTS[j] for j in HUBO2PLUS_JOINTS])
_INDEX = {j: i for i, j in enumerate(HUBO2PLUS_JOINTS)}
_GROUP_IDX = {g: np.array([_INDEX[j] for j in joints]) for g, joints in GROUPS.items()}


def _state_problem(state: np.ndarray) -> str | None:
    """What in a hubo-state the loop cannot use (a NaN or inf joint position, IMU or foot FT
    reading, naming the first), or None."""
    pos = np.asarray(state["joint"]["pos"])[_SLOTS]
    bad = np.flatnonzero(~np.isfinite(pos))
    if bad.size:
        return f"{HUBO2PLUS_JOINTS[int(bad[0])]} position is {float(pos[bad[0]])}"
    imu = state["imu"][IMU_BODY]
    for key in ("ax", "ay", "wx", "wy"):
        if not math.isfinite(float(imu[key])):
            return f"IMU {key} is {float(imu[key])}"
    for name, slot in (("right foot", FT_RIGHT_FOOT), ("left foot", FT_LEFT_FOOT)):
        for key in ("mx", "my", "fz"):
            value = float(state["ft"][slot][key])
            if not math.isfinite(value):
                return f"{name} FT {key} is {value}"
    return None


@dataclass(frozen=True)
class SupervisorConfig:
    period_s: float = 0.005
    limiter: str = "ruckig"
    ankle_balance: bool = True
    distance_every: int = 10  # cycles between full self-distance computations (status only)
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


@dataclass
class _Group:
    owner: str = ""
    lease_until: float = -math.inf
    times: np.ndarray | None = None
    postures: np.ndarray | None = None  # (n, 38) in HUBO2PLUS order
    started: float = 0.0
    scale: float = 1.0
    stream: np.ndarray | None = None  # this cycle's streamed posture, the group's joints
    plan: StreamPlan | None = None
    stream_seq: int = 0
    stream_note: tuple = ()  # what the stream was last answered, so it is answered on changes only


@dataclass
class SupervisorStats:
    refusals: int = 0
    held_stale: int = 0
    vetoed_references: int = 0
    last_veto: str = ""
    last_refusal: str = ""
    faults: int = 0  # cycles held because something could not be computed or read
    last_fault: str = ""
    history: list[Answer] = field(default_factory=list)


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
        self.lower, self.upper = np.asarray(self.limits.q_min), np.asarray(self.limits.q_max)
        self.groups = {g: _Group() for g in GROUP_NAMES}
        self.stats = SupervisorStats()
        self.estop = False
        self.feet: tuple[str, ...] = ("rightFoot", "leftFoot")
        self._cmd: np.ndarray | None = None
        self._goal: np.ndarray | None = None
        self._v = np.zeros(len(HUBO2PLUS_JOINTS))
        self._a = np.zeros(len(HUBO2PLUS_JOINTS))
        self._tilt = (0.0, 0.0)
        self._measured_q: np.ndarray | None = None
        self._v_history: deque[np.ndarray] = deque(maxlen=max(1, round(config.walk_torque_window_s / config.period_s)))
        self._measured_zmp: np.ndarray | None = None
        self._walk_zmp_margin = math.nan  # the last walking stream's planned ZMP margin
        self._cycle = 0
        self._answer_seq = 0
        self._ref = np.zeros((), HUBO_REF_DTYPE)
        self._ref["mode"][:] = REF
        self._status = np.zeros((), STATUS_DTYPE)
        self._status["min_self_distance_m"] = math.nan
        # Each Hubo-Ach joint's value goes to one or more model coordinates (a finger's knuckles):
        # the scatter as index arrays, built once, since it runs several times every cycle.
        self._q_dst = np.array([i for j in HUBO2PLUS_JOINTS for i in robot.joints[j].q_indices], dtype=np.intp)
        self._q_src = np.array(
            [k for k, j in enumerate(HUBO2PLUS_JOINTS) for _ in robot.joints[j].q_indices], dtype=np.intp
        )
        self._v_dst = np.array([i for j in HUBO2PLUS_JOINTS for i in robot.joints[j].v_indices], dtype=np.intp)
        self._v_src = np.array(
            [k for k, j in enumerate(HUBO2PLUS_JOINTS) for _ in robot.joints[j].v_indices], dtype=np.intp
        )
        self._checking = Guarantee.NONE  # the guarantee being computed, named if it cannot be

    @property
    def status(self) -> np.ndarray:
        """The status it last published (what `supervisor-status` carries)."""
        return self._status.copy()

    # --- the model's view of a posture -----------------------------------------------------------

    def configuration(self, joints: np.ndarray) -> np.ndarray:
        """Pinocchio q for a 38-joint posture, the base tilted as the IMU says (yaw 0, at the origin)."""
        q = self.robot.neutral()
        roll, pitch = self._tilt
        q[3:7] = pin.Quaternion(pin.rpy.rpyToMatrix(roll, pitch, 0.0)).coeffs()
        q[self._q_dst] = np.asarray(joints, dtype=float)[self._q_src]
        return q

    def _velocity_vector(self, joints_v: np.ndarray) -> np.ndarray:
        v = np.zeros(self.robot.model.nv)
        v[self._v_dst] = np.asarray(joints_v, dtype=float)[self._v_src]
        return v

    # --- one cycle ---------------------------------------------------------------------------------

    def step(self, now_s: float) -> None:
        """One cycle; never raises (see the module's docstring)."""
        try:
            self._step(now_s)
        except Exception as err:  # the safety layer holds rather than dies, whatever failed
            self._hold(now_s, Guarantee.NONE, "supervisor", f"{type(err).__name__}: {err}")

    def _step(self, now_s: float) -> None:
        state = self._read_state()
        if state is None:
            return
        problem = _state_problem(state)
        if problem is not None:
            self._hold(now_s, Guarantee.INPUT, "hubo-state", problem)
            return
        measured = np.asarray(state["joint"]["pos"])[_SLOTS]
        imu = state["imu"][IMU_BODY]
        self._tilt = (float(imu["ax"]), float(imu["ay"]))
        self.feet = self.balance.feet_in_contact(
            float(state["ft"]["fz"][FT_RIGHT_FOOT]), float(state["ft"]["fz"][FT_LEFT_FOOT])
        )
        if self._cmd is None:
            # An encoder a hair past a bound is still where the robot is: start from the range.
            self._cmd = np.clip(measured, self.lower, self.upper)
            self._goal = self._cmd.copy()
            self.limiter.reset(self._cmd)
        ft = state["ft"]
        self._measured_q = self.configuration(measured)
        zmp = self.balance.measured_zmp(
            self._measured_q,
            [float(ft[FT_RIGHT_FOOT][k]) for k in ("mx", "my", "fz")],
            [float(ft[FT_LEFT_FOOT][k]) for k in ("mx", "my", "fz")],
        )
        self._measured_zmp = zmp
        self._status["zmp_measured_xy"] = zmp if zmp is not None else (math.nan, math.nan)
        self._status["zmp_disagreement_m"] = (
            float(np.linalg.norm(zmp - self._status["zmp_model_xy"])) if zmp is not None else math.nan
        )
        self._take_requests(now_s)
        self._expire_leases(now_s)
        self._play_trajectories(now_s)
        if self.estop:
            q_next, v, a = self._cmd.copy(), np.zeros_like(self._v), np.zeros_like(self._a)
        else:
            scale = min([g.scale for g in self.groups.values() if g.owner] or [1.0])
            try:
                q_next, v, a = self.limiter.step(self._goal, time_scale=scale)
            except LimiterError as err:
                self._hold(now_s, Guarantee.JOINT_LIMITS, err.joint, f"joint limiter: {err}")
                return
            q_next, v, a = self._apply_streams(now_s, q_next, v, a)
            veto = self._check_reference(q_next, v, a)
            if veto is not None:
                self._veto(now_s, veto)
                q_next, v, a = self._cmd.copy(), np.zeros_like(v), np.zeros_like(a)
                self.limiter.reset(self._cmd)
        self._cmd, self._v, self._a = np.asarray(q_next, float), np.asarray(v, float), np.asarray(a, float)
        out = self._cmd.copy()
        self._status["reference"][_SLOTS] = self._cmd
        if self.ankle is not None and not self.estop:
            # The tilt the leg references mean to hold: the controller must not fight a lean or crouch.
            # A walk's references carry its servo-sag correction, so it says the tilt it plans.
            walk = self._walk_plan()
            desired = walk.tilt if walk is not None else reference_tilt({j: out[_INDEX[j]] for j in GROUPS["legs"]})
            offsets = self.ankle.offsets(
                float(imu["ax"]), float(imu["ay"]), float(imu["wx"]), float(imu["wy"]), desired_tilt=desired
            )
            adjusted = self.ankle.apply({j: out[_INDEX[j]] for j in ("RAP", "LAP", "RAR", "LAR")}, offsets)
            self._status["ankle_offset_rad"] = (offsets.pitch_rad, offsets.roll_rad)
            for j, value in adjusted.items():
                out[_INDEX[j]] = value
        # The hand boards take duties: the fingers' position references become the duty that drives them there.
        out[FINGER_INDEX] = finger_duties(self._cmd[FINGER_INDEX], measured[FINGER_INDEX])
        self._write_ref(now_s, out)
        self._publish_status(now_s)
        self._cycle += 1

    def _hold(self, now_s: float, guarantee: Guarantee, subject: str, detail: str) -> None:
        """Hold the last reference sent and stop every motion, telling each owner why.

        The limiter restarts at rest on the held reference. Before any reference was sent there is
        nothing to hold: the daemon holds its own last one. Should holding itself fail (a channel
        gone), the daemon's stale-reference hold keeps the robot where it was.
        """
        self.stats.faults += 1
        self.stats.last_fault = f"{subject + ': ' if subject else ''}{detail}"
        if self._cmd is None:
            return
        try:
            answer = Answer(0, "", Verdict.REFUSED, guarantee, subject, 0.0, f"held: {self.stats.last_fault}")
            self._veto(now_s, answer, count=False)
            self._v, self._a = np.zeros_like(self._v), np.zeros_like(self._a)
            self.limiter.reset(self._cmd)
            self._status["reference"][_SLOTS] = self._cmd
            self._write_ref(now_s, self._cmd)
            self._publish_status(now_s)
        except Exception as err:
            self.stats.last_fault += f"; holding failed too ({type(err).__name__}: {err})"

    def _read_state(self) -> np.ndarray | None:
        got = self.ch.state.get(last=True, copy=True)
        if got.data is None:
            return None
        try:
            return from_bytes(got.data, HUBO_STATE_DTYPE)
        except MessageError:
            return None

    # --- guarantees on the reference -------------------------------------------------------------

    def _check_reference(self, q_next: np.ndarray, v: np.ndarray, a: np.ndarray) -> Answer | None:
        """The first guarantee the reference breaks, as a refusal; a check that cannot be computed
        (an exception in the model, a NaN) refuses it too, naming that guarantee."""
        try:
            return self._check_reference_guarantees(q_next, v, a)
        except Exception as err:
            return self._uncomputable(0, "", err)

    def _uncomputable(self, seq: int, requester: str, err: Exception) -> Answer:
        name = self._checking.name.lower().replace("_", "-") if self._checking is not Guarantee.NONE else "a"
        return Answer(
            seq,
            requester,
            Verdict.REFUSED,
            self._checking,
            detail=f"the {name} check could not be computed ({type(err).__name__}: {err})",
        )

    def _check_reference_guarantees(self, q_next: np.ndarray, v: np.ndarray, a: np.ndarray) -> Answer | None:
        self._checking = Guarantee.SELF_COLLISION
        q1 = self.configuration(q_next)
        pair = self.collision.first_collision(q1)
        if pair is None:
            hit = self.collision.check_motion(self.configuration(self._cmd), q1, self.config.motion_check_step_rad)
            pair = None if hit is None else hit[1]
        if pair is not None:
            return Answer(
                0,
                "",
                Verdict.REFUSED,
                Guarantee.SELF_COLLISION,
                f"{pair[0]}-{pair[1]}",
                detail=f"reference would bring {pair[0]} and {pair[1]} into contact",
            )
        self._checking = Guarantee.BALANCE
        walk = self._walk_plan()
        # A walk knows which foot it swings: the FT threshold still counts a lifting foot as support.
        feet = walk.support if walk is not None else self.feet
        self._v_history.append(np.asarray(v, float))
        if walk is not None and len(self._v_history) == self._v_history.maxlen:
            a = (self._v_history[-1] - self._v_history[0]) / ((len(self._v_history) - 1) * self.config.period_s)
        vq, aq = self.balance.supported_motion(q1, self._velocity_vector(v), self._velocity_vector(a), feet)
        if walk is None:
            report = self.balance.check(q1, vq, aq, feet)
            self._status["com_margin_m"], self._status["zmp_margin_m"] = report.com_margin_m, report.zmp_margin_m
            self._status["zmp_model_xy"] = report.zmp_xy if report.zmp_xy is not None else (math.nan, math.nan)
            self._status["capture_margin_m"] = report.capture_margin_m
            refusal = self.balance.refusal(report)
            if refusal is not None and self._makes_balance_worse(report):
                return Answer(
                    0,
                    "",
                    Verdict.REFUSED,
                    Guarantee.BALANCE,
                    "support polygon",
                    min(report.com_margin_m, report.zmp_margin_m),
                    refusal,
                )
        else:
            # A walk's balance was judged on its plan and the measured ZMP as the posture was streamed;
            # the stance margins mean nothing in single support.
            self._status["com_margin_m"] = self._status["capture_margin_m"] = math.nan
            self._status["zmp_margin_m"] = self._walk_zmp_margin
            self._status["zmp_model_xy"] = (math.nan, math.nan)
        self._checking = Guarantee.TORQUE
        torque = self.torque.torques(q1, vq, aq, feet)
        self._status["max_torque_ratio"] = torque.max_ratio
        self._status["torque_joint"] = torque.joint.encode()
        if not torque.within_limits:
            return Answer(
                0,
                "",
                Verdict.REFUSED,
                Guarantee.TORQUE,
                torque.joint,
                torque.max_ratio,
                f"{torque.joint} would need {torque.max_ratio:.2f} of its maximum torque (allowed {torque.margin:.2f})",
            )
        return None

    def _makes_balance_worse(self, report) -> bool:
        """A reference outside the margins is vetoed only if holding still would be better.

        After a push the robot can be off balance whatever is commanded; vetoing every reference
        then would freeze it and fight the ankle controller. What must never pass is a reference
        that takes it further out than holding the current one does.
        """
        zero = np.zeros(self.robot.model.nv)
        held = self.balance.check(self.configuration(self._cmd), zero, zero, self.feet)
        if not held.feet_in_contact:
            return False
        return report.com_margin_m < held.com_margin_m - 1e-4 or report.zmp_margin_m < held.zmp_margin_m - 1e-4

    def _veto(self, now_s: float, answer: Answer, count: bool = True) -> None:
        """A reference failed a check: hold, stop every moving group, tell its owners why."""
        if count:
            self.stats.vetoed_references += 1
        self.stats.last_veto = answer.detail
        self._goal = self._cmd.copy()
        for name, g in self.groups.items():
            if g.owner and (
                g.times is not None or g.stream is not None or np.any(np.abs(self._v[_GROUP_IDX[name]]) > 1e-6)
            ):
                self._answer(
                    now_s,
                    Answer(
                        g.stream_seq if g.stream is not None else 0,
                        g.owner,
                        answer.verdict,
                        answer.guarantee,
                        answer.subject,
                        answer.amount,
                        f"motion of {name} stopped: {answer.detail}",
                    ),
                )
                g.times = g.postures = None
                g.stream = g.plan = None
                g.stream_note = ()

    # --- requests --------------------------------------------------------------------------------

    def _take_requests(self, now_s: float) -> None:
        while True:
            got = self.ch.requests.get()
            if got.status not in (AchStatus.OK, AchStatus.MISSED_FRAME) or got.data is None:
                return
            try:
                req = MotionRequest.from_bytes(got.data)
            except MessageError as err:
                self._answer(now_s, Answer(0, "?", Verdict.REFUSED, Guarantee.INPUT, detail=str(err)))
                continue
            self._checking = Guarantee.NONE
            try:
                answer = self._decide(now_s, req)
            except Exception as err:  # a check that cannot be computed refuses the request
                if req.group in GROUPS:
                    self._end_stream(req.group)
                answer = self._uncomputable(req.seq, req.requester, err)
            if answer is not None:
                self._answer(now_s, answer)

    def _decide(self, now_s: float, req: MotionRequest) -> Answer | None:
        def refuse(guarantee: Guarantee, detail: str, subject: str = "", amount: float = 0.0) -> Answer:
            return Answer(req.seq, req.requester, Verdict.REFUSED, guarantee, subject, amount, detail)

        if req.kind is RequestKind.ESTOP:
            self.estop = True
            self._goal = self._cmd.copy()
            for g in self.groups.values():
                g.times = g.postures = None
            return Answer(req.seq, req.requester, Verdict.ACCEPTED, detail="e-stop: frozen in place")
        if req.kind is RequestKind.RESET:
            self.estop = False
            self.limiter.reset(self._cmd)
            return Answer(req.seq, req.requester, Verdict.ACCEPTED, detail="e-stop cleared")
        if req.group not in GROUPS:
            return refuse(Guarantee.INPUT, f"unknown joint group {req.group!r}; groups: {', '.join(GROUP_NAMES)}")
        g = self.groups[req.group]
        if g.owner and g.owner != req.requester and now_s < g.lease_until:
            return refuse(
                Guarantee.OWNERSHIP,
                f"{req.group} is owned by {g.owner!r} for {g.lease_until - now_s:.2f} s more",
                g.owner,
            )
        if req.kind is RequestKind.CANCEL:
            self._stop_group(req.group)
            g.owner, g.lease_until = "", -math.inf
            return Answer(req.seq, req.requester, Verdict.ACCEPTED, detail=f"{req.group} stopped and released")
        if req.kind is RequestKind.KEEPALIVE:
            g.owner, g.lease_until = req.requester, now_s + max(0.05, req.lease_s)
            return Answer(req.seq, req.requester, Verdict.ACCEPTED, detail=f"lease on {req.group} renewed")
        if self.estop:
            return refuse(Guarantee.ESTOP, "the supervisor is e-stopped; send RESET first")
        problem = self._validate_points(req)
        if problem is not None:
            if req.kind is RequestKind.STREAM:
                self._end_stream(req.group)
            return problem
        if req.kind is RequestKind.STREAM:
            return self._take_stream(now_s, req, g)
        idx = _GROUP_IDX[req.group]
        slots = _SLOTS[idx]
        postures = req.postures[:, slots]
        if req.kind is RequestKind.TARGET:
            final = self._goal.copy()
            final[idx] = postures[-1]
            verdict = self._check_path(req, [self._cmd, final], static_balance=self._walk_plan() is None)
            if verdict is not None:
                return verdict
            g.times = g.postures = None
            g.stream = g.plan = None
            self._goal[idx] = postures[-1]
            g.scale = req.speed_scale
            detail = f"{req.group} to target at {req.speed_scale:.2f}x speed"
            shaped = None
        else:
            path = []
            for p in postures:
                full = self._goal.copy()
                full[idx] = p
                path.append(full)
            verdict = self._check_path(req, [self._cmd, *path], static_balance=self._walk_plan() is None)
            if verdict is not None:
                return verdict
            scale = self._trajectory_time_scale(req.times, np.array(path))
            if isinstance(scale, Answer):
                return Answer(
                    req.seq, req.requester, scale.verdict, scale.guarantee, scale.subject, scale.amount, scale.detail
                )
            g.times, g.postures, g.started, g.scale = req.times.copy(), np.array(path), now_s, scale
            g.stream = g.plan = None
            detail = f"{req.group}: {len(path)} points over {req.times[-1]:.2f} s"
            shaped = scale if scale < 1.0 else None
        g.owner, g.lease_until = req.requester, now_s + max(0.05, req.lease_s)
        if shaped is not None:
            return Answer(
                req.seq,
                req.requester,
                Verdict.SHAPED,
                Guarantee.TORQUE,
                amount=shaped,
                detail=f"{detail}, slowed to {shaped:.2f}x to keep the torques within the motors' limits",
            )
        return Answer(req.seq, req.requester, Verdict.ACCEPTED, detail=detail)

    def _validate_points(self, req: MotionRequest) -> Answer | None:
        def refuse(guarantee: Guarantee, detail: str, subject: str = "", amount: float = 0.0) -> Answer:
            return Answer(req.seq, req.requester, Verdict.REFUSED, guarantee, subject, amount, detail)

        if req.postures is None or len(req.postures) == 0:
            return refuse(Guarantee.INPUT, f"{req.kind.name} needs at least one posture")
        if req.kind in (RequestKind.TARGET, RequestKind.STREAM) and len(req.postures) != 1:
            return refuse(Guarantee.INPUT, f"{req.kind.name} takes one posture, got {len(req.postures)}")
        if not (0.0 < req.speed_scale <= 1.0) or not math.isfinite(req.speed_scale):
            return refuse(Guarantee.INPUT, f"speed_scale must be in (0, 1], got {req.speed_scale}")
        idx = _GROUP_IDX[req.group]
        values = req.postures[:, _SLOTS[idx]]
        bad = ~np.isfinite(values)
        if bad.any():
            k, j = np.argwhere(bad)[0]
            return refuse(
                Guarantee.INPUT, f"{GROUPS[req.group][j]} is {values[k, j]} at point {k}", GROUPS[req.group][j]
            )
        lo, hi = self.lower[idx], self.upper[idx]
        over = np.maximum(values - hi, lo - values)
        if (over > 0).any():
            k, j = np.unravel_index(int(np.argmax(over)), over.shape)
            name = GROUPS[req.group][j]
            return refuse(
                Guarantee.JOINT_LIMITS,
                f"{name} = {values[k, j]:.4f} rad at point {k} is outside [{lo[j]:.4f}, {hi[j]:.4f}] by {over[k, j]:.4f} rad",
                name,
                float(over[k, j]),
            )
        if req.kind is RequestKind.TRAJECTORY:
            t = req.times
            if not np.all(np.isfinite(t)) or t[0] < 0 or np.any(np.diff(t) <= 0):
                return refuse(Guarantee.INPUT, "trajectory times must be finite, start at >= 0 and increase")
            if len(t) > MAX_POINTS:
                return refuse(Guarantee.INPUT, f"at most {MAX_POINTS} points")
        return None

    # --- streams -----------------------------------------------------------------------------------

    def _walk_plan(self) -> StreamPlan | None:
        """The plan of the walk streaming the legs now, if one is."""
        legs = self.groups["legs"]
        return legs.plan if legs.stream is not None else None

    def _end_stream(self, name: str) -> None:
        if self.groups[name].stream is not None:
            self._stop_group(name)

    def _take_stream(self, now_s: float, req: MotionRequest, g: _Group) -> Answer | None:
        """Check this cycle's streamed posture; it becomes the group's reference from the next cycle."""

        def refuse(guarantee: Guarantee, detail: str, subject: str = "", amount: float = 0.0) -> Answer:
            self._end_stream(req.group)
            g.stream_note = ()
            return Answer(req.seq, req.requester, Verdict.REFUSED, guarantee, subject, amount, detail)

        idx = _GROUP_IDX[req.group]
        posture = req.postures[0, _SLOTS[idx]]
        plan = req.plan
        if plan is not None:
            values = np.concatenate([np.ravel(plan.zmp_xy), np.ravel(plan.polygon), np.ravel(plan.tilt)])
            if not np.all(np.isfinite(values)):
                return refuse(Guarantee.INPUT, "the stream plan's ZMP, support polygon or tilt is not finite")
        full = self._goal.copy()
        full[idx] = posture
        self._checking = Guarantee.SELF_COLLISION
        pair = self.collision.first_collision(self.configuration(full))
        if pair is not None:
            return refuse(
                Guarantee.SELF_COLLISION,
                f"streamed {req.group} posture brings {pair[0]} and {pair[1]} into contact",
                f"{pair[0]}-{pair[1]}",
            )
        if plan is not None:
            self._checking = Guarantee.BALANCE
            margin = self.balance.config.zmp_margin_m
            planned = signed_distance(shrink_polygon(np.asarray(plan.polygon, float), margin), plan.zmp_xy)
            self._walk_zmp_margin = planned
            if planned < 0.0:
                return refuse(
                    Guarantee.BALANCE,
                    f"planned ZMP {-planned:.3f} m outside the planned support polygon shrunk by {margin:g} m",
                    "planned support polygon",
                    -planned,
                )
            if not self.feet or self._measured_zmp is None:
                return refuse(
                    Guarantee.BALANCE,
                    "no foot in contact (foot FT below "
                    f"{self.balance.config.contact_force_n:g} N): the walk has no support",
                    "support",
                )
            real = self.robot.support_polygon(self._measured_q, self.feet)
            measured = signed_distance(real, self._measured_zmp)
            tol = self.config.measured_zmp_tolerance_m
            if measured < -tol:
                return refuse(
                    Guarantee.BALANCE,
                    f"measured ZMP (foot FT) {-measured:.3f} m outside the soles in "
                    f"contact ({' and '.join(self.feet)}; tolerance {tol:g} m)",
                    "measured ZMP",
                    -measured,
                )
        first = g.stream is None
        g.times = g.postures = None
        g.stream, g.plan, g.stream_seq, g.scale = posture.copy(), plan, req.seq, 1.0
        self._goal[idx] = posture
        g.owner, g.lease_until = req.requester, now_s + max(self.config.period_s, req.lease_s)
        if first:
            g.stream_note = ("accepted",)
            kind = "a walk (planned ZMP checked)" if plan is not None else "a posture stream"
            return Answer(req.seq, req.requester, Verdict.ACCEPTED, detail=f"{req.group} streaming {kind}")
        return None

    def _apply_streams(
        self, now_s: float, q: np.ndarray, v: np.ndarray, a: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Put each streamed posture in the reference, its velocity and acceleration clamped.

        The limiter's own state for those joints is set at rest, so when the stream ends it holds
        them where they are instead of braking from the walk's speed at its comfort limits.
        """
        streamed = [name for name, g in self.groups.items() if g.stream is not None]
        if not streamed:
            return q, v, a
        q, v, a = np.array(q, float), np.array(v, float), np.array(a, float)
        dt, a_max = self.config.period_s, self.config.stream_accel_max_rad_s2
        rest_v, rest_a = v.copy(), a.copy()
        for name in streamed:
            g, idx = self.groups[name], _GROUP_IDX[name]
            want_v = (g.stream - self._cmd[idx]) / dt
            v_max = np.asarray(self.limits.v_max)[idx]
            new_v = np.clip(np.clip(want_v, self._v[idx] - a_max * dt, self._v[idx] + a_max * dt), -v_max, v_max)
            q[idx] = np.clip(self._cmd[idx] + new_v * dt, self.lower[idx], self.upper[idx])
            a[idx] = (new_v - self._v[idx]) / dt
            v[idx] = new_v
            rest_v[idx] = rest_a[idx] = 0.0
            off = np.abs(new_v - want_v)
            if off.max() > 1e-9:
                j = int(np.argmax(off))
                joint = GROUPS[name][j]
                by = "velocity" if abs(new_v[j]) >= v_max[j] - 1e-9 else "acceleration"
                note = ("shaped", joint, by)
                if g.stream_note != note:
                    g.stream_note = note
                    self._answer(
                        now_s,
                        Answer(
                            g.stream_seq,
                            g.owner,
                            Verdict.SHAPED,
                            Guarantee.JOINT_LIMITS,
                            joint,
                            float(off[j] * dt),
                            f"{name} stream: {joint} {by} clamped "
                            f"({want_v[j]:.2f} rad/s asked, {new_v[j]:.2f} rad/s sent)",
                        ),
                    )
            else:
                g.stream_note = ("accepted",)
        self.limiter.reset(q, rest_v, rest_a)
        return q, v, a

    def _check_path(self, req: MotionRequest, path: list[np.ndarray], static_balance: bool = True) -> Answer | None:
        """Self-collision on every posture and between them, static balance and torque at each.

        While a walk streams the legs the static margins fail in every single support: another
        group's motion is then judged by the walk's measured-ZMP check as the walk goes on.
        """
        qs = [self.configuration(p) for p in path]
        for k, q in enumerate(qs[1:], start=1):
            self._checking = Guarantee.SELF_COLLISION
            pair = self.collision.first_collision(q)
            where = f"at point {k - 1}"
            if pair is None:
                hit = self.collision.check_motion(qs[k - 1], q, self.config.motion_check_step_rad)
                pair, where = (None, "") if hit is None else (hit[1], f"on the way to point {k - 1}")
            if pair is not None:
                depth = self.collision.check(q).min_distance_m if where.startswith("at") else 0.0
                return Answer(
                    req.seq,
                    req.requester,
                    Verdict.REFUSED,
                    Guarantee.SELF_COLLISION,
                    f"{pair[0]}-{pair[1]}",
                    abs(depth),
                    f"{pair[0]} and {pair[1]} would collide {where}",
                )
            zero = np.zeros(self.robot.model.nv)
            self._checking = Guarantee.BALANCE
            report = self.balance.check(q, zero, zero, self.feet)
            refusal = self.balance.refusal(report) if static_balance else None
            if refusal is not None:
                return Answer(
                    req.seq,
                    req.requester,
                    Verdict.REFUSED,
                    Guarantee.BALANCE,
                    "support polygon",
                    report.com_margin_m,
                    f"{refusal} at point {k - 1}",
                )
            self._checking = Guarantee.TORQUE
            torque = self.torque.torques(q, zero, zero, self.feet)
            if not torque.within_limits:
                return Answer(
                    req.seq,
                    req.requester,
                    Verdict.REFUSED,
                    Guarantee.TORQUE,
                    torque.joint,
                    torque.max_ratio,
                    f"holding point {k - 1} needs {torque.max_ratio:.2f}x {torque.joint}'s allowed torque",
                )
        return None

    def _trajectory_time_scale(self, times: np.ndarray, path: np.ndarray) -> float | Answer:
        self._checking = Guarantee.TORQUE
        dt = np.diff(np.concatenate([[0.0], times]))
        start = np.vstack([self._cmd, path])
        v = np.diff(start, axis=0) / dt[:, None]
        a = np.diff(np.vstack([np.zeros(len(self._cmd)), v]), axis=0) / dt[:, None]
        qs = np.array([self.configuration(p) for p in path])
        supported = [
            self.balance.supported_motion(q, self._velocity_vector(x), self._velocity_vector(y), self.feet)
            for q, x, y in zip(qs, v, a)
        ]
        vs = np.array([s[0] for s in supported])
        as_ = np.array([s[1] for s in supported])
        try:
            return self.torque.time_scale_for(qs, vs, as_, self.feet)
        except TorqueRefusal as err:
            return Answer(0, "", Verdict.REFUSED, Guarantee.TORQUE, err.report.joint, err.report.max_ratio, str(err))

    def _stop_group(self, name: str) -> None:
        g = self.groups[name]
        g.times = g.postures = None
        g.stream = g.plan = None
        idx = _GROUP_IDX[name]
        self._goal[idx] = self._cmd[idx]

    def _expire_leases(self, now_s: float) -> None:
        for name, g in self.groups.items():
            if g.owner and now_s >= g.lease_until:
                self.stats.held_stale += 1
                self._stop_group(name)
                self._answer(
                    now_s,
                    Answer(
                        0,
                        g.owner,
                        Verdict.REFUSED,
                        Guarantee.OWNERSHIP,
                        name,
                        detail=f"{g.owner!r} went quiet: {name} holds where it is",
                    ),
                )
                g.owner, g.lease_until = "", -math.inf

    def _play_trajectories(self, now_s: float) -> None:
        for name, g in self.groups.items():
            if g.times is None:
                continue
            t = (now_s - g.started) * g.scale
            idx = _GROUP_IDX[name]
            if t >= g.times[-1]:
                self._goal[idx] = g.postures[-1][idx]
                g.times = g.postures = None
                continue
            k = int(np.searchsorted(g.times, t))
            t0, p0 = (0.0, self._cmd[idx]) if k == 0 else (g.times[k - 1], g.postures[k - 1][idx])
            alpha = (t - t0) / (g.times[k] - t0)
            self._goal[idx] = p0 + alpha * (g.postures[k][idx] - p0)

    # --- outputs ---------------------------------------------------------------------------------

    def _answer(self, now_s: float, answer: Answer) -> None:
        self._answer_seq += 1
        if answer.verdict is Verdict.REFUSED:
            self.stats.refusals += 1
            self.stats.last_refusal = str(answer)
        self.stats.history.append(answer)
        del self.stats.history[:-200]
        self.ch.answers.put(answer.to_bytes(self._answer_seq, now_s))

    def _write_ref(self, now_s: float, joints: np.ndarray) -> None:
        r = self._ref
        r["seq"] += 1
        r["time"] = now_s
        ref = np.zeros(HUBO_JOINT_COUNT)
        ref[_SLOTS] = joints
        r["ref"] = ref
        self.ch.ref.put(to_bytes(r))

    def _publish_status(self, now_s: float) -> None:
        s = self._status
        s["seq"] += 1
        s["time"] = now_s
        if self._cycle % self.config.distance_every == 0:
            s["min_self_distance_m"] = self.collision.check(self.configuration(self._cmd)).min_distance_m
        for i, name in enumerate(GROUP_NAMES):
            s["owners"][i] = self.groups[name].owner.encode()
        s["estop"], s["ankle_balance"] = int(self.estop), int(self.config.ankle_balance)
        s["feet"] = int("rightFoot" in self.feet) | int("leftFoot" in self.feet) << 1
        s["refusals"] = self.stats.refusals
        s["last_refusal"] = self.stats.last_refusal.encode()[:200]
        self.ch.status.put(s.tobytes())
