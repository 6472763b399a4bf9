"""hubo-daemon: the fixed 200 Hz loop between the channels and the motor and sensor boards on the CAN buses.

Each cycle, as Hubo-Ach's: take the newest `hubo-ref`; shape it (`lowlevel.ref_filter`); send one
reference frame per motor board; run every new `hubo-board-cmd` exactly once, in order; poll every
board's encoders, the FT, IMU and foot-accelerometer boards, and one board's status per bus
(round-robin); publish `hubo-state` with the cycle's timestamp. What Hubo-Ach lacked is here too:
startup hold, stale-reference watchdog, limit clamp and max-step check (in RefFilter), late cycles
counted and never caught up by spinning, lost replies counted per board, a board that stays
silent flagged. The same code runs in lock-step (`send_phase` / `receive_phase`, stepped by the
runner around the boards) and in real time (`run`, absolute-deadline sleeps). The per-cycle frames
are coded by `lowlevel.cycle_frames` with the DBC's compiled layouts. Must not import MuJoCo or
`sim_worlds`.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import can
import numpy as np

from lowlevel import board_map as bm
from lowlevel import can_protocol as cp
from lowlevel.ach_status import AchStatus
from lowlevel.board_map import BoardLayout, SensorKind
from lowlevel.can_protocol import Command, SensorRequestKind
from lowlevel.channel import Channel
from lowlevel.cycle_frames import EncoderRoute, ReferencePacker, ReplyReader, StatusRoute
from lowlevel.joint_limits import JointLimit
from lowlevel.joints import HUBO_JOINT_COUNT, JOINT_SLOTS, SLOT_NAMES
from lowlevel.periodic import LoopStats, run_periodic
from lowlevel.messages import (
    ALL_JOINTS,
    BUS_COUNT,
    FT_LEFT_FOOT,
    FT_LEFT_HAND,
    FT_RIGHT_FOOT,
    FT_RIGHT_HAND,
    HUBO_BOARD_CMD,
    HUBO_BOARD_CMD_DTYPE,
    HUBO_REF,
    HUBO_REF_DTYPE,
    HUBO_STATE,
    HUBO_STATE_DTYPE,
    IMU_BODY,
    IMU_LEFT_FOOT,
    IMU_RIGHT_FOOT,
    MESSAGE_DTYPES,
    BoardCommand,
    JointStatus,
    MessageError,
    from_bytes,
    to_bytes,
    validate_board_cmd,
)
from lowlevel.ref_filter import RefFilter, RefFilterConfig

SILENT_AFTER_CYCLES = 20  # 0.1 s without a single reply: the board is flagged silent
_FT_SLOT = {0x30: FT_RIGHT_FOOT, 0x31: FT_LEFT_FOOT, 0x35: FT_RIGHT_HAND, 0x36: FT_LEFT_HAND}
_ACC_SLOT = {0x33: IMU_RIGHT_FOOT, 0x34: IMU_LEFT_FOOT}


#: Frames each of the daemon's channels keeps (board commands queue up; the others are read newest).
CHANNEL_FRAMES = {HUBO_REF: 16, HUBO_STATE: 16, HUBO_BOARD_CMD: 64}


def create_channels(namespace) -> tuple[Channel, Channel, Channel]:
    """hubo-ref, hubo-state and hubo-board-cmd in `namespace` (shared memory or in-process), sized
    for their layouts; existing channels are reused."""
    return tuple(
        namespace.create(name, count, MESSAGE_DTYPES[name].itemsize, exist_ok=True)
        for name, count in CHANNEL_FRAMES.items()
    )


@dataclass(frozen=True)
class DaemonConfig:
    period_s: float = 0.005
    ref_filter: RefFilterConfig = field(default_factory=RefFilterConfig)


@dataclass
class BoardHealth:
    lost_replies: int = 0
    silent_cycles: int = 0  # consecutive cycles without any reply

    @property
    def silent(self) -> bool:
        return self.silent_cycles >= SILENT_AFTER_CYCLES


@dataclass
class CommandRecord:
    seq: int
    command: str
    joint: str
    outcome: str  # "sent" or why it was refused


class HuboDaemon:
    """One instance per robot. `buses` maps bus index (0 lower, 1 upper) to a python-can bus."""

    def __init__(
        self,
        buses: dict[int, can.BusABC],
        ref_channel: Channel,
        state_channel: Channel,
        cmd_channel: Channel,
        limits: dict[str, JointLimit],
        config: DaemonConfig = DaemonConfig(),
    ):
        self.buses, self.config = buses, config
        self._ref_ch, self._state_ch, self._cmd_ch = ref_channel, state_channel, cmd_channel
        self.boards = {b.number: b for bus in buses for b in bm.boards_on_bus(bus)}
        # A hand board's references are PWM duties, not positions: the filter's clamp for its
        # joints is the duty range (a finger's position range would let it open at 1.7 % duty).
        duty = {j for b in self.boards.values() if b.layout is BoardLayout.HAND for j in b.joint_names}
        self.filter = RefFilter(
            {n: replace(lim, lower=-1.0, upper=1.0) if n in duty else lim for n, lim in limits.items()},
            config.ref_filter,
        )
        # Where the filter starts from or holds "the measured posture", a hand's reference is no
        # duty at all: a finger's position read as a duty would close the hand on a hold.
        self._duty_slots = np.array(sorted(JOINT_SLOTS[j] for j in duty), dtype=np.intp)
        self.state = np.zeros((), dtype=HUBO_STATE_DTYPE)
        self.sensors = {s.number: s for bus in buses for s in bm.sensors_on_bus(bus)}
        self.health = {n: BoardHealth() for n in [*self.boards, *self.sensors]}
        self.commands: list[CommandRecord] = []
        self.cycles = 0
        self.loop = LoopStats()  # deadline figures: filled in real time only
        self.estopped = False
        self._pos = np.zeros(HUBO_JOINT_COUNT)
        self._prev_pos: np.ndarray | None = None
        self._status = np.zeros(HUBO_JOINT_COUNT, dtype=np.uint32)
        self._have_encoders = False
        self._encoders_seen: set[int] = set()
        self._replied: set[int] = set()
        self._expected: dict[int, int] = {}
        self._cycle_time = 0.0
        self._status_rr = {bus: 0 for bus in buses}
        self._outbox: dict[int, list[can.Message]] = {bus: [] for bus in buses}
        for name, slot in JOINT_SLOTS.items():
            self.state["joint"]["active"][slot] = int(name in limits)
        # The polls are the same every cycle: build them once (python-can lets a sender reuse them).
        self._polls: list[tuple[int, int, can.Message]] = []
        for b in self.boards.values():
            for g in tuple(cp.HAND_ENCODER_GROUPS) if b.layout is BoardLayout.HAND else (0,):
                self._polls.append((b.bus, b.number, cp.command_frame(b.number, Command.GET_ENCODER, g)))
        request = {
            SensorKind.FT: SensorRequestKind.FT,
            SensorKind.IMU: SensorRequestKind.IMU,
            SensorKind.ACCEL: SensorRequestKind.ACC,
        }
        for sb in self.sensors.values():
            self._polls.append((sb.bus, sb.number, cp.sensor_request(sb.number, request[sb.kind])))
        self._status_polls = {n: cp.command_frame(n, Command.GET_STATUS) for n in self.boards}
        self._poll_counts: dict[int, int] = {}
        for _, board, _ in self._polls:
            self._poll_counts[board] = self._poll_counts.get(board, 0) + 1
        self._on_bus = {bus: bm.boards_on_bus(bus) for bus in buses}
        self._references = ReferencePacker(list(self.boards.values()))
        self._replies = ReplyReader(list(self.boards.values()), list(self.sensors.values()))
        # Replies land in hubo-state through views of its arrays, taken once.
        self._ft = {board: self.state["ft"][slot] for board, slot in _FT_SLOT.items()}
        self._imu = {board: self.state["imu"][slot] for board, slot in _ACC_SLOT.items()}
        for sb in self.sensors.values():
            if sb.kind is SensorKind.IMU:
                self._imu[sb.number] = self.state["imu"][IMU_BODY]

    # --- one cycle ---------------------------------------------------------------------------------

    def send_phase(self, now_s: float) -> None:
        """Read the newest reference and the commands; send references and polls to the boards."""
        self._cycle_time = now_s
        self._replied.clear()
        got = self._ref_ch.get(last=True)
        if got.status in (AchStatus.OK, AchStatus.MISSED_FRAME) and got.data is not None:
            try:
                ref = from_bytes(got.data, HUBO_REF_DTYPE)
                self.filter.offer(now_s, ref["ref"], ref["mode"], ref["comply"])
            except MessageError:
                self.filter.stats.rejected_refs += 1
        self._run_board_commands()
        if self._have_encoders:
            if self.estopped:
                self.filter.hold(self._held())
                refs = self.filter.f.copy()
            else:
                refs = self.filter.cycle(now_s, self._held())
            for bus, frame in self._references.frames(refs):
                self._send(bus, frame)
        for bus, _, msg in self._polls:
            self._send(bus, msg)
        self._expected = dict(self._poll_counts)
        for bus in self.buses:
            on_bus = self._on_bus[bus]
            polled = on_bus[self._status_rr[bus] % len(on_bus)]
            self._status_rr[bus] += 1
            self._send(bus, self._status_polls[polled.number])
            self._expected[polled.number] = self._expected.get(polled.number, 0) + 1
        self._flush()

    def receive_phase(self, now_s: float, timeout_s: float = 0.0) -> None:
        """Collect the replies (waiting up to `timeout_s` for missing ones) and publish hubo-state."""
        deadline = time.monotonic() + timeout_s
        pending = dict(self._expected)
        while pending:
            progressed = False
            for bus in self.buses.values():
                for msg in _waiting(bus):
                    progressed = True
                    self._take_reply(msg, pending)
            if not pending or (not progressed and time.monotonic() >= deadline):
                break
            if not progressed:
                time.sleep(50e-6)
        for number, health in self.health.items():
            if number in self._expected:
                health.lost_replies += pending.get(number, 0)
            health.silent_cycles = 0 if number in self._replied else health.silent_cycles + 1
        # References start, and hubo-state is published, once every board that answers has
        # reported its encoders: the filter starts from the measured posture, and the supervisor
        # takes the first hubo-state as its first reference; a joint whose first reply was lost
        # would read 0, and be driven there.
        if not self._have_encoders:
            self._have_encoders = all(n in self._encoders_seen or self.health[n].silent for n in self.boards)
        if self._have_encoders:
            self._publish(now_s)
        self.cycles += 1

    def cycle(self, now_s: float) -> None:
        """A whole real-time cycle: take the replies to the previous cycle's polls, publish, then send.

        Pipelining the polls by one cycle (the state is 5 ms old) keeps the cycle from waiting on
        the boards, whose replies cross processes; in lock-step the runner orders the phases so the
        replies come back within the cycle.
        """
        self.receive_phase(now_s, 0.0)
        self.send_phase(now_s)

    def _held(self) -> np.ndarray:
        """The measured posture as references: positions, and no duty for the hands' joints."""
        held = self._pos.copy()
        held[self._duty_slots] = 0.0
        return held

    # --- replies ---------------------------------------------------------------------------------

    def _take_reply(self, msg: can.Message, pending: dict[int, int]) -> None:
        read = self._replies.read(msg)
        if read is not None:
            route, values = read
            board = route.board
            if isinstance(route, EncoderRoute):
                pos = self._pos
                for slot, value in zip(route.slots, values, strict=True):
                    pos[slot] = value
                self._encoders_seen.add(board)
            elif isinstance(route, StatusRoute):
                status = self._status
                for slot, bits in zip(route.slots, values, strict=True):
                    status[slot] = bits
            else:
                self._take_sensor(route.kind, board, values)
        else:
            decoded = self._take_decoded(msg)
            if decoded is None:
                return
            board = decoded
        self._replied.add(board)
        left = pending.get(board, 0)
        if left > 1:
            pending[board] = left - 1
        elif left == 1:
            del pending[board]

    def _take_sensor(self, kind: SensorKind, board: int, values: Sequence[float]) -> None:
        if kind is SensorKind.FT:
            ft = self._ft[board]
            ft["mx"], ft["my"], ft["fz"] = values
        elif kind is SensorKind.IMU:
            imu = self._imu[board]
            # Hubo-Ach's body IMU record holds tilt angles where the feet hold accelerations.
            imu["ax"], imu["ay"], imu["wx"], imu["wy"] = values
        else:
            acc = self._imu[board]
            acc["ax"], acc["ay"], acc["az"] = values

    def _take_decoded(self, msg: can.Message) -> int | None:
        """A reply off the common path, decoded and checked; the board it came from, None if refused."""
        try:
            frame = cp.decode(msg)
        except cp.CanProtocolError:
            return None
        board = getattr(frame, "board", None)
        if board is None or board not in self.health:
            return None
        if isinstance(frame, cp.EncoderReply):
            for joint, pos in zip(frame.joints, frame.positions):
                self._pos[JOINT_SLOTS[joint]] = pos
            self._encoders_seen.add(board)
        elif isinstance(frame, cp.StatusReply):
            self._take_status(frame)
        elif isinstance(frame, cp.FTReply):
            self._take_sensor(SensorKind.FT, board, [frame.mx, frame.my, frame.fz])
        elif isinstance(frame, cp.IMUReply):
            self._take_sensor(SensorKind.IMU, board, [frame.tilt_x, frame.tilt_y, frame.rate_x, frame.rate_y])
        elif isinstance(frame, cp.AccelReply):
            self._take_sensor(SensorKind.ACCEL, board, [frame.ax, frame.ay, frame.az])
        else:
            return None
        return board

    def _take_status(self, frame: cp.StatusReply) -> None:
        b = self.boards[frame.board]
        blocks = frame.channels if len(frame.channels) == len(b.joints) else frame.channels * len(b.joints)
        for joint, ch in zip(b.joint_names, blocks):
            bits = JointStatus(0)
            for flag, on in (
                (JointStatus.DRIVER_ON, ch.driver_on),
                (JointStatus.CTRL_ON, ch.ctrl_on),
                (JointStatus.LIMIT_SWITCH, ch.limit_switch),
                (JointStatus.HOME_FLAG, ch.homed),
                (JointStatus.BIG_ERROR, ch.big_error),
                (JointStatus.POS_ERR, ch.pos_min_error or ch.pos_max_error),
                (JointStatus.JAM, ch.jam),
                (JointStatus.ENC_ERROR, ch.enc_error),
            ):
                if on:
                    bits |= flag
            self._status[JOINT_SLOTS[joint]] = int(bits)

    def _publish(self, now_s: float) -> None:
        s = self.state
        s["seq"] = self.cycles + 1
        s["time"] = now_s
        j = s["joint"]
        j["ref"] = self.filter.f
        j["pos"] = self._pos
        if self._prev_pos is not None:
            j["vel"] = (self._pos - self._prev_pos) / self.config.period_s
        self._prev_pos = self._pos.copy()
        status = self._status.copy()
        for number, health in self.health.items():
            if health.silent and number in self.boards:
                for joint in self.boards[number].joint_names:
                    status[JOINT_SLOTS[joint]] |= int(JointStatus.ENC_ERROR)
        j["status"] = status
        loop = s["loop"]
        loop["cycles"], loop["late_cycles"] = self.cycles + 1, self.loop.late_cycles
        loop["ref_wait_cycles"] = self.filter.stats.stale_cycles
        loop["max_jitter"] = self.loop.max_jitter_s
        for bus_index, bus in self.buses.items():
            stats = getattr(bus, "stats", None)
            if callable(stats) and bus_index < BUS_COUNT:
                st = stats()
                rec = s["bus"][bus_index]
                rec["frames_sent"], rec["frames_dropped"] = st.frames, st.dropped
                rec["frames_corrupt"], rec["utilisation"] = st.corrupt, st.last_cycle_utilisation
        self._state_ch.put(to_bytes(s))

    # --- board commands ----------------------------------------------------------------------------

    def _send(self, bus: int, msg: can.Message) -> None:
        self._outbox[bus].append(msg)

    def _flush(self) -> None:
        """Put the cycle's frames on each bus at once (one batch where the bus supports it)."""
        for bus, msgs in self._outbox.items():
            if not msgs:
                continue
            port = self.buses[bus]
            try:
                if hasattr(port, "send_batch"):
                    port.send_batch(msgs)
                else:
                    for msg in msgs:
                        port.send(msg)
            except can.CanOperationError:
                pass  # bus-off: the missing replies are counted as lost, the boards flagged silent
            msgs.clear()

    def _run_board_commands(self) -> None:
        while True:
            got = self._cmd_ch.get()
            if got.status not in (AchStatus.OK, AchStatus.MISSED_FRAME) or got.data is None:
                return
            try:
                msg = from_bytes(got.data, HUBO_BOARD_CMD_DTYPE)
                command = validate_board_cmd(msg)
            except MessageError as err:
                self.commands.append(CommandRecord(got.seq, "?", "?", f"refused: {err}"))
                continue
            slot = int(msg["joint"])
            joint = SLOT_NAMES.get(slot, "all") if slot != ALL_JOINTS else "all"
            outcome = self._execute(command, joint, [float(p) for p in msg["param"]])
            self.commands.append(CommandRecord(int(msg["seq"]), command.name, joint, outcome))

    def _board_of(self, joint: str) -> tuple[bm.MotorBoard, int] | None:
        try:
            drive = bm.drive_of(joint)
        except KeyError:
            return None
        return bm.motor_board(drive.board), drive.channel

    def _execute(self, command: BoardCommand, joint: str, params: list[float]) -> str:
        C = BoardCommand
        if command in (C.HOME_ALL, C.CTRL_ALL, C.CTRL_OFF_ALL, C.INIT_ALL, C.ESTOP):
            code = {
                C.HOME_ALL: Command.HOME,
                C.CTRL_ALL: Command.CTRL_ON,
                C.CTRL_OFF_ALL: Command.CTRL_OFF,
                C.INIT_ALL: Command.INIT_BOARD,
                C.ESTOP: Command.ESTOP,
            }[command]
            if command is C.ESTOP:
                self.estopped = True
            elif command is C.INIT_ALL:
                self.estopped = False
            if command is C.CTRL_ALL:
                skipped = [b.name for b in self.boards.values() if not self._board_ready(b)]
                for b in self.boards.values():
                    if self._board_ready(b):
                        self.filter.hold_joints(self._held(), b.joint_names)
                        self._send(b.bus, cp.command_frame(b.number, Command.CTRL_ON))
                return "sent" if not skipped else f"sent; skipped (not active and homed): {', '.join(skipped)}"
            if code in cp.BROADCAST_COMMANDS:
                for bus in self.buses:
                    self._send(bus, cp.command_frame(bm.BROADCAST_BOARD, code))
            else:
                for b in self.boards.values():
                    self._send(b.bus, cp.command_frame(b.number, code, (1 << len(b.joints)) - 1))
            return "sent"
        located = self._board_of(joint)
        if located is None:
            return f"refused: {joint} has no motor board"
        board, channel = located
        mask = 1 << channel
        if command is C.HOME:
            self._send(board.bus, cp.command_frame(board.number, Command.HOME, mask))
        elif command is C.ZERO:
            self._send(board.bus, cp.command_frame(board.number, Command.SET_ENC_ZERO, mask))
        elif command is C.CTRL_ON:
            if not self._board_ready(board):
                return f"refused: {joint} is not active and homed"
            self.filter.hold_joints(self._held(), board.joint_names)
            self._send(board.bus, cp.command_frame(board.number, Command.CTRL_ON))
        elif command is C.CTRL_OFF:
            self._send(board.bus, cp.command_frame(board.number, Command.CTRL_OFF))
        elif command in (C.INIT, C.RESET):
            self._send(board.bus, cp.command_frame(board.number, Command.INIT_BOARD))
        elif command is C.BEEP:
            # The board counts tenths of a second in one byte: clamp before scaling, which keeps a
            # huge (finite) duration from overflowing to infinity.
            seconds = min(params[0], 25.5) if params[0] > 0 else 0.1
            self._send(board.bus, cp.command_frame(board.number, Command.BEEP, max(1, round(seconds * 10))))
        else:
            return f"refused: {command.name} is not supported by the boards' protocol"
        return "sent"

    def _board_ready(self, board: bm.MotorBoard) -> bool:
        return all(
            self._status[JOINT_SLOTS[j]] & JointStatus.HOME_FLAG and self.state["joint"]["active"][JOINT_SLOTS[j]]
            for j in board.joint_names
        )

    # --- real time ---------------------------------------------------------------------------------

    def run(
        self, stop: threading.Event, clock: Callable[[], float] = time.monotonic, duration_s: float | None = None
    ) -> None:
        """The real-time loop: absolute deadlines; a late cycle is counted and the missed ones skipped."""
        run_periodic(self.cycle, self.config.period_s, stop, duration_s, clock, self.loop)


def _waiting(bus: can.BusABC) -> list[can.Message]:
    """Every frame waiting on a bus: at once where the bus can (`recv_all`), else recv until empty."""
    recv_all = getattr(bus, "recv_all", None)
    if recv_all is not None:
        return recv_all()
    out = []
    while (msg := bus.recv(timeout=0.0)) is not None:
        out.append(msg)
    return out
