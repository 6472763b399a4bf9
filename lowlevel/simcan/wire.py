"""One simulated CAN wire as one observer sees it: arbitration and bit timing, fault decisions, statistics.

Both transports (in-process hub, shared memory) feed a Wire the frames nodes queue and deliver
what it puts on the wire. It owns no thread, no clock and no I/O: callers pass times in.
"""

from __future__ import annotations

import math
import random
from collections.abc import Iterable
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Generic, NamedTuple, TypeVar

import can

from lowlevel import board_map as bm
from lowlevel.can_dbc import board_of_frame
from lowlevel.can_timing import (
    BITRATE,
    BusTimeline,
    WireSlot,
    data_frame_bits_with_ifs,
    corrupted_frame_bits,
    message_bits,
)

T = TypeVar("T")


class FrameFate(IntEnum):
    """What happens to a frame a node sends (decided once, when it is sent)."""

    DELIVER = 0
    DROP = 1  #: on the wire, but no node receives it
    CORRUPT = 2  #: fails the CRC check: an error frame follows and no node receives it
    SILENCE = 3  #: to or from a silent board: never reaches the wire


@dataclass(frozen=True)
class BusFaults:
    """Faults to inject on a bus. Rates are per frame; `seed` makes the sequence repeatable."""

    drop_rate: float = 0.0
    corrupt_rate: float = 0.0
    silent_boards: frozenset[int] = field(default_factory=frozenset)  #: board numbers (any iterable is accepted)
    bus_off: bool = False  #: every send raises can.CanOperationError
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("drop_rate", "corrupt_rate"):
            rate = getattr(self, name)
            if not (isinstance(rate, (int, float)) and math.isfinite(rate) and 0.0 <= rate <= 1.0):
                raise ValueError(f"BusFaults.{name} must be a number in [0, 1], got {rate!r}")
        if self.drop_rate + self.corrupt_rate > 1.0:
            raise ValueError(
                f"BusFaults: drop_rate + corrupt_rate must be <= 1, got {self.drop_rate} + {self.corrupt_rate}"
            )
        boards = frozenset(self.silent_boards)
        unknown = sorted(b for b in boards if not (isinstance(b, int) and bm.is_board(b)))
        if unknown:
            raise ValueError(f"BusFaults.silent_boards: unknown board number(s) {unknown}; see lowlevel.board_map")
        object.__setattr__(self, "silent_boards", boards)
        if not isinstance(self.bus_off, bool):
            raise ValueError(f"BusFaults.bus_off must be a bool, got {self.bus_off!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ValueError(f"BusFaults.seed must be an int, got {self.seed!r}")


class FaultInjector:
    """Decides each sent frame's fate from a BusFaults; a new BusFaults restarts its random stream."""

    def __init__(self, faults: BusFaults | None = None) -> None:
        self.faults = faults or BusFaults()
        self._rng = random.Random(self.faults.seed)
        f = self.faults
        #: whether any frame can get another fate than DELIVER (bus-off refuses sends before this)
        self.active = bool(f.silent_boards or f.drop_rate or f.corrupt_rate)

    def fate(self, msg: can.Message) -> FrameFate:
        f = self.faults
        if f.silent_boards and board_of_frame(msg.arbitration_id, bytes(msg.data)) in f.silent_boards:
            return FrameFate.SILENCE
        if f.drop_rate or f.corrupt_rate:
            u = self._rng.random()
            if u < f.drop_rate:
                return FrameFate.DROP
            if u < f.drop_rate + f.corrupt_rate:
                return FrameFate.CORRUPT
        return FrameFate.DELIVER


@dataclass(frozen=True)
class BusStats:
    """A snapshot of what a bus carried. Utilisation figures are per control cycle of the bus clock."""

    channel: str
    bitrate: int
    cycle_period_s: float
    frames: int  #: valid frames received by the nodes
    bits: int  #: bus time used, in bits: valid, dropped and corrupted frames, error frames, intermissions
    dropped: int
    corrupt: int
    silenced: int  #: frames to or from a silent board, which never reached the wire
    per_id: dict[int, int]  #: frames on the wire per identifier, whatever their fate
    completed_cycles: int  #: cycles from the first frame's cycle up to (not including) the current one
    last_cycle_utilisation: float
    max_cycle_utilisation: float
    mean_cycle_utilisation: float
    max_queue_delay_s: float  #: longest a frame waited for the bus (arbitration losses, busy bus)
    rx_overruns: int  #: frames this observer missed because its receive ring overflowed


class Queued(NamedTuple, Generic[T]):
    """A frame waiting for the wire: the message, its fate and who sent it (one per frame sent)."""

    msg: can.Message
    fate: FrameFate
    origin: T


class Wire(Generic[T]):
    """Arbitration, bit timing and counters of one bus. Not thread-safe: callers hold their own lock."""

    def __init__(self, channel: str, bitrate: int = BITRATE, cycle_period_s: float = 0.005) -> None:
        if not (math.isfinite(cycle_period_s) and cycle_period_s > 0):
            raise ValueError(f"{channel}: cycle_period_s must be positive, got {cycle_period_s!r}")
        self.channel = channel
        self.bitrate = bitrate
        self.cycle_period_s = cycle_period_s
        self._timeline: BusTimeline[Queued[T]] = BusTimeline(bitrate)
        self._frames = self._bits = self._dropped = self._corrupt = self._silenced = 0
        self._rx_overruns = 0
        self._per_id: dict[int, int] = {}
        self._cycle: int | None = None
        self._cycle_bits = 0
        self._completed = 0
        self._completed_bits = 0
        self._last_cycle_bits = 0
        self._max_cycle_bits = 0
        self._max_queue_delay = 0.0

    def queue(self, t: float, msg: can.Message, fate: FrameFate, origin: T) -> None:
        """Hand a frame to the wire at time t (a silenced frame is only counted)."""
        self.queue_many(t, ((msg, fate),), origin)

    def queue_many(self, t: float, frames: Iterable[tuple[can.Message, FrameFate]], origin: T) -> None:
        """Hand frames one node sends at the same time t to the wire, in order, each with its fate."""
        entries = []
        for msg, fate in frames:
            if fate is FrameFate.DELIVER and not msg.is_remote_frame:
                bits = data_frame_bits_with_ifs(msg.arbitration_id, bytes(msg.data[: msg.dlc]))
            elif fate is FrameFate.SILENCE:
                self._silenced += 1
                continue
            else:
                bits = corrupted_frame_bits(msg) if fate is FrameFate.CORRUPT else message_bits(msg)
            entries.append((msg.arbitration_id, bits, Queued(msg, fate, origin), msg.is_remote_frame))
        self._timeline.enqueue_many(t, entries)

    @property
    def pending(self) -> int:
        """Frames queued and not yet on the wire."""
        return self._timeline.pending

    def count_overrun(self, frames: int) -> None:
        self._rx_overruns += frames

    def resolve(self) -> list[WireSlot[Queued[T]]]:
        """Transmit everything queued, in arbitration order; returns the slots of the frames to deliver."""
        delivered = []
        per_id, period = self._per_id, self.cycle_period_s
        for slot in self._timeline.resolve():
            fate = slot.item.fate
            bits = slot.bits
            self._bits += bits
            per_id[slot.arbitration_id] = per_id.get(slot.arbitration_id, 0) + 1
            delay = slot.start - slot.queued
            if delay > self._max_queue_delay:
                self._max_queue_delay = delay
            cycle = math.floor(slot.start / period)
            if cycle != self._cycle:
                self._close_cycles(cycle)
            self._cycle_bits += bits
            if fate is FrameFate.DELIVER:
                self._frames += 1
                delivered.append(slot)
            elif fate is FrameFate.DROP:
                self._dropped += 1
            else:
                self._corrupt += 1
        return delivered

    def _close_cycles(self, cycle: int) -> None:
        """A frame starts in control cycle `cycle`: close the current one and any empty ones between."""
        if self._cycle is None:
            self._cycle = cycle
            return
        if cycle < self._cycle:
            return  # a frame stamped in a closed cycle counts in the current one
        self._completed += cycle - self._cycle
        self._completed_bits += self._cycle_bits
        self._max_cycle_bits = max(self._max_cycle_bits, self._cycle_bits)
        self._last_cycle_bits = self._cycle_bits if cycle == self._cycle + 1 else 0
        self._cycle, self._cycle_bits = cycle, 0

    def stats(self) -> BusStats:
        per_cycle = self.cycle_period_s * self.bitrate
        return BusStats(
            channel=self.channel,
            bitrate=self.bitrate,
            cycle_period_s=self.cycle_period_s,
            frames=self._frames,
            bits=self._bits,
            dropped=self._dropped,
            corrupt=self._corrupt,
            silenced=self._silenced,
            per_id=dict(self._per_id),
            completed_cycles=self._completed,
            last_cycle_utilisation=self._last_cycle_bits / per_cycle,
            max_cycle_utilisation=self._max_cycle_bits / per_cycle,
            mean_cycle_utilisation=self._completed_bits / (self._completed * per_cycle) if self._completed else 0.0,
            max_queue_delay_s=self._max_queue_delay,
            rx_overruns=self._rx_overruns,
        )


_new_message = can.Message.__new__


def copy_for_receiver(msg: can.Message, timestamp: float, channel: str, is_rx: bool) -> can.Message:
    """The frame as one receiver gets it: its own Message object, stamped when the frame completed."""
    # Every field set directly, as can.Message(...) would set them from these arguments: this
    # runs twice per frame on the wire and python-can's keyword constructor costs three times as much.
    out = _new_message(can.Message)
    out.timestamp = timestamp
    out.arbitration_id = msg.arbitration_id
    out.is_extended_id = False
    remote = out.is_remote_frame = msg.is_remote_frame
    out.is_error_frame = False
    out.channel = channel
    out.is_fd = False
    out.is_rx = is_rx
    out.bitrate_switch = False
    out.error_state_indicator = False
    out.data = bytearray() if remote else bytearray(msg.data[: msg.dlc])
    out.dlc = msg.dlc
    return out


def check_sendable(msg: can.Message, channel: str) -> None:
    """Reject what a CAN 2.0A wire cannot carry, naming the frame and the bus."""
    if msg.is_error_frame:
        raise ValueError(f"{channel}: error frames are the bus's to send, not a node's")
    if msg.is_fd:
        raise ValueError(f"{channel}: CAN FD frames are not supported on this CAN 2.0A bus")
    if msg.is_extended_id:
        raise ValueError(f"{channel}: 29-bit identifier 0x{msg.arbitration_id:X}; this bus models CAN 2.0A only")
    if not 0 <= msg.arbitration_id <= 0x7FF:
        raise ValueError(f"{channel}: identifier 0x{msg.arbitration_id:X} does not fit 11 bits")
    if not 0 <= msg.dlc <= 8 or (not msg.is_remote_frame and len(msg.data) < msg.dlc):
        raise ValueError(f"{channel}: DLC {msg.dlc} with {len(msg.data)} data bytes is not a CAN 2.0 frame")
