"""Ach-style named channels: a ring of frames in shared memory, read with per-reader cursors.

The same ring (`lowlevel.channel_ring`) runs on a POSIX shared-memory file
(`lowlevel.channel_shm.ShmNamespace`, real-time mode: one channel shared by many processes) or on
a bytearray (`lowlevel.channel_memory.MemoryNamespace`, lock-step mode: one process); the file
layout is `lowlevel.channel_layout`. This module is the import path the other layers use. The
channels must stay free of message layouts, of the simulator and of MuJoCo.
"""

from lowlevel.channel_layout import (
    DEFAULT_DIRECTORY,
    DEFAULT_FRAME_COUNT,
    DEFAULT_FRAME_SIZE,
    DEFAULT_MODE,
    DEFAULT_PREFIX,
    NAME_MAX,
    validate_name,
)
from lowlevel.channel_memory import MemoryNamespace
from lowlevel.channel_ring import Channel, ChannelInfo, GetResult
from lowlevel.channel_shm import ShmNamespace

__all__ = [
    "DEFAULT_DIRECTORY",
    "DEFAULT_FRAME_COUNT",
    "DEFAULT_FRAME_SIZE",
    "DEFAULT_MODE",
    "DEFAULT_PREFIX",
    "NAME_MAX",
    "Channel",
    "ChannelInfo",
    "GetResult",
    "MemoryNamespace",
    "ShmNamespace",
    "validate_name",
]
