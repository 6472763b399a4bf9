"""Cross-process transport (real-time mode): a bus is one Ach-style shared-memory channel of frame records.

Every node appends the frames it sends to the channel `simcan-<bus>` and reads every record,
its own included, with its own cursor; each node runs the same wire model (arbitration, bit
timing, statistics) over that one ordered stream, on the wall clock the senders stamped. Frames
that reach the channel in one batch compete by identifier; a frame read after the wire went idle
simply follows. Faults are decided by the sending node (its own BusFaults) and carried in the
record, so every reader agrees on a frame's fate. Must not import MuJoCo.
"""

from __future__ import annotations

import secrets
import threading
import time
from collections import deque
from typing import Final

import can
import numpy as np

from lowlevel.ach_status import AchStatus, ChannelError
from lowlevel.channel import DEFAULT_PREFIX, GetResult, ShmNamespace
from lowlevel.simcan.wire import BusFaults, BusStats, FaultInjector, FrameFate, Wire, check_sendable, copy_for_receiver

CHANNEL_PREFIX: Final = "simcan-"
#: Records the ring holds: at 1 Mbit/s a bus carries at most ~9,000 frames/s, so a reader may
#: fall about 0.4 s behind before it misses frames.
RING_FRAMES: Final = 4096
PUT_RECORDS_MAX: Final = RING_FRAMES // 4  # records per channel message, well inside its data size

FLAG_REMOTE: Final = 0x01

#: One frame in the channel; a fixed little-endian layout (32 bytes).
RECORD: Final = np.dtype(
    [
        ("sender", "<u8"),  # random id of the sending node (readers skip their own frames)
        ("queued", "<f8"),  # wall clock (time.time) when the frame was sent
        ("arbitration_id", "<u4"),
        ("flags", "u1"),  # FLAG_REMOTE
        ("dlc", "u1"),
        ("fate", "u1"),  # FrameFate decided by the sender
        ("reserved", "u1"),
        ("data", "u1", (8,)),
    ]
)


class ShmPort:
    """A node's connection to a shared-memory bus."""

    transport = "shared memory"

    def __init__(
        self,
        channel: str,
        *,
        bitrate: int,
        cycle_period_s: float,
        receive_own_messages: bool,
        rx_queue_size: int,
        faults: BusFaults | None,
        prefix: str = DEFAULT_PREFIX,
    ) -> None:
        self.channel = channel
        self.receive_own_messages = receive_own_messages
        try:
            self._chan = ShmNamespace(prefix=prefix).create(
                CHANNEL_PREFIX + channel, RING_FRAMES, RECORD.itemsize, exist_ok=True
            )
        except ChannelError as e:
            raise can.CanInitializationError(f"hubosim {channel}: cannot open its shared-memory channel: {e}") from None
        self._chan.flush()  # join the bus now: frames sent before this node existed are not for it
        self.wire: Wire[int] = Wire(channel, bitrate, cycle_period_s)
        self._injector = FaultInjector(faults)
        self._sender = secrets.randbits(64)
        self._seq: int | None = None
        self._rx: deque[can.Message] = deque()
        self._rx_limit = rx_queue_size
        self._lock = threading.Lock()  # wire, injector and record buffer: send and recv may run in two threads
        self._recv_lock = threading.Lock()
        self._closed = False

    @property
    def faults(self) -> BusFaults:
        return self._injector.faults

    def set_faults(self, faults: BusFaults) -> None:
        """Faults this node applies to the frames it sends (other processes apply their own)."""
        if not isinstance(faults, BusFaults):
            raise TypeError(f"{self.channel}: faults must be a BusFaults, got {type(faults).__name__}")
        with self._lock:
            self._injector = FaultInjector(faults)

    def send(self, msg: can.Message) -> None:
        self.send_batch([msg])

    def send_batch(self, msgs: list[can.Message]) -> None:
        """Frames queued at the same instant, in one channel put: they compete by identifier as if
        each node had queued its own at once, and the put's cost is paid once per batch."""
        self._check_open()
        for msg in msgs:
            check_sendable(msg, self.channel)
        with self._lock:
            if self._injector.faults.bus_off:
                ids = ", ".join(f"0x{m.arbitration_id:03X}" for m in msgs)
                raise can.CanOperationError(f"{self.channel}: bus-off (injected); frames {ids} not sent")
            records = np.zeros(len(msgs), RECORD)
            n = 0
            now = time.time()
            for msg in msgs:
                fate = self._injector.fate(msg)
                if fate is FrameFate.SILENCE:
                    self.wire.queue(0.0, msg, fate, self._sender)
                    continue
                r = records[n]
                r["sender"] = self._sender
                r["queued"] = now
                r["arbitration_id"] = msg.arbitration_id
                r["flags"] = FLAG_REMOTE if msg.is_remote_frame else 0
                r["dlc"] = msg.dlc
                r["fate"] = fate
                payload = b"" if msg.is_remote_frame else bytes(msg.data[: msg.dlc])
                r["data"] = np.frombuffer(payload.ljust(8, b"\0"), np.uint8)
                n += 1
            # A node that fell behind (a starved process answering a second of requests at once)
            # can batch more frames than one channel message holds: put them in chunks, all
            # stamped with the same instant, so they still compete on the wire as one batch.
            for start in range(0, n, PUT_RECORDS_MAX):
                status = self._chan.put(records[start : min(n, start + PUT_RECORDS_MAX)].tobytes())
                if status is not AchStatus.OK:
                    raise can.CanOperationError(f"{self.channel}: shared-memory put failed ({status.name})")

    def recv(self, timeout: float | None) -> can.Message | None:
        self._check_open()
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._recv_lock:
            while True:
                while (result := self._chan.get()).status in (AchStatus.OK, AchStatus.MISSED_FRAME):
                    self._take(result)
                self._check_get(result)
                self._resolve()
                if self._rx:
                    return self._rx.popleft()
                remaining = None if deadline is None else deadline - time.monotonic()
                if self._closed or (remaining is not None and remaining <= 0):
                    return None
                result = self._chan.get(wait=True, timeout=remaining)
                if result.status in (AchStatus.OK, AchStatus.MISSED_FRAME):
                    self._take(result)
                elif result.status is AchStatus.CANCELED:
                    return None
                elif result.status is not AchStatus.TIMEOUT:
                    self._check_get(result)

    def recv_all(self) -> list[can.Message]:
        """Every frame waiting for this node, oldest first, without waiting."""
        self._check_open()
        with self._recv_lock:
            while (result := self._chan.get()).status in (AchStatus.OK, AchStatus.MISSED_FRAME):
                self._take(result)
            self._check_get(result)
            self._resolve()
            out = list(self._rx)
            self._rx.clear()
            return out

    def _check_get(self, result: GetResult) -> None:
        if result.status not in (AchStatus.STALE_FRAMES, AchStatus.TIMEOUT):
            raise can.CanOperationError(f"{self.channel}: shared-memory get failed ({result.status.name})")

    def _take(self, result: GetResult) -> None:
        if result.data is None or not result.data or len(result.data) % RECORD.itemsize:
            size = 0 if result.data is None else len(result.data)
            raise can.CanOperationError(
                f"{self.channel}: message {result.seq} is {size} bytes, not a whole number of {RECORD.itemsize}-byte frame records"
            )
        with self._lock:
            if self._seq is not None and result.seq > self._seq + 1:
                self.wire.count_overrun(result.seq - self._seq - 1)
            self._seq = result.seq
            for rec in np.frombuffer(result.data, RECORD).tolist():
                sender, queued, arbitration_id, flags, dlc, fate, _, data = rec
                remote = bool(flags & FLAG_REMOTE)
                msg = can.Message(
                    arbitration_id=arbitration_id,
                    is_extended_id=False,
                    is_remote_frame=remote,
                    dlc=dlc,
                    data=None if remote else bytes(data[:dlc]),
                    channel=self.channel,
                )
                self.wire.queue(queued, msg, FrameFate(fate), sender)

    def _resolve(self) -> None:
        with self._lock:
            for slot in self.wire.resolve():
                own = slot.item.origin == self._sender
                if own and not self.receive_own_messages:
                    continue
                if self._rx_limit and len(self._rx) >= self._rx_limit:
                    self._rx.popleft()
                    self.wire.count_overrun(1)
                self._rx.append(copy_for_receiver(slot.item.msg, slot.end, self.channel, is_rx=not own))

    def stats(self) -> BusStats:
        with self._lock:
            return self.wire.stats()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._chan.cancel()  # wakes a recv waiting in another thread
        # A Ctrl-C that lands between a recv's lock acquire and its `with` block leaves the lock
        # held by nobody (python-can's logger then hung in shutdown): wait for a recv only briefly.
        locked = self._recv_lock.acquire(timeout=1.0)
        try:
            self._chan.close()
        finally:
            if locked:
                self._recv_lock.release()

    def _check_open(self) -> None:
        if self._closed:
            raise can.CanOperationError(f"{self.channel}: this node is shut down")
