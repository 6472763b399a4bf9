"""hubo-daemon's per-cycle frame coding: every board's reference from the joint array, replies read in place.

The frames are the protocol's (`lowlevel.can_protocol`), coded with the DBC's compiled layouts
and laid out once per board at start-up, so that a cycle builds no reference frame and no decoded
frame object, and looks nothing up by name. Anything off the common path (a value out of a
field's range, a malformed reply, an unknown encoder group) goes through the checked
`lowlevel.can_protocol` path, which gives the same bytes or the same error. It codes frames
only: it must not touch a bus, a channel or a clock.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import can
import numpy as np

from lowlevel import board_map as bm
from lowlevel import can_protocol as cp
from lowlevel.board_map import BoardLayout, MotorBoard, SensorBoard, SensorKind
from lowlevel.can_codec import MessageLayout
from lowlevel.can_dbc import layout
from lowlevel.joints import JOINT_SLOTS
from lowlevel.messages import JointStatus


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
    """A position board's encoder reply, or one encoder group of a hand board's."""

    board: int
    slots: tuple[int, ...]  #: hubo-state joint slots of the counts the frame carries, in order
    counts_per_rad: tuple[float, ...]


@dataclass(frozen=True)
class SensorRoute:
    board: int
    kind: SensorKind


# Status signal (without its block digit) -> the hubo-state joint status bit it sets.
_STATUS_BITS: Final = (
    ("DRIVER_ON", JointStatus.DRIVER_ON),
    ("CTRL_ON", JointStatus.CTRL_ON),
    ("LIMIT", JointStatus.LIMIT_SWITCH),
    ("BIG_ERR", JointStatus.BIG_ERROR),
    ("POS_MIN_ERR", JointStatus.POS_ERR),
    ("POS_MAX_ERR", JointStatus.POS_ERR),
    ("JAM", JointStatus.JAM),
    ("ENC_ERR", JointStatus.ENC_ERROR),
)


@dataclass(frozen=True)
class StatusRoute:
    """A motor board's status reply: per joint, where its status block's signals are."""

    board: int
    slots: tuple[int, ...]  #: hubo-state slots of the board's joints
    blocks: tuple[tuple[tuple[int, int], ...], ...]  #: per joint: (signal index, bit) of each flag
    homes: tuple[int, ...]  #: per joint: the index of its block's HOME signal

    def joint_bits(self, raws: list[int]) -> list[int]:
        """hubo-state status bits of each of the board's joints (HOME_FLAG when homed)."""
        out = []
        for flags, home in zip(self.blocks, self.homes, strict=True):
            bits = int(JointStatus.HOME_FLAG) if raws[home] == cp.HOME_OK else 0
            for index, bit in flags:
                if raws[index]:
                    bits |= bit
            out.append(bits)
        return out


Route = EncoderRoute | SensorRoute | StatusRoute


class ReplyReader:
    """Reads the replies of a cycle (encoders, hand encoder groups, FT, IMU, accelerometers,
    status) straight from their payloads; `read` returns None for any frame off that path (a
    wrong DLC, an unknown encoder group, a remote frame...), for the checked decode to handle."""

    def __init__(self, boards: list[MotorBoard], sensors: list[SensorBoard]) -> None:
        self._routes: dict[int, tuple[MessageLayout, Route]] = {}
        self._groups: dict[int, dict[int, tuple[MessageLayout, EncoderRoute]]] = {}
        for b in boards:
            frame_id = cp.ENC_BASE + b.number
            slots = tuple(JOINT_SLOTS[j] for j in b.joint_names)
            cprs = tuple(d.counts_per_rad for d in b.joints)
            if b.layout is BoardLayout.HAND:
                self._groups[frame_id] = {
                    g: (
                        layout(frame_id).muxed(g),
                        EncoderRoute(b.number, tuple(slots[k] for k in ch), tuple(cprs[k] for k in ch)),
                    )
                    for g, ch in cp.HAND_ENCODER_GROUPS.items()
                }
            else:
                self._routes[frame_id] = (layout(frame_id), EncoderRoute(b.number, slots, cprs))
            status_id = cp.STATUS_BASE + b.number
            status = layout(status_id)
            index = {sig.name: i for i, sig in enumerate(status.signals)}
            blocks = cp.status_blocks(b)
            per_block = [tuple((index[f"{name}{k}"], int(bit)) for name, bit in _STATUS_BITS) for k in range(blocks)]
            joint_block = [k if blocks == len(b.joints) else 0 for k in range(len(b.joints))]
            self._routes[status_id] = (
                status,
                StatusRoute(
                    b.number,
                    slots,
                    tuple(per_block[k] for k in joint_block),
                    tuple(index[f"HOME{k}"] for k in joint_block),
                ),
            )
        bases = {SensorKind.FT: cp.FT_BASE, SensorKind.IMU: cp.IMU_BASE, SensorKind.ACCEL: cp.IMU_BASE}
        for s in sensors:
            frame_id = bases[s.kind] + s.sensor_no
            self._routes[frame_id] = (layout(frame_id), SensorRoute(s.number, s.kind))

    def read(self, msg: can.Message) -> tuple[Route, list[float] | list[int]] | None:
        """(route, values): encoder positions in rad, a sensor's physical values in DBC order, or
        the status bits of each of the board's joints."""
        if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            return None
        entry = self._routes.get(msg.arbitration_id)
        data = msg.data
        if entry is None:
            groups = self._groups.get(msg.arbitration_id)
            entry = groups.get(data[0]) if groups is not None and data else None
            if entry is None:
                return None
        compiled, route = entry
        if msg.dlc != compiled.length or len(data) < compiled.length:
            return None
        raws = compiled.unpack(bytes(data[: compiled.length]))
        if isinstance(route, EncoderRoute):
            counts = raws[1:] if compiled.signals[0].name == "GROUP" else raws
            return route, [c / k for c, k in zip(counts, route.counts_per_rad, strict=True)]
        if isinstance(route, StatusRoute):
            return route, route.joint_bits(raws)
        return route, [float(s.to_value(r)) for s, r in zip(compiled.signals, raws, strict=True)]
