"""Ach status codes and the channel exception, shared by every channel user.

Plain values only: this module must not touch shared memory or import the channel itself.
The numbers are those of Ach's `enum ach_status` (ach/generic.h), so a logged code means the
same thing here as in the C library.
"""

from __future__ import annotations

import enum


class AchStatus(enum.IntEnum):
    """Outcome of a channel operation (the subset of Ach's codes this project can produce)."""

    OK = 0
    """The call did what was asked."""
    OVERFLOW = 1
    """put: the message is larger than the channel's data area; get: larger than `max_size`."""
    INVALID_NAME = 2
    """The channel name breaks the naming rules."""
    STALE_FRAMES = 5
    """get: this reader has already seen the newest frame (or the channel is empty)."""
    MISSED_FRAME = 6
    """get: frames were skipped (evicted, or jumped over by LAST); the data is still returned."""
    TIMEOUT = 7
    """get with wait: no new frame before the timeout or deadline."""
    EEXIST = 8
    """create: a channel of that name already exists."""
    ENOENT = 9
    """open/unlink: no channel of that name."""
    CORRUPT = 13
    """The channel file is not a channel, or its guard words or index were overwritten."""
    EACCES = 15
    """The caller may not open (or write) the channel file."""
    CANCELED = 16
    """get with wait: `Channel.cancel()` interrupted the wait."""


class ChannelError(Exception):
    """A channel could not be created, opened or removed; `.status` says why."""

    def __init__(self, status: AchStatus, channel: str, detail: str) -> None:
        super().__init__(f"channel {channel!r}: {detail} ({status.name})")
        self.status = status
        self.channel = channel
