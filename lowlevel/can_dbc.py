"""hubo.dbc checked against the board table and compiled: which frame an identifier carries, and its layout.

cantools reads the DBC once (strict); every message is compiled into a `lowlevel.can_codec`
layout that the per-frame paths use. This module knows identifiers and layouts only: it must not
touch a bus, a clock or a simulator.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import cantools
from cantools.database.can import Database
from cantools.database.can import Message as DbcMessage

from lowlevel import board_map as bm
from lowlevel.board_map import SensorKind
from lowlevel.can_codec import MessageLayout, compile_message
from lowlevel.can_frames import (
    COMMAND_ID,
    CURRENT_BASE,
    ENC_BASE,
    FT_BASE,
    IMU_BASE,
    REF_BASE,
    SENSOR_REQUEST_ID,
    STATUS_BASE,
    CanProtocolError,
)

DBC_PATH: Final = Path(__file__).with_name("hubo.dbc")


@dataclass(frozen=True)
class Route:
    """What an identifier carries: the frame kind, the board it belongs to, its DBC message and layout."""

    kind: str
    board: int
    message: DbcMessage
    layout: MessageLayout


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
    db = cantools.database.load_file(DBC_PATH, strict=True)
    if not isinstance(db, Database):
        raise CanProtocolError(f"{DBC_PATH}: not a CAN database")
    return db


@functools.cache
def routes() -> dict[int, Route]:
    """Every Hubo identifier's route; CanProtocolError if the DBC and the board table disagree."""
    db = database()
    expected = _expected_routes()
    defined = {m.frame_id: m for m in db.messages}
    if set(defined) != set(expected):
        missing = sorted(f"0x{i:03X}" for i in set(expected) - set(defined))
        extra = sorted(f"0x{i:03X}" for i in set(defined) - set(expected))
        raise CanProtocolError(f"{DBC_PATH}: does not match the board table; missing {missing}, unexpected {extra}")
    out = {}
    for frame_id, (kind, board, name) in expected.items():
        message = defined[frame_id]
        if message.name != name:
            raise CanProtocolError(f"{DBC_PATH}: 0x{frame_id:03X} is {message.name}, expected {name}")
        out[frame_id] = Route(kind, board, message, compile_message(message))
    return out


def layout(frame_id: int) -> MessageLayout:
    """The compiled layout of a Hubo identifier (KeyError for one outside the protocol)."""
    return routes()[frame_id].layout


def signal_limits(frame_id: int) -> dict[str, tuple[float, float]]:
    """The DBC range of every signal of a frame: what a sensor saturates at."""
    return {
        s.name: (s.minimum, s.maximum)
        for s in layout(frame_id).signals
        if s.minimum is not None and s.maximum is not None
    }


def board_of_frame(arbitration_id: int, data: bytes) -> int | None:
    """The board a frame comes from or goes to; None for broadcasts and identifiers outside the protocol."""
    if arbitration_id == COMMAND_ID:
        return data[0] if data and bm.is_board(data[0]) else None
    if arbitration_id == SENSOR_REQUEST_ID:
        number = bm.SENSOR_BOARD_BASE + data[0] if data else -1
        return number if bm.is_board(number) else None
    route = routes().get(arbitration_id)
    return route.board if route is not None else None
