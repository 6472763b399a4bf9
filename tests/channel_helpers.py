"""What the channel tests share: the two namespace backings as one type, frames with known bytes, fork."""

from __future__ import annotations

import multiprocessing

from lowlevel.channel import MemoryNamespace, ShmNamespace

#: Child processes are forked so they inherit the test's namespace as it is.
FORK = multiprocessing.get_context("fork")
Namespace = ShmNamespace | MemoryNamespace


def frame_bytes(seq: int, size: int = 16) -> bytes:
    """`size` bytes that differ for every `seq`, so a frame read back shows which put it came from."""
    return bytes((seq * 31 + i) & 0xFF for i in range(size))


def unlink_all(ns: ShmNamespace) -> None:
    """Remove every channel of the namespace (its prefix's files only)."""
    for name in ns.list():
        ns.unlink(name)
