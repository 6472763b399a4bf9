"""Ach semantics of lowlevel.channel, case by case and against a reference model, on both backings."""

from __future__ import annotations

import multiprocessing
import multiprocessing.connection
import os
import stat
import threading
import time
import uuid
from collections.abc import Iterator

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lowlevel.ach_status import AchStatus, ChannelError
from lowlevel.channel import Channel, MemoryNamespace, ShmNamespace

FORK = multiprocessing.get_context("fork")
Namespace = ShmNamespace | MemoryNamespace


def _cleanup(ns: ShmNamespace) -> None:
    for name in ns.list():
        ns.unlink(name)


@pytest.fixture
def shm_ns() -> Iterator[ShmNamespace]:
    ns = ShmNamespace(prefix=f"test-{uuid.uuid4().hex[:12]}-")
    yield ns
    _cleanup(ns)


@pytest.fixture(params=["shm", "memory"])
def ns(request: pytest.FixtureRequest, shm_ns: ShmNamespace) -> Namespace:
    return shm_ns if request.param == "shm" else MemoryNamespace()


def _frame(seq: int, size: int = 16) -> bytes:
    return bytes((seq * 31 + i) & 0xFF for i in range(size))


# ---------------------------------------------------------------------- names and lifecycle


@pytest.mark.parametrize("bad", ["", "a" * 64, "a/b", ".hidden", "sp ace", "tab\t", "caf\u00e9", "a\0b"])
def test_invalid_names_are_refused_everywhere(ns: Namespace, bad: str) -> None:
    for call in (lambda: ns.create(bad), lambda: ns.open(bad), lambda: ns.unlink(bad)):
        with pytest.raises(ChannelError) as err:
            call()
        assert err.value.status is AchStatus.INVALID_NAME
        assert repr(bad) in str(err.value)


def test_longest_name_and_every_allowed_character_work(ns: Namespace) -> None:
    name = ("Az09-_." * 10)[:63]
    with ns.create(name) as channel:
        assert channel.put(b"x") is AchStatus.OK
    assert name in ns.list()


def test_open_or_unlink_of_a_missing_channel_is_enoent(ns: Namespace) -> None:
    for call in (lambda: ns.open("missing"), lambda: ns.unlink("missing")):
        with pytest.raises(ChannelError) as err:
            call()
        assert err.value.status is AchStatus.ENOENT
        assert "'missing'" in str(err.value)


def test_create_of_an_existing_channel_is_eexist_unless_exist_ok(ns: Namespace) -> None:
    first = ns.create("dup", 4, 32)
    first.put(b"kept")
    with pytest.raises(ChannelError) as err:
        ns.create("dup", 4, 32)
    assert err.value.status is AchStatus.EEXIST
    again = ns.create("dup", 4, 32, exist_ok=True)
    assert again.get().data == b"kept"  # the same channel, not a new one
    with pytest.raises(ChannelError) as err:
        ns.create("dup", 8, 32, exist_ok=True)
    assert err.value.status is AchStatus.EEXIST and "8 x 32" in str(err.value)


@pytest.mark.parametrize("count, size", [(0, 16), (4, 0), (-1, 16), (2.5, 16), (True, 16)])
def test_bad_geometry_is_a_value_error(ns: Namespace, count: object, size: object) -> None:
    with pytest.raises(ValueError, match="'geo'"):
        ns.create("geo", count, size)  # type: ignore[arg-type]
    assert "geo" not in ns.list()


def test_list_and_unlink(ns: Namespace) -> None:
    for name in ("b", "a", "c"):
        ns.create(name).close()
    assert ns.list() == ["a", "b", "c"]
    kept = ns.open("b")
    kept.put(b"still here")
    ns.unlink("b")
    assert ns.list() == ["a", "c"]
    assert kept.get().data == b"still here"  # an open handle outlives the name
    kept.close()


def test_shm_list_ignores_other_prefixes_and_leaves_no_temp_files(shm_ns: ShmNamespace) -> None:
    other = ShmNamespace(prefix=f"test-{uuid.uuid4().hex[:12]}-")
    try:
        other.create("theirs").close()
        shm_ns.create("mine").close()
        assert shm_ns.list() == ["mine"]
        assert other.list() == ["theirs"]
        leftovers = [f for f in os.listdir(shm_ns.directory) if shm_ns.prefix in f and f.startswith(".")]
        assert leftovers == []
    finally:
        _cleanup(other)


def test_closed_handle_refuses_work(ns: Namespace) -> None:
    with ns.create("c") as channel:
        pass
    for call in (lambda: channel.put(b"x"), channel.get, channel.flush, channel.info):
        with pytest.raises(ValueError, match="closed"):
            call()
    channel.close()  # closing twice is harmless


def test_info_reports_geometry_and_sequence(ns: Namespace) -> None:
    with ns.create("inf", 4, 100) as channel:
        empty = channel.info()
        assert (empty.name, empty.frame_count, empty.frame_size, empty.data_size) == ("inf", 4, 100, 400)
        assert (empty.last_seq, empty.oldest_seq, empty.mode) == (0, 0, 0o600)
        for i in range(6):
            channel.put(_frame(i))
        full = channel.info()
        assert (full.last_seq, full.oldest_seq) == (6, 3)
        if isinstance(ns, ShmNamespace):
            assert full.path == ns.path("inf") and os.path.exists(full.path)
        else:
            assert full.path is None


# ---------------------------------------------------------------------- put / get semantics


def test_empty_channel_is_stale_for_every_kind_of_get(ns: Namespace) -> None:
    with ns.create("e") as channel:
        for kwargs in ({}, {"last": True}, {"copy": True}, {"last": True, "copy": True}):
            result = channel.get(**kwargs)
            assert (result.status, result.data, result.seq) == (AchStatus.STALE_FRAMES, None, 0)


def test_next_reads_every_frame_in_order_then_stale(ns: Namespace) -> None:
    with ns.create("n", 8, 16) as channel:
        for seq in (1, 2, 3):
            assert channel.put(_frame(seq)) is AchStatus.OK
        got = [channel.get() for _ in range(3)]
        assert [(r.status, r.seq, r.data) for r in got] == [(AchStatus.OK, s, _frame(s)) for s in (1, 2, 3)]
        stale = channel.get()
        assert (stale.status, stale.seq) == (AchStatus.STALE_FRAMES, 3)


def test_last_is_ok_after_one_new_put_and_missed_after_two(ns: Namespace) -> None:
    with ns.create("l", 8, 16) as channel:
        channel.put(_frame(1))
        assert channel.get(last=True).status is AchStatus.OK
        channel.put(_frame(2))
        one = channel.get(last=True)
        assert (one.status, one.seq, one.data) == (AchStatus.OK, 2, _frame(2))
        channel.put(_frame(3))
        channel.put(_frame(4))
        two = channel.get(last=True)
        assert (two.status, two.seq, two.data) == (AchStatus.MISSED_FRAME, 4, _frame(4))
        assert channel.get(last=True).status is AchStatus.STALE_FRAMES


def test_next_after_eviction_reports_missed_and_resumes_at_the_oldest_frame(ns: Namespace) -> None:
    with ns.create("ev", 4, 16) as writer, ns.open("ev") as reader:
        for seq in range(1, 11):
            writer.put(_frame(seq))
        first = reader.get()
        assert (first.status, first.seq, first.data) == (AchStatus.MISSED_FRAME, 7, _frame(7))
        rest = [reader.get() for _ in range(3)]
        assert [(r.status, r.seq) for r in rest] == [(AchStatus.OK, 8), (AchStatus.OK, 9), (AchStatus.OK, 10)]


def test_put_evicts_the_oldest_frame_when_the_ring_is_full(ns: Namespace) -> None:
    with ns.create("ring", 3, 8) as writer, ns.open("ring") as reader:
        for seq in (1, 2, 3):
            writer.put(_frame(seq, 8))
        assert reader.get().seq == 1
        writer.put(_frame(4, 8))  # evicts 1: 2 is still next
        writer.put(_frame(5, 8))  # evicts 2
        assert writer.info().oldest_seq == 3
        result = reader.get()
        assert (result.status, result.seq, result.data) == (AchStatus.MISSED_FRAME, 3, _frame(3, 8))


def test_copy_returns_the_newest_frame_again(ns: Namespace) -> None:
    with ns.create("cp") as channel:
        channel.put(b"one")
        channel.put(b"two")
        assert channel.get(last=True).data == b"two"
        for _ in range(2):
            again = channel.get(copy=True)
            assert (again.status, again.seq, again.data) == (AchStatus.OK, 2, b"two")
        assert channel.get().status is AchStatus.STALE_FRAMES
        channel.put(b"three")
        assert channel.get(copy=True).data == b"three"  # something new: copy reads it normally


def test_flush_skips_everything_already_there(ns: Namespace) -> None:
    with ns.create("fl") as writer, ns.open("fl") as reader:
        for seq in range(1, 5):
            writer.put(_frame(seq))
        reader.flush()
        assert reader.get().status is AchStatus.STALE_FRAMES
        assert reader.get(last=True).status is AchStatus.STALE_FRAMES
        writer.put(_frame(5))
        result = reader.get()
        assert (result.status, result.seq, result.data) == (AchStatus.OK, 5, _frame(5))


def test_readers_keep_independent_cursors(ns: Namespace) -> None:
    with ns.create("cur") as writer, ns.open("cur") as fast, ns.open("cur") as slow:
        writer.put(b"a")
        writer.put(b"b")
        assert fast.get(last=True).data == b"b"
        assert slow.get().data == b"a"
        assert slow.get().data == b"b"
        assert fast.get().status is AchStatus.STALE_FRAMES


def test_put_larger_than_the_data_area_is_overflow_and_changes_nothing(ns: Namespace) -> None:
    with ns.create("ov", 4, 8) as writer, ns.open("ov") as reader:
        writer.put(b"kept")
        assert writer.put(b"x" * 33) is AchStatus.OVERFLOW
        assert writer.info().last_seq == 1
        result = reader.get()
        assert (result.status, result.data) == (AchStatus.OK, b"kept")
        assert reader.get().status is AchStatus.STALE_FRAMES


def test_a_message_bigger_than_frame_size_fits_while_the_data_area_holds_it(ns: Namespace) -> None:
    with ns.create("big", 4, 8) as writer, ns.open("big") as reader:
        assert writer.info().data_size == 32
        for size in (30, 32, 9, 32):
            message = _frame(size, size)
            assert writer.put(message) is AchStatus.OK
            assert reader.get().data == message


def test_messages_never_split_across_the_end_of_the_data_area(ns: Namespace) -> None:
    """Sizes chosen so that puts keep wrapping: every frame comes back byte for byte."""
    with ns.create("wrap", 3, 16) as writer, ns.open("wrap") as reader:
        sent = {}
        for seq, size in enumerate([40, 48, 7, 33, 48, 1, 47, 20, 48, 48, 3] * 3, start=1):
            sent[seq] = _frame(seq, size)
            assert writer.put(sent[seq]) is AchStatus.OK
            result = reader.get()
            assert (result.seq, result.data) == (seq, sent[seq])
        newest = reader.get(copy=True)
        assert newest.data == sent[len(sent)]


def test_get_with_a_too_small_max_size_is_overflow_and_keeps_the_cursor(ns: Namespace) -> None:
    with ns.create("ms") as channel:
        channel.put(b"12345")
        small = channel.get(max_size=4)
        assert (small.status, small.data, small.size_needed, small.seq) == (AchStatus.OVERFLOW, None, 5, 1)
        fits = channel.get(max_size=5)
        assert (fits.status, fits.data, fits.size_needed) == (AchStatus.OK, b"12345", 0)
    with pytest.raises(ValueError, match="max_size"):
        MemoryNamespace().create("m").get(max_size=-1)


def test_zero_length_and_non_buffer_puts_raise(ns: Namespace) -> None:
    with ns.create("z") as channel:
        with pytest.raises(ValueError, match="zero-length"):
            channel.put(b"")
        with pytest.raises(TypeError, match="'z'"):
            channel.put("text")  # type: ignore[arg-type]
        assert channel.info().last_seq == 0


def test_put_accepts_any_contiguous_bytes_like(ns: Namespace) -> None:
    with ns.create("bl") as channel:
        array = np.arange(4, dtype="<u4")
        for data in (b"bytes", bytearray(b"bytearray"), memoryview(b"view"), array):
            assert channel.put(data) is AchStatus.OK
            assert channel.get().data == bytes(memoryview(data).cast("B"))
        with pytest.raises(TypeError, match="C-contiguous"):
            channel.put(np.arange(8, dtype="u1")[::2])


class _Overtaking:
    """Stands in for a reader's data view: the first copy out of it is preceded by `puts` puts,
    as if the reader had been preempted between reading the index and copying the bytes."""

    def __init__(self, view: memoryview, writer: Channel, puts: list[bytes]) -> None:
        self.view, self.writer, self.puts = view, writer, puts

    def __getitem__(self, where: slice) -> memoryview:
        while self.puts:
            self.writer.put(self.puts.pop(0))
        return self.view[where]


def test_a_reader_overtaken_mid_copy_retries_instead_of_returning_overwritten_bytes() -> None:
    ns = MemoryNamespace()
    with ns.create("slow", 1, 16) as writer, ns.open("slow") as reader:
        writer.put(_frame(1))
        # Three more 16-byte puts come round the 48-byte data area onto frame 1's bytes.
        real = reader._data
        reader._data = _Overtaking(real, writer, [_frame(2), _frame(3), _frame(4)])
        try:
            result = reader.get()
        finally:
            reader._data = real
        assert (result.status, result.seq, result.data) == (AchStatus.MISSED_FRAME, 4, _frame(4))


# ---------------------------------------------------------------------- waiting


def test_wait_returns_at_once_when_a_frame_is_unseen(ns: Namespace) -> None:
    with ns.create("w0") as channel:
        channel.put(b"ready")
        start = time.monotonic()
        assert channel.get(wait=True, timeout=5).data == b"ready"
        assert time.monotonic() - start < 1


def test_wait_with_relative_timeout_times_out(ns: Namespace) -> None:
    with ns.create("wt") as channel:
        channel.put(b"seen")
        channel.get()
        start = time.monotonic()
        result = channel.get(wait=True, timeout=0.05)
        elapsed = time.monotonic() - start
        assert (result.status, result.data, result.seq) == (AchStatus.TIMEOUT, None, 1)
        assert 0.05 <= elapsed < 1


def test_wait_with_absolute_deadline_times_out(ns: Namespace) -> None:
    with ns.create("wd") as channel:
        deadline = time.monotonic() + 0.05
        assert channel.get(wait=True, deadline=deadline).status is AchStatus.TIMEOUT
        assert time.monotonic() >= deadline
        start = time.monotonic()
        assert channel.get(wait=True, deadline=start - 1).status is AchStatus.TIMEOUT  # already past
        assert time.monotonic() - start < 1


def test_wait_wakes_up_for_a_put_from_another_thread(ns: Namespace) -> None:
    with ns.create("wth") as reader, ns.open("wth") as writer:
        timer = threading.Timer(0.05, writer.put, args=(b"late",))
        timer.start()
        start = time.monotonic()
        result = reader.get(wait=True, timeout=5)
        timer.join()
        assert (result.status, result.data) == (AchStatus.OK, b"late")
        assert time.monotonic() - start < 1


def test_wait_ignores_copy_and_waits_for_a_new_frame(ns: Namespace) -> None:
    with ns.create("wc") as channel:
        channel.put(b"old")
        channel.get()
        assert channel.get(wait=True, copy=True, timeout=0.02).status is AchStatus.TIMEOUT


def test_cancel_ends_a_wait_in_progress(ns: Namespace) -> None:
    with ns.create("can") as channel:
        timer = threading.Timer(0.05, channel.cancel)
        timer.start()
        start = time.monotonic()
        result = channel.get(wait=True)  # no timeout: only cancel can end it
        timer.join()
        assert result.status is AchStatus.CANCELED
        assert time.monotonic() - start < 1
        assert channel.get(wait=True, timeout=0.02).status is AchStatus.TIMEOUT  # cancel was used up


def test_cancel_before_a_wait_cancels_that_wait(ns: Namespace) -> None:
    with ns.create("can2") as channel:
        channel.cancel()
        assert channel.get(wait=True, timeout=5).status is AchStatus.CANCELED


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"wait": True, "timeout": 1, "deadline": 1}, "not both"),
        ({"timeout": 1}, "only apply with wait"),
        ({"deadline": 1}, "only apply with wait"),
        ({"wait": True, "timeout": -1}, ">= 0"),
        ({"wait": True, "timeout": float("nan")}, ">= 0"),
    ],
)
def test_bad_wait_arguments_are_value_errors(ns: Namespace, kwargs: dict, match: str) -> None:
    with ns.create("wa") as channel, pytest.raises(ValueError, match=match):
        channel.get(**kwargs)


# ---------------------------------------------------------------------- shared memory only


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


def _put_after(ns: ShmNamespace, name: str, delay: float, data: bytes) -> None:
    time.sleep(delay)
    with ns.open(name) as channel:
        channel.put(data)


def test_wait_wakes_up_for_a_put_from_another_process(shm_ns: ShmNamespace) -> None:
    with shm_ns.create("xproc") as reader:
        process = FORK.Process(target=_put_after, args=(shm_ns, "xproc", 0.1, b"from child"))
        process.start()
        start = time.monotonic()
        result = reader.get(wait=True, timeout=5)
        elapsed = time.monotonic() - start
        process.join(5)
        assert (result.status, result.data) == (AchStatus.OK, b"from child")
        assert 0.05 < elapsed < 2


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


# ---------------------------------------------------------------------- reference model


class _Model:
    """The ring as Ach documents it: at most frame_count frames, per-reader cursors."""

    def __init__(self, frame_count: int, frame_size: int) -> None:
        self.frame_count = frame_count
        self.frame_size = frame_size
        self.data_size = frame_count * frame_size
        self.frames: dict[int, bytes] = {}
        self.last = 0
        self.oldest = 1
        self.cursors: dict[int, int] = {}

    def put(self, data: bytes) -> AchStatus:
        if len(data) > self.data_size:
            return AchStatus.OVERFLOW
        self.last += 1
        self.frames[self.last] = data
        return AchStatus.OK

    def check_oldest(self, oldest: int) -> None:
        """The channel may evict early only to make room for messages larger than frame_size."""
        by_count = max(1, self.last - self.frame_count + 1)
        assert max(self.oldest, by_count) <= oldest <= self.last
        if all(len(self.frames[s]) <= self.frame_size for s in range(by_count, self.last + 1)):
            assert oldest == by_count
        self.oldest = oldest

    def get(self, reader: int, last: bool, copy: bool, max_size: int | None, wait: bool) -> tuple:
        cursor = self.cursors.get(reader, 0)
        copy = copy and not wait
        if self.last == 0 or (self.last == cursor and not copy):
            return (AchStatus.TIMEOUT if wait else AchStatus.STALE_FRAMES, None, cursor, 0)
        status = AchStatus.OK
        if self.last == cursor or last:
            target = self.last
            if self.last - cursor > 1:
                status = AchStatus.MISSED_FRAME
        else:
            target = cursor + 1
            if target < self.oldest:
                target, status = self.oldest, AchStatus.MISSED_FRAME
        data = self.frames[target]
        if max_size is not None and len(data) > max_size:
            return (AchStatus.OVERFLOW, None, target, len(data))
        self.cursors[reader] = target
        return (status, data, target, 0)

    def flush(self, reader: int) -> None:
        self.cursors[reader] = self.last


def _assert_holds(ns: Namespace, model: _Model) -> None:
    """Every frame the channel claims to hold reads back as it was put (no overlap, no tear)."""
    with ns.open("model") as fresh:
        got = [fresh.get() for _ in range(model.last - model.oldest + 1)]
    assert [(r.seq, r.data) for r in got] == [(s, model.frames[s]) for s in range(model.oldest, model.last + 1)]


_OPS = st.lists(
    st.one_of(
        st.tuples(st.just("put"), st.integers(1, 50), st.integers(0, 255)),
        st.tuples(
            st.just("get"),
            st.integers(0, 2),
            st.booleans(),
            st.booleans(),
            st.one_of(st.none(), st.integers(0, 100)),
            st.booleans(),
        ),
        st.tuples(st.just("flush"), st.integers(0, 2)),
    ),
    max_size=60,
)


@settings(max_examples=400, deadline=None)
@given(frame_count=st.integers(1, 8), frame_size=st.integers(1, 8), data=st.data())
def test_every_frame_held_reads_back_intact_whatever_the_sizes(
    frame_count: int, frame_size: int, data: st.DataObject
) -> None:
    """Long runs of puts of any size up to the data area: the eviction rule is what is tested."""
    sizes = data.draw(st.lists(st.integers(1, frame_count * frame_size + 1), min_size=10, max_size=80))
    ns = MemoryNamespace()
    model = _Model(frame_count, frame_size)
    with ns.create("model", frame_count, frame_size) as writer:
        for size in sizes:
            message = bytes((model.last * 7 + i) & 0xFF for i in range(size))
            status = writer.put(message)
            assert status is model.put(message)
            if status is AchStatus.OK:
                model.check_oldest(writer.info().oldest_seq)
                _assert_holds(ns, model)


@pytest.mark.parametrize("backing", ["memory", "shm"])
@settings(max_examples=150, deadline=None)
@given(frame_count=st.integers(1, 6), frame_size=st.integers(1, 8), ops=_OPS)
def test_ring_matches_the_reference_model(backing: str, frame_count: int, frame_size: int, ops: list) -> None:
    ns: Namespace = MemoryNamespace() if backing == "memory" else ShmNamespace(prefix=f"test-{uuid.uuid4().hex}-")
    model = _Model(frame_count, frame_size)
    writer = ns.create("model", frame_count, frame_size)
    readers = [ns.open("model") for _ in range(3)]
    try:
        for op in ops:
            if op[0] == "put":
                _, size, fill = op
                data = bytes((fill + model.last + i) & 0xFF for i in range(size))
                status = writer.put(data)
                assert status is model.put(data)
                if status is AchStatus.OK:
                    model.check_oldest(writer.info().oldest_seq)
                    _assert_holds(ns, model)
            elif op[0] == "get":
                _, reader, last, copy, max_size, wait = op
                timing = {"wait": True, "timeout": 0} if wait else {}
                result = readers[reader].get(last=last, copy=copy, max_size=max_size, **timing)
                expected = model.get(reader, last, copy, max_size, wait)
                assert (result.status, result.data, result.seq, result.size_needed) == expected, op
            else:
                readers[op[1]].flush()
                model.flush(op[1])
    finally:
        for channel in [writer, *readers]:
            channel.close()
        ns.unlink("model")
