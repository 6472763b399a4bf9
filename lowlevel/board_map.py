"""The Hubo2+ board table: which motor board drives which joint, on which CAN bus, and the sensor boards.

Also the per-joint drive train (pulleys, harmonic drive, encoder) that turns radians into encoder
counts. Board numbers follow Hubo-Ach's canID.h (JMC0-11 = 0x00-0x0B, EJMC0-5 = 0x20-0x25, sensor
boards 0x30-0x36 with sensor numbers 1-7); the joint-to-board assignment follows Hubo-Ach's
joint.table. The drive-train numbers are MADE UP: plausible values in the spirit of Hubo-Ach's
table, not measured on a robot. This module is plain data and arithmetic: no I/O, no simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Final

from lowlevel.joints import HUBO2PLUS_JOINTS

LOWER_BUS: Final = 0
UPPER_BUS: Final = 1
#: python-can channel names of the two buses (bus index -> name).
BUS_NAMES: Final[tuple[str, str]] = ("hubo-lower", "hubo-upper")

#: Board byte of a command frame addressed to every board on the bus.
BROADCAST_BOARD: Final = 0xFF

#: Hubo-Ach numbers sensor boards 0x30.. and addresses them as "sensor number" = board - 0x2F.
SENSOR_BOARD_BASE: Final = 0x2F


class BoardLayout(Enum):
    """Frame layout of a motor board, fixed by how many channels it drives and how."""

    SINGLE = 1  #: one position-controlled joint (the second reference slot repeats the first)
    DUAL = 2  #: two position-controlled joints
    TRIPLE = 3  #: the neck: three position-controlled joints, 16-bit fields
    HAND = 5  #: five fingers, open-loop PWM (references are duty cycles, not positions)


class SensorKind(Enum):
    FT = "ft"  #: 3-axis force/torque (mx, my, fz)
    IMU = "imu"  #: body IMU (tilt and tilt rate about x and y)
    ACCEL = "accel"  #: foot tilt accelerometer (ax, ay, az)


@dataclass(frozen=True)
class JointDrive:
    """One joint's place on its board and its drive train (counts = rad * counts_per_rad)."""

    joint: str
    board: int
    channel: int
    drive: int  #: motor-side pulley teeth
    driven: int  #: joint-side pulley teeth
    harmonic: int  #: harmonic drive reduction
    encoder_cpr: int  #: encoder counts per motor revolution (after quadrature)

    @property
    def counts_per_rad(self) -> float:
        return self.driven / self.drive * self.harmonic * self.encoder_cpr / (2.0 * math.pi)


@dataclass(frozen=True)
class MotorBoard:
    number: int
    name: str
    bus: int
    joints: tuple[JointDrive, ...]  #: in channel order

    @property
    def layout(self) -> BoardLayout:
        return BoardLayout(len(self.joints))

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.joint for j in self.joints)


@dataclass(frozen=True)
class SensorBoard:
    number: int
    name: str
    kind: SensorKind
    bus: int
    location: str

    @property
    def sensor_no(self) -> int:
        """The number a sensor request and the sensor's reply identifiers use (1-7)."""
        return self.number - SENSOR_BOARD_BASE


# Board number -> (name, bus). Hubo-Ach's split: legs and waist on the lower bus, the rest upper.
_MOTOR_BOARDS: Final[dict[int, tuple[str, int]]] = {
    0x00: ("JMC0", LOWER_BUS),
    0x01: ("JMC1", LOWER_BUS),
    0x02: ("JMC2", LOWER_BUS),
    0x03: ("JMC3", LOWER_BUS),
    0x04: ("JMC4", LOWER_BUS),
    0x05: ("JMC5", LOWER_BUS),
    0x06: ("JMC6", LOWER_BUS),
    0x07: ("JMC7", LOWER_BUS),
    0x23: ("EJMC3", LOWER_BUS),
    0x08: ("JMC8", UPPER_BUS),
    0x09: ("JMC9", UPPER_BUS),
    0x0A: ("JMC10", UPPER_BUS),
    0x0B: ("JMC11", UPPER_BUS),
    0x20: ("EJMC0", UPPER_BUS),
    0x21: ("EJMC1", UPPER_BUS),
    0x22: ("EJMC2", UPPER_BUS),
    0x24: ("EJMC4", UPPER_BUS),
    0x25: ("EJMC5", UPPER_BUS),
}

# The one drive-train table (MADE-UP values). Columns: joint, board, channel, drive, driven,
# harmonic, encoder counts/rev. Limits the frames impose, checked below: 24-bit references and
# 32-bit encoders (JMC), 16-bit references and encoders (neck, fingers) must cover a full turn.
_DRIVE_TABLE: Final[tuple[tuple[str, int, int, int, int, int, int], ...]] = (
    ("RHY", 0x00, 0, 10, 25, 100, 4000),
    ("RHR", 0x00, 1, 20, 32, 160, 4000),
    ("RHP", 0x01, 0, 16, 20, 160, 4000),
    ("RKN", 0x02, 0, 16, 16, 160, 4000),
    ("RAP", 0x03, 0, 10, 25, 100, 4000),
    ("RAR", 0x03, 1, 20, 32, 100, 4000),
    ("LHY", 0x04, 0, 10, 25, 100, 4000),
    ("LHR", 0x04, 1, 20, 32, 160, 4000),
    ("LHP", 0x05, 0, 16, 20, 160, 4000),
    ("LKN", 0x06, 0, 16, 16, 160, 4000),
    ("LAP", 0x07, 0, 10, 25, 100, 4000),
    ("LAR", 0x07, 1, 20, 32, 100, 4000),
    ("WST", 0x23, 0, 10, 25, 100, 4000),
    ("RSP", 0x08, 0, 11, 16, 100, 4000),
    ("RSR", 0x08, 1, 1, 1, 100, 4000),
    ("RSY", 0x09, 0, 1, 1, 100, 4000),
    ("REB", 0x09, 1, 20, 20, 100, 4000),
    ("LSP", 0x0A, 0, 11, 16, 100, 4000),
    ("LSR", 0x0A, 1, 1, 1, 100, 4000),
    ("LSY", 0x0B, 0, 1, 1, 100, 4000),
    ("LEB", 0x0B, 1, 20, 20, 100, 4000),
    ("RWY", 0x20, 0, 1, 1, 100, 4000),
    ("RWP", 0x20, 1, 1, 1, 100, 4000),
    ("LWY", 0x21, 0, 1, 1, 100, 4000),
    ("LWP", 0x21, 1, 1, 1, 100, 4000),
    ("NKY", 0x22, 0, 1, 1, 100, 128),
    ("NK1", 0x22, 1, 1, 1, 100, 128),
    ("NK2", 0x22, 2, 1, 1, 100, 128),
    ("RF1", 0x24, 0, 1, 1, 200, 128),
    ("RF2", 0x24, 1, 1, 1, 200, 128),
    ("RF3", 0x24, 2, 1, 1, 200, 128),
    ("RF4", 0x24, 3, 1, 1, 200, 128),
    ("RF5", 0x24, 4, 1, 1, 200, 128),
    ("LF1", 0x25, 0, 1, 1, 200, 128),
    ("LF2", 0x25, 1, 1, 1, 200, 128),
    ("LF3", 0x25, 2, 1, 1, 200, 128),
    ("LF4", 0x25, 3, 1, 1, 200, 128),
    ("LF5", 0x25, 4, 1, 1, 200, 128),
)

#: Largest |count| each layout's reference and encoder fields can carry.
MAX_REFERENCE_COUNTS: Final[dict[BoardLayout, int]] = {
    BoardLayout.SINGLE: (1 << 23) - 1,
    BoardLayout.DUAL: (1 << 23) - 1,
    BoardLayout.TRIPLE: (1 << 15) - 1,
    BoardLayout.HAND: (1 << 15) - 1,
}
MAX_ENCODER_COUNTS: Final[dict[BoardLayout, int]] = {
    BoardLayout.SINGLE: (1 << 31) - 1,
    BoardLayout.DUAL: (1 << 31) - 1,
    BoardLayout.TRIPLE: (1 << 15) - 1,
    BoardLayout.HAND: (1 << 15) - 1,
}

SENSOR_BOARDS: Final[tuple[SensorBoard, ...]] = (
    SensorBoard(0x30, "RFFT", SensorKind.FT, LOWER_BUS, "right ankle/foot"),
    SensorBoard(0x31, "LFFT", SensorKind.FT, LOWER_BUS, "left ankle/foot"),
    SensorBoard(0x32, "IMU0", SensorKind.IMU, LOWER_BUS, "pelvis, near the centre of mass"),
    SensorBoard(0x33, "RFACC", SensorKind.ACCEL, LOWER_BUS, "right foot"),
    SensorBoard(0x34, "LFACC", SensorKind.ACCEL, LOWER_BUS, "left foot"),
    SensorBoard(0x35, "RHFT", SensorKind.FT, UPPER_BUS, "right wrist/palm"),
    SensorBoard(0x36, "LHFT", SensorKind.FT, UPPER_BUS, "left wrist/palm"),
)


def _build_motor_boards() -> tuple[MotorBoard, ...]:
    drives = [JointDrive(*row) for row in _DRIVE_TABLE]
    by_board: dict[int, list[JointDrive]] = {}
    for d in drives:
        if d.board not in _MOTOR_BOARDS:
            raise ValueError(f"board_map: joint {d.joint} is on unknown board 0x{d.board:02X}")
        by_board.setdefault(d.board, []).append(d)
    boards = []
    for number, (name, bus) in _MOTOR_BOARDS.items():
        joints = tuple(sorted(by_board.get(number, []), key=lambda d: d.channel))
        if [d.channel for d in joints] != list(range(len(joints))):
            raise ValueError(f"board_map: {name} channels must be 0..n-1, got {[d.channel for d in joints]}")
        board = MotorBoard(number, name, bus, joints)
        try:
            layout = board.layout
        except ValueError:
            raise ValueError(f"board_map: {name} drives {len(joints)} joints; a board drives 1, 2, 3 or 5") from None
        for d in joints:
            turn = 2.0 * math.pi * d.counts_per_rad
            if layout is not BoardLayout.HAND and turn > MAX_REFERENCE_COUNTS[layout]:
                raise ValueError(
                    f"board_map: {d.joint}: one turn is {turn:.0f} counts, more than its reference field holds"
                )
            if turn > MAX_ENCODER_COUNTS[layout]:
                raise ValueError(
                    f"board_map: {d.joint}: one turn is {turn:.0f} counts, more than its encoder field holds"
                )
        boards.append(board)
    listed = [d.joint for d in drives]
    if sorted(listed) != sorted(HUBO2PLUS_JOINTS):
        missing = sorted(set(HUBO2PLUS_JOINTS) - set(listed))
        extra = sorted(set(listed) - set(HUBO2PLUS_JOINTS))
        raise ValueError(
            f"board_map: drive table must list each Hubo2+ joint once; missing {missing}, extra or repeated {extra}"
        )
    return tuple(sorted(boards, key=lambda b: b.number))


MOTOR_BOARDS: Final[tuple[MotorBoard, ...]] = _build_motor_boards()
_MOTOR_BY_NUMBER: Final[dict[int, MotorBoard]] = {b.number: b for b in MOTOR_BOARDS}
_SENSOR_BY_NUMBER: Final[dict[int, SensorBoard]] = {s.number: s for s in SENSOR_BOARDS}
_DRIVE_BY_JOINT: Final[dict[str, JointDrive]] = {d.joint: d for b in MOTOR_BOARDS for d in b.joints}


def motor_board(number: int) -> MotorBoard:
    """The motor board with this Hubo-Ach board number; KeyError naming the known boards otherwise."""
    try:
        return _MOTOR_BY_NUMBER[number]
    except KeyError:
        known = ", ".join(f"0x{n:02X} {b.name}" for n, b in _MOTOR_BY_NUMBER.items())
        raise KeyError(f"no motor board {_board_label(number)}; known: {known}") from None


def sensor_board(number: int) -> SensorBoard:
    """The sensor board with this board number (0x30-0x36, not the sensor number 1-7)."""
    try:
        return _SENSOR_BY_NUMBER[number]
    except KeyError:
        known = ", ".join(f"0x{n:02X} {s.name}" for n, s in _SENSOR_BY_NUMBER.items())
        raise KeyError(f"no sensor board {_board_label(number)}; known: {known}") from None


def is_board(number: int) -> bool:
    return number in _MOTOR_BY_NUMBER or number in _SENSOR_BY_NUMBER


def drive_of(joint: str) -> JointDrive:
    """Board, channel and drive train of a Hubo2+ joint; KeyError naming the joint otherwise."""
    try:
        return _DRIVE_BY_JOINT[joint]
    except KeyError:
        raise KeyError(
            f"joint {joint!r} is not driven by any board; driven joints: {', '.join(_DRIVE_BY_JOINT)}"
        ) from None


def boards_on_bus(bus: int) -> tuple[MotorBoard, ...]:
    _check_bus(bus)
    return tuple(b for b in MOTOR_BOARDS if b.bus == bus)


def sensors_on_bus(bus: int) -> tuple[SensorBoard, ...]:
    _check_bus(bus)
    return tuple(s for s in SENSOR_BOARDS if s.bus == bus)


def bus_of_channel(channel: str) -> int:
    """Bus index of a python-can channel name ("hubo-lower" -> 0)."""
    try:
        return BUS_NAMES.index(channel)
    except ValueError:
        raise KeyError(f"unknown Hubo bus {channel!r}; buses: {', '.join(BUS_NAMES)}") from None


def rad_to_counts(joint: str, rad: float) -> int:
    """Encoder counts of a joint angle, rounded to the nearest count; ValueError on NaN or infinity."""
    if not math.isfinite(rad):
        raise ValueError(f"{joint}: angle must be finite, got {rad!r}")
    return round(rad * drive_of(joint).counts_per_rad)


def counts_to_rad(joint: str, counts: int) -> float:
    return counts / drive_of(joint).counts_per_rad


def _board_label(number: object) -> str:
    return f"0x{number:02X}" if isinstance(number, int) and not isinstance(number, bool) else repr(number)


def _check_bus(bus: int) -> None:
    if bus not in (LOWER_BUS, UPPER_BUS):
        raise ValueError(f"bus must be {LOWER_BUS} (lower) or {UPPER_BUS} (upper), got {bus!r}")
