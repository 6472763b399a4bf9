"""Fuzzing the frame readers: hubo-ref and hubo-board-cmd as hubo-daemon reads them, CAN frames as the boards read them.

Random structures (messages of the right layout with any field values; frames with the
protocol's identifiers and any payload) and random bytes go through the real channels, the real
simulated bus and the real daemon and boards of one lock-step robot (the daemon reads the fuzzed
CAN frames on the same bus too). Each must be answered by a refusal the code counts or reports (a
channel status, a rejected reference, a refused command record, a rejected frame) or by a valid
result (references finite and within the joints' ranges, the physics finite), never an
exception, within 1 s (hypothesis's deadline).
"""

from __future__ import annotations

from collections.abc import Iterator

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from executive.sim_session import SimSession
from lowlevel import board_map as bm
from lowlevel import can_protocol as cp
from lowlevel.ach_status import AchStatus
from lowlevel.board_map import BUS_NAMES
from lowlevel.joints import SLOT_NAMES
from lowlevel.messages import ALL_JOINTS, HUBO_BOARD_CMD_DTYPE, HUBO_REF_DTYPE, BoardCommand, read_state, to_bytes
from lowlevel.simcan import SimCanBus
from sim_worlds.robot_stack import CONTROL_PERIOD_S, SimulatedLowLevel
from sim_worlds.world_file import world_from_text

HOLD_SLACK_RAD = 0.05
FUZZ = settings(
    max_examples=100,
    deadline=1000,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


class Robot:
    """One standing robot on the real lock-step low level, and a fuzzing node on each CAN bus."""

    def __init__(self) -> None:
        self.session = SimSession(world_from_text("seed: 0\n"))
        self.low: SimulatedLowLevel = self.session.attach_low_level()
        self.fuzzers = [SimCanBus(channel=name, hub=self.low.hub) for name in BUS_NAMES]
        self.run(0.3)  # the daemon has every board's encoders: it sends references
        self.state = self.low.open_channels().state

    def run(self, duration_s: float) -> None:
        # The runner itself, not session.run: that one stops at a fall, which a fuzzed command
        # (e-stop, control off) may well cause, and the frames must still be read.
        self.session.runner.run(duration_s)

    def cycle(self) -> None:
        self.run(CONTROL_PERIOD_S)

    def check_valid(self) -> None:
        """What the daemon drives and publishes, and the physics, stay finite and in range."""
        daemon = self.low.daemon
        f, active = daemon.filter.f, daemon.filter.active
        assert np.all(np.isfinite(f))
        # Within each joint's range; a hold (e-stop, control switched on) starts from the measured
        # position, which MuJoCo's soft joint limits let lie a little past the range.
        lower, upper = daemon.filter.lower[active] - HOLD_SLACK_RAD, daemon.filter.upper[active] + HOLD_SLACK_RAD
        assert np.all((f[active] >= lower) & (f[active] <= upper))
        data = self.session.physics.data
        assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.ctrl))
        state = read_state(self.state)
        assert state is not None and int(state["seq"]) == daemon.cycles

    def close(self) -> None:
        for bus in self.fuzzers:
            bus.shutdown()
        self.session.close()


@pytest.fixture(scope="module")
def robot() -> Iterator[Robot]:
    r = Robot()
    yield r
    r.close()


def _ref_messages() -> st.SearchStrategy[bytes]:
    joints = HUBO_REF_DTYPE["ref"].shape[0]
    plausible = st.builds(
        _ref,
        st.lists(st.floats(-4.0, 4.0) | st.floats(), min_size=joints, max_size=joints),
        st.lists(st.integers(-1, 4), min_size=joints, max_size=joints),
        st.lists(st.integers(-128, 127), min_size=joints, max_size=joints),
    )
    return arrays(HUBO_REF_DTYPE, ()).map(to_bytes) | plausible


def _ref(values: list[float], modes: list[int], comply: list[int]) -> bytes:
    msg = np.zeros((), dtype=HUBO_REF_DTYPE)
    msg["ref"], msg["mode"], msg["comply"] = values, modes, comply
    return to_bytes(msg)


@given(frame=_ref_messages() | st.binary(min_size=1, max_size=2 * HUBO_REF_DTYPE.itemsize))
@FUZZ
def test_any_hubo_ref_frame_is_taken_or_counted_as_rejected(robot: Robot, frame: bytes) -> None:
    daemon = robot.low.daemon
    rejected, cycles = daemon.filter.stats.rejected_refs, daemon.cycles
    status = robot.low.channels.ref.put(frame)
    assert status in (AchStatus.OK, AchStatus.OVERFLOW)  # larger than the channel's data area: refused
    robot.cycle()
    assert daemon.cycles == cycles + 1
    if status is AchStatus.OK and len(frame) != HUBO_REF_DTYPE.itemsize:
        assert daemon.filter.stats.rejected_refs == rejected + 1
    robot.check_valid()


def _board_cmd(command: int, joint: int, params: list[float]) -> bytes:
    msg = np.zeros((), dtype=HUBO_BOARD_CMD_DTYPE)
    msg["command"], msg["joint"], msg["param"] = command, joint, params
    return to_bytes(msg)


_BOARD_CMDS = st.builds(
    _board_cmd,
    st.sampled_from([int(c) for c in BoardCommand]) | st.integers(0, 2**16 - 1),
    st.sampled_from([*SLOT_NAMES, ALL_JOINTS]) | st.integers(-(2**15), 2**15 - 1),
    st.lists(st.floats(), min_size=4, max_size=4),
)


@given(
    frame=_BOARD_CMDS
    | arrays(HUBO_BOARD_CMD_DTYPE, ()).map(to_bytes)
    | st.binary(min_size=1, max_size=2 * HUBO_BOARD_CMD_DTYPE.itemsize)
)
@example(frame=_board_cmd(int(BoardCommand.BEEP), 0, [1e308, 0.0, 0.0, 0.0]))
@FUZZ
def test_any_board_command_frame_is_run_once_or_refused_with_a_reason(robot: Robot, frame: bytes) -> None:
    daemon = robot.low.daemon
    records = len(daemon.commands)
    status = robot.low.channels.board_cmd.put(frame)
    assert status in (AchStatus.OK, AchStatus.OVERFLOW)
    robot.cycle()
    if status is AchStatus.OK:
        assert len(daemon.commands) == records + 1
        outcome = daemon.commands[-1].outcome
        assert outcome.startswith("sent") or outcome.startswith("refused: ")
    robot.check_valid()
    # Undo what a command may have left (e-stop, control off), so the next frame meets a standing robot.
    for command in (BoardCommand.INIT_ALL, BoardCommand.CTRL_ALL):
        robot.low.channels.board_cmd.put(_board_cmd(int(command), ALL_JOINTS, [0.0] * 4))
    robot.cycle()


_HUBO_IDS = sorted(m.frame_id for m in cp.database().messages)
_HAND = next(b for b in bm.MOTOR_BOARDS if b.layout is bm.BoardLayout.HAND)


@given(
    bus=st.integers(0, len(BUS_NAMES) - 1),
    arbitration_id=st.sampled_from(_HUBO_IDS) | st.integers(0, 0x7FF),
    data=st.binary(max_size=8),
    remote=st.booleans(),
)
@example(
    bus=_HAND.bus,
    arbitration_id=cp.COMMAND_ID,
    data=bytes([_HAND.number, int(cp.Command.GET_ENCODER), 7]),
    remote=False,
)
@FUZZ
def test_any_can_frame_is_handled_or_counted_as_rejected_by_the_boards(
    robot: Robot, bus: int, arbitration_id: int, data: bytes, remote: bool
) -> None:
    rack = robot.low.racks[bus]
    rejected = rack.frames_rejected
    msg = can.Message(
        arbitration_id=arbitration_id, data=data, is_extended_id=False, is_remote_frame=remote, dlc=len(data)
    )
    robot.fuzzers[bus].send(msg)
    robot.run(0.001)  # the boards service their bus every physics tick
    try:
        cp.decode(msg)
    except cp.CanProtocolError:
        assert rack.frames_rejected == rejected + 1
    robot.cycle()  # the daemon reads the same bus: the frame is no reply it waits for
    robot.check_valid()
