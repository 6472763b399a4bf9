"""The Hubo CAN protocol: typed frames -> python-can messages, coded with the DBC's compiled layouts.

Every encoder checks its values (board, channel count, range of each DBC signal) and raises
CanProtocolError naming what is wrong; `decode` (from `lowlevel.can_decode`) goes the other way.
The vocabulary (identifiers, commands, frame types) is `lowlevel.can_frames`, re-exported here,
as are the DBC's routes (`lowlevel.can_dbc`). This module knows frame layouts only: it must not
touch a bus, a clock or a simulator, and must not import MuJoCo.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence

import can

from lowlevel import board_map as bm
from lowlevel.board_map import BoardLayout, MotorBoard, SensorKind
from lowlevel.can_codec import CodecError
from lowlevel.can_dbc import DBC_PATH, board_of_frame, database, routes, signal_limits
from lowlevel.can_decode import decode
from lowlevel.can_frames import (
    BROADCAST_COMMANDS,
    COMMAND_ID,
    COMMANDS_WITH_PARAM,
    CURRENT_BASE,
    ENC_BASE,
    FT_BASE,
    HAND_ENCODER_GROUPS,
    HOME_OK,
    IMU_BASE,
    NULL_ACC,
    NULL_FT,
    NULL_PARAM,
    REF_BASE,
    SENSOR_REQUEST_ID,
    SENSOR_REQUESTS,
    STATUS_BASE,
    STATUS_SIGNALS,
    AccelReply,
    CanProtocolError,
    ChannelStatus,
    Command,
    CommandFrame,
    CurrentReply,
    EncoderReply,
    Frame,
    FTReply,
    IMUReply,
    ReferenceFrame,
    SensorRequest,
    SensorRequestKind,
    StatusReply,
    motor_board_of,
    sensor_board_of,
    status_blocks,
)

__all__ = [
    "BROADCAST_COMMANDS",
    "COMMAND_ID",
    "COMMANDS_WITH_PARAM",
    "CURRENT_BASE",
    "DBC_PATH",
    "ENC_BASE",
    "FT_BASE",
    "HAND_ENCODER_GROUPS",
    "HOME_OK",
    "IMU_BASE",
    "NULL_ACC",
    "NULL_FT",
    "REF_BASE",
    "SENSOR_REQUEST_ID",
    "STATUS_BASE",
    "AccelReply",
    "CanProtocolError",
    "ChannelStatus",
    "Command",
    "CommandFrame",
    "CurrentReply",
    "EncoderReply",
    "Frame",
    "FTReply",
    "IMUReply",
    "ReferenceFrame",
    "SensorRequest",
    "SensorRequestKind",
    "StatusReply",
    "accel_reply",
    "board_of_frame",
    "command_frame",
    "current_reply",
    "database",
    "decode",
    "encoder_reply",
    "frame_message",
    "ft_reply",
    "imu_reply",
    "reference_frame",
    "sensor_request",
    "signal_limits",
    "status_blocks",
    "status_reply",
]


def _encode(frame_id: int, values: Mapping[str, float], length: int | None = None) -> can.Message:
    """Check every value against its DBC range, then encode; errors name the message, signal and range."""
    return frame_message(frame_id, _encode_values(frame_id, values, length))


def _encode_values(frame_id: int, values: Mapping[str, float], length: int | None = None) -> bytes:
    return _encode_payload(frame_id, tuple(sorted(values.items())), length)


_new_message = can.Message.__new__


def frame_message(frame_id: int, data: bytes) -> can.Message:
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
    layout = routes()[frame_id].layout
    for signal in layout.signals:
        if signal.name not in values:
            continue
        value = values[signal.name]
        if not math.isfinite(value):
            raise CanProtocolError(f"{layout.name}: {signal.name} must be finite, got {value!r}")
        if (signal.minimum is not None and value < signal.minimum) or (
            signal.maximum is not None and value > signal.maximum
        ):
            raise CanProtocolError(
                f"{layout.name}: {signal.name} = {value!r} outside [{signal.minimum}, {signal.maximum}] {signal.unit}".rstrip()
            )
    try:
        data = layout.encode(values)
    except CodecError as e:
        raise CanProtocolError(str(e)) from None
    return data[:length] if length is not None else data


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
    return frame_message(REF_BASE + board, payload)


# A held posture sends the same targets cycle after cycle, and a standing robot's encoders read the
# same counts: whole payloads are cached by their inputs (errors are raised again, never cached).
@functools.lru_cache(maxsize=4096)
def _reference_payload(board: int, targets: tuple[float, ...]) -> bytes:
    b = motor_board_of(board, "reference_frame")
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
        motor_board_of(board, "command_frame")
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
    s = sensor_board_of(board, "sensor_request")
    try:
        request = SensorRequestKind(request)
    except ValueError:
        raise CanProtocolError(
            f"sensor_request: unknown request {request!r}; known: {[r.name for r in SensorRequestKind]}"
        ) from None
    if request not in SENSOR_REQUESTS[s.kind]:
        allowed = sorted(r.name for r in SENSOR_REQUESTS[s.kind])
        raise CanProtocolError(
            f"sensor_request: {s.name} is a {s.kind.value} board; it answers {allowed}, not {request.name}"
        )
    if request is SensorRequestKind.NULL:
        param = NULL_PARAM[s.kind] if param is None else param
        if param != NULL_PARAM[s.kind]:
            raise CanProtocolError(
                f"sensor_request: NULL parameter for {s.name} must be {NULL_PARAM[s.kind]}, got {param!r}"
            )
        return _encode(SENSOR_REQUEST_ID, {"SENSOR": s.sensor_no, "REQUEST": int(request), "PARAM": param}, length=3)
    if param not in (None, 0):
        raise CanProtocolError(f"sensor_request: {request.name} takes no parameter, got {param!r}")
    return _encode(SENSOR_REQUEST_ID, {"SENSOR": s.sensor_no, "REQUEST": int(request), "PARAM": 0}, length=2)


def encoder_reply(board: int, positions: Sequence[float], group: int = 0) -> can.Message:
    """A board's answer to GET_ENCODER; positions of all its channels in rad (a hand board sends `group`)."""
    payload = _encoder_payload(board, tuple(positions), group)  # validates the board before its identifier is formed
    return frame_message(ENC_BASE + board, payload)


@functools.lru_cache(maxsize=4096)
def _encoder_payload(board: int, positions: tuple[float, ...], group: int) -> bytes:
    b = motor_board_of(board, "encoder_reply")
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
    return frame_message(STATUS_BASE + board, payload)


@functools.lru_cache(maxsize=1024)
def _status_payload(board: int, channels: tuple[ChannelStatus, ...]) -> bytes:
    b = motor_board_of(board, "status_reply")
    blocks = status_blocks(b)
    if len(channels) != blocks:
        raise CanProtocolError(f"status_reply: {b.name} reports {blocks} status block(s), got {len(channels)}")
    values: dict[str, int] = {}
    for k, ch in enumerate(channels):
        for attr, signal in STATUS_SIGNALS.items():
            values[f"{signal}{k}"] = int(getattr(ch, attr))
    return _encode_values(STATUS_BASE + board, values)


def current_reply(board: int, currents: Sequence[float], temperature: float | None = None) -> can.Message:
    """A board's answer to GET_CURRENT (A per channel; temperature only on 1- and 2-channel boards)."""
    b = motor_board_of(board, "current_reply")
    if len(currents) != len(b.joints):
        raise CanProtocolError(f"current_reply: {b.name} has {len(b.joints)} channels, got {len(currents)} currents")
    has_temp = b.layout in (BoardLayout.SINGLE, BoardLayout.DUAL)
    if has_temp and temperature is None:
        raise CanProtocolError(f"current_reply: {b.name} reports a temperature; pass temperature=")
    if not has_temp and temperature is not None:
        raise CanProtocolError(f"current_reply: {b.name} has no temperature sensor")
    values = {f"CUR{k}": c for k, c in enumerate(currents)}
    if temperature is not None:
        values["TEMP"] = temperature
    return _encode(CURRENT_BASE + board, values)


def ft_reply(board: int, mx: float, my: float, fz: float) -> can.Message:
    s = sensor_board_of(board, "ft_reply", SensorKind.FT)
    return _encode(FT_BASE + s.sensor_no, {"MX": mx, "MY": my, "FZ": fz})


def imu_reply(board: int, tilt_x: float, tilt_y: float, rate_x: float, rate_y: float) -> can.Message:
    s = sensor_board_of(board, "imu_reply", SensorKind.IMU)
    return _encode(IMU_BASE + s.sensor_no, {"TILT_X": tilt_x, "TILT_Y": tilt_y, "RATE_X": rate_x, "RATE_Y": rate_y})


def accel_reply(board: int, ax: float, ay: float, az: float) -> can.Message:
    s = sensor_board_of(board, "accel_reply", SensorKind.ACCEL)
    return _encode(IMU_BASE + s.sensor_no, {"AX": ax, "AY": ay, "AZ": az})
