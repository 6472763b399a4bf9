"""The Hubo CAN protocol: hubo.dbc against the board table, round trips of every frame kind, errors."""

from __future__ import annotations

import math
import random

import can
import cantools
import pytest

from lowlevel import board_map as bm
from lowlevel import can_protocol as cp
from lowlevel.can_cycle import frame_set_per_cycle
from lowlevel.board_map import BoardLayout, SensorKind
from lowlevel.can_protocol import CanProtocolError, ChannelStatus, Command, SensorRequestKind
from lowlevel.joints import HUBO2PLUS_JOINTS

LEG_JOINTS = {f"{s}{j}" for s in "RL" for j in ("HY", "HR", "HP", "KN", "AP", "AR")}


def _msg(frame_id: int, data: bytes, **kw: object) -> can.Message:
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, **kw)


# --- the board table ------------------------------------------------------------------------------


def test_every_hubo2plus_joint_is_driven_by_exactly_one_board_channel() -> None:
    driven = [j for b in bm.MOTOR_BOARDS for j in b.joint_names]
    assert sorted(driven) == sorted(HUBO2PLUS_JOINTS)
    for b in bm.MOTOR_BOARDS:
        assert [d.channel for d in b.joints] == list(range(len(b.joints)))


def test_buses_split_lower_body_from_upper_body() -> None:
    lower = {j for b in bm.boards_on_bus(bm.LOWER_BUS) for j in b.joint_names}
    upper = {j for b in bm.boards_on_bus(bm.UPPER_BUS) for j in b.joint_names}
    assert lower == LEG_JOINTS | {"WST"}
    assert upper == set(HUBO2PLUS_JOINTS) - lower
    assert bm.BUS_NAMES == ("hubo-lower", "hubo-upper")
    assert bm.bus_of_channel("hubo-upper") == bm.UPPER_BUS


def test_boards_drive_two_joints_except_knees_hip_pitches_waist_neck_and_hands() -> None:
    sizes = {b.name: len(b.joints) for b in bm.MOTOR_BOARDS}
    assert sizes["EJMC4"] == sizes["EJMC5"] == 5  # a hand board per hand, one channel per finger
    assert {b.joint_names for b in bm.MOTOR_BOARDS if b.layout is BoardLayout.HAND} == {
        ("RF1", "RF2", "RF3", "RF4", "RF5"),
        ("LF1", "LF2", "LF3", "LF4", "LF5"),
    }
    assert bm.motor_board(0x22).joint_names == ("NKY", "NK1", "NK2")
    assert {n for n, k in sizes.items() if k == 1} == {"JMC1", "JMC2", "JMC5", "JMC6", "EJMC3"}
    assert sum(1 for k in sizes.values() if k == 2) == 10


def test_sensor_boards_four_ft_one_imu_two_foot_accelerometers() -> None:
    kinds = [s.kind for s in bm.SENSOR_BOARDS]
    assert kinds.count(SensorKind.FT) == 4 and kinds.count(SensorKind.IMU) == 1 and kinds.count(SensorKind.ACCEL) == 2
    assert [s.sensor_no for s in bm.SENSOR_BOARDS] == [1, 2, 3, 4, 5, 6, 7]
    assert {s.name for s in bm.sensors_on_bus(bm.UPPER_BUS)} == {"RHFT", "LHFT"}


def test_rad_counts_conversion_follows_the_drive_train() -> None:
    d = bm.drive_of("RHY")  # 10:25 pulleys, 100:1 harmonic drive, 4000 counts/rev
    assert d.counts_per_rad == pytest.approx(25 / 10 * 100 * 4000 / (2 * math.pi))
    assert bm.rad_to_counts("RHY", 2 * math.pi) == 1_000_000
    assert bm.counts_to_rad("RHY", bm.rad_to_counts("RHY", -0.731)) == pytest.approx(-0.731, abs=1 / d.counts_per_rad)
    with pytest.raises(ValueError, match="RHY.*finite"):
        bm.rad_to_counts("RHY", math.nan)
    with pytest.raises(KeyError, match="LWR"):
        bm.drive_of("LWR")  # Hubo2+ has no wrist roll
    with pytest.raises(KeyError, match="0x30"):
        bm.motor_board(0x30)


# --- hubo.dbc -------------------------------------------------------------------------------------


def test_dbc_loads_with_cantools_and_defines_exactly_the_board_tables_messages() -> None:
    db = cantools.database.load_file(str(cp.DBC_PATH), strict=True)
    hubo_bus = {m.frame_id: m.dbc.attributes["HuboBus"].value for m in db.messages}
    expected: dict[int, tuple[str, int, int]] = {0x01: ("CMD", 3, 2), 0x02: ("SENSOR_REQ", 3, 2)}
    for b in bm.MOTOR_BOARDS:
        ref = 5 if b.layout is BoardLayout.HAND else 6
        enc = {BoardLayout.SINGLE: 4, BoardLayout.DUAL: 8, BoardLayout.TRIPLE: 6, BoardLayout.HAND: 7}[b.layout]
        status = 4 * len(b.joints) if len(b.joints) <= 2 else 4
        cur = {BoardLayout.SINGLE: 3, BoardLayout.DUAL: 5, BoardLayout.TRIPLE: 6, BoardLayout.HAND: 5}[b.layout]
        expected[0x10 + b.number] = (f"REF_{b.name}", ref, b.bus)
        expected[0x60 + b.number] = (f"ENC_{b.name}", enc, b.bus)
        expected[0x150 + b.number] = (f"STATUS_{b.name}", status, b.bus)
        expected[0x1C0 + b.number] = (f"CURRENT_{b.name}", cur, b.bus)
    for s in bm.SENSOR_BOARDS:
        prefix, base, dlc = {
            SensorKind.FT: ("FT", 0x40, 6),
            SensorKind.IMU: ("IMU", 0x50, 8),
            SensorKind.ACCEL: ("ACC", 0x50, 6),
        }[s.kind]
        expected[base + s.sensor_no] = (f"{prefix}_{s.name}", dlc, s.bus)
    assert {m.frame_id: (m.name, m.length, hubo_bus[m.frame_id]) for m in db.messages} == expected
    assert all(m.comment for m in db.messages), "every message is documented in the DBC"
    assert all(not m.is_extended_frame for m in db.messages)


# --- round trips ----------------------------------------------------------------------------------


@pytest.mark.parametrize("board", bm.MOTOR_BOARDS, ids=lambda b: b.name)
def test_reference_round_trip_for_every_motor_board(board: bm.MotorBoard) -> None:
    rng = random.Random(board.number)
    if board.layout is BoardLayout.HAND:
        targets = [rng.choice([-1.0, -0.37, 0.0, 0.5, 1.0]) for _ in board.joints]
    else:
        targets = [rng.uniform(-3.0, 3.0) for _ in board.joints]
    msg = cp.reference_frame(board.number, targets)
    assert msg.arbitration_id == 0x10 + board.number and not msg.is_extended_id
    assert msg.dlc == (5 if board.layout is BoardLayout.HAND else 6)
    frame = cp.decode(msg)
    assert isinstance(frame, cp.ReferenceFrame) and frame.board == board.number
    for joint, want, got in zip(board.joints, targets, frame.targets):
        resolution = 0.01 if board.layout is BoardLayout.HAND else 0.5 / joint.counts_per_rad
        assert got == pytest.approx(want, abs=resolution)


def test_one_channel_board_repeats_its_target_in_the_second_slot_like_hubo_ach() -> None:
    msg = cp.reference_frame(0x01, [0.25])
    assert msg.data[0:3] == msg.data[3:6]
    assert cp.decode(msg).targets == pytest.approx((0.25,), abs=1e-5)


def test_24_bit_sign_magnitude_edge_cases() -> None:
    cpr, cpr1 = bm.drive_of("RHY").counts_per_rad, bm.drive_of("RHR").counts_per_rad
    largest = (1 << 23) - 1
    top = cp.reference_frame(0x00, [largest / cpr, -largest / cpr1])
    assert bytes(top.data) == bytes([0xFF, 0xFF, 0x7F, 0xFF, 0xFF, 0xFF])
    assert cp.decode(top).raw == (largest, -largest)
    # Hubo-Ach's signConvention: magnitude in bits 0-22, sign in bit 23, little-endian.
    assert bytes(cp.reference_frame(0x00, [-1 / cpr, 5 / cpr1]).data) == bytes([0x01, 0x00, 0x80, 0x05, 0x00, 0x00])
    assert bytes(cp.reference_frame(0x00, [-0.0, 0.0]).data) == bytes(6)
    negative_zero = _msg(0x10, bytes([0x00, 0x00, 0x80, 0x00, 0x00, 0x80]))
    assert cp.decode(negative_zero).raw == (0, 0)
    assert cp.decode(negative_zero).targets == (0.0, 0.0)
    with pytest.raises(CanProtocolError, match="RHY.*beyond"):
        cp.reference_frame(0x00, [(largest + 1) / cpr, 0.0])


def test_hand_references_are_sign_magnitude_duty_percent() -> None:
    msg = cp.reference_frame(0x24, [1.0, -1.0, 0.0, -0.05, 0.42])
    assert bytes(msg.data) == bytes([100, 0x80 | 100, 0, 0x80 | 5, 42])
    with pytest.raises(CanProtocolError, match="RF2.*duty"):
        cp.reference_frame(0x24, [0.0, 1.01, 0.0, 0.0, 0.0])


@pytest.mark.parametrize("board", bm.MOTOR_BOARDS, ids=lambda b: b.name)
def test_encoder_reply_round_trip_for_every_board_and_group(board: bm.MotorBoard) -> None:
    rng = random.Random(board.number)
    positions = [rng.uniform(-1.5, 1.5) for _ in board.joints]
    groups = cp.HAND_ENCODER_GROUPS if board.layout is BoardLayout.HAND else {0: tuple(range(len(board.joints)))}
    seen: list[str] = []
    for group, channels in groups.items():
        reply = cp.decode(cp.encoder_reply(board.number, positions, group))
        assert isinstance(reply, cp.EncoderReply) and reply.group == group
        assert reply.joints == tuple(board.joint_names[k] for k in channels)
        for k, got in zip(channels, reply.positions):
            assert got == pytest.approx(positions[k], abs=0.5 / board.joints[k].counts_per_rad)
        seen += reply.joints
    assert seen == list(board.joint_names)


@pytest.mark.parametrize("board", bm.MOTOR_BOARDS, ids=lambda b: b.name)
def test_status_and_current_round_trip_for_every_board(board: bm.MotorBoard) -> None:
    rng = random.Random(board.number)
    blocks = len(board.joints) if len(board.joints) <= 2 else 1
    names = [f for f in ChannelStatus.__dataclass_fields__ if f not in ("mode", "home_flag")]
    statuses = [
        ChannelStatus(
            mode=rng.randint(0, 1), home_flag=rng.choice([0, 6, 15]), **{n: rng.random() < 0.5 for n in names}
        )
        for _ in range(blocks)
    ]
    status = cp.decode(cp.status_reply(board.number, statuses))
    assert status == cp.StatusReply(board.number, tuple(statuses))
    currents = [
        rng.uniform(0.0, 0.2) if board.layout is BoardLayout.HAND else rng.uniform(-20, 20) for _ in board.joints
    ]
    temperature = 41.0 if len(board.joints) <= 2 else None
    current = cp.decode(cp.current_reply(board.number, currents, temperature))
    assert isinstance(current, cp.CurrentReply) and current.temperature == temperature
    step = 0.001 if board.layout is BoardLayout.HAND else 0.01
    assert current.currents == pytest.approx(currents, abs=step / 2 + 1e-9)


def test_status_flags_sit_where_hubo_ach_reads_them() -> None:
    ch = ChannelStatus(driver_on=True, ctrl_on=True, home_flag=cp.HOME_OK, big_error=True, enc_error=True)
    data = bytes(cp.status_reply(0x01, [ch]).data)
    assert data == bytes([0x01 | 0x02 | (6 << 4), 0x04 | 0x08, 0x00, 0x00])
    decoded = cp.decode(_msg(0x151, data)).channels[0]
    assert decoded.homed and decoded.has_error and not decoded.estop


def test_sensor_replies_round_trip_in_si_units() -> None:
    ft = cp.decode(cp.ft_reply(0x30, mx=-12.34, my=5.67, fz=401.2))
    assert ft == cp.FTReply(0x30, pytest.approx(-12.34), pytest.approx(5.67), pytest.approx(401.2))
    assert cp.ft_reply(0x35, 0, 0, 0).arbitration_id == 0x46  # right hand FT is sensor 6
    imu = cp.decode(cp.imu_reply(0x32, 0.0123, -0.0456, 0.789, -1.5))
    assert (imu.tilt_x, imu.tilt_y, imu.rate_x, imu.rate_y) == pytest.approx((0.0123, -0.0456, 0.789, -1.5))
    acc = cp.decode(cp.accel_reply(0x34, 0.1, -0.2, 9.81))
    assert isinstance(acc, cp.AccelReply) and acc.board == 0x34 and acc.az == pytest.approx(9.81)
    with pytest.raises(CanProtocolError, match="FZ.*outside"):
        cp.ft_reply(0x30, 0.0, 0.0, 5000.0)
    with pytest.raises(CanProtocolError, match="IMU0 is a imu board, not ft"):
        cp.ft_reply(0x32, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("command", list(Command), ids=lambda c: c.name)
def test_command_round_trip_and_length(command: Command) -> None:
    param = {
        Command.GET_ENCODER: 1,
        Command.SET_ENC_ZERO: 0b10,
        Command.SWITCH_DRIVER: 1,
        Command.HOME: 0b11,
        Command.ALARM: 3,
        Command.BEEP: 5,
    }.get(command, 0)
    board = 0x24 if command is Command.GET_ENCODER else 0x00  # group 1 exists on hand boards only
    msg = cp.command_frame(board, command, param)
    assert msg.arbitration_id == 0x01 and msg.dlc == (3 if command in cp.COMMANDS_WITH_PARAM else 2)
    assert cp.decode(msg) == cp.CommandFrame(board, command, param)


def test_commands_refuse_what_a_board_cannot_do() -> None:
    assert cp.decode(cp.command_frame(bm.BROADCAST_BOARD, Command.ESTOP)).board == 0xFF
    with pytest.raises(CanProtocolError, match="HOME cannot be broadcast"):
        cp.command_frame(bm.BROADCAST_BOARD, Command.HOME, 1)
    with pytest.raises(CanProtocolError, match="HOME channel mask for JMC1"):
        cp.command_frame(0x01, Command.HOME, 0b10)  # JMC1 has one channel
    with pytest.raises(CanProtocolError, match="GET_ENCODER group for JMC0"):
        cp.command_frame(0x00, Command.GET_ENCODER, 1)
    with pytest.raises(CanProtocolError, match="CTRL_ON takes no parameter"):
        cp.command_frame(0x00, Command.CTRL_ON, 1)
    with pytest.raises(CanProtocolError, match="unknown command code"):
        cp.command_frame(0x00, 0x55)  # type: ignore[arg-type]
    with pytest.raises(CanProtocolError, match="no motor board 0x40"):
        cp.command_frame(0x40, Command.GET_STATUS)


def test_sensor_requests_round_trip_and_match_the_board_kind() -> None:
    for s in bm.SENSOR_BOARDS:
        read = {
            SensorKind.FT: SensorRequestKind.FT,
            SensorKind.IMU: SensorRequestKind.IMU,
            SensorKind.ACCEL: SensorRequestKind.ACC,
        }[s.kind]
        msg = cp.sensor_request(s.number, read)
        assert (msg.arbitration_id, msg.dlc, msg.data[0]) == (0x02, 2, s.sensor_no)
        assert cp.decode(msg) == cp.SensorRequest(s.number, read, 0)
        null = cp.decode(cp.sensor_request(s.number, SensorRequestKind.NULL))
        assert null.param == (cp.NULL_FT if s.kind is SensorKind.FT else cp.NULL_ACC)
    with pytest.raises(CanProtocolError, match="RFFT is a ft board; it answers"):
        cp.sensor_request(0x30, SensorRequestKind.IMU)


# --- bad frames -----------------------------------------------------------------------------------


def test_decode_names_unknown_identifiers_and_bad_lengths() -> None:
    with pytest.raises(CanProtocolError, match="unknown Hubo CAN identifier 0x0FF"):
        cp.decode(_msg(0x0FF, b"\x00"))
    with pytest.raises(CanProtocolError, match=r"REF_JMC0 \(0x010\) needs DLC 6, got 5"):
        cp.decode(_msg(0x10, bytes(5)))
    with pytest.raises(CanProtocolError, match="ENC_JMC0 .* needs DLC 8, got 4"):
        cp.decode(_msg(0x60, bytes(4)))
    with pytest.raises(CanProtocolError, match="CMD .* GET_STATUS needs DLC 2, got 3"):
        cp.decode(_msg(0x01, bytes([0x00, 0x02, 0x00])))
    with pytest.raises(CanProtocolError, match="unknown command code 0x77"):
        cp.decode(_msg(0x01, bytes([0x00, 0x77])))
    with pytest.raises(CanProtocolError, match="unknown board 0x19"):
        cp.decode(_msg(0x01, bytes([0x19, 0x02])))
    with pytest.raises(CanProtocolError, match="29-bit"):
        cp.decode(can.Message(arbitration_id=0x10, data=bytes(6), is_extended_id=True))
    with pytest.raises(CanProtocolError, match="remote frame"):
        cp.decode(can.Message(arbitration_id=0x10, is_remote_frame=True, dlc=6, is_extended_id=False))
    with pytest.raises(CanProtocolError, match="ENC_EJMC4"):
        cp.decode(_msg(0x84, bytes([2]) + bytes(6)))  # hand encoder reply with no group 2


def test_encoders_refuse_nan_wrong_counts_and_unknown_boards() -> None:
    with pytest.raises(CanProtocolError, match="JMC0 RHY: angle must be finite"):
        cp.reference_frame(0x00, [math.nan, 0.0])
    with pytest.raises(CanProtocolError, match=r"JMC0 drives 2 joints \('RHY', 'RHR'\), got 1"):
        cp.reference_frame(0x00, [0.0])
    with pytest.raises(CanProtocolError, match="reference_frame: no motor board 0x0C"):
        cp.reference_frame(0x0C, [0.0, 0.0])
    with pytest.raises(CanProtocolError, match="NK1.*beyond"):
        cp.encoder_reply(0x22, [0.0, 17.0, 0.0])  # 16-bit neck encoder: ~16 rad at most


# --- the daemon cycle -----------------------------------------------------------------------------


def test_frame_set_per_cycle_is_hubo_ach_shaped() -> None:
    cycle = frame_set_per_cycle()
    total = sum(len(frames) for frames in cycle.values())
    print(f"\nframes per 200 Hz cycle: lower {len(cycle[0])}, upper {len(cycle[1])}, total {total}")
    assert 75 <= total <= 80
    for bus, frames in cycle.items():
        decoded = [cp.decode(m) for m in frames]
        boards = bm.boards_on_bus(bus)
        refs = [f.board for f in decoded if isinstance(f, cp.ReferenceFrame)]
        assert sorted(refs) == sorted(b.number for b in boards)
        requests = [f for f in decoded if isinstance(f, cp.CommandFrame) and f.command is Command.GET_ENCODER]
        replies = [f for f in decoded if isinstance(f, cp.EncoderReply)]
        hands = sum(b.layout is BoardLayout.HAND for b in boards)
        assert len(requests) == len(replies) == len(boards) + hands
        sensors = [f.board for f in decoded if isinstance(f, (cp.FTReply, cp.IMUReply, cp.AccelReply))]
        assert sorted(sensors) == sorted(s.number for s in bm.sensors_on_bus(bus))
        assert sum(isinstance(f, cp.StatusReply) for f in decoded) == 1
        for msg, frame in zip(frames, decoded):
            daemon_sends = isinstance(frame, (cp.ReferenceFrame, cp.CommandFrame, cp.SensorRequest))
            assert msg.is_rx is not daemon_sends
            assert msg.channel == bm.BUS_NAMES[bus]


def test_status_poll_visits_every_board_of_a_bus_in_turn() -> None:
    for bus in (bm.LOWER_BUS, bm.UPPER_BUS):
        n = len(bm.boards_on_bus(bus))
        polled = set()
        for cycle in range(n):
            status = [cp.decode(m) for m in frame_set_per_cycle(cycle)[bus] if m.arbitration_id >= 0x150]
            polled |= {s.board for s in status}
        assert polled == {b.number for b in bm.boards_on_bus(bus)}


def test_board_of_frame_finds_the_board_behind_every_identifier() -> None:
    assert cp.board_of_frame(0x13, bytes(6)) == 0x03
    assert cp.board_of_frame(0x01, bytes([0x22, 0x03, 0x00])) == 0x22
    assert cp.board_of_frame(0x01, bytes([0xFF, 0xE5])) is None  # broadcast
    assert cp.board_of_frame(0x02, bytes([0x03, 0x13])) == 0x32  # sensor 3 is board 0x32
    assert cp.board_of_frame(0x53, bytes(8)) == 0x32
    assert cp.board_of_frame(0x175, bytes(4)) == 0x25
    assert cp.board_of_frame(0x7FF, b"") is None
