"""The in-process backing of a channel: a bytearray, a lock and a condition (lock-step mode, one process).

`MemoryNamespace` gives the same ring (`lowlevel.channel_ring`) as shared memory, without files.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Final

from lowlevel.ach_status import AchStatus, ChannelError
from lowlevel.channel_layout import (
    DEFAULT_FRAME_COUNT,
    DEFAULT_FRAME_SIZE,
    DEFAULT_MODE,
    W_LAST,
    Geometry,
    check_mode,
    validate_name,
)
from lowlevel.channel_ring import Channel


# A memory-channel wait re-checks `cancel()` at least this often (a signal handler that
# cancels cannot safely notify a condition variable).
_MEMORY_WAIT_SLICE_S: Final = 0.01


class _MemoryStore:
    """One in-process channel: its bytes, its writer lock, and the condition readers wait on."""

    def __init__(self, geometry: Geometry, mode: int) -> None:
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
            while words[W_LAST] == cursor:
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
        geometry = Geometry.for_channel(name, frame_count, frame_size)
        check_mode(name, mode)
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
