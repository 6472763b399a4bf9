"""In-process transport: the nodes of one process share buses through a SimCanHub, on the hub's clock.

Lock-step use: every frame is queued at the hub clock's reading when it is sent, and the wire is
resolved (arbitrated, timed, delivered) when any node on the bus receives or its stats are read,
so frames queued at the same simulated instant compete by identifier. Delivery is not held back
until the simulated clock reaches a frame's end; the frame's timestamp says when it completed.

The per-process default hub (`SimCanHub.as_default`) is this package's only global state: it is
what lets code that constructs the bus by name, like python-can's tools
(`can.Bus(interface="hubosim", channel="hubo-lower")`), join a hub it was not handed.
Must not import MuJoCo or `sim_worlds`.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator

import can

from lowlevel.can_timing import BITRATE
from lowlevel.simcan.wire import (
    BusFaults,
    BusStats,
    FaultInjector,
    FrameFate,
    Wire,
    check_sendable,
    copy_for_receiver,
)

_default_hub: SimCanHub | None = None


def default_hub() -> SimCanHub | None:
    """The hub installed by `SimCanHub.as_default()`, if any."""
    return _default_hub


class SimCanHub:
    """Simulated buses of one process, by channel name, all on one clock.

    `clock` is the bus clock in seconds and must never go backwards: the simulation's time in
    lock-step, the wall clock (default) otherwise. `cycle_period_s` is the control cycle the
    utilisation figures are counted over (200 Hz by default).
    """

    def __init__(self, clock: Callable[[], float] = time.time, cycle_period_s: float = 0.005) -> None:
        if not callable(clock):
            raise TypeError(f"SimCanHub: clock must be a callable returning seconds, got {clock!r}")
        if not (isinstance(cycle_period_s, (int, float)) and math.isfinite(cycle_period_s) and cycle_period_s > 0):
            raise ValueError(f"SimCanHub: cycle_period_s must be a positive number of seconds, got {cycle_period_s!r}")
        self.clock = clock
        self.cycle_period_s = cycle_period_s
        self._buses: dict[str, HubBus] = {}
        self._lock = threading.Lock()

    def __repr__(self) -> str:
        return f"<SimCanHub buses={sorted(self._buses)}>"

    def bus(self, channel: str, bitrate: int | None = None) -> HubBus:
        """The bus named `channel`, created on first use; a bitrate differing from the bus's is an error."""
        with self._lock:
            bus = self._buses.get(channel)
            if bus is None:
                bus = self._buses[channel] = HubBus(self, channel, bitrate or BITRATE)
            elif bitrate is not None and bitrate != bus.wire.bitrate:
                raise can.CanInitializationError(
                    f"{channel}: runs at {bus.wire.bitrate} bit/s; a node at {bitrate} bit/s cannot join it"
                )
            return bus

    def set_faults(self, channel: str, faults: BusFaults) -> None:
        """Inject faults on a bus for every node on it (restarts the fault random stream)."""
        self.bus(channel).set_faults(faults)

    def stats(self, channel: str) -> BusStats:
        return self.bus(channel).stats()

    @contextlib.contextmanager
    def as_default(self) -> Iterator[SimCanHub]:
        """Make buses constructed without `hub=` in this process join this hub, for the with-block."""
        global _default_hub
        previous, _default_hub = _default_hub, self
        try:
            yield self
        finally:
            _default_hub = previous


class HubBus:
    """One bus of a hub: its wire, its faults and the ports (nodes) attached to it."""

    def __init__(self, hub: SimCanHub, channel: str, bitrate: int) -> None:
        self.hub = hub
        self.channel = channel
        self.wire: Wire[HubPort] = Wire(channel, bitrate, hub.cycle_period_s)
        self.cond = threading.Condition()
        self._injector = FaultInjector()
        self._ports: list[HubPort] = []

    @property
    def faults(self) -> BusFaults:
        return self._injector.faults

    def set_faults(self, faults: BusFaults) -> None:
        if not isinstance(faults, BusFaults):
            raise TypeError(f"{self.channel}: faults must be a BusFaults, got {type(faults).__name__}")
        with self.cond:
            self._injector = FaultInjector(faults)

    def attach(self, receive_own_messages: bool, rx_queue_size: int) -> HubPort:
        port = HubPort(self, receive_own_messages, rx_queue_size)
        with self.cond:
            self._ports.append(port)
        return port

    def detach(self, port: HubPort) -> None:
        with self.cond:
            if port in self._ports:
                self._ports.remove(port)
            self.cond.notify_all()

    def send(self, port: HubPort, msg: can.Message) -> None:
        self.send_batch(port, (msg,))

    def send_batch(self, port: HubPort, msgs: Iterable[can.Message]) -> None:
        """Queue frames in order at one clock reading, under one lock (each checked as `send` would)."""
        channel, wire, injector = self.channel, self.wire, self._injector
        faults = injector.faults
        with self.cond:
            t = self.hub.clock()
            queued = []
            try:
                for msg in msgs:
                    check_sendable(msg, channel)
                    if faults.bus_off:
                        raise can.CanOperationError(
                            f"{channel}: bus-off (injected); frame 0x{msg.arbitration_id:03X} not sent"
                        )
                    snapshot = copy_for_receiver(msg, 0.0, channel, False)  # the sender may reuse its Message
                    queued.append((snapshot, injector.fate(msg) if injector.active else FrameFate.DELIVER))
            finally:
                wire.queue_many(t, queued, port)  # the frames before a refused one are on their way
                self.cond.notify_all()

    def resolve_locked(self) -> None:
        if not self.wire.pending:
            return  # most polls find nothing queued: boards are serviced at 1 kHz, the daemon sends at 200 Hz
        channel, ports = self.channel, self._ports
        two_nodes = len(ports) == 2 and not (ports[0].receive_own_messages or ports[1].receive_own_messages)
        for slot in self.wire.resolve():
            queued = slot.item
            if two_nodes and queued.origin in ports:
                # The usual two-node bus: the snapshot taken at send is nobody else's, so it is the copy.
                port, msg = ports[1] if ports[0] is queued.origin else ports[0], queued.msg
                msg.timestamp, msg.is_rx = slot.end, True
                port.deliver(msg)
                continue
            receivers = [p for p in ports if p is not queued.origin or p.receive_own_messages]
            if len(receivers) == 1:
                # The usual two-node bus: the snapshot taken at send is nobody else's, so it is the copy.
                port, msg = receivers[0], queued.msg
                msg.timestamp, msg.is_rx = slot.end, port is not queued.origin
                port.deliver(msg)
                continue
            for port in receivers:
                own = port is queued.origin
                port.deliver(copy_for_receiver(queued.msg, slot.end, channel, is_rx=not own))

    def stats(self) -> BusStats:
        """Counts after putting every queued frame on the wire (it waits in the receivers' queues)."""
        with self.cond:
            self.resolve_locked()
            return self.wire.stats()


class HubPort:
    """A node's connection to a hub bus: its receive queue (oldest frames dropped when full)."""

    transport = "in-process"

    def __init__(self, bus: HubBus, receive_own_messages: bool, rx_queue_size: int) -> None:
        self.bus = bus
        self.receive_own_messages = receive_own_messages
        self._rx: deque[can.Message] = deque()
        self._rx_limit = rx_queue_size
        self._closed = False

    def deliver(self, msg: can.Message) -> None:
        if self._rx_limit and len(self._rx) >= self._rx_limit:
            self._rx.popleft()
            self.bus.wire.count_overrun(1)
        self._rx.append(msg)

    def send(self, msg: can.Message) -> None:
        self._check_open()
        self.bus.send(self, msg)

    def send_batch(self, msgs: Iterable[can.Message]) -> None:
        self._check_open()
        self.bus.send_batch(self, msgs)

    def recv(self, timeout: float | None) -> can.Message | None:
        self._check_open()
        bus = self.bus
        if timeout is not None and timeout <= 0:
            # A poll (the lock-step case): no clock reads, no waiting on the condition.
            with bus.cond:
                bus.resolve_locked()
                return self._rx.popleft() if self._rx else None
        deadline = None if timeout is None else time.monotonic() + timeout
        with bus.cond:
            while True:
                bus.resolve_locked()
                if self._rx:
                    return self._rx.popleft()
                if self._closed:
                    return None
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    return None
                bus.cond.wait(remaining)

    def recv_all(self) -> list[can.Message]:
        """Every frame waiting for this node, oldest first, without waiting (one lock for all)."""
        self._check_open()
        bus = self.bus
        with bus.cond:
            bus.resolve_locked()
            if not self._rx:
                return []
            out = list(self._rx)
            self._rx.clear()
            return out

    @property
    def faults(self) -> BusFaults:
        return self.bus.faults

    def set_faults(self, faults: BusFaults) -> None:
        self.bus.set_faults(faults)

    def stats(self) -> BusStats:
        return self.bus.stats()

    def close(self) -> None:
        self._closed = True
        self.bus.detach(self)

    def _check_open(self) -> None:
        if self._closed:
            raise can.CanOperationError(f"{self.bus.channel}: this node is shut down")
