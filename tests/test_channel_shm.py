"""Shared-memory channels only: file modes and permissions, the pinned file layout, corruption, writers in other processes."""

from __future__ import annotations

import multiprocessing
import multiprocessing.connection
import os
import stat
import time

import pytest

from lowlevel.ach_status import AchStatus, ChannelError
from lowlevel.channel import Channel, ShmNamespace
from tests.channel_helpers import FORK


def test_channels_are_created_with_exactly_the_mode_asked_whatever_the_umask(shm_ns: ShmNamespace) -> None:
    old = os.umask(0)
    try:
        shm_ns.create("loose-umask").close()
        os.umask(0o077)
        shm_ns.create("tight-umask", mode=0o644).close()
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(shm_ns.path("loose-umask")).st_mode) == 0o600
    assert stat.S_IMODE(os.stat(shm_ns.path("tight-umask")).st_mode) == 0o644
    with shm_ns.open("tight-umask") as channel:
        assert channel.info().mode == 0o644
    with pytest.raises(ValueError, match="mode"):
        shm_ns.create("bad-mode", mode=0o1777)


def _open_as_other_user(ns: ShmNamespace, name: str, conn: multiprocessing.connection.Connection) -> None:
    if os.geteuid() == 0:
        os.setgid(65534)
        os.setuid(65534)
    try:
        with ns.open(name) as channel:
            conn.send(("opened", channel.put(b"intruder").name, channel.get(last=True).data))
    except ChannelError as err:
        conn.send(("error", err.status.name, str(err)))


def _as_other_user(ns: ShmNamespace, name: str) -> tuple:
    parent, child = FORK.Pipe()
    process = FORK.Process(target=_open_as_other_user, args=(ns, name, child))
    process.start()
    assert parent.poll(10), "the child process sent no answer"
    answer = parent.recv()
    process.join(10)
    return answer


def test_permissions_give_eacces_or_a_read_only_handle(shm_ns: ShmNamespace) -> None:
    private = shm_ns.create("private")
    public = shm_ns.create("public", mode=0o644)
    public.put(b"hello")
    if os.geteuid() != 0:  # without root, remove our own access instead of switching user
        os.chmod(shm_ns.path("private"), 0)
        os.chmod(shm_ns.path("public"), 0o444)
    kind, status, message = _as_other_user(shm_ns, "private")
    assert (kind, status) == ("error", "EACCES") and "'private'" in message
    assert _as_other_user(shm_ns, "public") == ("opened", "EACCES", b"hello")
    assert public.get(last=True).data == b"hello"  # the refused put changed nothing
    private.close()
    public.close()


def _file_word(ns: ShmNamespace, name: str, offset: int, value: int) -> None:
    with open(ns.path(name), "r+b") as f:
        f.seek(offset)
        f.write(value.to_bytes(8, "little"))


# Byte offsets of the pinned file layout (16 header words, guard, index of 4-word entries).
HEADER_GUARD = 128
INDEX = 136


def test_file_layout_is_pinned(shm_ns: ShmNamespace) -> None:
    shm_ns.create("layout", 16, 512).close()
    # header 128 + guard 8 + index 17 x 32 + guard 8 + data 3 x 8192 + guard 8
    assert os.path.getsize(shm_ns.path("layout")) == 25272
    with open(shm_ns.path("layout"), "rb") as f:
        raw = f.read(INDEX)
    assert raw[:8] == b"hubo-ach"
    assert [int.from_bytes(raw[i : i + 8], "little") for i in range(8, 96, 8)] == [
        1,
        16,
        512,
        8192,
        3 * 8192,
        17,
        INDEX,
        INDEX + 17 * 32 + 8,
        25272,
        0,
        1,
    ]


def test_a_file_that_is_not_a_channel_is_corrupt(shm_ns: ShmNamespace) -> None:
    with open(os.path.join(shm_ns.directory, shm_ns.prefix + "junk"), "wb") as f:
        f.write(os.urandom(4096))
    with open(os.path.join(shm_ns.directory, shm_ns.prefix + "tiny"), "wb") as f:
        f.write(b"tiny")
    shm_ns.create("badmagic").close()
    _file_word(shm_ns, "badmagic", 0, 0xDEADBEEF)
    for name in ("junk", "tiny", "badmagic"):
        with pytest.raises(ChannelError) as err:
            shm_ns.open(name)
        assert err.value.status is AchStatus.CORRUPT and repr(name) in str(err.value)


def test_overwritten_guard_words_make_get_and_put_corrupt(shm_ns: ShmNamespace) -> None:
    with shm_ns.create("guard") as channel:
        channel.put(b"before")
        _file_word(shm_ns, "guard", HEADER_GUARD, 0)
        assert channel.get().status is AchStatus.CORRUPT
        assert channel.put(b"after") is AchStatus.CORRUPT
        with pytest.raises(ChannelError) as err:
            shm_ns.open("guard")
        assert err.value.status is AchStatus.CORRUPT


def test_an_overwritten_index_entry_is_corrupt_not_garbage(shm_ns: ShmNamespace) -> None:
    with shm_ns.create("idx", 4, 16) as channel:
        channel.put(b"frame one")
        _file_word(shm_ns, "idx", INDEX + 16, 10**9)  # entry of seq 1: offset beyond the data area
        result = channel.get()
        assert (result.status, result.data) == (AchStatus.CORRUPT, None)
        assert channel.put(b"next") is AchStatus.CORRUPT


def _write_tagged(ns: ShmNamespace, name: str, writer: int, count: int) -> None:
    with ns.open(name) as channel:
        for i in range(count):
            status = channel.put(writer.to_bytes(2, "little") + i.to_bytes(4, "little") + bytes(writer * 10 + 1))
            assert status is AchStatus.OK


def test_several_writer_processes_interleave_whole_frames(shm_ns: ShmNamespace) -> None:
    writers, per_writer = 4, 300
    with shm_ns.create("many", writers * per_writer, 64) as reader:
        processes = [FORK.Process(target=_write_tagged, args=(shm_ns, "many", w, per_writer)) for w in range(writers)]
        for p in processes:
            p.start()
        seen: dict[int, list[int]] = {w: [] for w in range(writers)}
        seqs = []
        deadline = time.monotonic() + 20
        while len(seqs) < writers * per_writer and time.monotonic() < deadline:
            result = reader.get(wait=True, timeout=1)
            if result.data is None:
                continue
            assert result.status is AchStatus.OK  # the ring holds everything: nothing missed
            writer = int.from_bytes(result.data[:2], "little")
            assert result.data[6:] == bytes(writer * 10 + 1)
            seen[writer].append(int.from_bytes(result.data[2:6], "little"))
            seqs.append(result.seq)
        for p in processes:
            p.join(10)
            assert p.exitcode == 0
    assert seqs == list(range(1, writers * per_writer + 1))
    assert all(counts == list(range(per_writer)) for counts in seen.values())


def _put_with_inherited(channel: Channel, conn: multiprocessing.connection.Connection) -> None:
    try:
        channel.put(b"x")
        conn.send("put worked")
    except RuntimeError as err:
        conn.send(str(err))


def test_a_handle_inherited_through_fork_refuses_to_write(shm_ns: ShmNamespace) -> None:
    with shm_ns.create("forked") as channel:
        parent, child = FORK.Pipe()
        process = FORK.Process(target=_put_with_inherited, args=(channel, child))
        process.start()
        assert parent.poll(10), "the child process sent no answer"
        assert "open the channel again after fork()" in parent.recv()
        process.join(10)
        assert channel.info().last_seq == 0
