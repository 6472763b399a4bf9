"""Who moves which joint group and what a request is answered: owners, leases, validation, refusals.

The `Arbiter` keeps each group's owner, lease and motion (a target, a trajectory or a stream), the
goal every joint is headed to and the reference it holds, the e-stop, and the joints a silent board
blocks. It validates a request's shape and numbers (kind, group, points, finite values, position
limits, times) and decides ownership; `refuse` is the one path by which anything is refused, and it
clears what the refusal stops. It needs no model and no simulation: the checks against the body
(self-collision, balance, torque) are the reference guard's, and it writes no channel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from lowlevel.joints import HUBO2PLUS_JOINTS, JOINT_SLOTS
from supervisor.requests import (
    GROUP_NAMES,
    GROUPS,
    MAX_POINTS,
    Answer,
    Guarantee,
    MotionRequest,
    RequestKind,
    StreamPlan,
    Verdict,
)

#: Hubo-Ach slot of each joint, in HUBO2PLUS_JOINTS order.
SLOTS = np.array([JOINT_SLOTS[j] for j in HUBO2PLUS_JOINTS])
INDEX = {j: i for i, j in enumerate(HUBO2PLUS_JOINTS)}
#: Each group's joints as indices into a HUBO2PLUS_JOINTS-ordered vector.
GROUP_INDEX = {g: np.array([INDEX[j] for j in joints]) for g, joints in GROUPS.items()}

#: The shortest lease a request takes (s): a requester must be able to renew it between its ticks.
MIN_LEASE_S = 0.05


@dataclass(frozen=True)
class Breach:
    """A broken rule or guarantee: which, why (the detail a user reads), and the joint, body pair,
    board or owner it concerns and by how much (m, rad, torque ratio; 0 when it has no size)."""

    guarantee: Guarantee
    detail: str
    subject: str = ""
    amount: float = 0.0


class Stop(Enum):
    """What a refusal stops in the refused group."""

    NOTHING = "nothing"  # a new request refused: the group's current motion goes on
    STREAM = "stream"  # the group's stream, if it streams
    MOTION = "motion"  # the group's motion, whatever it is: it holds where it is
    RELEASE = "release"  # the motion, and the group is released (its owner went quiet)


@dataclass
class GroupState:
    """One joint group: its owner and lease, and the motion it plays (at most one kind at a time)."""

    owner: str = ""
    lease_until: float = -math.inf
    times: np.ndarray | None = None  # a trajectory's times from `started` (s)
    postures: np.ndarray | None = None  # (n, 38) HUBO2PLUS order, the trajectory's points
    started: float = 0.0
    scale: float = 1.0  # time scale of the motion (speed scale of a target, torque scale of a trajectory)
    stream: np.ndarray | None = None  # the streamed posture, the group's joints
    plan: StreamPlan | None = None
    stream_seq: int = 0
    stream_note: tuple[str, ...] = ()  # what the stream was last answered: answered on changes only

    @property
    def streaming(self) -> bool:
        return self.stream is not None

    def clear_motion(self) -> None:
        self.times = self.postures = self.stream = None
        self.plan = None
        self.stream_note = ()

    def claim(self, requester: str, until: float) -> None:
        self.owner, self.lease_until = requester, until

    def release(self) -> None:
        self.owner, self.lease_until = "", -math.inf


def answer(req: MotionRequest, verdict: Verdict, detail: str, guarantee: Guarantee = Guarantee.NONE) -> Answer:
    return Answer(req.seq, req.requester, verdict, guarantee, detail=detail)


class Arbiter:
    """The groups' owners, leases and motions, and the one refusal path."""

    def __init__(self, lower: np.ndarray, upper: np.ndarray) -> None:
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.groups = {g: GroupState() for g in GROUP_NAMES}
        self.estop = False
        n = len(HUBO2PLUS_JOINTS)
        self.reference = np.zeros(n)  # the last reference sent: where a stopped joint holds
        self.goal = np.zeros(n)  # where each joint is headed (the limiter's target)
        self.started = False  # a reference exists (the first hubo-state was read)
        self.silent: dict[str, str] = {}  # joint -> the silent board that drives it

    def start(self, measured: np.ndarray) -> None:
        """Take the measured posture as the first reference (an encoder a hair past a bound is
        still where the robot is: the reference starts from the range)."""
        self.reference = np.clip(np.asarray(measured, float), self.lower, self.upper)
        self.goal = self.reference.copy()
        self.started = True

    # --- the one refusal path --------------------------------------------------------------------

    def refuse(
        self, seq: int, requester: str, breach: Breach, group: str | None = None, stop: Stop = Stop.NOTHING
    ) -> Answer:
        """The one refusal path: the answer to `requester` naming the breach; `stop` says what of
        `group` the refusal stops."""
        if group is not None and group in self.groups:
            g = self.groups[group]
            if (stop is Stop.STREAM and g.streaming) or stop in (Stop.MOTION, Stop.RELEASE):
                self.hold_group(group)
            if stop is Stop.STREAM:
                g.stream_note = ()
            if stop is Stop.RELEASE:
                g.release()
        b = breach
        return Answer(seq, requester, Verdict.REFUSED, b.guarantee, b.subject, b.amount, b.detail)

    def hold_group(self, name: str) -> None:
        """Stop a group's motion: its joints head for the reference they hold."""
        self.groups[name].clear_motion()
        idx = GROUP_INDEX[name]
        self.goal[idx] = self.reference[idx]

    def stop_all(self, breach: Breach, v: np.ndarray) -> list[Answer]:
        """Hold everything (a reference failed a check, or the cycle could not run): every owner
        whose group was moving (a plan, a stream, or joints still in motion) is told why."""
        told = []
        for name, g in self.groups.items():
            if g.owner and (g.times is not None or g.streaming or np.any(np.abs(v[GROUP_INDEX[name]]) > 1e-6)):
                seq = g.stream_seq if g.streaming else 0
                said = Breach(
                    breach.guarantee, f"motion of {name} stopped: {breach.detail}", breach.subject, breach.amount
                )
                told.append(self.refuse(seq, g.owner, said, name))
            self.hold_group(name)
        self.goal = self.reference.copy()
        return told

    # --- leases ------------------------------------------------------------------------------------

    def expire(self, now_s: float) -> list[Answer]:
        """Groups whose owner went quiet: held where they are, released, the owner told."""
        told = []
        for name, g in self.groups.items():
            if g.owner and now_s >= g.lease_until:
                owner = g.owner
                quiet = Breach(Guarantee.OWNERSHIP, f"{owner!r} went quiet: {name} holds where it is", name)
                told.append(self.refuse(0, owner, quiet, name, Stop.RELEASE))
        return told

    def time_scale(self) -> float:
        """The slowest owned group's time scale: the limiter plays every joint at it."""
        return min([g.scale for g in self.groups.values() if g.owner] or [1.0])

    # --- requests ------------------------------------------------------------------------------------

    def admit(self, now_s: float, req: MotionRequest) -> Answer | None:
        """Answer the requests that need no check against the body (e-stop, reset, cancel, keepalive)
        and refuse the ones that break ownership, the e-stop, a silent board or the request's own
        rules. None: a motion request (TARGET, TRAJECTORY, STREAM) for the reference guard to check."""
        if req.kind is RequestKind.ESTOP:
            self.estop = True
            self.goal = self.reference.copy()
            for g in self.groups.values():
                g.times = g.postures = None
            return answer(req, Verdict.ACCEPTED, "e-stop: frozen in place")
        if req.kind is RequestKind.RESET:
            self.estop = False
            return answer(req, Verdict.ACCEPTED, "e-stop cleared")
        if req.group is None or req.group not in GROUPS:
            known = ", ".join(GROUP_NAMES)
            return self.refuse(
                req.seq, req.requester, Breach(Guarantee.INPUT, f"unknown joint group {req.group!r}; groups: {known}")
            )
        group = req.group
        g = self.groups[group]
        owned = self._owned_by_another(now_s, req, group)
        if owned is not None:
            return self.refuse(req.seq, req.requester, owned)
        if req.kind is RequestKind.CANCEL:
            self.hold_group(group)
            g.release()
            return answer(req, Verdict.ACCEPTED, f"{group} stopped and released")
        if req.kind is RequestKind.KEEPALIVE:
            g.claim(req.requester, now_s + max(MIN_LEASE_S, req.lease_s))
            return answer(req, Verdict.ACCEPTED, f"lease on {group} renewed")
        stop = Stop.STREAM if req.kind is RequestKind.STREAM else Stop.NOTHING
        if self.estop:
            return self.refuse(
                req.seq, req.requester, Breach(Guarantee.ESTOP, "the supervisor is e-stopped; send RESET first")
            )
        silent = self._silent_board(group)
        if silent is not None:
            return self.refuse(req.seq, req.requester, silent, group, stop)
        problem = self.validate(req, group)
        if problem is not None:
            return self.refuse(req.seq, req.requester, problem, group, stop)
        if req.with_groups:
            if req.kind is not RequestKind.TRAJECTORY:
                with_groups = Breach(Guarantee.INPUT, f"with_groups is for a TRAJECTORY, not a {req.kind.name}")
                return self.refuse(req.seq, req.requester, with_groups, group, stop)
            for other in req.with_groups:
                problem = self._companion_problem(now_s, req, other)
                if problem is not None:
                    return self.refuse(req.seq, req.requester, problem)
        return None

    def _companion_problem(self, now_s: float, req: MotionRequest, group: str) -> Breach | None:
        """What keeps `group` from moving with a trajectory of another group: unknown, owned by
        another requester, driven by a silent board, or its points out of range."""
        if group not in GROUPS:
            return Breach(
                Guarantee.INPUT, f"unknown joint group {group!r} in with_groups; groups: {', '.join(GROUP_NAMES)}"
            )
        return self._owned_by_another(now_s, req, group) or self._silent_board(group) or self.validate(req, group)

    def _owned_by_another(self, now_s: float, req: MotionRequest, group: str) -> Breach | None:
        g = self.groups[group]
        if g.owner and g.owner != req.requester and now_s < g.lease_until:
            owned = f"{group} is owned by {g.owner!r} for {g.lease_until - now_s:.2f} s more"
            return Breach(Guarantee.OWNERSHIP, owned, g.owner)
        return None

    def _silent_board(self, group: str) -> Breach | None:
        blocked = self.silent_joint(group)
        if blocked is None:
            return None
        joint, board = blocked
        return Breach(Guarantee.BOARD, f"board {board} is silent (no encoder for {joint}): {group} holds", board)

    def set_silent(self, silent: dict[str, str]) -> list[Answer]:
        """The joints silent boards drive now (joint -> board): a group with a newly silent joint
        stops and holds where it is, and its owner, if it was moving, is told which board."""
        new = {j: b for j, b in silent.items() if j not in self.silent}
        self.silent = dict(silent)
        told = []
        for name, g in self.groups.items():
            hit = next((j for j in GROUPS[name] if j in new), None)
            if hit is None:
                continue
            idx = GROUP_INDEX[name]
            moving = g.times is not None or g.streaming or not np.array_equal(self.goal[idx], self.reference[idx])
            if g.owner and moving:
                board = new[hit]
                said = Breach(
                    Guarantee.BOARD,
                    f"board {board} went silent (no encoder for {hit}): motion of {name} stopped, it holds",
                    board,
                )
                told.append(self.refuse(g.stream_seq if g.streaming else 0, g.owner, said, name, Stop.MOTION))
            else:
                self.hold_group(name)
        return told

    def silent_joint(self, group: str) -> tuple[str, str] | None:
        """The first of the group's joints a silent board drives, and that board's name."""
        for joint in GROUPS[group]:
            if joint in self.silent:
                return joint, self.silent[joint]
        return None

    def validate(self, req: MotionRequest, group: str) -> Breach | None:
        """What is wrong with a motion request's points, or None."""
        if req.postures is None or len(req.postures) == 0:
            return Breach(Guarantee.INPUT, f"{req.kind.name} needs at least one posture")
        if req.kind in (RequestKind.TARGET, RequestKind.STREAM) and len(req.postures) != 1:
            return Breach(Guarantee.INPUT, f"{req.kind.name} takes one posture, got {len(req.postures)}")
        if not (0.0 < req.speed_scale <= 1.0) or not math.isfinite(req.speed_scale):
            return Breach(Guarantee.INPUT, f"speed_scale must be in (0, 1], got {req.speed_scale}")
        idx = GROUP_INDEX[group]
        names = GROUPS[group]
        values = req.postures[:, SLOTS[idx]]
        bad = ~np.isfinite(values)
        if bad.any():
            k, j = np.argwhere(bad)[0]
            return Breach(Guarantee.INPUT, f"{names[j]} is {values[k, j]} at point {k}", names[j])
        lo, hi = self.lower[idx], self.upper[idx]
        over = np.maximum(values - hi, lo - values)
        if (over > 0).any():
            k, j = np.unravel_index(int(np.argmax(over)), over.shape)
            return Breach(
                Guarantee.JOINT_LIMITS,
                f"{names[j]} = {values[k, j]:.4f} rad at point {k} is outside "
                f"[{lo[j]:.4f}, {hi[j]:.4f}] by {over[k, j]:.4f} rad",
                names[j],
                float(over[k, j]),
            )
        if req.kind is RequestKind.TRAJECTORY:
            t = req.times
            if t is None or len(t) != len(req.postures):
                return Breach(Guarantee.INPUT, "a trajectory needs one time per posture")
            if not np.all(np.isfinite(t)) or t[0] < 0 or np.any(np.diff(t) <= 0):
                return Breach(Guarantee.INPUT, "trajectory times must be finite, start at >= 0 and increase")
            if len(t) > MAX_POINTS:
                return Breach(Guarantee.INPUT, f"at most {MAX_POINTS} points")
        return None

    def postures_of(self, req: MotionRequest, groups: tuple[str, ...]) -> list[np.ndarray]:
        """The request's points as whole-body postures: the moving groups' joints from the
        request, the others where they are headed."""
        assert req.postures is not None  # validated
        idx = np.concatenate([GROUP_INDEX[g] for g in groups])
        path = []
        for p in req.postures[:, SLOTS[idx]]:
            full = self.goal.copy()
            full[idx] = p
            path.append(full)
        return path

    def take_target(self, now_s: float, req: MotionRequest, group: str, posture: np.ndarray) -> None:
        g = self.groups[group]
        g.clear_motion()
        self.goal[GROUP_INDEX[group]] = posture[GROUP_INDEX[group]]
        g.scale = req.speed_scale
        g.claim(req.requester, now_s + max(MIN_LEASE_S, req.lease_s))

    def take_trajectory(
        self, now_s: float, req: MotionRequest, group: str, path: list[np.ndarray], scale: float
    ) -> None:
        assert req.times is not None  # validated
        g = self.groups[group]
        g.clear_motion()
        g.times, g.postures, g.started, g.scale = req.times.copy(), np.array(path), now_s, scale
        g.claim(req.requester, now_s + max(MIN_LEASE_S, req.lease_s))

    # --- trajectories ----------------------------------------------------------------------------

    def play(self, now_s: float) -> None:
        """Move each trajectory's goal along its points (linear between them, at its time scale)."""
        for name, g in self.groups.items():
            if g.times is None or g.postures is None:
                continue
            t = (now_s - g.started) * g.scale
            idx = GROUP_INDEX[name]
            if t >= g.times[-1]:
                self.goal[idx] = g.postures[-1][idx]
                g.times = g.postures = None
                continue
            k = int(np.searchsorted(g.times, t))
            t0, p0 = (0.0, self.reference[idx]) if k == 0 else (float(g.times[k - 1]), g.postures[k - 1][idx])
            alpha = (t - t0) / (g.times[k] - t0)
            self.goal[idx] = p0 + alpha * (g.postures[k][idx] - p0)
