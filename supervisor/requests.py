"""Motion requests, the supervisor's answers and its status: what crosses the channels above hubo-ref.

A request (channel `supervisor-requests`) is a header plus its points, one fixed binary layout:
- TARGET: one posture for a joint group, reached at `speed_scale` x the joints' limits;
- TRAJECTORY: up to MAX_POINTS timed postures for a group (times from the start, increasing),
  and for the groups `with_groups` names, which move with it: the supervisor judges the one
  whole-body path they make together and plays them on one clock (judged one group at a time,
  an arm's path would be checked against a head or waist frozen where it starts);
- STREAM: this cycle's posture for a group, taken as the next reference after the checks, with a
  short lease (a pattern generator streaming at 200 Hz, e.g. walking); it carries a `StreamPlan`
  block: the planned ZMP, the planned support polygon and the pelvis tilt the posture means to
  hold, which the balance check of a walking stream uses instead of the static margins. A stream
  is answered when its verdict or reason changes (its first posture, a shaping, a refusal), not
  at every posture;
- CANCEL: stop the group's motion and release it; KEEPALIVE: renew the lease on a group;
- ESTOP / RESET: freeze everything in place / allow motion again.
Joint values are indexed by Hubo-Ach slot; only the group's joints are read. Every request names
its requester and is answered on `supervisor-answers` (ACCEPTED, SHAPED with how, or REFUSED with
the guarantee, the joint or body pair, and by how much). Layouts only: no decisions here.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Final

import numpy as np

from lowlevel.joints import HUBO_JOINT_COUNT, JOINT_SLOTS
from lowlevel.messages import MessageError
from supervisor.robot_model import FEET

REQUESTS: Final = "supervisor-requests"
ANSWERS: Final = "supervisor-answers"
STATUS: Final = "supervisor-status"
MAX_POINTS: Final = 400
NAME_BYTES: Final = 32
TEXT_BYTES: Final = 200

#: Joint groups: each has one owner at a time.
GROUPS: Final[dict[str, tuple[str, ...]]] = {
    "legs": ("RHY", "RHR", "RHP", "RKN", "RAP", "RAR", "LHY", "LHR", "LHP", "LKN", "LAP", "LAR"),
    "waist": ("WST",),
    "left_arm": ("LSP", "LSR", "LSY", "LEB", "LWY", "LWP"),
    "right_arm": ("RSP", "RSR", "RSY", "REB", "RWY", "RWP"),
    "left_hand": ("LF1", "LF2", "LF3", "LF4", "LF5"),
    "right_hand": ("RF1", "RF2", "RF3", "RF4", "RF5"),
    "head": ("NKY", "NK1", "NK2"),
}
GROUP_NAMES: Final = tuple(GROUPS)


class RequestKind(enum.IntEnum):
    TARGET = 1
    TRAJECTORY = 2
    CANCEL = 3
    KEEPALIVE = 4
    ESTOP = 5
    RESET = 6
    STREAM = 7


class Verdict(enum.IntEnum):
    ACCEPTED = 1
    SHAPED = 2
    REFUSED = 3


class Guarantee(enum.IntEnum):
    NONE = 0
    INPUT = 1  # malformed request: NaN, unknown group or joint, bad times
    JOINT_LIMITS = 2
    SELF_COLLISION = 3
    BALANCE = 4
    TORQUE = 5
    OWNERSHIP = 6
    ESTOP = 7
    BOARD = 8  # a motor board is silent (or its encoder failed): its joints hold where they are


REQUEST_HEADER_DTYPE: Final = np.dtype(
    [
        ("seq", "<u8"),
        ("time", "<f8"),
        ("requester", f"S{NAME_BYTES}"),
        ("kind", "<u2"),
        ("group", "<i2"),
        ("n_points", "<u2"),
        ("with_groups", "<u2"),  # TRAJECTORY: bit k set, GROUP_NAMES[k] moves with `group`
        ("speed_scale", "<f8"),
        ("lease_s", "<f8"),  # how long the group stays owned without a new request
    ],
    align=True,
)

POINT_DTYPE: Final = np.dtype([("t", "<f8"), ("q", "<f8", (HUBO_JOINT_COUNT,))], align=True)

#: Vertices a streamed support polygon may have (two soles' hull has at most 8).
MAX_POLYGON: Final = 16

#: A STREAM request's balance plan, after its one point. n_vertices 0: no plan (static checks apply).
STREAM_PLAN_DTYPE: Final = np.dtype(
    [
        ("zmp_xy", "<f8", (2,)),  # planned ZMP, in the plan's own floor frame
        ("tilt", "<f8", (2,)),  # (roll, pitch) of the pelvis the posture means to hold (rad)
        ("n_vertices", "<u2"),
        ("support", "<u2"),
        ("_pad", "<u2", (2,)),  # support: bit 0 right foot, bit 1 left
        ("polygon", "<f8", (MAX_POLYGON, 2)),  # planned support polygon (CCW), same frame as zmp_xy
    ],
    align=True,
)

ANSWER_DTYPE: Final = np.dtype(
    [
        ("seq", "<u8"),
        ("time", "<f8"),
        ("request_seq", "<u8"),
        ("requester", f"S{NAME_BYTES}"),
        ("verdict", "<u2"),
        ("guarantee", "<u2"),
        ("_pad", "<u4"),
        ("amount", "<f8"),  # by how much (m, N m ratio, rad), or the time scale when shaped
        ("subject", f"S{NAME_BYTES * 2}"),  # the joint or the body pair
        ("detail", f"S{TEXT_BYTES}"),
    ],
    align=True,
)

STATUS_DTYPE: Final = np.dtype(
    [
        ("seq", "<u8"),
        ("time", "<f8"),
        ("com_margin_m", "<f8"),
        ("zmp_margin_m", "<f8"),
        ("capture_margin_m", "<f8"),
        ("min_self_distance_m", "<f8"),
        ("max_torque_ratio", "<f8"),
        ("zmp_model_xy", "<f8", (2,)),
        ("zmp_measured_xy", "<f8", (2,)),  # the FT sensors' centre of pressure
        ("zmp_disagreement_m", "<f8"),  # |measured - model|, NaN while either is undefined
        ("ankle_offset_rad", "<f8", (2,)),  # (pitch, roll) the ankle balance controller adds to both ankles
        ("reference", "<f8", (HUBO_JOINT_COUNT,)),  # the last reference by slot, before the ankle offsets
        ("torque_joint", f"S{NAME_BYTES}"),
        ("owners", f"S{NAME_BYTES}", (len(GROUPS),)),
        ("estop", "u1"),
        ("ankle_balance", "u1"),
        ("feet", "u1"),
        ("_pad", "u1", (5,)),
        ("refusals", "<u8"),
        ("last_refusal", f"S{TEXT_BYTES}"),
    ],
    align=True,
)


@dataclass(frozen=True)
class StreamPlan:
    """What a streamed walking posture plans for balance: the ZMP, the support it must stay in, the tilt.

    zmp_xy and polygon share one floor frame (the walker's odometry frame); the supervisor only
    compares them with each other, never with its own frame.
    """

    zmp_xy: np.ndarray  # (2,)
    polygon: np.ndarray  # (n, 2), 3 <= n <= MAX_POLYGON, counter-clockwise
    tilt: tuple[float, float] = (0.0, 0.0)
    support: tuple[str, ...] = FEET  # the feet planned on the floor: foot frames, FEET order

    def to_record(self) -> np.ndarray:
        poly = np.asarray(self.polygon, float)
        if poly.ndim != 2 or poly.shape[1] != 2 or not 3 <= len(poly) <= MAX_POLYGON:
            raise MessageError(
                f"{REQUESTS}: a stream plan's polygon needs 3-{MAX_POLYGON} (x, y) vertices, got shape {poly.shape}"
            )
        rec = np.zeros((), STREAM_PLAN_DTYPE)
        rec["zmp_xy"], rec["tilt"] = self.zmp_xy, self.tilt
        unknown = [f for f in self.support if f not in FEET]
        if unknown or not self.support:
            raise MessageError(f"{REQUESTS}: a stream plan's support must name some of {FEET}, got {self.support!r}")
        rec["n_vertices"] = len(poly)
        rec["support"] = sum(1 << FEET.index(f) for f in self.support)
        rec["polygon"][: len(poly)] = poly
        return rec

    @classmethod
    def from_record(cls, rec: np.ndarray) -> StreamPlan | None:
        n = int(rec["n_vertices"])
        if n == 0:
            return None
        if n > MAX_POLYGON:
            raise MessageError(f"{REQUESTS}: a stream plan claims {n} vertices, at most {MAX_POLYGON}")
        bits = int(rec["support"])
        support = tuple(f for i, f in enumerate(FEET) if bits & (1 << i))
        if not support or bits >> len(FEET):
            raise MessageError(f"{REQUESTS}: a stream plan's support bits {bits:#x} name no foot or an unknown one")
        return cls(
            rec["zmp_xy"].copy(), rec["polygon"][:n].copy(), (float(rec["tilt"][0]), float(rec["tilt"][1])), support
        )


@dataclass(frozen=True)
class MotionRequest:
    requester: str
    kind: RequestKind
    group: str | None = None
    times: np.ndarray | None = None  # (n,) s from the start
    postures: np.ndarray | None = None  # (n, 42) rad by slot
    speed_scale: float = 1.0
    lease_s: float = 0.5
    seq: int = 0
    time: float = 0.0
    plan: StreamPlan | None = None  # STREAM only
    with_groups: tuple[str, ...] = ()  # TRAJECTORY only: the other groups the points move

    def to_bytes(self) -> bytes:
        n = 0 if self.postures is None else len(self.postures)
        if n > MAX_POINTS:
            raise MessageError(f"{REQUESTS}: at most {MAX_POINTS} points, got {n}")
        head = np.zeros((), REQUEST_HEADER_DTYPE)
        head["seq"], head["time"] = self.seq, self.time
        head["requester"] = self.requester.encode()[:NAME_BYTES]
        head["kind"] = int(self.kind)
        head["group"] = GROUP_NAMES.index(self.group) if self.group in GROUP_NAMES else -1
        head["n_points"], head["speed_scale"], head["lease_s"] = n, self.speed_scale, self.lease_s
        unknown = [g for g in self.with_groups if g not in GROUP_NAMES]
        if unknown:
            raise MessageError(f"{REQUESTS}: unknown joint groups {unknown} in with_groups; groups: {GROUP_NAMES}")
        head["with_groups"] = sum(1 << GROUP_NAMES.index(g) for g in set(self.with_groups))
        points = np.zeros(n, POINT_DTYPE)
        if n:
            points["t"] = self.times
            points["q"] = self.postures
        tail = b""
        if self.kind is RequestKind.STREAM:
            tail = (self.plan.to_record() if self.plan is not None else np.zeros((), STREAM_PLAN_DTYPE)).tobytes()
        return head.tobytes() + points.tobytes() + tail

    @classmethod
    def from_bytes(cls, buf: bytes) -> MotionRequest:
        """Decode; a message of the wrong size or an unknown kind is a MessageError naming it."""
        hsize = REQUEST_HEADER_DTYPE.itemsize
        if len(buf) < hsize:
            raise MessageError(f"{REQUESTS}: {len(buf)} bytes, shorter than the {hsize}-byte header")
        head = np.frombuffer(buf[:hsize], REQUEST_HEADER_DTYPE)[0]
        n = int(head["n_points"])
        try:
            kind = RequestKind(int(head["kind"]))
        except ValueError:
            raise MessageError(f"{REQUESTS} seq {int(head['seq'])}: unknown request kind {int(head['kind'])}") from None
        tail = STREAM_PLAN_DTYPE.itemsize if kind is RequestKind.STREAM else 0
        end = hsize + n * POINT_DTYPE.itemsize
        if len(buf) != end + tail:
            raise MessageError(
                f"{REQUESTS} seq {int(head['seq'])}: {len(buf)} bytes for {n} points"
                f"{' and a stream plan' if tail else ''}, expected {end + tail}"
            )
        g = int(head["group"])
        points = np.frombuffer(buf[hsize:end], POINT_DTYPE) if n else None
        plan = StreamPlan.from_record(np.frombuffer(buf[end:], STREAM_PLAN_DTYPE)[0]) if tail else None
        return cls(
            requester=bytes(head["requester"]).decode(errors="replace"),
            kind=kind,
            group=GROUP_NAMES[g] if 0 <= g < len(GROUP_NAMES) else (None if g == -1 else f"#{g}"),
            times=None if points is None else points["t"].copy(),
            postures=None if points is None else points["q"].copy(),
            speed_scale=float(head["speed_scale"]),
            lease_s=float(head["lease_s"]),
            seq=int(head["seq"]),
            time=float(head["time"]),
            plan=plan,
            with_groups=tuple(
                GROUP_NAMES[k] if k < len(GROUP_NAMES) else f"#{k}"
                for k in range(16)
                if int(head["with_groups"]) >> k & 1
            ),
        )


def posture_vector(joints: dict[str, float]) -> np.ndarray:
    """A 42-slot vector from joint values by name (unknown names: KeyError naming them)."""
    v = np.zeros(HUBO_JOINT_COUNT)
    for name, value in joints.items():
        if name not in JOINT_SLOTS:
            raise KeyError(f"unknown joint {name!r}")
        v[JOINT_SLOTS[name]] = value
    return v


@dataclass(frozen=True)
class Answer:
    request_seq: int
    requester: str
    verdict: Verdict
    guarantee: Guarantee = Guarantee.NONE
    subject: str = ""
    amount: float = 0.0
    detail: str = ""

    def to_bytes(self, seq: int, now_s: float) -> bytes:
        a = np.zeros((), ANSWER_DTYPE)
        a["seq"], a["time"], a["request_seq"] = seq, now_s, self.request_seq
        a["requester"] = self.requester.encode()[:NAME_BYTES]
        a["verdict"], a["guarantee"] = int(self.verdict), int(self.guarantee)
        a["amount"] = self.amount if math.isfinite(self.amount) else 0.0
        a["subject"] = self.subject.encode()[: NAME_BYTES * 2]
        a["detail"] = self.detail.encode()[:TEXT_BYTES]
        return a.tobytes()

    @classmethod
    def from_bytes(cls, buf: bytes) -> Answer:
        if len(buf) != ANSWER_DTYPE.itemsize:
            raise MessageError(f"{ANSWERS}: {len(buf)} bytes, expected {ANSWER_DTYPE.itemsize}")
        a = np.frombuffer(buf, ANSWER_DTYPE)[0]
        return cls(
            int(a["request_seq"]),
            bytes(a["requester"]).decode(errors="replace"),
            Verdict(int(a["verdict"])),
            Guarantee(int(a["guarantee"])),
            bytes(a["subject"]).decode(errors="replace"),
            float(a["amount"]),
            bytes(a["detail"]).decode(errors="replace"),
        )

    def __str__(self) -> str:
        if self.verdict is Verdict.REFUSED:
            return (
                f"refused ({self.guarantee.name.lower()}{': ' + self.subject if self.subject else ''}): {self.detail}"
            )
        return f"{self.verdict.name.lower()}" + (f": {self.detail}" if self.detail else "")


#: Frames kept by the supervisor's channels (requests and answers queue up; status is read newest).
CHANNEL_FRAMES: Final = {REQUESTS: 64, ANSWERS: 256, STATUS: 16}


def create_channels(namespace) -> dict[str, object]:
    """The supervisor's request, answer and status channels in `namespace`, reused if they exist.

    A request may carry MAX_POINTS points: the nominal frame size is one small request, and
    Ach-style channels take a larger message while it fits the data area (64 nominal frames).
    """
    sizes = {
        REQUESTS: REQUEST_HEADER_DTYPE.itemsize + 16 * POINT_DTYPE.itemsize,
        ANSWERS: ANSWER_DTYPE.itemsize,
        STATUS: STATUS_DTYPE.itemsize,
    }
    return {name: namespace.create(name, count, sizes[name], exist_ok=True) for name, count in CHANNEL_FRAMES.items()}
