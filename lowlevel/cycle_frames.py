"""hubo-daemon's per-cycle frame coding: every board's reference from the joint array, replies into arrays.

The frames are the protocol's (`lowlevel.can_protocol`), coded with the DBC's compiled layouts
and laid out once per board at start-up, so that a cycle allocates no frame objects and looks
nothing up by name. Anything off the common path (a value out of a field's range, a multiplexed
or malformed reply) goes through the checked `lowlevel.can_protocol` path, which gives the same
bytes or the same error. It codes frames only: it must not touch a bus, a channel or a clock.
"""

from __future__ import annotations

from dataclasses import dataclass

import can
import numpy as np

from lowlevel import board_map as bm
from lowlevel import can_protocol as cp
from lowlevel.board_map import BoardLayout, MotorBoard, SensorBoard, SensorKind
from lowlevel.can_codec import MessageLayout
from lowlevel.can_dbc import layout
from lowlevel.joints import JOINT_SLOTS


@dataclass
class _BoardReference:
    board: MotorBoard
    bus: int
    slots: np.ndarray  #: the board's joints in hubo-ref, channel order
    layout: MessageLayout
    limit: int  #: largest |field| the frame carries: counts, or duty percent
    single: bool  #: a 1-channel board, whose frame carries its target twice
    frame: can.Message  #: refilled every cycle
    fields: list[int] | None = None  #: the fields the frame carries now (a held posture repeats them)


class ReferencePacker:
    """The reference frame of every motor board, one per board per cycle, refilled in place."""

    def __init__(self, boards: list[MotorBoard]) -> None:
        self._boards = [
            _BoardReference(
                b,
                b.bus,
                np.array([JOINT_SLOTS[j] for j in b.joint_names], dtype=np.intp),
                layout(cp.REF_BASE + b.number),
                100 if b.layout is BoardLayout.HAND else bm.MAX_REFERENCE_COUNTS[b.layout],
                b.layout is BoardLayout.SINGLE,
                cp.frame_message(cp.REF_BASE + b.number, bytes(layout(cp.REF_BASE + b.number).length)),
            )
            for b in boards
        ]
        slots = np.concatenate([r.slots for r in self._boards]) if self._boards else np.zeros(0, np.intp)
        self._slots = slots
        # Per joint, what one unit of its reference is in the frame's field: encoder counts per
        # rad, or duty percent for a hand's PWM joints; the same products `cp.reference_frame` rounds.
        self._scale = np.array(
            [
                100.0 if r.board.layout is BoardLayout.HAND else drive.counts_per_rad
                for r in self._boards
                for drive in r.board.joints
            ]
        )
        self._hand = np.array([r.board.layout is BoardLayout.HAND for r in self._boards for _ in r.board.joints])
        self._spans = np.cumsum([0] + [len(r.board.joints) for r in self._boards]).tolist()

    def frames(self, refs: np.ndarray) -> list[tuple[int, can.Message]]:
        """(bus, frame) of every board for the references `refs` (hubo-ref's joint array).

        Hand joints take their duty clipped to [-1, 1]. A value a field cannot carry raises the
        CanProtocolError `cp.reference_frame` raises for it.
        """
        values = refs[self._slots]
        values = np.where(self._hand, np.clip(values, -1.0, 1.0), values)
        fields = np.rint(values * self._scale)
        if not np.all(np.isfinite(fields)):
            self._raise_for(values)
        counts = fields.astype(np.int64).tolist()
        out = []
        spans = self._spans
        for k, r in enumerate(self._boards):
            c = counts[spans[k] : spans[k + 1]]
            if c != r.fields:
                if max(c) > r.limit or -min(c) > r.limit:
                    self._raise_for(values)
                r.fields = c
                if r.single:
                    c = [c[0], c[0]]  # Hubo-Ach fills the unused slot with the same target
                raws = []
                for v in c:
                    raws.append(-v if v < 0 else v)
                    raws.append(int(v < 0))
                r.frame.data[:] = r.layout.pack(raws)
            out.append((r.bus, r.frame))
        return out

    def _raise_for(self, values: np.ndarray) -> None:
        """Raise the checked encoder's error for the first board whose references no frame carries."""
        spans = self._spans
        for k, r in enumerate(self._boards):
            cp.reference_frame(r.board.number, values[spans[k] : spans[k + 1]].tolist())
        raise cp.CanProtocolError(f"reference_frame: references {values.tolist()} do not fit their frames")


@dataclass(frozen=True)
class EncoderRoute:
    board: int
    slots: tuple[int, ...]
    counts_per_rad: tuple[float, ...]


@dataclass(frozen=True)
class SensorRoute:
    board: int
    kind: SensorKind


class ReplyReader:
    """Reads the common replies (position boards' encoders, FT, IMU, accelerometers) straight from
    their payloads; `read` returns None for any other frame, for the checked decode to handle."""

    def __init__(self, boards: list[MotorBoard], sensors: list[SensorBoard]) -> None:
        self._routes: dict[int, tuple[MessageLayout, EncoderRoute | SensorRoute]] = {}
        for b in boards:
            if b.layout is BoardLayout.HAND:
                continue  # multiplexed replies: the checked decode reads them
            frame_id = cp.ENC_BASE + b.number
            route = EncoderRoute(
                b.number,
                tuple(JOINT_SLOTS[j] for j in b.joint_names),
                tuple(d.counts_per_rad for d in b.joints),
            )
            self._routes[frame_id] = (layout(frame_id), route)
        bases = {SensorKind.FT: cp.FT_BASE, SensorKind.IMU: cp.IMU_BASE, SensorKind.ACCEL: cp.IMU_BASE}
        for s in sensors:
            frame_id = bases[s.kind] + s.sensor_no
            self._routes[frame_id] = (layout(frame_id), SensorRoute(s.number, s.kind))

    def read(self, msg: can.Message) -> tuple[EncoderRoute | SensorRoute, list[float]] | None:
        """(route, values): encoder positions in rad, or a sensor's physical values in DBC order."""
        entry = self._routes.get(msg.arbitration_id)
        if entry is None or msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            return None
        compiled, route = entry
        data = msg.data
        if msg.dlc != compiled.length or len(data) < compiled.length:
            return None
        raws = compiled.unpack(bytes(data[: compiled.length]))
        if isinstance(route, EncoderRoute):
            return route, [c / k for c, k in zip(raws, route.counts_per_rad, strict=False)]
        return route, [float(s.to_value(r)) for s, r in zip(compiled.signals, raws, strict=True)]
