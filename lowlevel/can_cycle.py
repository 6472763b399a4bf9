"""The frames one 200 Hz hubo-daemon cycle puts on each bus, as Hubo-Ach's loop sends them: the bus-load model.

Built with the protocol's own encoders, from a plausible standing robot; it only builds frames,
and must not touch a bus, a clock or a simulator.
"""

from __future__ import annotations

import random

import can

from lowlevel import board_map as bm
from lowlevel.board_map import BoardLayout, SensorBoard, SensorKind
from lowlevel.can_protocol import (
    HAND_ENCODER_GROUPS,
    HOME_OK,
    ChannelStatus,
    Command,
    SensorRequestKind,
    accel_reply,
    command_frame,
    encoder_reply,
    ft_reply,
    imu_reply,
    reference_frame,
    sensor_request,
    status_blocks,
    status_reply,
)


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
        frames.append(_rx(status_reply(polled.number, [healthy] * status_blocks(polled))))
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
