"""SimCanBus: the simulated Hubo CAN bus as a python-can interface, registered as `hubosim`.

The channel is the bus name ("hubo-lower", "hubo-upper", or any Ach-style name). Transport:
- `hub=SimCanHub(...)`, or a hub installed with `SimCanHub.as_default()` in this process:
  in-process, lock-step, on the hub's clock;
- otherwise: cross-process over shared memory, on the wall clock (real-time mode), which is
  what python-can's own tools get: `python -m can.logger -i hubosim -c hubo-lower`.
Beyond BusABC, `send_batch` and `recv_all` move a whole cycle's frames in one call (each frame
still its own frame on the wire). Must not import MuJoCo or `sim_worlds`.
"""

from __future__ import annotations

import logging
import time
from typing import Any, Final

import can
from can.typechecking import AutoDetectedConfig, CanFilters

from lowlevel import board_map as bm
from lowlevel.can_timing import BITRATE
from lowlevel.channel import DEFAULT_PREFIX
from lowlevel.simcan.hub import HubPort, SimCanHub, default_hub
from lowlevel.simcan.shm import ShmPort
from lowlevel.simcan.wire import BusFaults, BusStats

INTERFACE_NAME: Final = "hubosim"
DEFAULT_RX_QUEUE: Final = 10_000
_LOG = logging.getLogger("can.bus")  # where BusABC.recv logs what it receives

# Keys python-can's configuration machinery may pass to any interface.
_GENERIC_KEYS: Final = frozenset({"single_handle", "fd", "data_bitrate", "timing", "state", "port"})


class SimCanBus(can.BusABC):
    """A node on a simulated CAN 2.0A bus: every other node sees what it sends, and it sees theirs."""

    def __init__(
        self,
        channel: str,
        can_filters: CanFilters | None = None,
        *,
        hub: SimCanHub | None = None,
        receive_own_messages: bool = False,
        bitrate: int | None = None,
        faults: BusFaults | None = None,
        cycle_period_s: float = 0.005,
        rx_queue_size: int = DEFAULT_RX_QUEUE,
        shm_prefix: str = DEFAULT_PREFIX,
        **kwargs: Any,
    ) -> None:
        """
        :param channel: bus name.
        :param hub: in-process hub to join (default: the process's default hub, else shared memory).
        :param receive_own_messages: also receive the frames this node sends (is_rx False).
        :param bitrate: bit/s, default 1 Mbit/s; all nodes of a bus must agree (a hub refuses a mismatch).
        :param faults: in-process, the bus's faults (every node); shared memory, this node's sends.
        :param cycle_period_s: control cycle the utilisation figures are counted over (shared memory
            only; a hub sets its own).
        :param rx_queue_size: frames held for this node before the oldest are dropped (0: no limit).
        :param shm_prefix: shared-memory file prefix (tests use their own to stay apart).
        """
        unknown = sorted(set(kwargs) - _GENERIC_KEYS)
        if unknown:
            raise can.CanInitializationError(
                f"hubosim: unknown option(s) {unknown}; accepted: hub, receive_own_messages, bitrate, faults, "
                "cycle_period_s, rx_queue_size, shm_prefix"
            )
        if kwargs.get("fd") or kwargs.get("data_bitrate") or kwargs.get("timing") is not None:
            raise can.CanInitializationError("hubosim: CAN 2.0A at a fixed bitrate only (no CAN FD, no bit timing)")
        if not isinstance(channel, str) or not channel:
            raise can.CanInitializationError(
                f"hubosim: channel must be a bus name such as {bm.BUS_NAMES[0]!r}, got {channel!r}"
            )
        if bitrate is not None and (isinstance(bitrate, bool) or not isinstance(bitrate, int) or bitrate <= 0):
            raise can.CanInitializationError(
                f"hubosim {channel}: bitrate must be a positive int (bit/s), got {bitrate!r}"
            )
        if isinstance(rx_queue_size, bool) or not isinstance(rx_queue_size, int) or rx_queue_size < 0:
            raise can.CanInitializationError(
                f"hubosim {channel}: rx_queue_size must be an int >= 0, got {rx_queue_size!r}"
            )
        hub = hub if hub is not None else default_hub()
        self._port: HubPort | ShmPort
        if hub is not None:
            self._port = hub.bus(channel, bitrate).attach(bool(receive_own_messages), rx_queue_size)
            if faults is not None:
                self._port.set_faults(faults)
        else:
            self._port = ShmPort(
                channel,
                bitrate=bitrate or BITRATE,
                cycle_period_s=cycle_period_s,
                receive_own_messages=bool(receive_own_messages),
                rx_queue_size=rx_queue_size,
                faults=faults,
                prefix=shm_prefix,
            )
        self.channel_name = channel
        self.channel_info = f"hubo-drc simulated CAN bus {channel!r} ({self._port.transport})"
        super().__init__(channel=channel, can_filters=can_filters)

    @property
    def transport(self) -> str:
        """ "in-process" or "shared memory"."""
        return self._port.transport

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Queue a frame; the bus never blocks a sender (timeout is accepted and unused).

        Raises can.CanOperationError when the bus is off (injected) and ValueError for a frame a
        CAN 2.0A bus cannot carry.
        """
        self._port.send(msg)

    def send_batch(self, msgs: list[can.Message]) -> None:
        """Send several frames queued at the same instant (one shared-memory put across processes).

        Not part of python-can's BusABC: hubo-daemon uses it when a bus has it, else `send`.
        """
        if hasattr(self._port, "send_batch"):
            self._port.send_batch(list(msgs))
        else:
            for msg in msgs:
                self._port.send(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """python-can's recv; a poll (timeout 0, how lock-step nodes read) skips BusABC's clock reads."""
        if timeout is not None and timeout <= 0:
            msg, _ = self._recv_internal(0.0)
            if msg is not None:
                _LOG.log(self.RECV_LOGGING_LEVEL, "Received: %s", msg)
            return msg
        return super().recv(timeout)

    def recv_all(self) -> list[can.Message]:
        """Every frame waiting for this node that passes its filters, oldest first, without waiting.

        Not part of python-can's BusABC: what `recv(timeout=0)` called until it returns None gives,
        in one call; hubo-daemon and the simulated boards use it when a bus has it.
        """
        msgs = self._port.recv_all()
        if self._filters is not None:
            msgs = [m for m in msgs if self._matches_filters(m)]
        if msgs and _LOG.isEnabledFor(self.RECV_LOGGING_LEVEL):
            for msg in msgs:
                _LOG.log(self.RECV_LOGGING_LEVEL, "Received: %s", msg)
        return msgs

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        # Filter here, like a controller's acceptance filter: BusABC.recv(0) would give up at the
        # first frame that does not match, even with matching frames queued behind it.
        if timeout is not None and timeout <= 0:
            while True:
                msg = self._port.recv(0.0)
                if msg is None or self._matches_filters(msg):
                    return msg, True
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            msg = self._port.recv(remaining)
            if msg is None or self._matches_filters(msg):
                return msg, True

    @property
    def faults(self) -> BusFaults:
        return self._port.faults

    def set_faults(self, faults: BusFaults) -> None:
        """In-process: faults of the whole bus. Shared memory: faults of the frames this node sends."""
        self._port.set_faults(faults)

    def stats(self) -> BusStats:
        """What the bus has carried, as this node's transport sees it."""
        return self._port.stats()

    @property
    def state(self) -> can.BusState:
        return can.BusState.ERROR if self._port.faults.bus_off else can.BusState.ACTIVE

    @state.setter
    def state(self, new_state: can.BusState) -> None:
        if new_state is not can.BusState.ACTIVE:
            raise NotImplementedError(f"hubosim {self.channel_name}: only the ACTIVE state is simulated")

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        super().shutdown()
        self._port.close()

    @staticmethod
    def _detect_available_configs() -> list[AutoDetectedConfig]:
        return [{"interface": INTERFACE_NAME, "channel": name} for name in bm.BUS_NAMES]
