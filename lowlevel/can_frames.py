"""The Hubo CAN protocol's vocabulary: identifiers, command codes and the typed frames, as Hubo-Ach defines them.

What each frame means, never how it is laid out in bytes (`lowlevel.can_dbc`) or coded
(`lowlevel.can_protocol`, `lowlevel.can_decode`). Must not touch a bus, a clock or a simulator.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Final

from lowlevel import board_map as bm
from lowlevel.board_map import BoardLayout, MotorBoard, SensorBoard, SensorKind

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

SENSOR_REQUESTS: Final[dict[SensorKind, frozenset[SensorRequestKind]]] = {
    SensorKind.FT: frozenset({SensorRequestKind.FT, SensorRequestKind.NULL}),
    SensorKind.IMU: frozenset({SensorRequestKind.IMU, SensorRequestKind.NULL}),
    SensorKind.ACCEL: frozenset({SensorRequestKind.ACC, SensorRequestKind.NULL}),
}
NULL_PARAM: Final[dict[SensorKind, int]] = {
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
STATUS_SIGNALS: Final[dict[str, str]] = {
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
INT_STATUS_FIELDS: Final = frozenset({"mode", "home_flag"})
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


def status_blocks(b: MotorBoard) -> int:
    """Status blocks a board reports: one per channel on 1- and 2-channel boards, one for the others."""
    return len(b.joints) if b.layout in (BoardLayout.SINGLE, BoardLayout.DUAL) else 1


def motor_board_of(board: int, where: str) -> MotorBoard:
    """The motor board numbered `board`; CanProtocolError naming `where` if there is none."""
    try:
        return bm.motor_board(board)
    except KeyError as e:
        raise CanProtocolError(f"{where}: {e.args[0]}") from None


def sensor_board_of(board: int, where: str, kind: SensorKind | None = None) -> SensorBoard:
    """The sensor board numbered `board` (of `kind` when given); CanProtocolError naming `where` otherwise."""
    try:
        s = bm.sensor_board(board)
    except KeyError as e:
        raise CanProtocolError(f"{where}: {e.args[0]}") from None
    if kind is not None and s.kind is not kind:
        raise CanProtocolError(f"{where}: board 0x{board:02X} {s.name} is a {s.kind.value} board, not {kind.value}")
    return s
