"""The Hubo CAN protocol: typed frames <-> python-can messages, encoded and decoded by cantools from hubo.dbc.

Also the set of frames one 200 Hz hubo-daemon cycle puts on each bus. This module knows frame
layouts only: it must not touch a bus, a clock or a simulator, and must not import MuJoCo.
"""

from __future__ import annotations

import functools
import math
import random
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from enum import IntEnum
from pathlib import Path
from typing import Final

import can
import cantools
from cantools.database.can import Database
from cantools.database.can import Message as DbcMessage

from lowlevel import board_map as bm
from lowlevel.board_map import BoardLayout, MotorBoard, SensorBoard, SensorKind

DBC_PATH: Final = Path(__file__).with_name("hubo.dbc")

COMMAND_ID: Final = 0x01
SENSOR_REQUEST_ID: Final = 0x02
REF_BASE: Final = 0x10
FT_BASE: Final = 0x40
IMU_BASE: Final = 0x50  # IMU and foot accelerometer replies share it, as in Hubo-Ach
ENC_BASE: Final = 0x60
STATUS_BASE: Final = 0x150
CURRENT_BASE: Final = 0x1C0

#: Home flag a homed channel reports (Hubo-Ach HUBO_HOME_OK).
HOME_OK: Final = 6


class CanProtocolError(ValueError):
    """A frame that is not valid Hubo protocol, or values that do not fit a frame."""


class Command(IntEnum):
    """CODE byte of a command frame (0x01); values from Hubo-Ach canID.h, ESTOP is ours."""

    GET_STATUS = 0x02
    GET_ENCODER = 0x03
    GET_CURRENT = 0x04
    SET_ENC_ZERO = 0x06
    SWITCH_DRIVER = 0x0B  # motor power stage on/off
    CTRL_ON = 0x0E
    CTRL_OFF = 0x0F
    HOME = 0x11
    ALARM = 0x82
    BEEP = 0x83
    ESTOP = 0xE5  # drivers off at once, latched until INIT_BOARD
    INIT_BOARD = 0xFA


class SensorRequestKind(IntEnum):
    """REQUEST byte of a sensor request (0x02)."""

    FT = 0x12
    IMU = 0x13
    ACC = 0x22
    NULL = 0x81  # zero the sensor offsets; PARAM says which


#: Commands that carry a PARAM byte (their frames are 3 bytes long, the others 2).
COMMANDS_WITH_PARAM: Final = frozenset(
    {Command.GET_ENCODER, Command.SET_ENC_ZERO, Command.SWITCH_DRIVER, Command.HOME, Command.ALARM, Command.BEEP}
)
#: Commands that may be addressed to BROADCAST_BOARD.
BROADCAST_COMMANDS: Final = frozenset({Command.CTRL_OFF, Command.SWITCH_DRIVER, Command.ESTOP, Command.INIT_BOARD})
NULL_FT: Final = 0x00
NULL_ACC: Final = 0x04

_SENSOR_REQUESTS: Final[dict[SensorKind, frozenset[SensorRequestKind]]] = {
    SensorKind.FT: frozenset({SensorRequestKind.FT, SensorRequestKind.NULL}),
    SensorKind.IMU: frozenset({SensorRequestKind.IMU, SensorRequestKind.NULL}),
    SensorKind.ACCEL: frozenset({SensorRequestKind.ACC, SensorRequestKind.NULL}),
}
_NULL_PARAM: Final[dict[SensorKind, int]] = {
    SensorKind.FT: NULL_FT,
    SensorKind.IMU: NULL_ACC,
    SensorKind.ACCEL: NULL_ACC,
}

#: Hand boards report their five fingers in two encoder replies: group -> channels.
HAND_ENCODER_GROUPS: Final[dict[int, tuple[int, ...]]] = {0: (0, 1, 2), 1: (3, 4)}


@dataclass(frozen=True)
class ReferenceFrame:
    """0x10 + board. targets: rad for position boards, duty in [-1, 1] for hand boards; raw: counts or percent."""

    board: int
    targets: tuple[float, ...]
    raw: tuple[int, ...]


@dataclass(frozen=True)
class CommandFrame:
    board: int  #: motor board number, or BROADCAST_BOARD
    command: Command
    param: int  #: 0 for commands without a parameter


@dataclass(frozen=True)
class SensorRequest:
    board: int  #: sensor board number (0x30-0x36)
    request: SensorRequestKind
    param: int


@dataclass(frozen=True)
class EncoderReply:
    board: int
    group: int  #: hand boards: 0 = fingers 1-3, 1 = fingers 4-5; other boards 0
    joints: tuple[str, ...]
    counts: tuple[int, ...]
    positions: tuple[float, ...]  #: rad


@dataclass(frozen=True)
class ChannelStatus:
    """Status flags of one channel (or of a whole 3- or 5-channel board), Hubo-Ach's bit layout."""

    driver_on: bool = False
    ctrl_on: bool = False
    mode: int = 0  #: 0 position control, 1 current control
    limit_switch: bool = False
    home_flag: int = 0  #: HOME_OK when homed
    jam: bool = False
    pwm_saturated: bool = False
    big_error: bool = False
    enc_error: bool = False
    driver_fault: bool = False
    motor_fail_a: bool = False
    motor_fail_b: bool = False
    pos_min_error: bool = False
    pos_max_error: bool = False
    vel_error: bool = False
    acc_error: bool = False
    temp_error: bool = False
    estop: bool = False  #: e-stop latched (ours)

    @property
    def homed(self) -> bool:
        return self.home_flag == HOME_OK

    @property
    def has_error(self) -> bool:
        return any(getattr(self, f) for f in _ERROR_FLAGS)


@dataclass(frozen=True)
class StatusReply:
    board: int
    channels: tuple[ChannelStatus, ...]  #: one per channel, or one for a 3- or 5-channel board


@dataclass(frozen=True)
class CurrentReply:
    board: int
    currents: tuple[float, ...]  #: A, per channel
    temperature: float | None  #: degC; None for boards without a temperature sensor


@dataclass(frozen=True)
class FTReply:
    board: int
    mx: float  #: N.m
    my: float  #: N.m
    fz: float  #: N


@dataclass(frozen=True)
class IMUReply:
    board: int
    tilt_x: float  #: rad
    tilt_y: float  #: rad
    rate_x: float  #: rad/s
    rate_y: float  #: rad/s


@dataclass(frozen=True)
class AccelReply:
    board: int
    ax: float  #: m/s^2
    ay: float
    az: float


Frame = (
    ReferenceFrame
    | CommandFrame
    | SensorRequest
    | EncoderReply
    | StatusReply
    | CurrentReply
    | FTReply
    | IMUReply
    | AccelReply
)

# ChannelStatus field -> DBC signal name (without the channel digit).
_STATUS_SIGNALS: Final[dict[str, str]] = {
    "driver_on": "DRIVER_ON",
    "ctrl_on": "CTRL_ON",
    "mode": "MODE",
    "limit_switch": "LIMIT",
    "home_flag": "HOME",
    "jam": "JAM",
    "pwm_saturated": "PWM_SAT",
    "big_error": "BIG_ERR",
    "enc_error": "ENC_ERR",
    "driver_fault": "DRV_FAULT",
    "motor_fail_a": "MOTOR_FAIL_A",
    "motor_fail_b": "MOTOR_FAIL_B",
    "pos_min_error": "POS_MIN_ERR",
    "pos_max_error": "POS_MAX_ERR",
    "vel_error": "VEL_ERR",
    "acc_error": "ACC_ERR",
    "temp_error": "TEMP_ERR",
    "estop": "ESTOP",
}
_INT_STATUS_FIELDS: Final = frozenset({"mode", "home_flag"})
_ERROR_FLAGS: Final = (
    "jam",
    "pwm_saturated",
    "big_error",
    "enc_error",
    "driver_fault",
    "motor_fail_a",
    "motor_fail_b",
    "pos_min_error",
    "pos_max_error",
    "vel_error",
    "acc_error",
    "temp_error",
)


@dataclass(frozen=True)
class _Route:
    """What an identifier carries: the frame kind, the board it belongs to and its DBC message."""

    kind: str
    board: int
    message: DbcMessage


def _expected_routes() -> dict[int, tuple[str, int, str]]:
    """id -> (kind, board, DBC message name), from the board table: the DBC must define exactly these."""
    routes: dict[int, tuple[str, int, str]] = {
        COMMAND_ID: ("command", bm.BROADCAST_BOARD, "CMD"),
        SENSOR_REQUEST_ID: ("sensor_request", bm.BROADCAST_BOARD, "SENSOR_REQ"),
    }
    for b in bm.MOTOR_BOARDS:
        routes[REF_BASE + b.number] = ("reference", b.number, f"REF_{b.name}")
        routes[ENC_BASE + b.number] = ("encoder", b.number, f"ENC_{b.name}")
        routes[STATUS_BASE + b.number] = ("status", b.number, f"STATUS_{b.name}")
        routes[CURRENT_BASE + b.number] = ("current", b.number, f"CURRENT_{b.name}")
    for s in bm.SENSOR_BOARDS:
        base, prefix = {
            SensorKind.FT: (FT_BASE, "FT"),
            SensorKind.IMU: (IMU_BASE, "IMU"),
            SensorKind.ACCEL: (IMU_BASE, "ACC"),
        }[s.kind]
        routes[base + s.sensor_no] = (s.kind.value, s.number, f"{prefix}_{s.name}")
    return routes


@functools.cache
def database() -> Database:
    """hubo.dbc, loaded once (strict: overlapping signals or bad lengths fail here)."""
    return cantools.database.load_file(DBC_PATH, strict=True)


@functools.cache
def _routes() -> dict[int, _Route]:
    db = database()
    expected = _expected_routes()
    defined = {m.frame_id: m for m in db.messages}
    if set(defined) != set(expected):
        missing = sorted(f"0x{i:03X}" for i in set(expected) - set(defined))
        extra = sorted(f"0x{i:03X}" for i in set(defined) - set(expected))
        raise CanProtocolError(f"{DBC_PATH}: does not match the board table; missing {missing}, unexpected {extra}")
    routes = {}
    for frame_id, (kind, board, name) in expected.items():
        message = defined[frame_id]
        if message.name != name:
            raise CanProtocolError(f"{DBC_PATH}: 0x{frame_id:03X} is {message.name}, expected {name}")
        routes[frame_id] = _Route(kind, board, message)
    return routes


def _dbc_message(frame_id: int) -> DbcMessage:
    return _routes()[frame_id].message


# --- encoding -------------------------------------------------------------------------------------


def _encode(frame_id: int, values: Mapping[str, float], length: int | None = None) -> can.Message:
    """Check every value against its DBC range, then encode; errors name the message, signal and range."""
    return _message(frame_id, _encode_values(frame_id, values, length))


def _encode_values(frame_id: int, values: Mapping[str, float], length: int | None = None) -> bytes:
    return _encode_payload(frame_id, tuple(sorted(values.items())), length)


_new_message = can.Message.__new__


def _message(frame_id: int, data: bytes) -> can.Message:
    """can.Message(arbitration_id=frame_id, data=data, is_extended_id=False), field by field: a
    cycle builds dozens of frames and python-can's keyword constructor is most of their cost."""
    msg = _new_message(can.Message)
    msg.timestamp = 0.0
    msg.arbitration_id = frame_id
    msg.is_extended_id = False
    msg.is_remote_frame = False
    msg.is_error_frame = False
    msg.channel = None
    msg.is_fd = False
    msg.is_rx = True
    msg.bitrate_switch = False
    msg.error_state_indicator = False
    msg.data = bytearray(data)
    msg.dlc = len(data)
    return msg


@functools.lru_cache(maxsize=8192)
def _encode_payload(frame_id: int, items: tuple[tuple[str, float], ...], length: int | None) -> bytes:
    # A cycle's polls, references and encoder replies repeat value for value while the robot holds
    # still, so most encodes are cache hits; an error raised here is not cached.
    values = dict(items)
    message = _dbc_message(frame_id)
    for signal in message.signals:
        if signal.name not in values:
            continue
        value = values[signal.name]
        if not math.isfinite(value):
            raise CanProtocolError(f"{message.name}: {signal.name} must be finite, got {value!r}")
        if (signal.minimum is not None and value < signal.minimum) or (
            signal.maximum is not None and value > signal.maximum
        ):
            raise CanProtocolError(
                f"{message.name}: {signal.name} = {value!r} outside [{signal.minimum}, {signal.maximum}] {signal.unit or ''}".rstrip()
            )
    # strict=False: the loop above already checked every value against the same DBC ranges,
    # with messages that name the signal; cantools' own check would only repeat it.
    data = message.encode(values, scaling=True, padding=False, strict=False)
    return bytes(data[:length] if length is not None else data)


def signal_limits(frame_id: int) -> dict[str, tuple[float, float]]:
    """The DBC range of every signal of a frame: what a sensor saturates at."""
    message = _dbc_message(frame_id)
    return {
        sig.name: (sig.minimum, sig.maximum)
        for sig in message.signals
        if sig.minimum is not None and sig.maximum is not None
    }


def _counts(b: MotorBoard, angles: Sequence[float], limit: int, where: str) -> list[int]:
    """Encoder counts of a board's channel angles (rad), each within the frame field's +-limit."""
    counts = []
    for drive, rad in zip(b.joints, angles):
        try:
            c = bm.rad_to_counts(drive.joint, rad)
        except ValueError as e:
            raise CanProtocolError(f"{where}: {b.name} {e}") from None
        if abs(c) > limit:
            raise CanProtocolError(
                f"{where}: {b.name} {drive.joint}: {rad!r} rad is {c} counts, beyond the field's +-{limit}"
            )
        counts.append(c)
    return counts


def _sign_magnitude(prefix: str, value: int) -> dict[str, int]:
    return {f"{prefix}_MAG": abs(value), f"{prefix}_NEG": int(value < 0)}


def reference_frame(board: int, targets: Sequence[float]) -> can.Message:
    """The reference frame of one motor board: one target per channel, in channel order.

    Position boards take joint angles in rad; hand boards take PWM duty cycles in [-1, 1]
    (Hubo2+ fingers are open-loop PWM, as in Hubo-Ach).
    """
    payload = _reference_payload(board, tuple(targets))  # validates the board before its identifier is formed
    return _message(REF_BASE + board, payload)


# A held posture sends the same targets cycle after cycle, and a standing robot's encoders read the
# same counts: whole payloads are cached by their inputs (errors are raised again, never cached).
@functools.lru_cache(maxsize=4096)
def _reference_payload(board: int, targets: tuple[float, ...]) -> bytes:
    b = _motor_board(board, "reference_frame")
    if len(targets) != len(b.joints):
        raise CanProtocolError(
            f"reference_frame: {b.name} drives {len(b.joints)} joints {b.joint_names}, got {len(targets)} targets"
        )
    values: dict[str, int] = {}
    if b.layout is BoardLayout.HAND:
        for k, (joint, duty) in enumerate(zip(b.joint_names, targets)):
            if not (math.isfinite(duty) and -1.0 <= duty <= 1.0):
                raise CanProtocolError(f"reference_frame: {b.name} {joint}: duty must be in [-1, 1], got {duty!r}")
            values |= _sign_magnitude(f"DUTY{k}", round(duty * 100.0))
        return _encode_values(REF_BASE + board, values)
    counts = _counts(b, targets, bm.MAX_REFERENCE_COUNTS[b.layout], "reference_frame")
    if b.layout is BoardLayout.SINGLE:
        counts.append(counts[0])  # Hubo-Ach fills the unused slot with the same target
    for k, c in enumerate(counts):
        values |= _sign_magnitude(f"REF{k}", c)
    return _encode_values(REF_BASE + board, values)


def command_frame(board: int, command: Command, param: int = 0) -> can.Message:
    """A command to one motor board (or BROADCAST_BOARD for the commands that allow it)."""
    try:
        command = Command(command)
    except ValueError:
        raise CanProtocolError(
            f"command_frame: unknown command code {command!r}; known: {[c.name for c in Command]}"
        ) from None
    if board == bm.BROADCAST_BOARD:
        if command not in BROADCAST_COMMANDS:
            raise CanProtocolError(
                f"command_frame: {command.name} cannot be broadcast; only {sorted(c.name for c in BROADCAST_COMMANDS)}"
            )
    else:
        _motor_board(board, "command_frame")
    has_param = command in COMMANDS_WITH_PARAM
    if not has_param and param != 0:
        raise CanProtocolError(f"command_frame: {command.name} takes no parameter, got {param!r}")
    if has_param:
        _check_command_param(board, command, param)
    return _encode(COMMAND_ID, {"BOARD": board, "CODE": int(command), "PARAM": param}, length=3 if has_param else 2)


def _check_command_param(board: int, command: Command, param: int) -> None:
    if not isinstance(param, int) or not 0 <= param <= 255:
        raise CanProtocolError(f"command_frame: {command.name} parameter must be an int 0-255, got {param!r}")
    if board == bm.BROADCAST_BOARD:
        if command is Command.SWITCH_DRIVER and param not in (0, 1):
            raise CanProtocolError(f"command_frame: SWITCH_DRIVER parameter is 1 (on) or 0 (off), got {param}")
        return
    b = bm.motor_board(board)
    if command is Command.GET_ENCODER:
        groups = tuple(HAND_ENCODER_GROUPS) if b.layout is BoardLayout.HAND else (0,)
        if param not in groups:
            raise CanProtocolError(
                f"command_frame: GET_ENCODER group for {b.name} must be one of {groups}, got {param}"
            )
    elif command in (Command.SET_ENC_ZERO, Command.HOME):
        if param == 0 or param >> len(b.joints):
            raise CanProtocolError(
                f"command_frame: {command.name} channel mask for {b.name} ({len(b.joints)} channels) must be 1-{(1 << len(b.joints)) - 1}, got {param}"
            )
    elif command is Command.SWITCH_DRIVER and param not in (0, 1):
        raise CanProtocolError(f"command_frame: SWITCH_DRIVER parameter is 1 (on) or 0 (off), got {param}")
    elif command is Command.ALARM and param > 4:
        raise CanProtocolError(f"command_frame: ALARM sound must be 0-4, got {param}")


def sensor_request(board: int, request: SensorRequestKind, param: int | None = None) -> can.Message:
    """A request to a sensor board (board number 0x30-0x36). NULL defaults to the sensor's own offsets."""
    s = _sensor_board(board, "sensor_request")
    try:
        request = SensorRequestKind(request)
    except ValueError:
        raise CanProtocolError(
            f"sensor_request: unknown request {request!r}; known: {[r.name for r in SensorRequestKind]}"
        ) from None
    if request not in _SENSOR_REQUESTS[s.kind]:
        allowed = sorted(r.name for r in _SENSOR_REQUESTS[s.kind])
        raise CanProtocolError(
            f"sensor_request: {s.name} is a {s.kind.value} board; it answers {allowed}, not {request.name}"
        )
    if request is SensorRequestKind.NULL:
        param = _NULL_PARAM[s.kind] if param is None else param
        if param != _NULL_PARAM[s.kind]:
            raise CanProtocolError(
                f"sensor_request: NULL parameter for {s.name} must be {_NULL_PARAM[s.kind]}, got {param!r}"
            )
        return _encode(SENSOR_REQUEST_ID, {"SENSOR": s.sensor_no, "REQUEST": int(request), "PARAM": param}, length=3)
    if param not in (None, 0):
        raise CanProtocolError(f"sensor_request: {request.name} takes no parameter, got {param!r}")
    return _encode(SENSOR_REQUEST_ID, {"SENSOR": s.sensor_no, "REQUEST": int(request), "PARAM": 0}, length=2)


def encoder_reply(board: int, positions: Sequence[float], group: int = 0) -> can.Message:
    """A board's answer to GET_ENCODER; positions of all its channels in rad (a hand board sends `group`)."""
    payload = _encoder_payload(board, tuple(positions), group)  # validates the board before its identifier is formed
    return _message(ENC_BASE + board, payload)


@functools.lru_cache(maxsize=4096)
def _encoder_payload(board: int, positions: tuple[float, ...], group: int) -> bytes:
    b = _motor_board(board, "encoder_reply")
    if len(positions) != len(b.joints):
        raise CanProtocolError(f"encoder_reply: {b.name} has {len(b.joints)} channels, got {len(positions)} positions")
    counts = _counts(b, positions, bm.MAX_ENCODER_COUNTS[b.layout], "encoder_reply")
    if b.layout is BoardLayout.HAND:
        if group not in HAND_ENCODER_GROUPS:
            raise CanProtocolError(
                f"encoder_reply: {b.name} group must be one of {tuple(HAND_ENCODER_GROUPS)}, got {group!r}"
            )
        values = {"GROUP": group} | {f"ENC{k}": counts[k] for k in HAND_ENCODER_GROUPS[group]}
    elif group != 0:
        raise CanProtocolError(f"encoder_reply: {b.name} has no encoder group {group!r}")
    else:
        values = {f"ENC{k}": c for k, c in enumerate(counts)}
    return _encode_values(ENC_BASE + board, values)


def status_reply(board: int, channels: Sequence[ChannelStatus]) -> can.Message:
    """A board's answer to GET_STATUS: one ChannelStatus per channel (one for a 3- or 5-channel board)."""
    payload = _status_payload(board, tuple(channels))  # validates the board before its identifier is formed
    return _message(STATUS_BASE + board, payload)


@functools.lru_cache(maxsize=1024)
def _status_payload(board: int, channels: tuple[ChannelStatus, ...]) -> bytes:
    b = _motor_board(board, "status_reply")
    blocks = _status_blocks(b)
    if len(channels) != blocks:
        raise CanProtocolError(f"status_reply: {b.name} reports {blocks} status block(s), got {len(channels)}")
    values: dict[str, int] = {}
    for k, ch in enumerate(channels):
        for attr, signal in _STATUS_SIGNALS.items():
            values[f"{signal}{k}"] = int(getattr(ch, attr))
    return _encode_values(STATUS_BASE + board, values)


def current_reply(board: int, currents: Sequence[float], temperature: float | None = None) -> can.Message:
    """A board's answer to GET_CURRENT (A per channel; temperature only on 1- and 2-channel boards)."""
    b = _motor_board(board, "current_reply")
    if len(currents) != len(b.joints):
        raise CanProtocolError(f"current_reply: {b.name} has {len(b.joints)} channels, got {len(currents)} currents")
    has_temp = b.layout in (BoardLayout.SINGLE, BoardLayout.DUAL)
    if has_temp and temperature is None:
        raise CanProtocolError(f"current_reply: {b.name} reports a temperature; pass temperature=")
    if not has_temp and temperature is not None:
        raise CanProtocolError(f"current_reply: {b.name} has no temperature sensor")
    values = {f"CUR{k}": c for k, c in enumerate(currents)}
    if has_temp:
        values["TEMP"] = temperature
    return _encode(CURRENT_BASE + board, values)


def ft_reply(board: int, mx: float, my: float, fz: float) -> can.Message:
    s = _sensor_board(board, "ft_reply", SensorKind.FT)
    return _encode(FT_BASE + s.sensor_no, {"MX": mx, "MY": my, "FZ": fz})


def imu_reply(board: int, tilt_x: float, tilt_y: float, rate_x: float, rate_y: float) -> can.Message:
    s = _sensor_board(board, "imu_reply", SensorKind.IMU)
    return _encode(IMU_BASE + s.sensor_no, {"TILT_X": tilt_x, "TILT_Y": tilt_y, "RATE_X": rate_x, "RATE_Y": rate_y})


def accel_reply(board: int, ax: float, ay: float, az: float) -> can.Message:
    s = _sensor_board(board, "accel_reply", SensorKind.ACCEL)
    return _encode(IMU_BASE + s.sensor_no, {"AX": ax, "AY": ay, "AZ": az})


# --- decoding -------------------------------------------------------------------------------------


def decode(msg: can.Message) -> Frame:
    """Decode any Hubo frame; CanProtocolError names the identifier and what is wrong with it."""
    if msg.is_error_frame:
        raise CanProtocolError("decode: error frame, not a Hubo frame")
    if msg.is_extended_id:
        raise CanProtocolError(
            f"decode: 0x{msg.arbitration_id:08X} is a 29-bit identifier; the Hubo protocol is CAN 2.0A"
        )
    if msg.is_remote_frame:
        raise CanProtocolError(f"decode: 0x{msg.arbitration_id:03X} is a remote frame; the Hubo protocol uses none")
    return _decode_payload(msg.arbitration_id, bytes(msg.data[: msg.dlc]))


@functools.lru_cache(maxsize=8192)
def _decode_payload(arbitration_id: int, data: bytes) -> Frame:
    # Frames are immutable and most of a cycle's frames (polls, a standing robot's references and
    # encoders) repeat byte for byte, so a cache of decoded payloads saves most of cantools' work.
    route = _routes().get(arbitration_id)
    if route is None:
        raise CanProtocolError(f"decode: unknown Hubo CAN identifier 0x{arbitration_id:03X}")
    name = route.message.name
    if route.kind in ("command", "sensor_request"):
        if len(data) not in (2, 3):
            raise CanProtocolError(f"decode: {name} (0x{arbitration_id:03X}) needs DLC 2 or 3, got {len(data)}")
    elif len(data) != route.message.length:
        raise CanProtocolError(
            f"decode: {name} (0x{arbitration_id:03X}) needs DLC {route.message.length}, got {len(data)}"
        )
    try:
        v = route.message.decode(data, decode_choices=False, scaling=True, allow_truncated=True)
    except cantools.database.DecodeError as e:
        raise CanProtocolError(f"decode: {name} (0x{arbitration_id:03X}): {e}") from None
    return _DECODERS[route.kind](route.board, v, len(data))


def _from_sign_magnitude(values: Mapping[str, float], prefix: str) -> int:
    magnitude = int(values[f"{prefix}_MAG"])
    return -magnitude if values[f"{prefix}_NEG"] else magnitude


def _decode_reference(board: int, v: Mapping[str, float], _dlc: int) -> ReferenceFrame:
    b = bm.motor_board(board)
    if b.layout is BoardLayout.HAND:
        raw = tuple(_from_sign_magnitude(v, f"DUTY{k}") for k in range(5))
        return ReferenceFrame(board, tuple(r / 100.0 for r in raw), raw)
    raw = tuple(_from_sign_magnitude(v, f"REF{k}") for k in range(len(b.joints)))
    return ReferenceFrame(board, tuple(bm.counts_to_rad(j, c) for j, c in zip(b.joint_names, raw)), raw)


def _decode_command(_board: int, v: Mapping[str, float], dlc: int) -> CommandFrame:
    board, code = int(v["BOARD"]), int(v["CODE"])
    try:
        command = Command(code)
    except ValueError:
        raise CanProtocolError(f"decode: CMD (0x001): unknown command code 0x{code:02X}") from None
    expected = 3 if command in COMMANDS_WITH_PARAM else 2
    if dlc != expected:
        raise CanProtocolError(f"decode: CMD (0x001) {command.name} needs DLC {expected}, got {dlc}")
    if board != bm.BROADCAST_BOARD and board not in {b.number for b in bm.MOTOR_BOARDS}:
        raise CanProtocolError(f"decode: CMD (0x001) addressed to unknown board 0x{board:02X}")
    return CommandFrame(board, command, int(v.get("PARAM", 0)))


def _decode_sensor_request(_board: int, v: Mapping[str, float], dlc: int) -> SensorRequest:
    sensor_no, code = int(v["SENSOR"]), int(v["REQUEST"])
    try:
        request = SensorRequestKind(code)
    except ValueError:
        raise CanProtocolError(f"decode: SENSOR_REQ (0x002): unknown request 0x{code:02X}") from None
    expected = 3 if request is SensorRequestKind.NULL else 2
    if dlc != expected:
        raise CanProtocolError(f"decode: SENSOR_REQ (0x002) {request.name} needs DLC {expected}, got {dlc}")
    number = bm.SENSOR_BOARD_BASE + sensor_no
    if not any(s.number == number for s in bm.SENSOR_BOARDS):
        raise CanProtocolError(f"decode: SENSOR_REQ (0x002) addressed to unknown sensor number {sensor_no}")
    return SensorRequest(number, request, int(v.get("PARAM", 0)))


def _decode_encoder(board: int, v: Mapping[str, float], _dlc: int) -> EncoderReply:
    b = bm.motor_board(board)
    group = int(v.get("GROUP", 0))
    channels = HAND_ENCODER_GROUPS[group] if b.layout is BoardLayout.HAND else tuple(range(len(b.joints)))
    joints = tuple(b.joint_names[k] for k in channels)
    counts = tuple(int(v[f"ENC{k}"]) for k in channels)
    return EncoderReply(board, group, joints, counts, tuple(bm.counts_to_rad(j, c) for j, c in zip(joints, counts)))


def _decode_status(board: int, v: Mapping[str, float], _dlc: int) -> StatusReply:
    b = bm.motor_board(board)
    channels = []
    for k in range(_status_blocks(b)):
        kw = {}
        for f in fields(ChannelStatus):
            raw = int(v[f"{_STATUS_SIGNALS[f.name]}{k}"])
            kw[f.name] = raw if f.name in _INT_STATUS_FIELDS else bool(raw)
        channels.append(ChannelStatus(**kw))
    return StatusReply(board, tuple(channels))


def _decode_current(board: int, v: Mapping[str, float], _dlc: int) -> CurrentReply:
    b = bm.motor_board(board)
    currents = tuple(float(v[f"CUR{k}"]) for k in range(len(b.joints)))
    return CurrentReply(board, currents, float(v["TEMP"]) if "TEMP" in v else None)


def _decode_ft(board: int, v: Mapping[str, float], _dlc: int) -> FTReply:
    return FTReply(board, float(v["MX"]), float(v["MY"]), float(v["FZ"]))


def _decode_imu(board: int, v: Mapping[str, float], _dlc: int) -> IMUReply:
    return IMUReply(board, float(v["TILT_X"]), float(v["TILT_Y"]), float(v["RATE_X"]), float(v["RATE_Y"]))


def _decode_accel(board: int, v: Mapping[str, float], _dlc: int) -> AccelReply:
    return AccelReply(board, float(v["AX"]), float(v["AY"]), float(v["AZ"]))


_DECODERS: Final = {
    "reference": _decode_reference,
    "command": _decode_command,
    "sensor_request": _decode_sensor_request,
    "encoder": _decode_encoder,
    "status": _decode_status,
    "current": _decode_current,
    SensorKind.FT.value: _decode_ft,
    SensorKind.IMU.value: _decode_imu,
    SensorKind.ACCEL.value: _decode_accel,
}


def board_of_frame(arbitration_id: int, data: bytes) -> int | None:
    """The board a frame comes from or goes to; None for broadcasts and identifiers outside the protocol."""
    if arbitration_id == COMMAND_ID:
        return data[0] if data and bm.is_board(data[0]) else None
    if arbitration_id == SENSOR_REQUEST_ID:
        number = bm.SENSOR_BOARD_BASE + data[0] if data else -1
        return number if bm.is_board(number) else None
    route = _routes().get(arbitration_id)
    return route.board if route is not None else None


# --- the daemon's cycle ---------------------------------------------------------------------------


def frame_set_per_cycle(cycle: int = 0, seed: int = 0) -> dict[int, tuple[can.Message, ...]]:
    """Every frame one 200 Hz hubo-daemon cycle puts on each bus, in the order the daemon runs them.

    Per bus, as Hubo-Ach's loop does: one reference per motor board; per board an encoder
    request and its reply (hand boards: two of each); per FT, accelerometer and IMU board a
    request and its reply; one status request and reply, round-robin over the bus's boards by
    `cycle` (Hubo-Ach polls one board per cycle; its bug that only two boards are ever polled is
    not reproduced). Payloads are a plausible standing robot drawn from `seed`, so that bit
    stuffing is representative. Frames the daemon sends have is_rx False, replies is_rx True.
    """
    out: dict[int, tuple[can.Message, ...]] = {}
    for bus in (bm.LOWER_BUS, bm.UPPER_BUS):
        rng = random.Random(f"hubo-cycle:{seed}:{bus}:{cycle}")
        frames: list[can.Message] = []
        boards = bm.boards_on_bus(bus)
        pose = {b.number: [rng.uniform(-0.5, 0.5) for _ in b.joints] for b in boards}
        for b in boards:
            frames.append(_tx(reference_frame(b.number, pose[b.number])))
        for b in boards:
            if b.layout is BoardLayout.HAND:  # fingers are duty-driven: any position in their range
                measured = [rng.uniform(0.0, 1.2) for _ in b.joints]
            else:  # position boards track their reference within a couple of mrad
                measured = [t + rng.gauss(0.0, 0.002) for t in pose[b.number]]
            for group in HAND_ENCODER_GROUPS if b.layout is BoardLayout.HAND else (0,):
                frames.append(_tx(command_frame(b.number, Command.GET_ENCODER, group)))
                frames.append(_rx(encoder_reply(b.number, measured, group)))
        for s in bm.sensors_on_bus(bus):
            frames.extend(_sensor_exchange(s, rng))
        polled = boards[cycle % len(boards)]
        frames.append(_tx(command_frame(polled.number, Command.GET_STATUS)))
        healthy = ChannelStatus(driver_on=True, ctrl_on=True, home_flag=HOME_OK)
        frames.append(_rx(status_reply(polled.number, [healthy] * _status_blocks(polled))))
        for msg in frames:
            msg.channel = bm.BUS_NAMES[bus]
        out[bus] = tuple(frames)
    return out


def _sensor_exchange(s: SensorBoard, rng: random.Random) -> tuple[can.Message, can.Message]:
    if s.kind is SensorKind.FT:
        foot = s.location.endswith("foot")
        fz = rng.gauss(190.0, 15.0) if foot else rng.gauss(5.0, 1.0)
        reply = ft_reply(s.number, rng.gauss(0.0, 3.0), rng.gauss(0.0, 3.0), fz)
        return _tx(sensor_request(s.number, SensorRequestKind.FT)), _rx(reply)
    if s.kind is SensorKind.IMU:
        reply = imu_reply(
            s.number, rng.gauss(0.0, 0.01), rng.gauss(0.0, 0.01), rng.gauss(0.0, 0.05), rng.gauss(0.0, 0.05)
        )
        return _tx(sensor_request(s.number, SensorRequestKind.IMU)), _rx(reply)
    reply = accel_reply(s.number, rng.gauss(0.0, 0.1), rng.gauss(0.0, 0.1), rng.gauss(9.81, 0.1))
    return _tx(sensor_request(s.number, SensorRequestKind.ACC)), _rx(reply)


def _tx(msg: can.Message) -> can.Message:
    msg.is_rx = False
    return msg


def _rx(msg: can.Message) -> can.Message:
    msg.is_rx = True
    return msg


def _status_blocks(b: MotorBoard) -> int:
    return len(b.joints) if b.layout in (BoardLayout.SINGLE, BoardLayout.DUAL) else 1


def _motor_board(board: int, where: str) -> MotorBoard:
    try:
        return bm.motor_board(board)
    except KeyError as e:
        raise CanProtocolError(f"{where}: {e.args[0]}") from None


def _sensor_board(board: int, where: str, kind: SensorKind | None = None) -> SensorBoard:
    try:
        s = bm.sensor_board(board)
    except KeyError as e:
        raise CanProtocolError(f"{where}: {e.args[0]}") from None
    if kind is not None and s.kind is not kind:
        raise CanProtocolError(f"{where}: board 0x{board:02X} {s.name} is a {s.kind.value} board, not {kind.value}")
    return s
