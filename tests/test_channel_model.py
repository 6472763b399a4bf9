"""lowlevel.channel against a reference model of the Ach ring (hypothesis), on both backings."""

from __future__ import annotations

import uuid

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lowlevel.ach_status import AchStatus
from lowlevel.channel import MemoryNamespace, ShmNamespace
from tests.channel_helpers import Namespace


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
