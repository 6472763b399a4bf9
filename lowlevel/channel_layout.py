"""The Ach-style channel's memory layout: names, sizes, header, index and guard words, and their geometry.

File layout (little-endian 64-bit words; all offsets in bytes)::

    header  16 words: magic, version, frame_count, frame_size, data_size, data_capacity,
            index_count, index_offset, data_offset, file_size, last_seq, first_seq, 4 reserved
    guard   1 word
    index   index_count entries of 4 words: lock, seq, offset, size
    guard   1 word
    data    data_capacity bytes
    guard   1 word

It computes offsets and checks names only: it must not map memory, lock or read frames.
"""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass
from typing import Final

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

MAGIC: Final = int.from_bytes(b"hubo-ach", "little")
VERSION: Final = 1
GUARD_HEADER: Final = 0xA5A5_0001_C0DE_F00D
GUARD_INDEX: Final = 0xA5A5_0002_C0DE_F00D
GUARD_DATA: Final = 0xA5A5_0003_C0DE_F00D

# Header word positions.
W_MAGIC, W_VERSION, W_FRAME_COUNT, W_FRAME_SIZE, W_DATA_SIZE, W_CAPACITY = range(6)
W_INDEX_COUNT, W_INDEX_OFFSET, W_DATA_OFFSET, W_FILE_SIZE, W_LAST, W_FIRST = range(6, 12)
HEADER_WORDS: Final = 16
ENTRY_WORDS: Final = 4  # lock, seq, offset, size
E_LOCK, E_SEQ, E_OFFSET, E_SIZE = range(4)
WORD: Final = 8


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


def format_bytes(n: int) -> str:
    """A byte count for people: 3.2 MB, 30 PB."""
    size = float(n)
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if size < 1000:
            return f"{size:.3g} {unit}"
        size /= 1000
    return f"{size:.3g} PB"


def round8(n: int) -> int:
    return (n + 7) & ~7


@dataclass(frozen=True)
class Geometry:
    frame_count: int
    frame_size: int
    data_size: int
    capacity: int
    index_count: int
    index_offset: int
    data_offset: int
    file_size: int

    @classmethod
    def for_channel(cls, name: str, frame_count: int, frame_size: int) -> Geometry:
        for what, value in (("frame_count", frame_count), ("frame_size", frame_size)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"channel {name!r}: {what} must be a positive integer, got {value!r}")
        data_size = frame_count * frame_size
        capacity = round8(3 * data_size)
        index_count = frame_count + 1
        index_offset = (HEADER_WORDS + 1) * WORD
        data_offset = index_offset + index_count * ENTRY_WORDS * WORD + WORD
        file_size = data_offset + capacity + WORD
        return cls(frame_count, frame_size, data_size, capacity, index_count, index_offset, data_offset, file_size)

    @classmethod
    def from_header(cls, name: str, words: memoryview, file_size: int) -> Geometry:
        if words[W_MAGIC] != MAGIC:
            raise ChannelError(AchStatus.CORRUPT, name, "not a channel file (bad magic number)")
        if words[W_VERSION] != VERSION:
            raise ChannelError(
                AchStatus.CORRUPT, name, f"layout version {words[W_VERSION]}, this code reads version {VERSION}"
            )
        expected = cls.for_channel(name, int(words[W_FRAME_COUNT]) or 1, int(words[W_FRAME_SIZE]) or 1)
        stored = (
            words[W_FRAME_COUNT],
            words[W_FRAME_SIZE],
            words[W_DATA_SIZE],
            words[W_CAPACITY],
            words[W_INDEX_COUNT],
            words[W_INDEX_OFFSET],
            words[W_DATA_OFFSET],
            words[W_FILE_SIZE],
        )
        if stored != tuple(vars(expected).values()) or file_size != expected.file_size:
            raise ChannelError(
                AchStatus.CORRUPT, name, f"inconsistent header (file is {file_size} bytes, header says {stored})"
            )
        return expected

    @property
    def guard_words(self) -> tuple[tuple[int, int], ...]:
        return (
            (HEADER_WORDS, GUARD_HEADER),
            ((self.data_offset - WORD) // WORD, GUARD_INDEX),
            ((self.data_offset + self.capacity) // WORD, GUARD_DATA),
        )

    def initial_words(self) -> dict[int, int]:
        """Word position -> value for a freshly created, empty channel."""
        words = {
            W_MAGIC: MAGIC,
            W_VERSION: VERSION,
            W_FRAME_COUNT: self.frame_count,
            W_FRAME_SIZE: self.frame_size,
            W_DATA_SIZE: self.data_size,
            W_CAPACITY: self.capacity,
            W_INDEX_COUNT: self.index_count,
            W_INDEX_OFFSET: self.index_offset,
            W_DATA_OFFSET: self.data_offset,
            W_FILE_SIZE: self.file_size,
            W_LAST: 0,
            W_FIRST: 1,
        }
        words.update(self.guard_words)
        return words


def check_mode(name: str, mode: int) -> None:
    """Raise ValueError unless `mode` is permission bits (0o000-0o777)."""
    if isinstance(mode, bool) or not isinstance(mode, int) or not 0 <= mode <= 0o777:
        raise ValueError(f"channel {name!r}: mode must be permission bits 0o000-0o777, got {mode!r}")
