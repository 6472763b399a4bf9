"""Fixed binary layouts of the Hubo-Ach channel messages: hubo-ref, hubo-state, hubo-board-cmd.

Each layout is a little-endian, C-aligned numpy structured dtype; its size and every field
offset are pinned by tests, so a writer and a reader built from different checkouts either
agree byte for byte or fail the size check. This module only describes bytes: it must not
open channels, talk to the bus, or import the simulator.

Every message starts with `seq` (the sender's message counter, from 1) and `time` (the
sender's clock in seconds: simulated time in lock-step, `time.monotonic()` in real time).
Per-joint arrays are indexed by Hubo-Ach slot (`lowlevel.joints.JOINT_SLOTS`).
"""

from __future__ import annotations

import enum
import math
from types import MappingProxyType
from typing import Final

import numpy as np

from lowlevel.joints import HUBO_JOINT_COUNT, SLOT_NAMES

HUBO_REF: Final = "hubo-ref"
HUBO_STATE: Final = "hubo-state"
HUBO_BOARD_CMD: Final = "hubo-board-cmd"


class MessageError(ValueError):
    """Bytes or an array that are not a valid message of the expected layout."""


class RefMode(enum.IntEnum):
    """How the daemon turns a joint's `ref` into the motor board's reference (hubo-ach)."""

    REF_FILTER = 0
    """Low-pass toward `ref`: f <- ((L - 1) f + ref) / L, L = 40 (about 0.2 s at 200 Hz)."""
    REF = 1
    """Send `ref` unfiltered."""
    COMPLIANT = 2
    """Follow the measured position (the joint is back-drivable)."""
    ENC_FILTER = 3
    """Low-pass toward `ref` starting from the measured position."""


REF_FILTER: Final = RefMode.REF_FILTER
REF: Final = RefMode.REF
COMPLIANT: Final = RefMode.COMPLIANT
ENC_FILTER: Final = RefMode.ENC_FILTER


class JointStatus(enum.IntFlag):
    """Bits of `hubo-state` `joint.status`, as the motor boards report them."""

    DRIVER_ON = 1 << 0
    """The motor driver (H-bridge) is powered."""
    CTRL_ON = 1 << 1
    """The board's position control loop is running."""
    MODE = 1 << 2
    """The board runs the joint in its second (PWM / compliant) control mode."""
    LIMIT_SWITCH = 1 << 3
    """The joint's limit switch is pressed."""
    HOME_FLAG = 1 << 4
    """The joint has been homed since power-up."""
    JAM = 1 << 5
    """The motor is stalled (current without motion)."""
    PWM_SATURATED = 1 << 6
    """The PWM duty is at its limit."""
    BIG_ERROR = 1 << 7
    """Position error above the board's threshold."""
    ENC_ERROR = 1 << 8
    """Encoder reading failed or jumped."""
    DRIVER_FAULT = 1 << 9
    """The driver chip reports a fault."""
    MOTOR_FAIL = 1 << 10
    """Motor open or short circuit."""
    POS_ERR = 1 << 11
    """Reference outside the joint's position limits."""
    VEL_ERR = 1 << 12
    """Reference step above the velocity limit."""
    ACC_ERR = 1 << 13
    """Reference change above the acceleration limit."""
    TEMP_ERR = 1 << 14
    """Motor or board over temperature."""


class BoardCommand(enum.IntEnum):
    """`hubo-board-cmd` commands (the hubo-ach console's). 0 is deliberately not a command,
    so an all-zero message is rejected instead of homing the waist."""

    HOME = 1
    """Home one joint (runs for several seconds; confirm with HOME_FLAG)."""
    HOME_ALL = 2
    """Home every joint."""
    CTRL_ON = 3
    """Start position control on one joint (refused unless it is active and homed)."""
    CTRL_OFF = 4
    """Stop position control on one joint."""
    CTRL_ALL = 5
    """Start position control on every active, homed joint."""
    CTRL_OFF_ALL = 6
    """Stop position control on every joint."""
    INIT = 7
    """Initialise one joint's board (load parameters, clear faults)."""
    INIT_ALL = 8
    """Initialise every board."""
    RESET = 9
    """Reset one joint's board."""
    ZERO = 10
    """Take one joint's present position as its encoder zero."""
    ESTOP = 11
    """Switch every driver off now."""
    BEEP = 12
    """Sound one board's buzzer for `param[0]` seconds."""
    SET_GAINS = 13
    """Set one joint's position gains: `param[0..2]` = kp, ki, kd."""


#: `joint` value of commands that act on the whole robot.
ALL_JOINTS: Final = -1

#: Commands that need a joint slot; all others need `joint == ALL_JOINTS`.
PER_JOINT_COMMANDS: Final = frozenset(
    {
        BoardCommand.HOME,
        BoardCommand.CTRL_ON,
        BoardCommand.CTRL_OFF,
        BoardCommand.INIT,
        BoardCommand.RESET,
        BoardCommand.ZERO,
        BoardCommand.BEEP,
        BoardCommand.SET_GAINS,
    }
)

# Slots of `hubo-state` imu[] (hubo.h order TILT_L, TILT_R, IMU), ft[] and bus[].
IMU_LEFT_FOOT: Final = 0
IMU_RIGHT_FOOT: Final = 1
IMU_BODY: Final = 2
IMU_COUNT: Final = 3
FT_RIGHT_HAND: Final = 0
FT_LEFT_HAND: Final = 1
FT_RIGHT_FOOT: Final = 2
FT_LEFT_FOOT: Final = 3
FT_COUNT: Final = 4
BUS_LOWER: Final = 0
BUS_UPPER: Final = 1
BUS_COUNT: Final = 2
BOARD_PARAM_COUNT: Final = 4

_J = HUBO_JOINT_COUNT
_HEADER: Final = [("seq", "<u8"), ("time", "<f8")]

HUBO_REF_DTYPE: Final = np.dtype(
    _HEADER
    + [
        ("ref", "<f8", (_J,)),  # rad
        ("mode", "<i2", (_J,)),  # RefMode
        ("comply", "i1", (_J,)),  # 1: compliant (PWM) control, 0: rigid
    ],
    align=True,
)

IMU_DTYPE: Final = np.dtype(
    [
        ("ax", "<f8"),
        ("ay", "<f8"),
        ("az", "<f8"),  # m/s^2
        ("wx", "<f8"),
        ("wy", "<f8"),
        ("wz", "<f8"),  # rad/s
    ],
    align=True,
)

FT_DTYPE: Final = np.dtype(
    [
        ("mx", "<f8"),
        ("my", "<f8"),  # N m
        ("fz", "<f8"),  # N
    ],
    align=True,
)

JOINT_STATE_DTYPE: Final = np.dtype(
    [
        ("ref", "<f8"),  # rad, reference the board is following
        ("pos", "<f8"),  # rad, encoder
        ("vel", "<f8"),  # rad/s
        ("cur", "<f8"),  # A
        ("duty", "<f8"),  # PWM duty, -1..1
        ("heat", "<f8"),  # J, estimated heat in the motor winding
        ("tmp", "<f8"),  # deg C
        ("status", "<u4"),  # JointStatus bits
        ("active", "u1"),  # 1 if a board drives this slot
        ("zeroed", "u1"),  # 1 once the encoder zero is set
        ("comply", "u1"),  # 1 in compliant (PWM) control
    ],
    align=True,
)

POWER_DTYPE: Final = np.dtype([("voltage", "<f8"), ("current", "<f8"), ("power", "<f8")], align=True)  # V A W

LOOP_DTYPE: Final = np.dtype(
    [
        ("cycles", "<u8"),  # daemon cycles since start
        ("late_cycles", "<u8"),  # real time: cycles that woke over 1 ms after their deadline
        ("ref_wait_cycles", "<u8"),  # cycles that ran without a fresh hubo-ref
        ("max_jitter", "<f8"),  # s, largest |wake-up - deadline| so far
    ],
    align=True,
)

BUS_DTYPE: Final = np.dtype(
    [
        ("frames_sent", "<u8"),
        ("frames_dropped", "<u8"),
        ("frames_corrupt", "<u8"),
        ("utilisation", "<f8"),  # fraction of bus time used over the last cycle, 0..1
    ],
    align=True,
)

HUBO_STATE_DTYPE: Final = np.dtype(
    _HEADER
    + [
        ("imu", IMU_DTYPE, (IMU_COUNT,)),
        ("ft", FT_DTYPE, (FT_COUNT,)),
        ("joint", JOINT_STATE_DTYPE, (_J,)),
        ("power", POWER_DTYPE),
        ("loop", LOOP_DTYPE),
        ("bus", BUS_DTYPE, (BUS_COUNT,)),
    ],
    align=True,
)

HUBO_BOARD_CMD_DTYPE: Final = np.dtype(
    _HEADER
    + [
        ("command", "<u2"),  # BoardCommand
        ("joint", "<i2"),  # slot, or ALL_JOINTS
        ("param", "<f8", (BOARD_PARAM_COUNT,)),  # command arguments, see BoardCommand
    ],
    align=True,
)

#: Channel name -> layout of its messages.
MESSAGE_DTYPES: Final = MappingProxyType(
    {
        HUBO_REF: HUBO_REF_DTYPE,
        HUBO_STATE: HUBO_STATE_DTYPE,
        HUBO_BOARD_CMD: HUBO_BOARD_CMD_DTYPE,
    }
)


def _message_name(dtype: np.dtype) -> str:
    for name, known in MESSAGE_DTYPES.items():
        if dtype == known:
            return name
    return f"message ({dtype.itemsize}-byte layout)"


def to_bytes(message: np.ndarray | np.void) -> bytes:
    """The wire bytes of one message (a 0-d or 1-element structured array, or a record)."""
    arr = np.asarray(message)
    if arr.dtype.names is None:
        raise MessageError(f"to_bytes: expected a structured message array, got dtype {arr.dtype}")
    if arr.size != 1:
        raise MessageError(
            f"to_bytes: a {_message_name(arr.dtype)} array must hold exactly one message, this one holds {arr.size}"
        )
    return arr.tobytes()


def from_bytes(buf: bytes | bytearray | memoryview, dtype: np.dtype) -> np.ndarray:
    """View `buf` as one message of `dtype` (a 0-d array; read-only when `buf` is bytes).

    Raises MessageError naming the message when the size is not the layout's size.
    """
    size = memoryview(buf).nbytes
    if size != dtype.itemsize:
        raise MessageError(f"{_message_name(dtype)} must be {dtype.itemsize} bytes, got {size}")
    return np.frombuffer(buf, dtype=dtype, count=1).reshape(())


def validate_board_cmd(message: np.ndarray | np.void) -> BoardCommand:
    """The command of a hubo-board-cmd message, or MessageError saying what is wrong with it."""
    arr = np.asarray(message)
    if arr.dtype != HUBO_BOARD_CMD_DTYPE or arr.size != 1:
        raise MessageError(f"{HUBO_BOARD_CMD}: expected one message of its layout, got {arr.size} of {arr.dtype}")
    msg = arr.reshape(())
    seq, value, joint = int(msg["seq"]), int(msg["command"]), int(msg["joint"])
    where = f"{HUBO_BOARD_CMD} seq {seq}"
    try:
        command = BoardCommand(value)
    except ValueError:
        known = ", ".join(f"{c.name}={c.value}" for c in BoardCommand)
        raise MessageError(f"{where}: unknown command {value} (known: {known})") from None
    if command in PER_JOINT_COMMANDS:
        if joint not in SLOT_NAMES:
            raise MessageError(
                f"{where}: {command.name} needs a joint slot with a joint "
                f"(0-{HUBO_JOINT_COUNT - 1}, not 18 or 25), got {joint}"
            )
    elif joint != ALL_JOINTS:
        raise MessageError(f"{where}: {command.name} acts on every joint; joint must be {ALL_JOINTS}, got {joint}")
    params = [float(p) for p in msg["param"]]
    if not all(math.isfinite(p) for p in params):
        raise MessageError(f"{where}: {command.name} parameters must be finite, got {params}")
    return command


def read_state(channel) -> np.ndarray | None:
    """The newest hubo-state on `channel` (a copy), or None before the daemon has published one."""
    got = channel.get(last=True, copy=True)
    return None if got.data is None else from_bytes(got.data, HUBO_STATE_DTYPE).copy()
