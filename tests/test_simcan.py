"""The simulated CAN bus as a python-can interface: delivery, timing, faults, both transports, python-can's tools."""

from __future__ import annotations

import math
import os
import selectors
import signal
import subprocess
import sys
import textwrap
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import can
import numpy as np
import pytest

from executive.launch_cli import restore_sigint
from lowlevel import board_map as bm
from lowlevel import can_protocol as cp
from lowlevel.can_cycle import frame_set_per_cycle
from lowlevel.can_timing import message_bits
from lowlevel.channel import ShmNamespace
from lowlevel.simcan import BusFaults, SimCanBus, SimCanHub
from lowlevel.simcan.shm import CHANNEL_PREFIX, RECORD

LOWER = bm.BUS_NAMES[bm.LOWER_BUS]


class SimClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def _msg(frame_id: int, data: bytes = b"\x00") -> can.Message:
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)


def _drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (msg := bus.recv(0)) is not None:
        out.append(msg)
    return out


@pytest.fixture
def clock() -> SimClock:
    return SimClock()


@pytest.fixture
def hub(clock: SimClock) -> SimCanHub:
    return SimCanHub(clock=clock)


@pytest.fixture
def nodes(hub: SimCanHub) -> Iterator[tuple[SimCanBus, SimCanBus, SimCanBus]]:
    buses = tuple(SimCanBus(LOWER, hub=hub) for _ in range(3))
    yield buses  # type: ignore[misc]
    for b in buses:
        b.shutdown()


@pytest.fixture
def shm_prefix() -> Iterator[str]:
    prefix = f"achshm-test-{os.getpid()}-{uuid.uuid4().hex[:8]}-"
    yield prefix
    namespace = ShmNamespace(prefix=prefix)
    for name in namespace.list():
        namespace.unlink(name)


# --- python-can integration -----------------------------------------------------------------------


def test_registered_as_a_python_can_interface(hub: SimCanHub) -> None:
    assert "hubosim" in can.interfaces.VALID_INTERFACES
    with can.Bus(interface="hubosim", channel=LOWER, hub=hub) as bus:
        assert isinstance(bus, SimCanBus) and bus.transport == "in-process"
    assert {c["channel"] for c in can.detect_available_configs("hubosim")} == set(bm.BUS_NAMES)


def test_by_name_construction_joins_the_default_hub_else_shared_memory(hub: SimCanHub, shm_prefix: str) -> None:
    with hub.as_default():
        with can.Bus(interface="hubosim", channel=LOWER) as a, SimCanBus(LOWER, hub=hub) as b:
            assert a.transport == "in-process"
            b.send(_msg(0x10))
            assert a.recv(0).arbitration_id == 0x10
    with can.Bus(interface="hubosim", channel=LOWER, shm_prefix=shm_prefix) as c:
        assert c.transport == "shared memory"


def test_bad_options_are_refused_with_their_names(hub: SimCanHub) -> None:
    with pytest.raises(can.CanInitializationError, match="unknown option.*recieve_own_messages"):
        SimCanBus(LOWER, hub=hub, recieve_own_messages=True)
    with pytest.raises(can.CanInitializationError, match="no CAN FD"):
        SimCanBus(LOWER, hub=hub, fd=True)
    with SimCanBus(LOWER, hub=hub):
        with pytest.raises(can.CanInitializationError, match="1000000 bit/s; a node at 500000"):
            SimCanBus(LOWER, hub=hub, bitrate=500_000)
    with SimCanBus(LOWER, hub=hub) as bus:
        with pytest.raises(ValueError, match="29-bit"):
            bus.send(can.Message(arbitration_id=0x10, data=b"", is_extended_id=True))


# --- delivery and timing (in-process, lock-step) --------------------------------------------------


def test_every_node_sees_every_frame_except_its_own(nodes: tuple[SimCanBus, SimCanBus, SimCanBus]) -> None:
    a, b, c = nodes
    a.send(_msg(0x10, b"a"))
    b.send(_msg(0x11, b"b"))
    assert [m.data for m in _drain(a)] == [bytearray(b"b")]
    assert [m.data for m in _drain(b)] == [bytearray(b"a")]
    assert [m.data for m in _drain(c)] == [bytearray(b"a"), bytearray(b"b")]
    assert all(m.is_rx and m.channel == LOWER for m in _drain(c))


def test_receive_own_messages_returns_own_frames_as_tx(hub: SimCanHub) -> None:
    with SimCanBus(LOWER, hub=hub, receive_own_messages=True) as a, SimCanBus(LOWER, hub=hub) as b:
        a.send(_msg(0x20))
        own = a.recv(0)
        assert own.arbitration_id == 0x20 and not own.is_rx
        assert b.recv(0).is_rx


def test_frames_sent_at_one_instant_go_out_by_identifier_timed_bit_by_bit(
    nodes: tuple[SimCanBus, SimCanBus, SimCanBus], clock: SimClock
) -> None:
    daemon, boards, logger = nodes
    clock.now = 1.0
    daemon.send(_msg(0x060, bytes(8)))
    boards.send(_msg(0x150, bytes(8)))
    daemon.send(_msg(0x010, bytes(6)))
    got = _drain(logger)
    assert [m.arbitration_id for m in got] == [0x010, 0x060, 0x150]
    ends = [1.0 + sum(message_bits(m) for m in got[: k + 1]) / 1e6 for k in range(3)]
    assert [m.timestamp for m in got] == pytest.approx(ends)
    clock.now = 2.0  # the bus has been idle: the next frame starts at once
    daemon.send(_msg(0x001, b"\x00\x02"))
    assert logger.recv(0).timestamp == pytest.approx(2.0 + message_bits(_msg(0x001, b"\x00\x02")) / 1e6)


def test_filters_apply_like_any_python_can_bus(hub: SimCanHub) -> None:
    with (
        SimCanBus(LOWER, hub=hub, can_filters=[{"can_id": 0x060, "can_mask": 0x7F0}]) as rx,
        SimCanBus(LOWER, hub=hub) as tx,
    ):
        for frame_id in (0x010, 0x063, 0x150, 0x06F):
            tx.send(_msg(frame_id))
        assert [m.arbitration_id for m in _drain(rx)] == [0x063, 0x06F]


def test_a_blocked_receiver_in_another_thread_wakes_on_send(hub: SimCanHub) -> None:
    with SimCanBus(LOWER, hub=hub) as rx, SimCanBus(LOWER, hub=hub) as tx:
        reader = can.BufferedReader()
        notifier = can.Notifier(rx, [reader], timeout=0.1)
        try:
            tx.send(_msg(0x42))
            got = reader.get_message(timeout=2.0)
        finally:
            notifier.stop()
        assert got is not None and got.arbitration_id == 0x42


def _run_daemon_cycles(hub: SimCanHub, clock: SimClock, period: float, cycles: int) -> list[can.Message]:
    """Lock-step: each cycle the daemon node sends its frames and the boards node its replies."""
    sent = []
    with SimCanBus(LOWER, hub=hub) as daemon, SimCanBus(LOWER, hub=hub) as boards, SimCanBus(LOWER, hub=hub) as logger:
        for k in range(cycles):
            clock.now = k * period
            frames = frame_set_per_cycle(k)[bm.LOWER_BUS]
            for msg in frames:
                (boards if msg.is_rx else daemon).send(msg)
            _drain(logger)
            sent.append(frames)
    return sent


def test_per_cycle_utilisation_of_the_daemon_cycle_at_200_hz(hub: SimCanHub, clock: SimClock) -> None:
    sent = _run_daemon_cycles(hub, clock, 0.005, cycles=20)
    stats = hub.stats(LOWER)
    expected = [sum(message_bits(m) for m in frames) / 5000 for frames in sent]
    print(
        f"\nhubo-lower, lock-step 200 Hz: mean {stats.mean_cycle_utilisation:.1%}, max {stats.max_cycle_utilisation:.1%}"
    )
    assert stats.completed_cycles == 19
    assert stats.mean_cycle_utilisation == pytest.approx(sum(expected[:19]) / 19)
    assert stats.max_cycle_utilisation == pytest.approx(max(expected[:19]))
    assert stats.frames == sum(len(f) for f in sent) and stats.bits == sum(e * 5000 for e in expected)
    assert stats.max_queue_delay_s < 0.005  # every cycle's frames clear the bus within the cycle


def test_the_same_frame_set_saturates_the_bus_at_400_hz(hub: SimCanHub, clock: SimClock) -> None:
    _run_daemon_cycles(hub, clock, 0.0025, cycles=20)
    stats = hub.stats(LOWER)
    assert stats.max_cycle_utilisation == pytest.approx(1.0, abs=0.05)
    assert stats.max_queue_delay_s > 0.0025  # frames now wait longer than a cycle: the backlog grows


# --- faults ---------------------------------------------------------------------------------------


def _send_many(tx: SimCanBus, n: int) -> None:
    for k in range(n):
        tx.send(_msg(0x060 + k % 16, k.to_bytes(4, "little")))


def test_drop_and_corrupt_rates_hold_statistically(
    hub: SimCanHub, nodes: tuple[SimCanBus, SimCanBus, SimCanBus]
) -> None:
    tx, rx, _ = nodes
    n = 4000
    hub.set_faults(LOWER, BusFaults(drop_rate=0.10, corrupt_rate=0.05, seed=7))
    _send_many(tx, n)
    received = _drain(rx)
    stats = hub.stats(LOWER)
    for count, rate in ((stats.dropped, 0.10), (stats.corrupt, 0.05)):
        assert abs(count - n * rate) < 4 * math.sqrt(n * rate * (1 - rate))
    assert len(received) == stats.frames == n - stats.dropped - stats.corrupt
    assert sum(stats.per_id.values()) == n  # dropped and corrupted frames still used the wire
    clean = sum(message_bits(m) for m in received)
    assert stats.bits > clean  # error frames and lost frames cost bus time too


def test_fault_sequence_repeats_for_a_seed(clock: SimClock) -> None:
    def survivors(seed: int) -> list[int]:
        hub = SimCanHub(clock=clock)
        with (
            SimCanBus(LOWER, hub=hub, faults=BusFaults(drop_rate=0.3, seed=seed)) as tx,
            SimCanBus(LOWER, hub=hub) as rx,
        ):
            _send_many(tx, 200)
            return [int.from_bytes(m.data, "little") for m in _drain(rx)]

    assert survivors(1) == survivors(1)
    assert survivors(1) != survivors(2)


def test_silent_board_frames_vanish_both_ways(hub: SimCanHub, nodes: tuple[SimCanBus, SimCanBus, SimCanBus]) -> None:
    daemon, boards, _ = nodes
    hub.set_faults(LOWER, BusFaults(silent_boards={0x03}))
    for b in bm.boards_on_bus(bm.LOWER_BUS):
        daemon.send(cp.command_frame(b.number, cp.Command.GET_STATUS))
        boards.send(cp.encoder_reply(b.number, [0.1] * len(b.joints)))
    heard_by_boards = {cp.decode(m).board for m in _drain(boards)}
    heard_by_daemon = {cp.decode(m).board for m in _drain(daemon)}
    others = {b.number for b in bm.boards_on_bus(bm.LOWER_BUS)} - {0x03}
    assert heard_by_boards == heard_by_daemon == others
    assert hub.stats(LOWER).silenced == 2


def test_bus_off_refuses_sends_until_cleared(hub: SimCanHub, nodes: tuple[SimCanBus, SimCanBus, SimCanBus]) -> None:
    tx, rx, _ = nodes
    hub.set_faults(LOWER, BusFaults(bus_off=True))
    assert tx.state is can.BusState.ERROR
    with pytest.raises(can.CanOperationError, match="hubo-lower: bus-off"):
        tx.send(_msg(0x10))
    hub.set_faults(LOWER, BusFaults())
    tx.send(_msg(0x10))
    assert tx.state is can.BusState.ACTIVE and rx.recv(0).arbitration_id == 0x10


def test_bad_faults_are_refused() -> None:
    with pytest.raises(ValueError, match="drop_rate must be a number in"):
        BusFaults(drop_rate=1.5)
    with pytest.raises(ValueError, match=r"unknown board number\(s\) \[24\]"):
        BusFaults(silent_boards={24})
    with pytest.raises(ValueError, match="drop_rate \\+ corrupt_rate"):
        BusFaults(drop_rate=0.6, corrupt_rate=0.6)


# --- cross-process (real time, shared memory) -----------------------------------------------------


def test_shared_memory_record_layout() -> None:
    assert RECORD.itemsize == 32
    assert {name: RECORD.fields[name][1] for name in RECORD.names} == {
        "sender": 0,
        "queued": 8,
        "arbitration_id": 16,
        "flags": 20,
        "dlc": 21,
        "fate": 22,
        "reserved": 23,
        "data": 24,
    }
    assert RECORD.fields["data"][0] == np.dtype(("u1", (8,)))


def test_shared_memory_nodes_in_one_process_exchange_with_timing_and_sender_faults(shm_prefix: str) -> None:
    with (
        SimCanBus(LOWER, shm_prefix=shm_prefix) as a,
        SimCanBus(LOWER, shm_prefix=shm_prefix, receive_own_messages=True) as b,
    ):
        t0 = time.time()
        a.send(_msg(0x150, bytes(8)))
        b.send(_msg(0x010, bytes(6)))
        got = [b.recv(1.0), b.recv(1.0)]
        assert {m.arbitration_id for m in got} == {0x150, 0x010}
        assert {m.is_rx for m in got} == {True, False}  # b's own frame comes back as tx
        assert all(t0 < m.timestamp < time.time() + 0.01 for m in got)
        assert a.recv(1.0).arbitration_id == 0x010 and a.recv(0.05) is None
        a.set_faults(BusFaults(drop_rate=1.0))
        a.send(_msg(0x011))
        assert b.recv(0.2) is None
        assert b.stats().dropped == 1


BOARDS_PROCESS = textwrap.dedent(
    """
    import sys
    import can
    from lowlevel import can_protocol as cp
    from lowlevel.simcan import SimCanBus

    prefix, expected = sys.argv[1], int(sys.argv[2])
    with SimCanBus("hubo-lower", shm_prefix=prefix) as bus:
        bus.send(can.Message(arbitration_id=0x7F0, data=b"ready", is_extended_id=False))
        for _ in range(expected):
            msg = bus.recv(10.0)
            if msg is None:
                sys.exit("boards: no request within 10 s")
            request = cp.decode(msg)
            joints = len(cp.bm.motor_board(request.board).joints)
            bus.send(cp.encoder_reply(request.board, [0.01 * request.board + 0.1 * k for k in range(joints)]))
    """
)


def test_a_shared_memory_batch_larger_than_one_channel_message_is_sent(shm_prefix: str) -> None:
    """A starved node answering a backlog at once (the real-time sim under load, which crashed on
    OVERFLOW): 5,000 frames in one batch, more than one channel message holds, are all sent; a
    reader that fell that far behind gets the newest ones, in order, like a receive buffer that
    overran."""
    batch = [can.Message(arbitration_id=0x123, data=k.to_bytes(4, "little"), is_extended_id=False) for k in range(5000)]
    with SimCanBus(LOWER, shm_prefix=shm_prefix) as sender, SimCanBus(LOWER, shm_prefix=shm_prefix) as receiver:
        sender.send_batch(batch)
        got = []
        while (msg := receiver.recv(timeout=0.5)) is not None:
            got.append(int.from_bytes(bytes(msg.data), "little"))
    assert got and got[-1] == 4999 and got == sorted(got)
    assert len(got) >= 1024  # at least the last whole channel message


def test_two_processes_exchange_frames_over_shared_memory(shm_prefix: str) -> None:
    boards = bm.boards_on_bus(bm.LOWER_BUS)
    with SimCanBus(LOWER, shm_prefix=shm_prefix) as daemon:
        child = subprocess.Popen([sys.executable, "-c", BOARDS_PROCESS, shm_prefix, str(len(boards))])
        try:
            ready = daemon.recv(15.0)
            assert ready is not None and ready.data == bytearray(b"ready")
            for b in boards:
                daemon.send(cp.command_frame(b.number, cp.Command.GET_ENCODER, 0))
            replies = {}
            while len(replies) < len(boards) and (msg := daemon.recv(10.0)) is not None:
                reply = cp.decode(msg)
                replies[reply.board] = reply
        finally:
            assert child.wait(timeout=15) == 0
    assert set(replies) == {b.number for b in boards}
    for number, reply in replies.items():
        assert reply.positions == pytest.approx([0.01 * number + 0.1 * k for k in range(len(reply.joints))], abs=1e-4)


def _wait_for_line(proc: subprocess.Popen[str], text: str, timeout: float) -> None:
    assert proc.stdout is not None
    deadline = time.monotonic() + timeout
    with selectors.DefaultSelector() as sel:
        sel.register(proc.stdout, selectors.EVENT_READ)
        while time.monotonic() < deadline:
            if sel.select(timeout=deadline - time.monotonic()):
                line = proc.stdout.readline()
                if text in line:
                    return
                if not line:
                    break
    raise AssertionError(f"can.logger did not print {text!r} within {timeout} s")


def test_python_can_logger_records_the_bus_to_a_standard_asc_file(shm_prefix: str, tmp_path: Path) -> None:
    log = tmp_path / "hubo-lower.asc"
    logger = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "can.logger",
            "-i",
            "hubosim",
            "-c",
            LOWER,
            "-f",
            str(log),
            "--bus-kwargs",
            f"shm_prefix={shm_prefix}",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        preexec_fn=restore_sigint,
    )
    try:
        _wait_for_line(logger, "Connected to SimCanBus", timeout=15.0)
        frames = frame_set_per_cycle()[bm.LOWER_BUS]
        with SimCanBus(LOWER, shm_prefix=shm_prefix) as sender:
            for msg in frames:
                sender.send(msg)
        time.sleep(1.5)
    finally:
        logger.send_signal(signal.SIGINT)
        _, stderr = logger.communicate(timeout=15)
    assert logger.returncode == 0, stderr
    with can.ASCReader(str(log)) as reader:
        logged = [m for m in reader if not m.is_error_frame]
    assert sorted((m.arbitration_id, bytes(m.data)) for m in logged) == sorted(
        (m.arbitration_id, bytes(m.data)) for m in frames
    )
    assert [type(m) for m in can.LogReader(str(log))] == [can.Message] * len(frames)
    # The timing model shows through the log: a frame cannot end before the previous one plus its own length.
    for prev, msg in zip(logged, logged[1:]):
        assert msg.timestamp - prev.timestamp >= message_bits(msg) / 1e6 - 2e-6
    assert CHANNEL_PREFIX + LOWER in ShmNamespace(prefix=shm_prefix).list()


def test_the_bus_stack_imports_no_simulator() -> None:
    code = (
        "import sys, lowlevel.simcan, lowlevel.can_timing, lowlevel.can_protocol, lowlevel.board_map\n"
        "bad = [m for m in ('mujoco', 'sim_worlds') if m in sys.modules]\n"
        "sys.exit(f'imported {bad}' if bad else 0)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
