"""The robot's embedded electronics, simulated: motor and sensor boards answering on a CAN bus.

One `BoardRack` per bus holds every board on it and listens on one bus node (a real bus has a
node per board; one shared node keeps the simulation cheap and changes nothing on the wire).
Motor boards behave like Hubo's JMCs:
- they phase-lock to the reference period (measured between reference frames) and interpolate
  linearly from the previous target to the new one at the physics rate;
- targets are quantised to encoder counts (`lowlevel.board_map`'s drive train);
- they refuse motion until the joint is homed, its driver on and control on; a joint that is not
  controlled is limp (its actuator pulls nowhere), as a motor with its driver off is;
- they report encoders, currents (torque / (Kt x gear ratio)) and status flags (homed, control on,
  limit, big error, e-stop); hand boards take PWM duties, which become finger torques.
Sensor boards (`sim_worlds.sensor_boards`) answer FT, IMU and foot-accelerometer requests with
noisy readings.
It touches the simulation only through actuator controls, and reads it only through sensors and
joint positions, like the hardware it stands for.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import can
import numpy as np

from lowlevel import board_map as bm
from lowlevel import can_protocol as cp
from lowlevel.board_map import BoardLayout, MotorBoard
from lowlevel.can_dbc import layout
from lowlevel.can_protocol import ChannelStatus, Command
from sim_worlds.physics import Physics
from sim_worlds.sensor_boards import SensorBoardSim
from sim_worlds.sensors import SensorSuite

HOMING_S = 2.0  # a homing run: the joint drives to its index and settles there
BIG_ERROR_RAD = 0.15  # |reference - position| that raises BIG_ERROR
LIMIT_SWITCH_RAD = math.radians(0.5)  # within this of a range end, the limit switch reads pressed
MOTOR_KT_NM_PER_A = 0.05  # motor torque constant, made up like the drive-train table
PERIOD_LIMITS_S = (0.002, 0.02)  # phase lock holds periods in this band; outside it, the last one


class _Drives:
    """Every joint of a rack's motor boards as arrays: what the physics-rate step reads, in one
    vectorised pass (a Python loop over the joints at 1 kHz was most of the boards' cost)."""

    def __init__(self, n: int) -> None:
        self.actuator = np.zeros(n, dtype=np.intp)
        self.qpos_adr = np.zeros(n, dtype=np.intp)
        self.counts_per_rad = np.ones(n)
        self.stall_torque = np.zeros(n)  #: hand joints: N.m at full PWM duty
        self.kp = np.ones(n)  #: the actuator's position gain
        self.lower = np.zeros(n)
        self.upper = np.zeros(n)
        self.is_hand = np.zeros(n, dtype=bool)
        self.seg_from = np.zeros(n)
        self.seg_to = np.zeros(n)
        self.seg_start = np.zeros(n)
        self.period = np.full(n, 0.005)  #: the board's phase-locked reference period
        self.target = np.zeros(n)
        self.homing_until = np.full(n, -1.0)
        self.driver_on = np.zeros(n, dtype=bool)
        self.ctrl_on = np.zeros(n, dtype=bool)
        self.estop = np.zeros(n, dtype=bool)
        self.homed = np.zeros(n, dtype=bool)
        self.zero_offset = np.zeros(n)  #: rad, set by SET_ENC_ZERO
        self.pos_error = np.zeros(n, dtype=bool)
        self.channels: list[_Channel] = []
        self.modes_changed = True  #: set whenever driver, control, e-stop, homing or period change

    def actuate(self, now_s: float, ctrl: np.ndarray, qpos: np.ndarray) -> None:
        """The actuators' set points at `now_s`: the same arithmetic, joint by joint, as the boards'
        firmware loop (interpolate, quantise to counts; PWM duty as torque; limp when not driven)."""
        if self.modes_changed:
            self._take_modes()
        if self._homing:
            done = np.flatnonzero((self.homing_until >= 0) & (now_s >= self.homing_until))
            for i in done:
                ch = self.channels[i]
                ch.homed, ch.homing_until = True, -1.0
                ch.seg_from = ch.seg_to = 0.0
            if len(done):
                self._take_modes()
        alpha = np.minimum(np.maximum((now_s - self.seg_start) / self._span, 0.0), 1.0)
        rad = self.seg_from + (self.seg_to - self.seg_from) * alpha
        out = np.round(rad * self.counts_per_rad) / self.counts_per_rad
        if self._any_hand or not self._all_driven:
            q = qpos[self.qpos_adr]
            if self._any_hand:
                # PWM duty -> motor torque: place the servo's set point so kp * error = duty * stall torque.
                duty = np.minimum(np.maximum(q + self.target * self.stall_torque / self.kp, self._low), self._high)
                out = np.where(self.is_hand, duty, out)
            if not self._all_driven:
                out = np.where(self._driven, out, q)  # limp: the actuator pulls nowhere, only its damping acts
        ctrl[self.actuator] = out

    def take_references(self, index: np.ndarray, values: np.ndarray, now_s: float) -> None:
        """Position joints `index` get reference `values` (rad) at `now_s`: the same arithmetic,
        joint by joint, as `MotorBoardSim.on_reference`'s (a range check, then, on a joint that moves
        and is not homing, a new segment from where the interpolation stands to the clamped
        reference), in one pass over every board's joints of a bus cycle."""
        ref = values + self.zero_offset[index]
        lower, upper = self.lower[index], self.upper[index]
        self.pos_error[index] = ~((lower <= ref) & (ref <= upper))
        homing_until = self.homing_until[index]
        take = self.homed[index] & self.driver_on[index] & self.ctrl_on[index] & ~self.estop[index]
        take &= ~(homing_until > now_s)
        if not take.any():
            return
        index = index[take]
        seg_from, seg_to, homing_until = self.seg_from[index], self.seg_to[index], homing_until[take]
        span = np.where(homing_until < 0, self.period[index], HOMING_S)
        alpha = np.minimum(np.maximum((now_s - self.seg_start[index]) / span, 0.0), 1.0)
        self.seg_from[index] = seg_from + (seg_to - seg_from) * alpha
        self.seg_to[index] = np.minimum(np.maximum(ref[take], lower[take]), upper[take])
        self.seg_start[index] = now_s

    def _take_modes(self) -> None:
        """Recompute what only changes with a command or a homing run: who is driven, who homes."""
        self.modes_changed = False
        self._driven = self.driver_on & self.ctrl_on & ~self.estop
        self._all_driven = bool(self._driven.all())
        self._any_hand = bool(self.is_hand.any())
        self._low, self._high = self.lower - 0.5, self.upper + 0.5
        homing = self.homing_until >= 0
        self._homing = bool(homing.any())
        self._span = np.where(homing, HOMING_S, self.period)


def _backed(name: str, kind: type) -> property:
    """A joint's field kept only in its rack's `_Drives` array `name`: written for every joint of a
    cycle at once (`_Drives.take_references`), read by a status reply now and then."""

    def get(ch: _Channel) -> object:
        return kind(getattr(ch.drives, name)[ch.index])

    def put(ch: _Channel, value: object) -> None:
        getattr(ch.drives, name)[ch.index] = value

    return property(get, put)


class _Channel:
    """One joint on a motor board. What the physics-rate step and a cycle's references need is in
    the joint's entries of its rack's `_Drives` arrays: the segment and the range error live only
    there; what changes only with a command (modes, homing, zero offset) or a hand's duty is a plain
    attribute, mirrored into the arrays on every write, as replies read it every cycle."""

    _MIRRORED = frozenset({"target", "homing_until", "driver_on", "ctrl_on", "homed", "zero_offset"})
    _MODES = frozenset({"homing_until", "driver_on", "ctrl_on"})

    seg_from = _backed("seg_from", float)
    seg_to = _backed("seg_to", float)
    seg_start = _backed("seg_start", float)
    pos_error = _backed("pos_error", bool)
    target: float  # position boards: rad; hand boards: PWM duty
    homing_until: float
    driver_on: bool
    ctrl_on: bool
    homed: bool
    zero_offset: float  # rad, set by SET_ENC_ZERO

    def __init__(
        self, drives: _Drives, index: int, joint: str, actuator: int, qpos_adr: int, lower: float, upper: float
    ) -> None:
        object.__setattr__(self, "drives", drives)
        object.__setattr__(self, "index", index)
        self.joint, self.actuator, self.qpos_adr, self.lower, self.upper = joint, actuator, qpos_adr, lower, upper
        self.counts_per_rad = float(drives.counts_per_rad[index])
        self.homed = False
        self.zero_offset = 0.0
        self.pos_error = False
        self.seg_from = self.seg_to = self.seg_start = self.target = 0.0
        self.homing_until = -1.0
        self.driver_on = self.ctrl_on = False
        drives.channels.append(self)

    def __setattr__(self, name: str, value: object) -> None:
        object.__setattr__(self, name, value)
        if name in self._MIRRORED:
            getattr(self.drives, name)[self.index] = value
            if name in self._MODES:
                self.drives.modes_changed = True


class MotorBoardSim:
    def __init__(self, board: MotorBoard, physics: Physics, ready: bool, drives: _Drives, first: int):
        """`board`'s channels are entries first, first + 1, ... of the rack's `drives`."""
        self.board = board
        self.is_hand = board.layout is BoardLayout.HAND
        m = physics.model
        self._data = physics.data
        self._drives = drives
        self._slots = slice(first, first + len(board.joints))
        self.index = np.arange(first, first + len(board.joints))  #: the board's joints in the rack's drives
        self.period_s = 0.005
        self._last_ref_time: float | None = None
        self._enc_id = cp.ENC_BASE + board.number
        self._enc_layout = layout(self._enc_id)
        self._enc_limit = bm.MAX_ENCODER_COUNTS[board.layout]
        # Per encoder group the board answers: (channel, signal) of each count it carries.
        groups = cp.HAND_ENCODER_GROUPS if self.is_hand else {0: tuple(range(len(board.joints)))}
        self._enc_fields = {g: [(k, f"ENC{k}") for k in channels] for g, channels in groups.items()}
        self.channels: list[_Channel] = []
        for k, drive in enumerate(board.joints):
            a = m.actuator(drive.joint)
            joint_id = int(m.actuator_trnid[a.id, 0])
            lo, hi = m.jnt_range[joint_id]
            i = first + k
            drives.actuator[i], drives.qpos_adr[i] = a.id, int(m.jnt_qposadr[joint_id])
            drives.counts_per_rad[i] = drive.counts_per_rad
            ch = _Channel(drives, i, drive.joint, a.id, int(m.jnt_qposadr[joint_id]), float(lo), float(hi))
            drives.lower[i], drives.upper[i], drives.is_hand[i] = ch.lower, ch.upper, self.is_hand
            if self.is_hand:
                # a hand board's full PWM duty is its finger motor's stall torque (the actuator's user
                # value), below the gear train's force range
                drives.stall_torque[i] = float(m.actuator_user[a.id, 0])
                drives.kp[i] = float(m.actuator_gainprm[a.id, 0])
            ch.homed = ch.driver_on = ch.ctrl_on = ready
            q = float(self._data.ctrl[a.id]) if ready else self.position(ch)
            ch.seg_from = ch.seg_to = ch.target = q
            self.channels.append(ch)

    @property
    def estop(self) -> bool:
        """E-stop latched: drivers off until INIT_BOARD."""
        return bool(self._drives.estop[self._slots.start])

    @estop.setter
    def estop(self, on: bool) -> None:
        self._drives.estop[self._slots] = on
        self._drives.modes_changed = True

    def position(self, ch: _Channel) -> float:
        return float(self._data.qpos[ch.qpos_adr])

    def _quantise(self, ch: _Channel, rad: float) -> float:
        return round(rad * ch.counts_per_rad) / ch.counts_per_rad

    def moving(self, ch: _Channel) -> bool:
        return ch.homed and ch.driver_on and ch.ctrl_on and not self.estop

    # --- frames in ---------------------------------------------------------------------------------

    def on_reference(self, targets: Sequence[float], now_s: float) -> None:
        """A reference frame's targets (rad, or PWM duty on a hand board), in channel order."""
        self.note_reference(now_s)
        if self.is_hand:
            for ch, value in zip(self.channels, targets):
                ch.target = value if self.moving(ch) else 0.0
            return
        values = np.asarray(targets, dtype=float)[: len(self.channels)]
        self._drives.take_references(self.index[: len(values)], values, now_s)

    def note_reference(self, now_s: float) -> None:
        """A reference frame came at `now_s`: the phase lock measures the period from the last one."""
        if self._last_ref_time is not None:
            measured = now_s - self._last_ref_time
            if PERIOD_LIMITS_S[0] <= measured <= PERIOD_LIMITS_S[1]:
                self.period_s = measured
                if measured != self._drives.period[self._slots.start]:
                    self._drives.period[self._slots] = measured
                    self._drives.modes_changed = True
        self._last_ref_time = now_s

    def on_command(self, frame: cp.CommandFrame, now_s: float) -> list[can.Message]:
        c, p = frame.command, frame.param
        chans = self.channels
        if c is Command.GET_ENCODER:
            return [self._encoder_reply(p)]
        if c is Command.GET_STATUS:
            statuses = [self._status(ch, now_s) for ch in chans]
            if self.board.layout in (BoardLayout.TRIPLE, BoardLayout.HAND):
                statuses = [_merge(statuses)]
            return [cp.status_reply(self.board.number, statuses)]
        if c is Command.GET_CURRENT:
            currents = [self._current(ch) for ch in chans]
            temp = 35.0 if self.board.layout in (BoardLayout.SINGLE, BoardLayout.DUAL) else None
            return [cp.current_reply(self.board.number, currents, temp)]
        masked = (
            [ch for k, ch in enumerate(chans) if p >> k & 1] if c in (Command.HOME, Command.SET_ENC_ZERO) else chans
        )
        for ch in masked:
            if c is Command.HOME:
                ch.homed, ch.driver_on, ch.ctrl_on = False, True, True
                ch.homing_until = now_s + HOMING_S
                ch.seg_from, ch.seg_to, ch.seg_start = self.position(ch), 0.0, now_s
            elif c is Command.SET_ENC_ZERO:
                ch.zero_offset = self.position(ch)
            elif c is Command.SWITCH_DRIVER:
                ch.driver_on = bool(p)
                ch.ctrl_on = ch.ctrl_on and ch.driver_on
            elif c is Command.CTRL_ON:
                if ch.homed and ch.driver_on and not self.estop:  # the board refuses otherwise
                    ch.ctrl_on = True
                    ch.seg_from = ch.seg_to = ch.target = self.position(ch)
                    ch.seg_start = now_s
            elif c is Command.CTRL_OFF:
                ch.ctrl_on = False
            elif c is Command.ESTOP:
                ch.driver_on = ch.ctrl_on = False
            elif c is Command.INIT_BOARD:
                ch.pos_error = False
        if c is Command.ESTOP:
            self.estop = True
        elif c is Command.INIT_BOARD:
            self.estop = False
        return []

    # --- physics side ------------------------------------------------------------------------------

    def _interpolated(self, ch: _Channel, now_s: float) -> float:
        span = self.period_s if ch.homing_until < 0 else HOMING_S
        alpha = min(1.0, max(0.0, (now_s - ch.seg_start) / span))
        return ch.seg_from + (ch.seg_to - ch.seg_from) * alpha

    # --- replies -----------------------------------------------------------------------------------

    def _encoder(self, ch: _Channel) -> float:
        return self._quantise(ch, self.position(ch) - ch.zero_offset)

    def _encoder_reply(self, group: int) -> can.Message:
        """GET_ENCODER's answer, its counts packed straight into the compiled layout: round(rad x
        counts/rad), the counts `cp.encoder_reply` makes of the quantised angle. An encoder group
        the board does not have, or a count its field cannot carry, takes the checked path (which raises)."""
        qpos = self._data.qpos
        counts = [round((float(qpos[ch.qpos_adr]) - ch.zero_offset) * ch.counts_per_rad) for ch in self.channels]
        fields = self._enc_fields.get(group)
        if fields is None or max(counts) > self._enc_limit or -min(counts) > self._enc_limit:
            return cp.encoder_reply(self.board.number, [self._encoder(ch) for ch in self.channels], group)
        if not self.is_hand:
            return cp.frame_message(self._enc_id, self._enc_layout.pack(counts))
        values = {"GROUP": group} | {name: counts[k] for k, name in fields}
        return cp.frame_message(self._enc_id, self._enc_layout.encode(values))

    def _current(self, ch: _Channel) -> float:
        drive = bm.drive_of(ch.joint)
        gear = drive.driven / drive.drive * drive.harmonic
        return float(self._data.actuator_force[ch.actuator]) / (MOTOR_KT_NM_PER_A * gear)

    def _status(self, ch: _Channel, now_s: float) -> ChannelStatus:
        q = self.position(ch)
        ref = self._interpolated(ch, now_s) if not self.is_hand else q
        return ChannelStatus(
            driver_on=ch.driver_on,
            ctrl_on=ch.ctrl_on and not self.estop,
            limit_switch=q <= ch.lower + LIMIT_SWITCH_RAD or q >= ch.upper - LIMIT_SWITCH_RAD,
            home_flag=cp.HOME_OK if ch.homed else 0,
            big_error=self.moving(ch) and abs(ref - q) > BIG_ERROR_RAD,
            pos_min_error=ch.pos_error,
            estop=self.estop,
        )


def _merge(statuses: list[ChannelStatus]) -> ChannelStatus:
    """A 3- or 5-channel board reports one status block: any channel's fault is the board's."""
    first = statuses[0]
    return ChannelStatus(
        driver_on=all(s.driver_on for s in statuses),
        ctrl_on=all(s.ctrl_on for s in statuses),
        limit_switch=any(s.limit_switch for s in statuses),
        home_flag=cp.HOME_OK if all(s.homed for s in statuses) else 0,
        big_error=any(s.big_error for s in statuses),
        pos_min_error=any(s.pos_min_error for s in statuses),
        estop=first.estop,
    )


class BoardRack:
    """Every board on one bus, behind one bus node: `service` answers frames, `actuate` drives joints."""

    def __init__(self, bus: can.BusABC, bus_index: int, physics: Physics, sensors: SensorSuite, ready: bool = True):
        self.bus = bus
        self.name = f"boards-{bm.BUS_NAMES[bus_index]}"
        boards = bm.boards_on_bus(bus_index)
        self.drives = _Drives(sum(len(b.joints) for b in boards))
        firsts = np.cumsum([0] + [len(b.joints) for b in boards]).tolist()
        self.motor = {b.number: MotorBoardSim(b, physics, ready, self.drives, f) for b, f in zip(boards, firsts)}
        self._data = physics.data
        self.sensor = {s.number: SensorBoardSim(s, sensors) for s in bm.sensors_on_bus(bus_index)}
        self.frames_rejected = 0
        self._recv_all = hasattr(bus, "recv_all")
        self._references = {cp.REF_BASE + n: _ReferenceReader(b) for n, b in self.motor.items()}

    def service(self, now_s: float) -> None:
        """Handle every frame waiting on the bus and send the replies."""
        msgs = self.bus.recv_all() if self._recv_all else _drain(self.bus)
        if not msgs:
            return
        replies: list[can.Message] = []
        references = self._references
        batch = _ReferenceBatch(self.drives, now_s)
        for msg in msgs:
            # A frame that decodes but asks for what the board cannot answer (an encoder group
            # it does not have) is rejected like a malformed one: the board stays silent.
            try:
                reference = references.get(msg.arbitration_id)
                if reference is not None and reference.plain(msg):
                    batch.add(reference.board, reference.targets(msg.data))
                else:
                    batch.flush()  # a command acts after the references before it, as it came
                    replies.extend(self._handle(cp.decode(msg), now_s))
            except cp.CanProtocolError:
                self.frames_rejected += 1
        batch.flush()
        if replies:
            self.bus.send_batch(replies)

    def _handle(self, frame: cp.Frame, now_s: float) -> list[can.Message]:
        if isinstance(frame, cp.ReferenceFrame) and frame.board in self.motor:
            self.motor[frame.board].on_reference(frame.targets, now_s)
        elif isinstance(frame, cp.CommandFrame):
            if frame.board == bm.BROADCAST_BOARD:
                for b in self.motor.values():
                    b.on_command(frame, now_s)
            elif frame.board in self.motor:
                return self.motor[frame.board].on_command(frame, now_s)
        elif isinstance(frame, cp.SensorRequest) and frame.board in self.sensor:
            return self.sensor[frame.board].on_request(frame)
        return []

    def actuate(self, now_s: float) -> None:
        """Drive every joint of the rack's boards at the physics rate."""
        self.drives.actuate(now_s, self._data.ctrl, self._data.qpos)

    def step(self, now_s: float) -> None:
        """Lock-step: one physics tick of servicing the bus and driving the joints."""
        self.service(now_s)
        self.actuate(now_s)


class _ReferenceBatch:
    """The plain reference frames of one service call, applied to the position boards' joints in
    one `_Drives.take_references` pass (the frames of a cycle touch each board once: a board's
    second frame first applies what came before it). Hand boards take theirs at once."""

    def __init__(self, drives: _Drives, now_s: float) -> None:
        self._drives, self._now_s = drives, now_s
        self._boards: list[MotorBoardSim] = []
        self._values: list[float] = []

    def add(self, board: MotorBoardSim, targets: list[float]) -> None:
        if board.is_hand:
            board.on_reference(targets, self._now_s)
            return
        if board in self._boards:
            self.flush()
        board.note_reference(self._now_s)
        self._boards.append(board)
        self._values.extend(targets[: len(board.channels)])

    def flush(self) -> None:
        if not self._boards:
            return
        index = np.concatenate([b.index for b in self._boards])
        self._drives.take_references(index, np.array(self._values), self._now_s)
        self._boards, self._values = [], []


class _ReferenceReader:
    """A motor board's reference frame read straight from its compiled layout: the targets
    `cp.decode` gives (counts / counts-per-rad, or duty percent / 100), without a frame object."""

    def __init__(self, board: MotorBoardSim) -> None:
        self.board = board
        self.layout = layout(cp.REF_BASE + board.board.number)
        self._scale = [100.0 if board.is_hand else ch.counts_per_rad for ch in board.channels]

    def plain(self, msg: can.Message) -> bool:
        """A standard data frame of the layout's length: what the compiled layout reads as is."""
        length = self.layout.length
        return not (msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame) and msg.dlc == length == len(
            msg.data
        )

    def targets(self, data: bytearray) -> list[float]:
        raws = self.layout.unpack(bytes(data))
        return [(-raws[2 * k] if raws[2 * k + 1] else raws[2 * k]) / scale for k, scale in enumerate(self._scale)]


def _drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (msg := bus.recv(timeout=0.0)) is not None:
        out.append(msg)
    return out
