"""CAN 2.0A timing bit by bit: frame bit sequences with a real CRC-15 and bit stuffing, arbitration, bus load.

Pure arithmetic on frames: it keeps no bus, no clock and no threads (the simulated bus in
`lowlevel.simcan` drives a BusTimeline with its own clock). Must not import MuJoCo.
"""

from __future__ import annotations

import functools
import heapq
import itertools
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Final, Generic, NamedTuple, TypeVar

import can

from lowlevel import board_map as bm
from lowlevel.can_cycle import frame_set_per_cycle

BITRATE: Final = 1_000_000
CONTROL_RATE_HZ: Final = 200.0
#: Bus use the thesis reports for hubo-daemon at 200 Hz on its 1 Mbit/s buses.
THESIS_UTILISATION: Final = 0.78

CRC15_POLY: Final = 0x4599  # x^15 + x^14 + x^10 + x^8 + x^7 + x^4 + x^3 + 1
# CRC delimiter, ACK slot, ACK delimiter, end of frame: fixed form, never stuffed.
TRAILER_BITS: Final = 1 + 2 + 7
INTERFRAME_BITS: Final = 3
# Error flag (6 dominant) and error delimiter (8 recessive). A CRC error is seen by every receiver
# at the same bit, so their error flags overlap instead of following one another.
ERROR_FRAME_BITS: Final = 6 + 8


def crc15(bits: str, crc: int = 0) -> int:
    """CRC-15/CAN of a '0'/'1' string, one bit at a time as the standard defines it (init 0)."""
    for b in bits:
        if b not in "01":
            raise ValueError(f"crc15: bits must be '0'/'1', got {b!r}")
        top = ((crc >> 14) & 1) ^ (b == "1")
        crc = (crc << 1) & 0x7FFF
        if top:
            crc ^= CRC15_POLY
    return crc


def _crc15_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 7
        for _ in range(8):
            crc = (crc << 1) ^ CRC15_POLY if crc & 0x4000 else crc << 1
        table.append(crc & 0x7FFF)
    return tuple(table)


_CRC_TABLE: Final = _crc15_table()


def _crc15_bytes(data: bytes, crc: int) -> int:
    for byte in data:
        crc = ((crc << 8) & 0x7FFF) ^ _CRC_TABLE[((crc >> 7) ^ byte) & 0xFF]
    return crc


def stuff(bits: str) -> str:
    """Insert a complementary bit after every 5 equal bits; a stuff bit counts toward the next run."""
    out = []
    carry = ""  # the last stuff bit: it starts the run the next input bits continue
    i = 0
    while True:
        window = carry + bits[i:]
        zeros, ones = window.find("00000"), window.find("11111")
        if zeros < 0 and ones < 0:
            out.append(bits[i:])
            return "".join(out)
        j = ones if zeros < 0 or 0 <= ones < zeros else zeros
        end = i + j + 5 - len(carry)
        carry = "1" if window[j] == "0" else "0"
        out.append(bits[i:end])
        out.append(carry)
        i = end


@dataclass(frozen=True)
class FrameBits:
    """One CAN 2.0A frame as bits. `unstuffed`/`stuffed` span SOF..CRC sequence, the stuffed region."""

    arbitration_id: int
    dlc: int
    remote: bool
    unstuffed: str
    stuffed: str
    crc: int

    @property
    def stuff_bits(self) -> int:
        return len(self.stuffed) - len(self.unstuffed)

    @property
    def wire(self) -> str:
        """The frame as seen on the bus: the ACK slot reads dominant because receivers acknowledge."""
        return self.stuffed + "1" + "01" + "1" * 7

    @property
    def length(self) -> int:
        """Bits from SOF to the end of EOF."""
        return len(self.stuffed) + TRAILER_BITS

    @property
    def length_with_ifs(self) -> int:
        """Bits the frame keeps the bus from the next frame: the frame plus the 3-bit intermission."""
        return self.length + INTERFRAME_BITS


@functools.lru_cache(maxsize=8192)
def frame_bits(arbitration_id: int, data: bytes = b"", remote: bool = False, dlc: int | None = None) -> FrameBits:
    """Build the bit sequence of a standard data (or remote) frame and stuff it.

    Fields: SOF, 11-bit identifier, RTR, IDE, r0, 4-bit DLC, data, 15-bit CRC. A remote frame
    carries no data; its DLC may still be nonzero (pass `dlc`).
    """
    if not 0 <= arbitration_id <= 0x7FF:
        raise ValueError(f"frame_bits: identifier 0x{arbitration_id:X} does not fit 11 bits (CAN 2.0A)")
    if remote:
        if data:
            raise ValueError("frame_bits: a remote frame carries no data")
        dlc = 0 if dlc is None else dlc
    else:
        if dlc is not None and dlc != len(data):
            raise ValueError(f"frame_bits: dlc {dlc} differs from {len(data)} data bytes")
        dlc = len(data)
    if not 0 <= dlc <= 8:
        raise ValueError(f"frame_bits: DLC must be 0-8 for CAN 2.0, got {dlc}")
    header = f"0{arbitration_id:011b}{int(remote)}00{dlc:04b}"
    body = format(int.from_bytes(data, "big"), f"0{8 * len(data)}b") if data else ""
    crc = _crc15_bytes(data, _header_crc(header))
    unstuffed = f"{header}{body}{crc:015b}"
    return FrameBits(arbitration_id, dlc, remote, unstuffed, stuff(unstuffed), crc)


@functools.lru_cache(maxsize=4096)
def _header_crc(header: str) -> int:
    return crc15(header)


def message_frame_bits(msg: can.Message) -> FrameBits:
    if msg.is_extended_id or msg.is_fd or msg.is_error_frame:
        raise ValueError(f"message_frame_bits: only CAN 2.0A data/remote frames are modelled, got {msg}")
    if msg.is_remote_frame:
        return frame_bits(msg.arbitration_id, b"", True, msg.dlc)
    return frame_bits(msg.arbitration_id, bytes(msg.data[: msg.dlc]))


def message_bits(msg: can.Message) -> int:
    """Bus time of a frame in bits, intermission included."""
    if msg.is_remote_frame or msg.is_extended_id or msg.is_fd or msg.is_error_frame:
        return message_frame_bits(msg).length_with_ifs
    return data_frame_bits_with_ifs(msg.arbitration_id, bytes(msg.data[: msg.dlc]))


# Bit stuffing as a state machine over whole bytes: the state is (last bit, length of its run),
# the run counting a stuff bit as its first bit, as `stuff` does. _STUFF_TABLE[width][state][chunk]
# gives the stuff bits a `width`-bit chunk adds and the state after it; state 0 is "no bit yet".
def _stuff_step(state: int, chunk: int, width: int) -> tuple[int, int]:
    last, run = state >> 3, state & 7
    added = 0
    for k in range(width - 1, -1, -1):
        bit = chunk >> k & 1
        run, last = (run + 1, last) if run and bit == last else (1, bit)
        if run == 5:
            added, last, run = added + 1, 1 - last, 1
    return added, last << 3 | run


_STUFF_TABLE: Final = tuple(
    tuple(tuple(_stuff_step(state, chunk, width) for chunk in range(1 << width)) for state in range(16))
    for width in range(9)
)


def stuff_bit_count(value: int, nbits: int) -> int:
    """Stuff bits `stuff` inserts into the `nbits`-bit sequence `value` (most significant bit first)."""
    state, added = 0, 0
    head = nbits % 8
    if head:
        added, state = _STUFF_TABLE[head][state][value >> (nbits - head)]
    table = _STUFF_TABLE[8]
    for shift in range(nbits - head - 8, -1, -8):
        n, state = table[state][value >> shift & 0xFF]
        added += n
    return added


@functools.lru_cache(maxsize=8192)
def data_frame_bits_with_ifs(arbitration_id: int, data: bytes) -> int:
    # Every frame on a simulated bus is timed, and frames whose payload changes every cycle
    # (encoders, FT) miss the cache: the CRC and the stuff bits are counted in one pass over the
    # bytes, from the header's CRC and stuffing state (the same for every frame of that id and DLC).
    if not 0 <= arbitration_id <= 0x7FF or len(data) > 8:
        return frame_bits(arbitration_id, data).length_with_ifs  # raises, naming the field
    crc, state, added = _header_state(arbitration_id << 7 | len(data))
    crc_table, table = _CRC_TABLE, _STUFF_TABLE[8]
    for byte in data:
        crc = ((crc << 8) & 0x7FFF) ^ crc_table[((crc >> 7) ^ byte) & 0xFF]
        n, state = table[state][byte]
        added += n
    n, state = _STUFF_TABLE[7][state][crc >> 8]  # the 15-bit CRC: its top 7 bits, then its low byte
    added += n + table[state][crc & 0xFF][0]
    return 19 + 8 * len(data) + 15 + added + TRAILER_BITS + INTERFRAME_BITS


@functools.lru_cache(maxsize=4096)
def _header_state(header: int) -> tuple[int, int, int]:
    """(CRC, stuffing state, stuff bits so far) after SOF, identifier, RTR, IDE, r0 and DLC: the
    19 bits `header` (all 0 but the identifier and the DLC) spells, SOF first."""
    crc = _header_crc(f"0{header:018b}")
    added, state = _STUFF_TABLE[3][0][header >> 16]
    for shift in (8, 0):
        n, state = _STUFF_TABLE[8][state][header >> shift & 0xFF]
        added += n
    return crc, state, added


def corrupted_frame_bits(msg: can.Message) -> int:
    """Bus time of a frame that fails its CRC check: up to the ACK delimiter, error frame, intermission."""
    return len(message_frame_bits(msg).stuffed) + 3 + ERROR_FRAME_BITS + INTERFRAME_BITS


def worst_case_bits(dlc: int) -> int:
    """Upper bound of a standard frame with `dlc` bytes, intermission included (Tindell/Davis: 8n+47+floor((34+8n-1)/4))."""
    if not 0 <= dlc <= 8:
        raise ValueError(f"worst_case_bits: DLC must be 0-8, got {dlc}")
    return 8 * dlc + 47 + (34 + 8 * dlc - 1) // 4


def utilisation(frames: Iterable[can.Message], period_s: float, bitrate: int = BITRATE) -> float:
    """Fraction of the bus `frames` occupy when all of them are sent once every `period_s`."""
    if period_s <= 0 or bitrate <= 0:
        raise ValueError(f"utilisation: period and bitrate must be positive, got {period_s!r} s, {bitrate!r} bit/s")
    return sum(message_bits(m) for m in frames) / (period_s * bitrate)


# --- arbitration ----------------------------------------------------------------------------------

T = TypeVar("T")


class WireSlot(NamedTuple, Generic[T]):
    """A frame's turn on the wire: [start, end) in seconds of the bus clock; queued when it was handed over.

    A named tuple, not a dataclass: one is made for every frame on every simulated bus.
    """

    start: float
    end: float
    bits: int
    arbitration_id: int
    queued: float
    item: T

    @property
    def queue_delay(self) -> float:
        return self.start - self.queued


class BusTimeline(Generic[T]):
    """Serialises frames on one bus: whenever the bus goes idle, the lowest identifier among the
    frames already queued wins (a remote frame loses to a data frame with its identifier), ties in
    queueing order. Times are whatever clock the caller uses; they must not go backwards.
    """

    def __init__(self, bitrate: int = BITRATE) -> None:
        if bitrate <= 0:
            raise ValueError(f"BusTimeline: bitrate must be positive, got {bitrate!r}")
        self.bitrate = bitrate
        self.busy_until = float("-inf")
        self._arrivals: deque[tuple[float, int, int, int, T]] = deque()
        self._ready: list[tuple[int, int, float, int, T]] = []
        self._seq = itertools.count()
        self._last_queued = float("-inf")

    @property
    def pending(self) -> int:
        return len(self._arrivals) + len(self._ready)

    def enqueue(self, t: float, arbitration_id: int, bits: int, item: T, remote: bool = False) -> None:
        """Queue a frame that a node hands to its controller at time t."""
        self.enqueue_many(t, ((arbitration_id, bits, item, remote),))

    def enqueue_many(self, t: float, frames: Iterable[tuple[int, int, T, bool]]) -> None:
        """Queue frames one node hands over at the same time t: (identifier, bits, item, remote) each."""
        # Nodes read the clock before taking the bus lock, so a frame may carry a time a hair older
        # than one already queued; it cannot have been queued earlier than that one.
        t = max(t, self._last_queued)
        self._last_queued = t
        seq, append = self._seq, self._arrivals.append
        for arbitration_id, bits, item, remote in frames:
            append((t, (arbitration_id << 1) | remote, next(seq), bits, item))

    def resolve(self) -> list[WireSlot[T]]:
        """Put every queued frame on the wire, in arbitration order, and return their slots."""
        slots: list[WireSlot[T]] = []
        arrivals, ready, bitrate = self._arrivals, self._ready, self.bitrate
        busy = self.busy_until
        if arrivals and not ready and arrivals[-1][0] <= max(busy, arrivals[0][0]):
            # Every frame is waiting when the bus next goes idle (one node's batch, the lock-step
            # case): the whole queue goes out in arbitration order, the order the heap gives.
            busy = max(busy, arrivals[0][0])
            for priority, _, t, bits, item in sorted((p, seq, t, bits, item) for t, p, seq, bits, item in arrivals):
                end = busy + bits / bitrate
                slots.append(WireSlot(busy, end, bits, priority >> 1, t, item))
                busy = end
            arrivals.clear()
            self.busy_until = busy
            return slots
        while arrivals or ready:
            if not ready and arrivals[0][0] > busy:
                busy = arrivals[0][0]  # the bus was idle until this frame came
            while arrivals and arrivals[0][0] <= busy:
                t, priority, seq, bits, item = arrivals.popleft()
                heapq.heappush(ready, (priority, seq, t, bits, item))
            priority, _, t, bits, item = heapq.heappop(ready)
            end = busy + bits / bitrate
            slots.append(WireSlot(busy, end, bits, priority >> 1, t, item))
            busy = end
        self.busy_until = busy
        return slots


def arbitrate(frames: Iterable[can.Message], t0: float = 0.0, bitrate: int = BITRATE) -> list[WireSlot[can.Message]]:
    """The wire schedule of frames all queued at t0 (by several nodes at once)."""
    timeline: BusTimeline[can.Message] = BusTimeline(bitrate)
    for msg in frames:
        timeline.enqueue(t0, msg.arbitration_id, message_bits(msg), msg, msg.is_remote_frame)
    return timeline.resolve()


# --- Hubo bus load --------------------------------------------------------------------------------


@dataclass(frozen=True)
class BusLoad:
    """Load one hubo-daemon cycle puts on one bus, averaged over the cycles measured."""

    bus: int
    channel: str
    frames: int  #: per cycle
    bits: float  #: per cycle, stuffing and intermission included
    stuff_bits: float  #: per cycle
    utilisation: float  #: at the control rate
    worst_case_utilisation: float  #: every frame stuffed as much as the Tindell/Davis bound allows

    @property
    def stuffing_overhead(self) -> float:
        """Stuff bits as a fraction of the unstuffed bits."""
        return self.stuff_bits / (self.bits - self.stuff_bits)


def hubo_bus_load(
    rate_hz: float = CONTROL_RATE_HZ, bitrate: int = BITRATE, cycles: int = 20, seed: int = 0
) -> dict[int, BusLoad]:
    """Per-bus load of the full Hubo frame set (frame_set_per_cycle) at `rate_hz`, over `cycles` cycles."""
    if cycles < 1:
        raise ValueError(f"hubo_bus_load: cycles must be >= 1, got {cycles}")
    period = 1.0 / rate_hz
    totals = {bus: [0, 0, 0, 0] for bus in (bm.LOWER_BUS, bm.UPPER_BUS)}  # frames, bits, stuff, worst
    for cycle in range(cycles):
        for bus, frames in frame_set_per_cycle(cycle, seed).items():
            acc = totals[bus]
            for msg in frames:
                fb = message_frame_bits(msg)
                acc[0] += 1
                acc[1] += fb.length_with_ifs
                acc[2] += fb.stuff_bits
                acc[3] += worst_case_bits(msg.dlc)
    return {
        bus: BusLoad(
            bus=bus,
            channel=bm.BUS_NAMES[bus],
            frames=round(frames / cycles),
            bits=bits / cycles,
            stuff_bits=stuffed / cycles,
            utilisation=bits / cycles / (period * bitrate),
            worst_case_utilisation=worst / cycles / (period * bitrate),
        )
        for bus, (frames, bits, stuffed, worst) in totals.items()
    }
