"""`hubo-drc ach ...` through the real command line entry point."""

from __future__ import annotations

import os
import stat
import threading
import uuid
from collections.abc import Iterator

import numpy as np
import pytest

from executive.cli import main
from lowlevel import messages as m
from lowlevel.channel import ShmNamespace
from lowlevel.joints import slot_of


@pytest.fixture
def ns() -> Iterator[ShmNamespace]:
    namespace = ShmNamespace(prefix=f"test-{uuid.uuid4().hex[:12]}-")
    yield namespace
    for name in namespace.list():
        namespace.unlink(name)


def ach(ns: ShmNamespace, *argv: str) -> int:
    return main(["ach", *argv, "--prefix", ns.prefix])


def test_mk_ls_info_rm(ns: ShmNamespace, capsys: pytest.CaptureFixture[str]) -> None:
    assert ach(ns, "mk", "cam", "--frames", "4", "--size", "1000", "--mode", "0644") == 0
    assert ach(ns, "mk", m.HUBO_STATE) == 0
    assert stat.S_IMODE(os.stat(ns.path("cam")).st_mode) == 0o644
    assert stat.S_IMODE(os.stat(ns.path(m.HUBO_STATE)).st_mode) == 0o600
    capsys.readouterr()

    assert ach(ns, "ls") == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["NAME", "FRAMES", "FRAME_SIZE", "LAST_SEQ", "MODE", "PROBLEM"]
    assert [line.split() for line in lines[1:]] == [
        ["cam", "4", "1000", "0", "0644"],
        ["hubo-state", "16", "3064", "0", "0600"],
    ]

    ns.open("cam").put(b"one")
    assert ach(ns, "info", "cam") == 0
    info = capsys.readouterr().out
    assert "frames:      4" in info and "data size:   4000 B" in info and "last seq:    1" in info
    assert "layout:      unknown" in info
    assert ach(ns, "info", m.HUBO_STATE) == 0
    assert "layout:      hubo-state message, 3064 bytes" in capsys.readouterr().out

    assert ach(ns, "rm", "cam") == 0
    assert ns.list() == [m.HUBO_STATE]


def test_ls_of_an_empty_namespace_says_so(ns: ShmNamespace, capsys: pytest.CaptureFixture[str]) -> None:
    assert ach(ns, "ls") == 0
    out = capsys.readouterr()
    assert out.out == "" and f"no channels in /dev/shm with prefix {ns.prefix!r}" in out.err


def test_cat_decodes_hubo_ref(ns: ShmNamespace, capsys: pytest.CaptureFixture[str]) -> None:
    msg = np.zeros((), m.HUBO_REF_DTYPE)
    msg["seq"], msg["time"] = 42, 1.25
    msg["ref"][slot_of("LSP")], msg["mode"][slot_of("LSP")] = -0.5, m.REF
    msg["comply"][slot_of("RKN")] = 1
    with ns.create(m.HUBO_REF, 4, m.HUBO_REF_DTYPE.itemsize) as channel:
        channel.put(m.to_bytes(msg))
    assert ach(ns, "cat", m.HUBO_REF, "--count", "1") == 0
    out = capsys.readouterr().out
    assert out.startswith("--- seq 1, 480 bytes\nseq 42  time 1.250000 s\n")
    assert "  LSP  ref -0.50000 rad  mode REF         comply 0" in out
    assert "  RKN  ref +0.00000 rad  mode REF_FILTER  comply 1" in out
    assert len([line for line in out.splitlines() if " ref " in line]) == 40  # every named slot


def test_cat_decodes_hubo_state_and_board_cmd(ns: ShmNamespace, capsys: pytest.CaptureFixture[str]) -> None:
    state = np.zeros((), m.HUBO_STATE_DTYPE)
    state["joint"]["pos"][slot_of("RHP")] = -0.25
    state["joint"]["status"][slot_of("RHP")] = m.JointStatus.CTRL_ON | m.JointStatus.JAM
    state["bus"][m.BUS_LOWER]["utilisation"] = 0.78
    with ns.create(m.HUBO_STATE, 2, m.HUBO_STATE_DTYPE.itemsize) as channel:
        channel.put(m.to_bytes(state))
    cmd = np.zeros((), m.HUBO_BOARD_CMD_DTYPE)
    cmd["seq"], cmd["command"], cmd["joint"], cmd["param"] = 3, m.BoardCommand.BEEP, slot_of("LEB"), (0.5, 0, 0, 0)
    with ns.create(m.HUBO_BOARD_CMD) as channel:
        channel.put(m.to_bytes(cmd))
    assert ach(ns, "cat", m.HUBO_STATE, "--count", "1") == 0
    out = capsys.readouterr().out
    rhp = next(line for line in out.splitlines() if line.startswith("  RHP "))
    assert "-0.2500" in rhp and rhp.endswith("CTRL_ON|JAM")
    assert "bus lower sent 0  dropped 0  corrupt 0  use 78.0 %" in out
    assert ach(ns, "cat", m.HUBO_BOARD_CMD, "--count", "1") == 0
    assert "seq 3  time 0.000000 s  BEEP LEB  param [0.5 0 0 0]" in capsys.readouterr().out


def test_cat_shows_unknown_channels_and_wrong_sizes_in_hex(
    ns: ShmNamespace, capsys: pytest.CaptureFixture[str]
) -> None:
    with ns.create("raw") as raw, ns.create(m.HUBO_REF) as ref:
        raw.put(b"hello, channel!!tail")
        ref.put(b"short")
    assert ach(ns, "cat", "raw", "--count", "1") == 0
    assert capsys.readouterr().out == (
        "--- seq 1, 20 bytes\n"
        "00000000  68 65 6c 6c 6f 2c 20 63 68 61 6e 6e 65 6c 21 21  hello, channel!!\n"
        "00000010  74 61 69 6c                                      tail\n"
    )
    assert ach(ns, "cat", m.HUBO_REF, "--count", "1") == 0
    out = capsys.readouterr().out
    assert "(not a hubo-ref message: 5 bytes, the layout has 480)" in out and "73 68 6f 72 74" in out


def test_cat_prints_frames_in_order_as_they_arrive(ns: ShmNamespace, capsys: pytest.CaptureFixture[str]) -> None:
    channel = ns.create("live")
    channel.put(b"already there")
    frames = [b"first new", b"second new"]
    timers = [threading.Timer(0.05 * (i + 1), channel.put, args=(f,)) for i, f in enumerate(frames)]
    for timer in timers:
        timer.start()
    assert ach(ns, "cat", "live", "--count", "3", "--timeout", "5") == 0
    for timer in timers:
        timer.join()
    out = capsys.readouterr().out
    assert [line for line in out.splitlines() if line.startswith("---")] == [
        "--- seq 1, 13 bytes",
        "--- seq 2, 9 bytes",
        "--- seq 3, 10 bytes",
    ]
    channel.close()


def test_cat_last_skips_the_backlog(ns: ShmNamespace, capsys: pytest.CaptureFixture[str]) -> None:
    with ns.create("backlog") as channel:
        for i in range(5):
            channel.put(bytes([i]))
    assert ach(ns, "cat", "backlog", "--last", "--count", "1") == 0
    assert capsys.readouterr().out.startswith("--- seq 5, 1 bytes\n")


def test_cat_gives_up_after_the_timeout(ns: ShmNamespace, capsys: pytest.CaptureFixture[str]) -> None:
    ns.create("quiet").close()
    assert ach(ns, "cat", "quiet", "--timeout", "0.05") == 1
    assert "no new frame on 'quiet' within 0.05 s" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv",
    [
        ["cat", "bad/name"],
        ["info", ".hidden"],
        ["rm", "sp ace"],
        ["mk", "x" * 64],
        ["mk", "nul\0byte"],
        ["mk", "../escape"],
    ],
)
def test_bad_names_exit_2_with_a_clear_message(
    ns: ShmNamespace, capsys: pytest.CaptureFixture[str], argv: list[str]
) -> None:
    assert ach(ns, *argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("hubo-drc: error: channel ") and repr(argv[1]) in err and "INVALID_NAME" in err
    assert ns.list() == []


@pytest.mark.parametrize("action", ["cat", "info", "rm"])
def test_a_missing_channel_exits_2(ns: ShmNamespace, capsys: pytest.CaptureFixture[str], action: str) -> None:
    assert ach(ns, action, "nothing") == 2
    err = capsys.readouterr().err
    assert "channel 'nothing'" in err and "no such channel" in err and "hubo-drc ach ls" in err


@pytest.mark.parametrize(
    "argv, message",
    [
        (["mk", "dup"], "already exists"),
        (["mk", "new", "--mode", "0999"], "--mode '0999': expected octal permission bits"),
        (["mk", "new", "--mode", "01777"], "--mode '01777'"),
        (["mk", "new", "--frames", "0"], "argument --frames: expected a whole number in [1, 1073741824], got 0"),
        (["mk", "new", "--size", "-4"], "argument --size: expected a whole number in [1, 1073741824], got -4"),
        (["mk", "new", "--frames", "100000000", "--size", "100000000"], "needs a 30 PB file; /dev/shm has"),
        (["cat", "dup", "--count", "0"], "argument --count: expected a whole number in [1,"),
        (["cat", "dup", "--timeout", "-1"], "argument --timeout: expected a duration in seconds >= 0, got '-1'"),
        (["cat", "dup", "--timeout", "nan"], "argument --timeout: expected a finite number, got 'nan'"),
    ],
)
def test_bad_arguments_exit_2_and_change_nothing(
    ns: ShmNamespace, capsys: pytest.CaptureFixture[str], argv: list[str], message: str
) -> None:
    ns.create("dup").close()
    assert ach(ns, *argv) == 2
    assert message in capsys.readouterr().err
    assert ns.list() == ["dup"]
    assert not [f for f in os.listdir(ns.directory) if f.startswith(f".{ns.prefix}")]  # no temporary file either


def test_a_corrupt_channel_is_reported_not_decoded(ns: ShmNamespace, capsys: pytest.CaptureFixture[str]) -> None:
    ns.create("broken").close()
    with open(ns.path("broken"), "r+b") as f:
        f.write(b"garbage!")
    assert ach(ns, "cat", "broken") == 2
    assert "channel 'broken'" in capsys.readouterr().err
    assert ach(ns, "ls") == 0
    row = capsys.readouterr().out.splitlines()[1]
    assert row.split()[:5] == ["broken", "-", "-", "-", "-"] and "bad magic number" in row and "CORRUPT" in row


def test_ls_and_info_report_foreign_files_and_directories(ns: ShmNamespace, capsys: pytest.CaptureFixture[str]) -> None:
    ns.create("good").close()
    with open(ns.path("short"), "wb") as f:
        f.write(os.urandom(300))
    with open(ns.path("huge"), "wb") as f:  # sparse, far larger than the memory that could map it
        f.truncate(2**54)
    os.mkdir(ns.path("folder"))
    try:
        assert ach(ns, "ls") == 0
        rows = {line.split()[0]: line for line in capsys.readouterr().out.splitlines()[1:]}
        assert rows["good"].split() == ["good", "16", "512", "0", "0600"]
        assert "300 bytes, not a channel file (CORRUPT)" in rows["short"]
        assert "bad magic number" in rows["huge"]
        for action in ("info", "cat", "rm"):
            assert ach(ns, action, "folder") == 2
            assert "a directory, not a channel file" in capsys.readouterr().err
            assert ach(ns, action if action != "rm" else "info", "huge") == 2
            assert "not a channel file (bad magic number)" in capsys.readouterr().err
        assert os.path.isdir(ns.path("folder"))
    finally:
        os.rmdir(ns.path("folder"))
