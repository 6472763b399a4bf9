"""The daemon's per-cycle coding gives the checked protocol's bytes and values, frame for frame."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lowlevel import board_map as bm
from lowlevel import can_protocol as cp
from lowlevel.board_map import BoardLayout, SensorKind
from lowlevel.cycle_frames import EncoderRoute, ReferencePacker, ReplyReader, SensorRoute, StatusRoute
from lowlevel.joints import HUBO_JOINT_COUNT, JOINT_SLOTS
from lowlevel.messages import JointStatus

BOARDS = list(bm.MOTOR_BOARDS)
SENSORS = list(bm.SENSOR_BOARDS)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1.6, 1.6), min_size=HUBO_JOINT_COUNT, max_size=HUBO_JOINT_COUNT))
def test_reference_frames_are_the_checked_encoders_bytes(refs):
    packer = ReferencePacker(BOARDS)
    refs = np.array(refs)
    for _ in range(2):  # the second cycle repeats the counts: the frames are reused as they are
        frames = packer.frames(refs)
        assert len(frames) == len(BOARDS)
        for (bus, frame), board in zip(frames, BOARDS, strict=True):
            targets = refs[[JOINT_SLOTS[j] for j in board.joint_names]]
            if board.layout is BoardLayout.HAND:
                targets = np.clip(targets, -1.0, 1.0)
            checked = cp.reference_frame(board.number, targets.tolist())
            assert bus == board.bus
            assert (frame.arbitration_id, bytes(frame.data), frame.dlc) == (
                checked.arbitration_id,
                bytes(checked.data),
                checked.dlc,
            )


def test_a_reference_no_frame_carries_raises_the_checked_encoders_error():
    refs = np.zeros(HUBO_JOINT_COUNT)
    refs[JOINT_SLOTS["RKN"]] = float("nan")
    with pytest.raises(cp.CanProtocolError, match="RKN"):
        ReferencePacker(BOARDS).frames(refs)


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_replies_read_in_place_give_the_checked_decodes_values(data):
    reader = ReplyReader(BOARDS, SENSORS)
    board = data.draw(st.sampled_from(BOARDS))
    kind = data.draw(st.sampled_from(["encoder", "status", "sensor"]))
    if kind == "encoder":
        group = data.draw(st.sampled_from(sorted(cp.HAND_ENCODER_GROUPS))) if board.layout is BoardLayout.HAND else 0
        positions = [data.draw(st.floats(-1.5, 1.5)) for _ in board.joints]
        msg = cp.encoder_reply(board.number, positions, group)
        route, values = reader.read(msg)
        frame = cp.decode(msg)
        assert isinstance(route, EncoderRoute) and route.board == board.number
        assert route.slots == tuple(JOINT_SLOTS[j] for j in frame.joints)
        assert values == list(frame.positions)
    elif kind == "status":
        flags = st.booleans()
        channels = [
            cp.ChannelStatus(
                driver_on=data.draw(flags),
                ctrl_on=data.draw(flags),
                limit_switch=data.draw(flags),
                home_flag=data.draw(st.sampled_from([0, cp.HOME_OK, 3])),
                big_error=data.draw(flags),
                pos_max_error=data.draw(flags),
                jam=data.draw(flags),
                enc_error=data.draw(flags),
            )
            for _ in range(cp.status_blocks(board))
        ]
        route, bits = reader.read(cp.status_reply(board.number, channels))
        assert isinstance(route, StatusRoute)
        blocks = channels if len(channels) == len(board.joints) else channels * len(board.joints)
        for got, ch in zip(bits, blocks, strict=True):
            want = JointStatus(0)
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
                    want |= flag
            assert got == int(want)
    else:
        s = data.draw(st.sampled_from(SENSORS))
        small = st.floats(-3.0, 3.0)
        if s.kind is SensorKind.FT:
            msg = cp.ft_reply(s.number, data.draw(small), data.draw(small), data.draw(st.floats(-500, 500)))
        elif s.kind is SensorKind.IMU:
            msg = cp.imu_reply(s.number, *(data.draw(small) for _ in range(4)))
        else:
            msg = cp.accel_reply(s.number, *(data.draw(st.floats(-20, 20)) for _ in range(3)))
        route, values = reader.read(msg)
        frame = cp.decode(msg)
        assert isinstance(route, SensorRoute) and route.board == s.number
        expected = [v for k, v in vars(frame).items() if k != "board"]
        assert values == expected


def test_frames_off_the_common_path_are_left_to_the_checked_decode():
    reader = ReplyReader(BOARDS, SENSORS)
    hand = next(b for b in BOARDS if b.layout is BoardLayout.HAND)
    msg = cp.encoder_reply(hand.number, [0.1] * len(hand.joints), 0)
    msg.data[0] = 7  # no such encoder group
    assert reader.read(msg) is None
    short = cp.encoder_reply(BOARDS[0].number, [0.1] * len(BOARDS[0].joints))
    short.data, short.dlc = short.data[:4], 4
    assert reader.read(short) is None
    assert reader.read(cp.command_frame(BOARDS[0].number, cp.Command.GET_STATUS)) is None
