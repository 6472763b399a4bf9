"""Ach-style named channels: a ring of frames in shared memory, read with per-reader cursors.

The same ring code runs on a POSIX shared-memory file (`ShmNamespace`, real-time mode: one
channel shared by many processes) or on a bytearray (`MemoryNamespace`, lock-step mode: one
process). It must stay free of message layouts, of the simulator and of MuJoCo.

File layout (little-endian 64-bit words; all offsets in bytes)::

    header  16 words: magic, version, frame_count, frame_size, data_size, data_capacity,
            index_count, index_offset, data_offset, file_size, last_seq, first_seq, 4 reserved
    guard   1 word
    index   index_count entries of 4 words: lock, seq, offset, size
    guard   1 word
    data    data_capacity bytes
    guard   1 word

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
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import mmap
import os
import re
import secrets
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Final, Protocol

from lowlevel.ach_status import AchStatus, ChannelError

if sys.byteorder != "little":
    raise ImportError("lowlevel.channel: the channel layout is little-endian; this host is big-endian")

DEFAULT_PREFIX: Final = "achshm-"
DEFAULT_DIRECTORY: Final = "/dev/shm"
DEFAULT_FRAME_COUNT: Final = 16
DEFAULT_FRAME_SIZE: Final = 512
DEFAULT_MODE: Final = 0o600
NAME_MAX: Final = 63

_NAME_RE: Final = re.compile(r"[A-Za-z0-9_.\-]+")

_MAGIC: Final = int.from_bytes(b"hubo-ach", "little")
_VERSION: Final = 1
_GUARD_HEADER: Final = 0xA5A5_0001_C0DE_F00D
_GUARD_INDEX: Final = 0xA5A5_0002_C0DE_F00D
_GUARD_DATA: Final = 0xA5A5_0003_C0DE_F00D

# Header word positions.
_W_MAGIC, _W_VERSION, _W_FRAME_COUNT, _W_FRAME_SIZE, _W_DATA_SIZE, _W_CAPACITY = range(6)
_W_INDEX_COUNT, _W_INDEX_OFFSET, _W_DATA_OFFSET, _W_FILE_SIZE, _W_LAST, _W_FIRST = range(6, 12)
_HEADER_WORDS: Final = 16
_ENTRY_WORDS: Final = 4  # lock, seq, offset, size
_E_LOCK, _E_SEQ, _E_OFFSET, _E_SIZE = range(4)
_WORD: Final = 8

# Waiting across processes: spin (yielding the CPU) for a short while to catch a frame that
# is just being written, then sleep in short, slowly growing steps.
_SPIN_S: Final = 20e-6
_SLEEP_MIN_S: Final = 20e-6
_SLEEP_MAX_S: Final = 50e-6
_SLEEP_GROWTH: Final = 1.5
# Linux adds up to 50 us of timer slack to every sleep of a normal thread, which would
# triple the wake-up latency; a waiting reader asks for 1 us and restores the old value.
_FINE_TIMER_SLACK_NS: Final = 1000
_PR_SET_TIMERSLACK: Final = 29
_PR_GET_TIMERSLACK: Final = 30
# A memory-channel wait re-checks `cancel()` at least this often (a signal handler that
# cancels cannot safely notify a condition variable).
_MEMORY_WAIT_SLICE_S: Final = 0.01


def _load_prctl() -> Callable[..., int] | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    prctl.restype = ctypes.c_int
    return prctl


_PRCTL: Final = _load_prctl()


def validate_name(name: str) -> None:
    """Raise ChannelError(INVALID_NAME) unless `name` follows Ach's rules."""
    if not isinstance(name, str):
        raise ChannelError(AchStatus.INVALID_NAME, repr(name), "a channel name must be a string")
    if not name:
        raise ChannelError(AchStatus.INVALID_NAME, name, "the name is empty")
    if len(name) > NAME_MAX:
        raise ChannelError(
            AchStatus.INVALID_NAME, name, f"the name is {len(name)} characters long; at most {NAME_MAX} are allowed"
        )
    if not _NAME_RE.fullmatch(name):
        bad = sorted({c for c in name if not _NAME_RE.fullmatch(c)})
        raise ChannelError(
            AchStatus.INVALID_NAME, name, f"characters {''.join(bad)!r} are not allowed (use A-Z a-z 0-9 - _ .)"
        )
    if name.startswith("."):
        raise ChannelError(AchStatus.INVALID_NAME, name, "a name must not start with '.'")


def _bytes(n: int) -> str:
    """A byte count for people: 3.2 MB, 30 PB."""
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if n < 1000:
            return f"{n:.3g} {unit}"
        n /= 1000
    return f"{n:.3g} PB"


def _round8(n: int) -> int:
    return (n + 7) & ~7


@dataclass(frozen=True)
class _Geometry:
    frame_count: int
    frame_size: int
    data_size: int
    capacity: int
    index_count: int
    index_offset: int
    data_offset: int
    file_size: int

    @classmethod
    def for_channel(cls, name: str, frame_count: int, frame_size: int) -> _Geometry:
        for what, value in (("frame_count", frame_count), ("frame_size", frame_size)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"channel {name!r}: {what} must be a positive integer, got {value!r}")
        data_size = frame_count * frame_size
        capacity = _round8(3 * data_size)
        index_count = frame_count + 1
        index_offset = (_HEADER_WORDS + 1) * _WORD
        data_offset = index_offset + index_count * _ENTRY_WORDS * _WORD + _WORD
        file_size = data_offset + capacity + _WORD
        return cls(frame_count, frame_size, data_size, capacity, index_count, index_offset, data_offset, file_size)

    @classmethod
    def from_header(cls, name: str, words: memoryview, file_size: int) -> _Geometry:
        if words[_W_MAGIC] != _MAGIC:
            raise ChannelError(AchStatus.CORRUPT, name, "not a channel file (bad magic number)")
        if words[_W_VERSION] != _VERSION:
            raise ChannelError(
                AchStatus.CORRUPT, name, f"layout version {words[_W_VERSION]}, this code reads version {_VERSION}"
            )
        expected = cls.for_channel(name, int(words[_W_FRAME_COUNT]) or 1, int(words[_W_FRAME_SIZE]) or 1)
        stored = (
            words[_W_FRAME_COUNT],
            words[_W_FRAME_SIZE],
            words[_W_DATA_SIZE],
            words[_W_CAPACITY],
            words[_W_INDEX_COUNT],
            words[_W_INDEX_OFFSET],
            words[_W_DATA_OFFSET],
            words[_W_FILE_SIZE],
        )
        if stored != tuple(vars(expected).values()) or file_size != expected.file_size:
            raise ChannelError(
                AchStatus.CORRUPT, name, f"inconsistent header (file is {file_size} bytes, header says {stored})"
            )
        return expected

    @property
    def guard_words(self) -> tuple[tuple[int, int], ...]:
        return (
            (_HEADER_WORDS, _GUARD_HEADER),
            ((self.data_offset - _WORD) // _WORD, _GUARD_INDEX),
            ((self.data_offset + self.capacity) // _WORD, _GUARD_DATA),
        )

    def initial_words(self) -> dict[int, int]:
        """Word position -> value for a freshly created, empty channel."""
        words = {
            _W_MAGIC: _MAGIC,
            _W_VERSION: _VERSION,
            _W_FRAME_COUNT: self.frame_count,
            _W_FRAME_SIZE: self.frame_size,
            _W_DATA_SIZE: self.data_size,
            _W_CAPACITY: self.capacity,
            _W_INDEX_COUNT: self.index_count,
            _W_INDEX_OFFSET: self.index_offset,
            _W_DATA_OFFSET: self.data_offset,
            _W_FILE_SIZE: self.file_size,
            _W_LAST: 0,
            _W_FIRST: 1,
        }
        words.update(self.guard_words)
        return words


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

    buffer: bytearray | mmap.mmap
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

    def __init__(self, name: str, backing: _Backing, geometry: _Geometry) -> None:
        self.name: Final = name
        self._backing = backing
        self._geometry = geometry
        self._view = memoryview(backing.buffer)
        self._words = self._view.cast("Q")
        self._data = self._view[geometry.data_offset : geometry.data_offset + geometry.capacity]
        self._index_word = geometry.index_offset // _WORD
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
            w[_W_MAGIC] == _MAGIC
            and w[_W_VERSION] == _VERSION
            and w[self._guard_h] == _GUARD_HEADER
            and w[self._guard_i] == _GUARD_INDEX
            and w[self._guard_d] == _GUARD_DATA
        )

    def _entry(self, seq: int) -> int:
        """Word position of the index entry that holds frame `seq`."""
        return self._index_word + ((seq - 1) % self._geometry.index_count) * _ENTRY_WORDS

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
        end = w[entry + _E_OFFSET] + w[entry + _E_SIZE]
        if w[entry + _E_SEQ] != last or end > self._geometry.capacity:
            return None
        return (end if end + size <= self._geometry.capacity else 0), end

    def _put_locked(self, view: memoryview, size: int) -> AchStatus:
        if not self._intact():
            return AchStatus.CORRUPT
        w = self._words
        last, first = w[_W_LAST], w[_W_FIRST]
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
            old_offset = w[entry + _E_OFFSET]
            if wrapped and old_offset >= newest_end:
                old += 1
                continue
            if old_offset >= offset + size or old_offset + w[entry + _E_SIZE] <= offset:
                break
            old += 1
            new_first = old
        # Order matters for lock-free readers: evict (first_seq) before touching any bytes,
        # mark the entry odd while it is inconsistent, publish last_seq only at the end.
        if new_first != first:
            w[_W_FIRST] = new_first
        entry = self._entry(seq)
        lock = (w[entry + _E_LOCK] + 1) | 1  # stays odd if a dead writer left it odd
        w[entry + _E_LOCK] = lock
        self._data[offset : offset + size] = view
        w[entry + _E_SEQ] = seq
        w[entry + _E_OFFSET] = offset
        w[entry + _E_SIZE] = size
        w[entry + _E_LOCK] = lock + 1
        w[_W_LAST] = seq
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
            oldest = w[_W_FIRST]
            newest = w[_W_LAST]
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
        lock = w[entry + _E_LOCK]
        offset, size = w[entry + _E_OFFSET], w[entry + _E_SIZE]
        consistent = (
            not lock & 1 and w[entry + _E_SEQ] == target and 0 < size <= g.data_size and offset + size <= g.capacity
        )
        payload: bytes | int | None = None
        if consistent:
            payload = size if max_size is not None and size > max_size else bytes(self._data[offset : offset + size])
        # A writer evicts (first_seq) before it touches an entry or its bytes, so if the frame
        # is still held after the copy, the copy is whole; if the entry changed while the frame
        # is still held, something other than a writer wrote into the channel.
        changed = w[entry + _E_LOCK] != lock
        if w[_W_FIRST] > target:
            return None
        if not consistent or changed:
            return AchStatus.CORRUPT
        return payload

    def flush(self) -> None:
        """Skip everything already in the channel: the next get() is STALE until a new put."""
        self._check_open()
        with self._lock:
            self._seq = self._words[_W_LAST]

    def cancel(self) -> None:
        """End a wait in progress on this handle with CANCELED (or the next wait, if none is).

        Safe to call from a signal handler or another thread.
        """
        self._cancel = True

    def info(self) -> ChannelInfo:
        self._check_open()
        g = self._geometry
        newest, first = self._words[_W_LAST], self._words[_W_FIRST]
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


# ---------------------------------------------------------------------- shared memory


@contextlib.contextmanager
def _fine_timer_slack() -> Iterator[None]:
    if _PRCTL is None:
        yield
        return
    old = _PRCTL(_PR_GET_TIMERSLACK, ctypes.c_ulong(0), ctypes.c_ulong(0), ctypes.c_ulong(0), ctypes.c_ulong(0))
    if old <= _FINE_TIMER_SLACK_NS:
        yield
        return
    _PRCTL(
        _PR_SET_TIMERSLACK,
        ctypes.c_ulong(_FINE_TIMER_SLACK_NS),
        ctypes.c_ulong(0),
        ctypes.c_ulong(0),
        ctypes.c_ulong(0),
    )
    try:
        yield
    finally:
        _PRCTL(_PR_SET_TIMERSLACK, ctypes.c_ulong(old), ctypes.c_ulong(0), ctypes.c_ulong(0), ctypes.c_ulong(0))


class _Flock:
    """Exclusive flock on the channel file; readers poll last_seq, so there is no one to wake."""

    def __init__(self, fd: int) -> None:
        self._fd = fd

    def __enter__(self) -> None:
        fcntl.flock(self._fd, fcntl.LOCK_EX)

    def __exit__(self, *exc: object) -> None:
        fcntl.flock(self._fd, fcntl.LOCK_UN)


class _ShmBacking:
    def __init__(self, fd: int, path: str, size: int, writable: bool) -> None:
        self.path: str | None = path
        self.writable = writable
        self._fd = fd
        self._pid = os.getpid()
        self.buffer = mmap.mmap(fd, size, access=mmap.ACCESS_WRITE if writable else mmap.ACCESS_READ)
        self._flock = _Flock(fd)

    def writer_lock(self) -> _Flock:
        return self._flock

    def check_process(self, name: str) -> None:
        # After fork() parent and child share one open file, so flock would not keep their
        # writes apart.
        if os.getpid() != self._pid:
            raise RuntimeError(
                f"channel {name!r}: this handle was opened in process {self._pid}; open the channel again after fork()"
            )

    def wait(self, words: memoryview, cursor: int, deadline: float | None, canceled: Callable[[], bool]) -> AchStatus:
        spin_end = time.monotonic() + _SPIN_S
        while True:
            if words[_W_LAST] != cursor:
                return AchStatus.OK
            if canceled():
                return AchStatus.CANCELED
            now = time.monotonic()
            if deadline is not None and now >= deadline:
                return AchStatus.TIMEOUT
            if now >= spin_end:
                break
            os.sched_yield()
        pause = _SLEEP_MIN_S
        with _fine_timer_slack():
            while True:
                time.sleep(pause if deadline is None else max(0.0, min(pause, deadline - now)))
                if words[_W_LAST] != cursor:
                    return AchStatus.OK
                if canceled():
                    return AchStatus.CANCELED
                now = time.monotonic()
                if deadline is not None and now >= deadline:
                    return AchStatus.TIMEOUT
                pause = min(pause * _SLEEP_GROWTH, _SLEEP_MAX_S)

    def mode(self) -> int:
        return os.fstat(self._fd).st_mode & 0o777

    def close(self) -> None:
        self.buffer.close()
        os.close(self._fd)


def _check_mode(name: str, mode: int) -> None:
    if isinstance(mode, bool) or not isinstance(mode, int) or not 0 <= mode <= 0o777:
        raise ValueError(f"channel {name!r}: mode must be permission bits 0o000-0o777, got {mode!r}")


class ShmNamespace:
    """Channels as POSIX shared-memory files `<directory>/<prefix><name>` (Ach: /dev/shm/achshm-NAME)."""

    def __init__(self, prefix: str = DEFAULT_PREFIX, directory: str = DEFAULT_DIRECTORY) -> None:
        if "/" in prefix or "\0" in prefix:
            raise ValueError(f"channel prefix {prefix!r} must not contain '/' or NUL")
        self.prefix: Final = prefix
        self.directory: Final = directory

    def __repr__(self) -> str:
        return f"ShmNamespace(prefix={self.prefix!r}, directory={self.directory!r})"

    def path(self, name: str) -> str:
        """The file behind channel `name` (validates the name)."""
        validate_name(name)
        return os.path.join(self.directory, self.prefix + name)

    def create(
        self,
        name: str,
        frame_count: int = DEFAULT_FRAME_COUNT,
        frame_size: int = DEFAULT_FRAME_SIZE,
        *,
        mode: int = DEFAULT_MODE,
        exist_ok: bool = False,
    ) -> Channel:
        """Create a channel of `frame_count` frames of nominally `frame_size` bytes.

        The file gets exactly `mode` whatever the umask. If the channel exists: EEXIST, or with
        `exist_ok` the existing channel when its geometry matches (EEXIST otherwise).
        """
        path = self.path(name)
        geometry = _Geometry.for_channel(name, frame_count, frame_size)
        _check_mode(name, mode)
        self._check_room(name, geometry)
        # Build the file under a hidden temporary name and link it into place, so no reader can
        # ever open a half-initialised channel and two creators cannot both succeed.
        temp = os.path.join(self.directory, f".{self.prefix}{name}.{os.getpid()}.{secrets.token_hex(4)}")
        try:
            fd = os.open(temp, os.O_RDWR | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o600)
        except OSError as err:
            raise self._os_error(name, err, f"cannot create a file in {self.directory}") from None
        try:
            os.fchmod(fd, mode)
            os.ftruncate(fd, geometry.file_size)
            for position, value in geometry.initial_words().items():
                os.pwrite(fd, value.to_bytes(_WORD, "little"), position * _WORD)
            os.link(temp, path)
        except FileExistsError:
            if not exist_ok:
                raise ChannelError(AchStatus.EEXIST, name, f"already exists ({path})") from None
            return self._open_matching(name, geometry)
        finally:
            os.close(fd)
            os.unlink(temp)
        try:
            return self.open(name)
        except BaseException:
            os.unlink(path)  # a channel that cannot be opened must not be left behind
            raise

    def _check_room(self, name: str, geometry: _Geometry) -> None:
        """ValueError unless the channel directory has room for the whole file.

        A shared-memory file is sparse until written, so creating one larger than the memory
        behind it succeeds and fails only when it is mapped; refuse it before creating anything.
        """
        try:
            fs = os.statvfs(self.directory)
        except OSError as err:
            raise self._os_error(self.directory, err, "cannot check the channel directory") from None
        free = fs.f_bavail * fs.f_frsize
        if geometry.file_size > free:
            raise ValueError(
                f"channel {name!r}: {geometry.frame_count} frames x {geometry.frame_size} B needs "
                f"a {_bytes(geometry.file_size)} file; {self.directory} has {_bytes(free)} free"
            )

    def _open_matching(self, name: str, geometry: _Geometry) -> Channel:
        channel = self.open(name)
        info = channel.info()
        if (info.frame_count, info.frame_size) != (geometry.frame_count, geometry.frame_size):
            channel.close()
            raise ChannelError(
                AchStatus.EEXIST,
                name,
                f"already exists with {info.frame_count} frames x {info.frame_size} B, "
                f"not {geometry.frame_count} x {geometry.frame_size} B",
            )
        return channel

    def open(self, name: str) -> Channel:
        """Open an existing channel; read-only (put -> EACCES) if only read access is allowed."""
        path = self.path(name)
        writable = True
        try:
            fd = os.open(path, os.O_RDWR | os.O_CLOEXEC)
        except PermissionError:
            writable = False
            try:
                fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
            except OSError as err:
                raise self._os_error(name, err, f"cannot open {path}") from None
        except OSError as err:
            raise self._os_error(name, err, f"cannot open {path}") from None
        try:
            size = os.fstat(fd).st_size
            if size < _Geometry.for_channel(name, 1, 1).file_size or size % _WORD:
                raise ChannelError(AchStatus.CORRUPT, name, f"{path} is {size} bytes, not a channel file")
            # The header is checked before the file is mapped: a foreign file of any size is
            # refused as CORRUPT without asking for memory to map it.
            with memoryview(os.pread(fd, _HEADER_WORDS * _WORD, 0)) as header, header.cast("Q") as words:
                geometry = _Geometry.from_header(name, words, size)
            try:
                backing = _ShmBacking(fd, path, size, writable)
            except OSError as err:
                raise OSError(err.errno, f"cannot map {path} ({_bytes(size)}): {err.strerror}") from None
        except BaseException:
            os.close(fd)
            raise
        channel = Channel(name, backing, geometry)
        if not channel._intact():
            channel.close()
            raise ChannelError(AchStatus.CORRUPT, name, f"guard words of {path} are overwritten")
        return channel

    def unlink(self, name: str) -> None:
        """Remove the channel's file; open handles keep working on the old channel."""
        path = self.path(name)
        try:
            os.unlink(path)
        except OSError as err:
            raise self._os_error(name, err, f"cannot remove {path}") from None

    def list(self) -> list[str]:
        """Names of the channel files in this namespace, sorted."""
        try:
            entries = os.listdir(self.directory)
        except FileNotFoundError:
            raise ChannelError(AchStatus.ENOENT, self.directory, "no such channel directory") from None
        except NotADirectoryError:
            raise ChannelError(AchStatus.ENOENT, self.directory, "not a directory") from None
        except OSError as err:
            raise self._os_error(self.directory, err, "cannot list the channel directory") from None
        names = []
        for entry in entries:
            if not entry.startswith(self.prefix):
                continue
            name = entry[len(self.prefix) :]
            try:
                validate_name(name)
            except ChannelError:
                continue
            if os.path.isfile(os.path.join(self.directory, entry)):
                names.append(name)
        return sorted(names)

    @staticmethod
    def _os_error(name: str, err: OSError, what: str) -> ChannelError | OSError:
        status = {
            errno.ENOENT: AchStatus.ENOENT,
            errno.EACCES: AchStatus.EACCES,
            errno.EPERM: AchStatus.EACCES,
            errno.EEXIST: AchStatus.EEXIST,
            errno.EISDIR: AchStatus.CORRUPT,
        }.get(err.errno or 0)
        if status is None:
            return err
        detail = {AchStatus.ENOENT: "no such channel", AchStatus.CORRUPT: "a directory, not a channel file"}.get(
            status, err.strerror
        )
        return ChannelError(status, name, f"{what}: {detail}")


# ---------------------------------------------------------------------- process memory


class _MemoryStore:
    """One in-process channel: its bytes, its writer lock, and the condition readers wait on."""

    def __init__(self, geometry: _Geometry, mode: int) -> None:
        self.geometry = geometry
        self.mode = mode
        self.buffer = bytearray(geometry.file_size)
        words = memoryview(self.buffer).cast("Q")
        for position, value in geometry.initial_words().items():
            words[position] = value
        words.release()
        self.condition = threading.Condition(threading.Lock())

    def __enter__(self) -> None:
        self.condition.acquire()

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is None:
            self.condition.notify_all()
        self.condition.release()


class _MemoryBacking:
    writable = True
    path: str | None = None

    def __init__(self, store: _MemoryStore) -> None:
        self._store = store
        self.buffer = store.buffer

    def writer_lock(self) -> _MemoryStore:
        return self._store

    def wait(self, words: memoryview, cursor: int, deadline: float | None, canceled: Callable[[], bool]) -> AchStatus:
        condition = self._store.condition
        with condition:
            while words[_W_LAST] == cursor:
                if canceled():
                    return AchStatus.CANCELED
                slice_s = _MEMORY_WAIT_SLICE_S
                if deadline is not None:
                    remaining = deadline - time.monotonic()
                    if remaining <= 0:
                        return AchStatus.TIMEOUT
                    slice_s = min(slice_s, remaining)
                condition.wait(slice_s)
        return AchStatus.OK

    def mode(self) -> int:
        return self._store.mode

    def check_process(self, name: str) -> None:
        """Memory channels live in one process; fork() copies them, so nothing to check."""

    def close(self) -> None:
        """The store belongs to the namespace; a handle has nothing of its own to free."""


class MemoryNamespace:
    """Channels in this process's memory, same semantics as `ShmNamespace` (lock-step mode).

    Each instance is its own namespace; handles opened on it share the channel's frames.
    """

    def __init__(self) -> None:
        self._stores: dict[str, _MemoryStore] = {}
        self._lock = threading.Lock()

    def __repr__(self) -> str:
        return f"<MemoryNamespace {sorted(self._stores)}>"

    def create(
        self,
        name: str,
        frame_count: int = DEFAULT_FRAME_COUNT,
        frame_size: int = DEFAULT_FRAME_SIZE,
        *,
        mode: int = DEFAULT_MODE,
        exist_ok: bool = False,
    ) -> Channel:
        validate_name(name)
        geometry = _Geometry.for_channel(name, frame_count, frame_size)
        _check_mode(name, mode)
        with self._lock:
            store = self._stores.get(name)
            if store is not None:
                if not exist_ok:
                    raise ChannelError(AchStatus.EEXIST, name, "already exists in this memory namespace")
                old = store.geometry
                if (old.frame_count, old.frame_size) != (frame_count, frame_size):
                    raise ChannelError(
                        AchStatus.EEXIST,
                        name,
                        f"already exists with {old.frame_count} frames x {old.frame_size} B, "
                        f"not {frame_count} x {frame_size} B",
                    )
            else:
                store = self._stores[name] = _MemoryStore(geometry, mode)
        return Channel(name, _MemoryBacking(store), store.geometry)

    def open(self, name: str) -> Channel:
        validate_name(name)
        with self._lock:
            store = self._stores.get(name)
        if store is None:
            raise ChannelError(AchStatus.ENOENT, name, "no such channel in this memory namespace")
        return Channel(name, _MemoryBacking(store), store.geometry)

    def unlink(self, name: str) -> None:
        validate_name(name)
        with self._lock:
            if self._stores.pop(name, None) is None:
                raise ChannelError(AchStatus.ENOENT, name, "no such channel in this memory namespace")

    def list(self) -> list[str]:
        with self._lock:
            return sorted(self._stores)
