"""Pinned wire layouts of hubo-ref, hubo-state and hubo-board-cmd, and their helpers."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from lowlevel import messages as m
from lowlevel.joints import HUBO_JOINT_COUNT, slot_of


def _offsets(dtype: np.dtype) -> dict[str, int]:
    return {name: dtype.fields[name][1] for name in dtype.names}


# Changing any number here changes the wire format: every process must be rebuilt together.
PINNED = {
    "HUBO_REF_DTYPE": (480, {"seq": 0, "time": 8, "ref": 16, "mode": 352, "comply": 436}),
    "IMU_DTYPE": (48, {"ax": 0, "ay": 8, "az": 16, "wx": 24, "wy": 32, "wz": 40}),
    "FT_DTYPE": (24, {"mx": 0, "my": 8, "fz": 16}),
    "JOINT_STATE_DTYPE": (
        64,
        {
            "ref": 0,
            "pos": 8,
            "vel": 16,
            "cur": 24,
            "duty": 32,
            "heat": 40,
            "tmp": 48,
            "status": 56,
            "active": 60,
            "zeroed": 61,
            "comply": 62,
        },
    ),
    "POWER_DTYPE": (24, {"voltage": 0, "current": 8, "power": 16}),
    "LOOP_DTYPE": (32, {"cycles": 0, "late_cycles": 8, "ref_wait_cycles": 16, "max_jitter": 24}),
    "BUS_DTYPE": (32, {"frames_sent": 0, "frames_dropped": 8, "frames_corrupt": 16, "utilisation": 24}),
    "HUBO_STATE_DTYPE": (
        3064,
        {"seq": 0, "time": 8, "imu": 16, "ft": 160, "joint": 256, "power": 2944, "loop": 2968, "bus": 3000},
    ),
    "HUBO_BOARD_CMD_DTYPE": (56, {"seq": 0, "time": 8, "command": 16, "joint": 18, "param": 24}),
}


@pytest.mark.parametrize("name", PINNED)
def test_layout_size_and_every_field_offset_are_pinned(name: str) -> None:
    dtype = getattr(m, name)
    size, offsets = PINNED[name]
    assert dtype.itemsize == size
    assert _offsets(dtype) == offsets


def test_array_fields_have_the_hubo_ach_shapes() -> None:
    ref, state, cmd = m.HUBO_REF_DTYPE, m.HUBO_STATE_DTYPE, m.HUBO_BOARD_CMD_DTYPE
    assert [ref.fields[f][0].shape for f in ("ref", "mode", "comply")] == [(HUBO_JOINT_COUNT,)] * 3
    assert state.fields["imu"][0].shape == (3,)
    assert state.fields["ft"][0].shape == (4,)
    assert state.fields["joint"][0].shape == (HUBO_JOINT_COUNT,)
    assert state.fields["bus"][0].shape == (m.BUS_COUNT,)
    assert cmd.fields["param"][0].shape == (m.BOARD_PARAM_COUNT,)


def _leaf_types(dtype: np.dtype) -> list[str]:
    if dtype.names is None:
        return [(dtype.subdtype[0] if dtype.subdtype else dtype).str]
    return [t for name in dtype.names for t in _leaf_types(dtype.fields[name][0])]


@pytest.mark.parametrize("dtype", list(m.MESSAGE_DTYPES.values()))
def test_every_field_is_explicitly_little_endian(dtype: np.dtype) -> None:
    assert all(t[0] in "<|" for t in _leaf_types(dtype))


def test_a_joint_reference_lands_at_its_hubo_ach_slot_on_the_wire() -> None:
    msg = np.zeros((), m.HUBO_REF_DTYPE)
    msg["seq"] = 7
    msg["ref"][slot_of("LSP")] = 0.5
    msg["mode"][slot_of("RKN")] = m.REF
    msg["comply"][slot_of("LF5")] = 1
    wire = m.to_bytes(msg)
    assert len(wire) == 480
    assert struct.unpack_from("<Q", wire, 0) == (7,)
    assert struct.unpack_from("<d", wire, 16 + 8 * 4) == (0.5,)
    assert struct.unpack_from("<h", wire, 352 + 2 * 29) == (1,)
    assert wire[436 + 41] == 1


def test_state_round_trips_through_bytes() -> None:
    msg = np.zeros((), m.HUBO_STATE_DTYPE)
    msg["time"] = 12.5
    msg["imu"][m.IMU_BODY]["az"] = 9.81
    msg["ft"][m.FT_LEFT_FOOT]["fz"] = 210.0
    msg["joint"]["pos"][slot_of("RHP")] = -0.3
    msg["joint"]["status"][slot_of("RHP")] = m.JointStatus.CTRL_ON | m.JointStatus.HOME_FLAG
    msg["bus"][m.BUS_UPPER]["utilisation"] = 0.78
    back = m.from_bytes(m.to_bytes(msg), m.HUBO_STATE_DTYPE)
    assert back.shape == ()
    assert back.tobytes() == msg.tobytes()
    assert back["joint"]["pos"][slot_of("RHP")] == -0.3
    assert (
        m.JointStatus(int(back["joint"]["status"][slot_of("RHP")])) == m.JointStatus.CTRL_ON | m.JointStatus.HOME_FLAG
    )


def test_from_bytes_of_bytes_is_read_only_and_of_bytearray_writable() -> None:
    wire = m.to_bytes(np.zeros((), m.HUBO_REF_DTYPE))
    assert not m.from_bytes(wire, m.HUBO_REF_DTYPE).flags.writeable
    assert m.from_bytes(bytearray(wire), m.HUBO_REF_DTYPE).flags.writeable


@pytest.mark.parametrize("name", list(m.MESSAGE_DTYPES))
def test_a_wrong_size_names_the_message_and_both_sizes(name: str) -> None:
    dtype = m.MESSAGE_DTYPES[name]
    with pytest.raises(m.MessageError, match=f"{name} must be {dtype.itemsize} bytes, got {dtype.itemsize - 1}"):
        m.from_bytes(b"\0" * (dtype.itemsize - 1), dtype)


def test_to_bytes_takes_exactly_one_structured_message() -> None:
    with pytest.raises(m.MessageError, match="hubo-ref array must hold exactly one message, this one holds 2"):
        m.to_bytes(np.zeros(2, m.HUBO_REF_DTYPE))
    with pytest.raises(m.MessageError, match="structured"):
        m.to_bytes(np.zeros(3))
    assert m.to_bytes(np.zeros(1, m.HUBO_BOARD_CMD_DTYPE)[0]) == bytes(56)  # a record works too


def test_reference_modes_have_the_hubo_ach_values() -> None:
    assert [(mode.name, int(mode)) for mode in m.RefMode] == [
        ("REF_FILTER", 0),
        ("REF", 1),
        ("COMPLIANT", 2),
        ("ENC_FILTER", 3),
    ]
    assert (m.REF_FILTER, m.REF, m.COMPLIANT, m.ENC_FILTER) == tuple(m.RefMode)


def test_status_flags_are_distinct_single_bits_with_pinned_positions() -> None:
    expected = [
        "DRIVER_ON",
        "CTRL_ON",
        "MODE",
        "LIMIT_SWITCH",
        "HOME_FLAG",
        "JAM",
        "PWM_SATURATED",
        "BIG_ERROR",
        "ENC_ERROR",
        "DRIVER_FAULT",
        "MOTOR_FAIL",
        "POS_ERR",
        "VEL_ERR",
        "ACC_ERR",
        "TEMP_ERR",
    ]
    assert [(flag.name, int(flag)) for flag in m.JointStatus] == [(n, 1 << i) for i, n in enumerate(expected)]


def test_board_command_values_are_pinned_and_zero_is_not_a_command() -> None:
    assert {c.name: int(c) for c in m.BoardCommand} == {
        "HOME": 1,
        "HOME_ALL": 2,
        "CTRL_ON": 3,
        "CTRL_OFF": 4,
        "CTRL_ALL": 5,
        "CTRL_OFF_ALL": 6,
        "INIT": 7,
        "INIT_ALL": 8,
        "RESET": 9,
        "ZERO": 10,
        "ESTOP": 11,
        "BEEP": 12,
        "SET_GAINS": 13,
    }
    with pytest.raises(m.MessageError, match="unknown command 0"):
        m.validate_board_cmd(np.zeros((), m.HUBO_BOARD_CMD_DTYPE))


def _cmd(command: int, joint: int, param: tuple[float, ...] = (0, 0, 0, 0), seq: int = 5) -> np.ndarray:
    msg = np.zeros((), m.HUBO_BOARD_CMD_DTYPE)
    msg["seq"], msg["command"], msg["joint"], msg["param"] = seq, command, joint, param
    return msg


def test_valid_board_commands_pass() -> None:
    assert m.validate_board_cmd(_cmd(m.BoardCommand.HOME, slot_of("LSP"))) is m.BoardCommand.HOME
    assert m.validate_board_cmd(_cmd(m.BoardCommand.ESTOP, m.ALL_JOINTS)) is m.BoardCommand.ESTOP
    gains = _cmd(m.BoardCommand.SET_GAINS, slot_of("RKN"), (900.0, 0.0, 12.0, 0.0))
    assert m.validate_board_cmd(m.from_bytes(m.to_bytes(gains), m.HUBO_BOARD_CMD_DTYPE)) is m.BoardCommand.SET_GAINS


@pytest.mark.parametrize(
    "command, joint, param, match",
    [
        (99, 0, (0, 0, 0, 0), "seq 5: unknown command 99"),
        (m.BoardCommand.HOME, 18, (0, 0, 0, 0), "HOME needs a joint slot.*got 18"),
        (m.BoardCommand.CTRL_ON, m.ALL_JOINTS, (0, 0, 0, 0), "CTRL_ON needs a joint slot.*got -1"),
        (m.BoardCommand.HOME_ALL, 3, (0, 0, 0, 0), "HOME_ALL acts on every joint; joint must be -1, got 3"),
        (m.BoardCommand.BEEP, 0, (float("nan"), 0, 0, 0), "BEEP parameters must be finite"),
    ],
)
def test_bad_board_commands_say_what_is_wrong(command: int, joint: int, param: tuple, match: str) -> None:
    with pytest.raises(m.MessageError, match=match):
        m.validate_board_cmd(_cmd(command, joint, param))


def test_validate_board_cmd_refuses_other_layouts() -> None:
    with pytest.raises(m.MessageError, match="hubo-board-cmd: expected one message of its layout"):
        m.validate_board_cmd(np.zeros((), m.HUBO_REF_DTYPE))


def test_channel_names_map_to_their_layouts_and_the_map_is_read_only() -> None:
    assert m.MESSAGE_DTYPES == {
        "hubo-ref": m.HUBO_REF_DTYPE,
        "hubo-state": m.HUBO_STATE_DTYPE,
        "hubo-board-cmd": m.HUBO_BOARD_CMD_DTYPE,
    }
    assert (m.HUBO_REF, m.HUBO_STATE, m.HUBO_BOARD_CMD) == ("hubo-ref", "hubo-state", "hubo-board-cmd")
    with pytest.raises(TypeError):
        m.MESSAGE_DTYPES["x"] = m.HUBO_REF_DTYPE  # type: ignore[index]
