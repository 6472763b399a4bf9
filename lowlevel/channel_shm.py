"""The shared-memory backing of a channel: a POSIX shared-memory file, flock for writers, 0600 by default.

Real-time mode: one channel shared by many processes (`ShmNamespace`). It creates, opens, lists
and removes the files and maps them; the ring itself is `lowlevel.channel_ring`.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import mmap
import os
import secrets
import sys
import time
from collections.abc import Callable, Iterator
from typing import Final

from lowlevel.ach_status import AchStatus, ChannelError
from lowlevel.channel_layout import (
    DEFAULT_DIRECTORY,
    DEFAULT_FRAME_COUNT,
    DEFAULT_FRAME_SIZE,
    DEFAULT_MODE,
    DEFAULT_PREFIX,
    HEADER_WORDS,
    W_LAST,
    WORD,
    Geometry,
    check_mode,
    format_bytes,
    validate_name,
)
from lowlevel.channel_ring import Channel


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
            if words[W_LAST] != cursor:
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
                if words[W_LAST] != cursor:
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
        geometry = Geometry.for_channel(name, frame_count, frame_size)
        check_mode(name, mode)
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
                os.pwrite(fd, value.to_bytes(WORD, "little"), position * WORD)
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

    def _check_room(self, name: str, geometry: Geometry) -> None:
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
                f"a {format_bytes(geometry.file_size)} file; {self.directory} has {format_bytes(free)} free"
            )

    def _open_matching(self, name: str, geometry: Geometry) -> Channel:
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
            if size < Geometry.for_channel(name, 1, 1).file_size or size % WORD:
                raise ChannelError(AchStatus.CORRUPT, name, f"{path} is {size} bytes, not a channel file")
            # The header is checked before the file is mapped: a foreign file of any size is
            # refused as CORRUPT without asking for memory to map it.
            with memoryview(os.pread(fd, HEADER_WORDS * WORD, 0)) as header, header.cast("Q") as words:
                geometry = Geometry.from_header(name, words, size)
            try:
                backing = _ShmBacking(fd, path, size, writable)
            except OSError as err:
                raise OSError(err.errno, f"cannot map {path} ({format_bytes(size)}): {err.strerror}") from None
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
