"""Hubo CAN frames -> typed frames: `decode` checks identifier, DLC and contents and names what is wrong.

Payloads are read with the DBC's compiled layouts (`lowlevel.can_dbc`). It only decodes: it must
not touch a bus, a clock or a simulator.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from dataclasses import fields
from typing import Final

import can

from lowlevel import board_map as bm
from lowlevel.board_map import BoardLayout, SensorKind
from lowlevel.can_codec import CodecError
from lowlevel.can_dbc import routes
from lowlevel.can_frames import (
    COMMANDS_WITH_PARAM,
    HAND_ENCODER_GROUPS,
    INT_STATUS_FIELDS,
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
    status_blocks,
)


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
    # encoders) repeat byte for byte, so a cache of decoded payloads saves most of the work.
    route = routes().get(arbitration_id)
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
        v = route.layout.decode(data, allow_truncated=True)
    except CodecError as e:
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
    for k in range(status_blocks(b)):
        raw = {f.name: int(v[f"{STATUS_SIGNALS[f.name]}{k}"]) for f in fields(ChannelStatus)}
        flags = {name: bool(value) for name, value in raw.items() if name not in INT_STATUS_FIELDS}
        channels.append(ChannelStatus(mode=raw["mode"], home_flag=raw["home_flag"], **flags))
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


_DECODERS: Final[dict[str, Callable[[int, Mapping[str, float], int], Frame]]] = {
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
