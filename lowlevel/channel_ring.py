"""The Ach-style ring of frames, on any backing: put, get (newest or next), wait, per-reader cursors.

Differences from Ach, all for crash safety:

* No mutex and no dirty flag in shared memory. Writers serialise with `flock` on the file,
  which the kernel drops when a writer dies. Readers never lock: each index entry carries a
  sequence lock (odd while its frame is being written), and the header's `last_seq` is
  published only after a frame is complete, so a writer killed mid-put leaves the last
  complete frame readable and the next put simply overwrites the half-written one.
* The newest complete frame is never overwritten by the put that follows it. For that the
  index has one spare entry (frame_count + 1) and the data area is three times
  `data_size` (= frame_count * frame_size, the largest message accepted, as in Ach); see
  `_place` for why three is enough and two is not.

Readers poll for new frames while waiting (spin briefly, then sleep tens of microseconds):
Python has no portable futex or process-shared condition variable, and a condition variable
in shared memory is exactly what Ach cannot recover when its owner dies.

The seqlock relies on the CPU keeping stores in order and loads in order (x86-64 TSO); the
module refuses to load on a big-endian host rather than misread the layout.

It runs the ring on a backing's bytes (`lowlevel.channel_shm`, `lowlevel.channel_memory`);
it must stay free of message layouts, of the simulator and of MuJoCo.
"""

from __future__ import annotations

import contextlib
import mmap
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final, Protocol

from lowlevel.ach_status import AchStatus
from lowlevel.channel_layout import (
    E_LOCK,
    E_OFFSET,
    E_SEQ,
    E_SIZE,
    ENTRY_WORDS,
    GUARD_DATA,
    GUARD_HEADER,
    GUARD_INDEX,
    MAGIC,
    VERSION,
    W_FIRST,
    W_LAST,
    W_MAGIC,
    W_VERSION,
    WORD,
    Geometry,
)


@dataclass(frozen=True)
class GetResult:
    """What `Channel.get` found.

    `data` is set for OK and MISSED_FRAME. `seq` is the sequence number of the frame returned
    (or, on OVERFLOW, of the frame that did not fit); otherwise the reader's cursor.
    `size_needed` is the frame's size on OVERFLOW, else 0.
    """

    status: AchStatus
    data: bytes | None
    seq: int
    size_needed: int


@dataclass(frozen=True)
class ChannelInfo:
    """A snapshot of a channel's geometry and state."""

    name: str
    frame_count: int
    frame_size: int
    data_size: int
    last_seq: int
    mode: int
    path: str | None
    oldest_seq: int


class _Backing(Protocol):
    """Where a channel's bytes live, and how writers exclude each other and readers wait."""

    @property
    def buffer(self) -> bytearray | mmap.mmap: ...  # read-only here, so either backing's own type fits

    writable: bool
    path: str | None

    def writer_lock(self) -> contextlib.AbstractContextManager[None]:
        """Held around a put: excludes other writers; on a clean exit wakes waiting readers."""

    def wait(
        self, words: memoryview, cursor: int, deadline: float | None, canceled: Callable[[], bool]
    ) -> AchStatus: ...
    def mode(self) -> int: ...
    def check_process(self, name: str) -> None: ...
    def close(self) -> None: ...


class Channel:
    """One handle on a channel: writes frames, and reads them with its own cursor.

    Get one from `ShmNamespace`/`MemoryNamespace` `.create()` or `.open()`. Each handle keeps
    its reader cursor in the process (never in the channel), so readers cannot slow writers
    down. Calls on one handle are serialised; give each thread its own handle for parallel
    reads. A handle must not cross `fork()`: open the channel again in the child.
    """

    def __init__(self, name: str, backing: _Backing, geometry: Geometry) -> None:
        self.name: Final = name
        self._backing = backing
        self._geometry = geometry
        self._view = memoryview(backing.buffer)
        self._words = self._view.cast("Q")
        self._data = self._view[geometry.data_offset : geometry.data_offset + geometry.capacity]
        self._index_word = geometry.index_offset // WORD
        (self._guard_h, _), (self._guard_i, _), (self._guard_d, _) = geometry.guard_words
        self._seq = 0
        self._cancel = False
        self._closed = False
        self._lock = threading.Lock()
        self._writer_lock = threading.Lock()

    def __repr__(self) -> str:
        g = self._geometry
        where = self._backing.path or "memory"
        return f"<Channel {self.name!r} {g.frame_count}x{g.frame_size} B at {where}>"

    def __enter__(self) -> Channel:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Release this handle (the channel itself stays; see the namespace's `unlink`)."""
        if self._closed:
            return
        self._closed = True
        self._data.release()
        self._words.release()
        self._view.release()
        self._backing.close()

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"channel {self.name!r}: this handle is closed")

    def _intact(self) -> bool:
        w = self._words
        return (
            w[W_MAGIC] == MAGIC
            and w[W_VERSION] == VERSION
            and w[self._guard_h] == GUARD_HEADER
            and w[self._guard_i] == GUARD_INDEX
            and w[self._guard_d] == GUARD_DATA
        )

    def _entry(self, seq: int) -> int:
        """Word position of the index entry that holds frame `seq`."""
        return self._index_word + ((seq - 1) % self._geometry.index_count) * ENTRY_WORDS

    # ------------------------------------------------------------------ writing

    def put(self, data: bytes | bytearray | memoryview) -> AchStatus:
        """Append one message; evicts the oldest frames as needed and never waits for readers.

        Returns OK, OVERFLOW (message larger than `data_size`: nothing changes), EACCES (the
        handle is read-only) or CORRUPT (guard words overwritten). A zero-length message
        raises ValueError.
        """
        self._check_open()
        try:
            view = memoryview(data).cast("B")
        except TypeError as err:
            raise TypeError(
                f"channel {self.name!r}: put needs a C-contiguous bytes-like object, got {type(data).__name__} ({err})"
            ) from None
        size = view.nbytes
        if size == 0:
            raise ValueError(f"channel {self.name!r}: a zero-length put is invalid")
        if not self._backing.writable:
            return AchStatus.EACCES
        if size > self._geometry.data_size:
            return AchStatus.OVERFLOW
        self._backing.check_process(self.name)
        with self._writer_lock, self._backing.writer_lock():
            return self._put_locked(view, size)

    def _place(self, last: int, size: int) -> tuple[int, int] | None:
        """(data offset for a new message of `size` bytes, end of the newest frame), or None if
        the newest index entry is corrupt.

        The message goes right after the newest frame [a, b), or wraps to 0 when it would run
        past the end. It must never overlap the newest frame, so that a writer dying mid-put
        leaves that frame intact. With capacity C and messages of at most D bytes: wrapping
        means b + size > C, and a >= b - D, so a > C - size - D; [0, size) clears [a, b) when
        a >= size, guaranteed once C >= 3 D (C = 2 D fails for size = D with a = D/2).
        """
        if last == 0:
            return 0, 0
        entry = self._entry(last)
        w = self._words
        end = w[entry + E_OFFSET] + w[entry + E_SIZE]
        if w[entry + E_SEQ] != last or end > self._geometry.capacity:
            return None
        return (end if end + size <= self._geometry.capacity else 0), end

    def _put_locked(self, view: memoryview, size: int) -> AchStatus:
        if not self._intact():
            return AchStatus.CORRUPT
        w = self._words
        last, first = w[W_LAST], w[W_FIRST]
        placed = self._place(last, size)
        if placed is None:
            return AchStatus.CORRUPT
        offset, newest_end = placed
        seq = last + 1
        new_first = max(first, seq - self._geometry.frame_count + 1)
        # Evict every frame up to the newest one the message overlaps, so the frames held stay
        # a contiguous run of sequence numbers. Held frames are disjoint and, oldest first,
        # lie in at most two ascending runs: frames above the newest frame's end (written
        # before the last wrap), then frames from low addresses up to the newest. Appending
        # after the newest can only hit the start of the first run; wrapping to 0 can only hit
        # the start of the second, so the scan skips the first run and stops at the first
        # frame that is clear.
        wrapped = offset == 0
        old = new_first
        while old <= last:
            entry = self._entry(old)
            old_offset = w[entry + E_OFFSET]
            if wrapped and old_offset >= newest_end:
                old += 1
                continue
            if old_offset >= offset + size or old_offset + w[entry + E_SIZE] <= offset:
                break
            old += 1
            new_first = old
        # Order matters for lock-free readers: evict (first_seq) before touching any bytes,
        # mark the entry odd while it is inconsistent, publish last_seq only at the end.
        if new_first != first:
            w[W_FIRST] = new_first
        entry = self._entry(seq)
        lock = (w[entry + E_LOCK] + 1) | 1  # stays odd if a dead writer left it odd
        w[entry + E_LOCK] = lock
        self._data[offset : offset + size] = view
        w[entry + E_SEQ] = seq
        w[entry + E_OFFSET] = offset
        w[entry + E_SIZE] = size
        w[entry + E_LOCK] = lock + 1
        w[W_LAST] = seq
        return AchStatus.OK

    # ------------------------------------------------------------------ reading

    def get(
        self,
        *,
        last: bool = False,
        wait: bool = False,
        timeout: float | None = None,
        deadline: float | None = None,
        copy: bool = False,
        max_size: int | None = None,
    ) -> GetResult:
        """Read a frame for this handle's cursor.

        Default: the next frame in order (MISSED_FRAME if it was evicted; the oldest held
        frame is returned). `last`: the newest frame (MISSED_FRAME if it skips any).
        `copy`: with nothing new, return the newest frame again (OK) instead of STALE_FRAMES.
        `wait`: block until there is a frame this handle has not seen, at most `timeout`
        seconds or until `deadline` (`time.monotonic()`), else TIMEOUT; `cancel()` ends the
        wait with CANCELED. With `wait`, `copy` has no effect. `max_size`: a larger frame
        gives OVERFLOW with `size_needed`, and the cursor does not move.
        """
        self._check_open()
        limit = self._wait_limit(wait, timeout, deadline)
        if max_size is not None and (isinstance(max_size, bool) or not isinstance(max_size, int) or max_size < 0):
            raise ValueError(f"channel {self.name!r}: max_size must be a non-negative integer, got {max_size!r}")
        with self._lock:
            while True:
                result = self._try_get(last, copy and not wait, max_size)
                if result.status is not AchStatus.STALE_FRAMES or not wait:
                    return result
                status = self._backing.wait(self._words, self._seq, limit, self._take_cancel)
                if status is not AchStatus.OK:
                    return GetResult(status, None, self._seq, 0)

    def _wait_limit(self, wait: bool, timeout: float | None, deadline: float | None) -> float | None:
        if timeout is not None and deadline is not None:
            raise ValueError(f"channel {self.name!r}: give timeout or deadline, not both")
        if not wait:
            if timeout is not None or deadline is not None:
                raise ValueError(f"channel {self.name!r}: timeout/deadline only apply with wait=True")
            return None
        if timeout is not None:
            if not timeout >= 0:  # also rejects NaN
                raise ValueError(f"channel {self.name!r}: timeout must be >= 0 seconds, got {timeout!r}")
            return time.monotonic() + timeout
        if deadline is not None and deadline != deadline:
            raise ValueError(f"channel {self.name!r}: deadline is NaN")
        return deadline

    def _take_cancel(self) -> bool:
        if self._cancel:
            self._cancel = False
            return True
        return False

    def _try_get(self, last: bool, copy: bool, max_size: int | None) -> GetResult:
        if not self._intact():
            return GetResult(AchStatus.CORRUPT, None, self._seq, 0)
        w = self._words
        cursor = self._seq
        while True:
            # first_seq before last_seq: a writer never evicts the newest frame, so read in this
            # order first_seq <= last_seq holds unless the header is damaged.
            oldest = w[W_FIRST]
            newest = w[W_LAST]
            if newest < cursor or (newest and oldest > newest):
                return GetResult(AchStatus.CORRUPT, None, cursor, 0)
            if newest == 0 or (newest == cursor and not copy):
                return GetResult(AchStatus.STALE_FRAMES, None, cursor, 0)
            status = AchStatus.OK
            if newest == cursor or last:
                target = newest
                if newest - cursor > 1:
                    status = AchStatus.MISSED_FRAME
            else:
                target = cursor + 1
                if target < oldest:
                    target, status = oldest, AchStatus.MISSED_FRAME
            outcome = self._read(target, max_size)
            if outcome is None:
                continue  # evicted while we read it: look again
            if isinstance(outcome, AchStatus):
                return GetResult(outcome, None, cursor, 0)
            if isinstance(outcome, int):
                return GetResult(AchStatus.OVERFLOW, None, target, outcome)
            self._seq = target
            return GetResult(status, outcome, target, 0)

    def _read(self, target: int, max_size: int | None) -> bytes | int | AchStatus | None:
        """Copy frame `target`: its bytes, its size if above max_size, None if it was evicted
        meanwhile, or CORRUPT."""
        w = self._words
        g = self._geometry
        entry = self._entry(target)
        lock = w[entry + E_LOCK]
        offset, size = w[entry + E_OFFSET], w[entry + E_SIZE]
        consistent = (
            not lock & 1 and w[entry + E_SEQ] == target and 0 < size <= g.data_size and offset + size <= g.capacity
        )
        payload: bytes | int | None = None
        if consistent:
            payload = size if max_size is not None and size > max_size else bytes(self._data[offset : offset + size])
        # A writer evicts (first_seq) before it touches an entry or its bytes, so if the frame
        # is still held after the copy, the copy is whole; if the entry changed while the frame
        # is still held, something other than a writer wrote into the channel.
        changed = w[entry + E_LOCK] != lock
        if w[W_FIRST] > target:
            return None
        if not consistent or changed:
            return AchStatus.CORRUPT
        return payload

    def flush(self) -> None:
        """Skip everything already in the channel: the next get() is STALE until a new put."""
        self._check_open()
        with self._lock:
            self._seq = self._words[W_LAST]

    def cancel(self) -> None:
        """End a wait in progress on this handle with CANCELED (or the next wait, if none is).

        Safe to call from a signal handler or another thread.
        """
        self._cancel = True

    def info(self) -> ChannelInfo:
        self._check_open()
        g = self._geometry
        newest, first = self._words[W_LAST], self._words[W_FIRST]
        return ChannelInfo(
            name=self.name,
            frame_count=g.frame_count,
            frame_size=g.frame_size,
            data_size=g.data_size,
            last_seq=newest,
            mode=self._backing.mode(),
            path=self._backing.path,
            oldest_seq=first if newest else 0,
        )
