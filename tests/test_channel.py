"""Ach semantics of lowlevel.channel case by case, on both backings: names and lifecycle, put and get."""

from __future__ import annotations

import os
import uuid

import numpy as np
import pytest

from lowlevel.ach_status import AchStatus, ChannelError
from lowlevel.channel import Channel, MemoryNamespace, ShmNamespace
from tests.channel_helpers import Namespace, frame_bytes, unlink_all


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
        unlink_all(other)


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
            channel.put(frame_bytes(i))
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
            assert channel.put(frame_bytes(seq)) is AchStatus.OK
        got = [channel.get() for _ in range(3)]
        assert [(r.status, r.seq, r.data) for r in got] == [(AchStatus.OK, s, frame_bytes(s)) for s in (1, 2, 3)]
        stale = channel.get()
        assert (stale.status, stale.seq) == (AchStatus.STALE_FRAMES, 3)


def test_last_is_ok_after_one_new_put_and_missed_after_two(ns: Namespace) -> None:
    with ns.create("l", 8, 16) as channel:
        channel.put(frame_bytes(1))
        assert channel.get(last=True).status is AchStatus.OK
        channel.put(frame_bytes(2))
        one = channel.get(last=True)
        assert (one.status, one.seq, one.data) == (AchStatus.OK, 2, frame_bytes(2))
        channel.put(frame_bytes(3))
        channel.put(frame_bytes(4))
        two = channel.get(last=True)
        assert (two.status, two.seq, two.data) == (AchStatus.MISSED_FRAME, 4, frame_bytes(4))
        assert channel.get(last=True).status is AchStatus.STALE_FRAMES


def test_next_after_eviction_reports_missed_and_resumes_at_the_oldestframe_bytes(ns: Namespace) -> None:
    with ns.create("ev", 4, 16) as writer, ns.open("ev") as reader:
        for seq in range(1, 11):
            writer.put(frame_bytes(seq))
        first = reader.get()
        assert (first.status, first.seq, first.data) == (AchStatus.MISSED_FRAME, 7, frame_bytes(7))
        rest = [reader.get() for _ in range(3)]
        assert [(r.status, r.seq) for r in rest] == [(AchStatus.OK, 8), (AchStatus.OK, 9), (AchStatus.OK, 10)]


def test_put_evicts_the_oldest_frame_when_the_ring_is_full(ns: Namespace) -> None:
    with ns.create("ring", 3, 8) as writer, ns.open("ring") as reader:
        for seq in (1, 2, 3):
            writer.put(frame_bytes(seq, 8))
        assert reader.get().seq == 1
        writer.put(frame_bytes(4, 8))  # evicts 1: 2 is still next
        writer.put(frame_bytes(5, 8))  # evicts 2
        assert writer.info().oldest_seq == 3
        result = reader.get()
        assert (result.status, result.seq, result.data) == (AchStatus.MISSED_FRAME, 3, frame_bytes(3, 8))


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
            writer.put(frame_bytes(seq))
        reader.flush()
        assert reader.get().status is AchStatus.STALE_FRAMES
        assert reader.get(last=True).status is AchStatus.STALE_FRAMES
        writer.put(frame_bytes(5))
        result = reader.get()
        assert (result.status, result.seq, result.data) == (AchStatus.OK, 5, frame_bytes(5))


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
            message = frame_bytes(size, size)
            assert writer.put(message) is AchStatus.OK
            assert reader.get().data == message


def test_messages_never_split_across_the_end_of_the_data_area(ns: Namespace) -> None:
    """Sizes chosen so that puts keep wrapping: every frame comes back byte for byte."""
    with ns.create("wrap", 3, 16) as writer, ns.open("wrap") as reader:
        sent = {}
        for seq, size in enumerate([40, 48, 7, 33, 48, 1, 47, 20, 48, 48, 3] * 3, start=1):
            sent[seq] = frame_bytes(seq, size)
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
        writer.put(frame_bytes(1))
        # Three more 16-byte puts come round the 48-byte data area onto frame 1's bytes.
        real = reader._data
        reader._data = _Overtaking(real, writer, [frame_bytes(2), frame_bytes(3), frame_bytes(4)])
        try:
            result = reader.get()
        finally:
            reader._data = real
        assert (result.status, result.seq, result.data) == (AchStatus.MISSED_FRAME, 4, frame_bytes(4))
