"""Waiting on a lowlevel.channel: timeouts, wake-ups by a thread or another process, cancel; on both backings."""

from __future__ import annotations

import threading
import time

import pytest

from lowlevel.ach_status import AchStatus
from lowlevel.channel import ShmNamespace
from tests.channel_helpers import FORK, Namespace


def test_wait_returns_at_once_when_a_frame_is_unseen(ns: Namespace) -> None:
    with ns.create("w0") as channel:
        channel.put(b"ready")
        start = time.monotonic()
        assert channel.get(wait=True, timeout=5).data == b"ready"
        assert time.monotonic() - start < 1


def test_wait_with_relative_timeout_times_out(ns: Namespace) -> None:
    with ns.create("wt") as channel:
        channel.put(b"seen")
        channel.get()
        start = time.monotonic()
        result = channel.get(wait=True, timeout=0.05)
        elapsed = time.monotonic() - start
        assert (result.status, result.data, result.seq) == (AchStatus.TIMEOUT, None, 1)
        assert 0.05 <= elapsed < 1


def test_wait_with_absolute_deadline_times_out(ns: Namespace) -> None:
    with ns.create("wd") as channel:
        deadline = time.monotonic() + 0.05
        assert channel.get(wait=True, deadline=deadline).status is AchStatus.TIMEOUT
        assert time.monotonic() >= deadline
        start = time.monotonic()
        assert channel.get(wait=True, deadline=start - 1).status is AchStatus.TIMEOUT  # already past
        assert time.monotonic() - start < 1


def test_wait_wakes_up_for_a_put_from_another_thread(ns: Namespace) -> None:
    with ns.create("wth") as reader, ns.open("wth") as writer:
        timer = threading.Timer(0.05, writer.put, args=(b"late",))
        timer.start()
        start = time.monotonic()
        result = reader.get(wait=True, timeout=5)
        timer.join()
        assert (result.status, result.data) == (AchStatus.OK, b"late")
        assert time.monotonic() - start < 1


def test_wait_ignores_copy_and_waits_for_a_newframe_bytes(ns: Namespace) -> None:
    with ns.create("wc") as channel:
        channel.put(b"old")
        channel.get()
        assert channel.get(wait=True, copy=True, timeout=0.02).status is AchStatus.TIMEOUT


def test_cancel_ends_a_wait_in_progress(ns: Namespace) -> None:
    with ns.create("can") as channel:
        timer = threading.Timer(0.05, channel.cancel)
        timer.start()
        start = time.monotonic()
        result = channel.get(wait=True)  # no timeout: only cancel can end it
        timer.join()
        assert result.status is AchStatus.CANCELED
        assert time.monotonic() - start < 1
        assert channel.get(wait=True, timeout=0.02).status is AchStatus.TIMEOUT  # cancel was used up


def test_cancel_before_a_wait_cancels_that_wait(ns: Namespace) -> None:
    with ns.create("can2") as channel:
        channel.cancel()
        assert channel.get(wait=True, timeout=5).status is AchStatus.CANCELED


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"wait": True, "timeout": 1, "deadline": 1}, "not both"),
        ({"timeout": 1}, "only apply with wait"),
        ({"deadline": 1}, "only apply with wait"),
        ({"wait": True, "timeout": -1}, ">= 0"),
        ({"wait": True, "timeout": float("nan")}, ">= 0"),
    ],
)
def test_bad_wait_arguments_are_value_errors(ns: Namespace, kwargs: dict, match: str) -> None:
    with ns.create("wa") as channel, pytest.raises(ValueError, match=match):
        channel.get(**kwargs)


def _put_after(ns: ShmNamespace, name: str, delay: float, data: bytes) -> None:
    time.sleep(delay)
    with ns.open(name) as channel:
        channel.put(data)


def test_wait_wakes_up_for_a_put_from_another_process(shm_ns: ShmNamespace) -> None:
    with shm_ns.create("xproc") as reader:
        process = FORK.Process(target=_put_after, args=(shm_ns, "xproc", 0.1, b"from child"))
        process.start()
        start = time.monotonic()
        result = reader.get(wait=True, timeout=5)
        elapsed = time.monotonic() - start
        process.join(5)
        assert (result.status, result.data) == (AchStatus.OK, b"from child")
        assert 0.05 < elapsed < 2
