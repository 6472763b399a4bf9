"""Crash safety of shared-memory channels: writers killed mid-put, stalled and dead readers.

Frames carry a CRC of their own content, so a reader would notice any torn frame.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.connection
import os
import signal
import time
import zlib


from lowlevel.ach_status import AchStatus
from lowlevel.channel import Channel, ShmNamespace
from tests.channel_helpers import FORK

FRAMES, FRAME_SIZE = 4, 256 * 1024  # data area 1 MiB: puts take long enough to be caught midway
SIZES = (64 * 1024, 300 * 1024, 1024 * 1024 - 8, 5000)  # includes messages far above frame_size
KILLS = 60


def _checked_frame(tag: int, size: int) -> bytes:
    body = tag.to_bytes(8, "little") + bytes((tag + i) & 0xFF for i in range(256)) * ((size - 12) // 256 + 1)
    body = body[: size - 4]
    return body + zlib.crc32(body).to_bytes(4, "little")


def _intact(data: bytes) -> bool:
    return zlib.crc32(data[:-4]) == int.from_bytes(data[-4:], "little")


def _put_forever(ns: ShmNamespace, name: str, writer: int) -> None:
    with ns.open(name) as channel:
        data_size = channel.info().data_size
        frames = [_checked_frame(writer * 10 + k, min(size, data_size)) for k, size in enumerate(SIZES)]
        while True:
            for frame in frames:
                channel.put(frame)


def _verify_forever(
    ns: ShmNamespace, name: str, stop: multiprocessing.synchronize.Event, conn: multiprocessing.connection.Connection
) -> None:
    good = torn = 0
    with ns.open(name) as channel:
        while not stop.is_set():
            result = channel.get(wait=True, timeout=0.01)
            if result.data is not None:
                if _intact(result.data):
                    good += 1
                else:
                    torn += 1
    conn.send((good, torn))


def _put_in_progress(channel: Channel) -> bool:
    """White-box: is the index entry of the next frame marked as being written (odd seqlock)?"""
    from lowlevel.channel_layout import E_LOCK, W_LAST

    words = channel._words
    return bool(words[channel._entry(words[W_LAST] + 1) + E_LOCK] & 1)


def test_writers_killed_mid_put_never_poison_the_channel(shm_ns: ShmNamespace) -> None:
    channel = shm_ns.create("crash", FRAMES, FRAME_SIZE)
    channel.put(_checked_frame(0, 1000))
    stop = FORK.Event()
    results, child_end = FORK.Pipe()
    verifier = FORK.Process(target=_verify_forever, args=(shm_ns, "crash", stop, child_end))
    verifier.start()
    mid_put = 0
    try:
        for kill in range(KILLS):
            writer = FORK.Process(target=_put_forever, args=(shm_ns, "crash", kill + 1))
            writer.start()
            before = channel.info().last_seq
            deadline = time.monotonic() + 5
            # Kill while a put is under way (seqlock odd), after it has completed a few puts.
            while time.monotonic() < deadline and not (
                channel.info().last_seq > before + kill % 3 and _put_in_progress(channel)
            ):
                pass
            os.kill(writer.pid, signal.SIGKILL)
            writer.join(5)
            assert writer.exitcode == -signal.SIGKILL
            mid_put += _put_in_progress(channel)

            newest = channel.get(last=True, copy=True)
            assert newest.status in (AchStatus.OK, AchStatus.MISSED_FRAME)
            assert newest.seq == channel.info().last_seq
            assert _intact(newest.data), f"kill {kill}: the last complete frame is torn"

            survivor = _checked_frame(1000 + kill, SIZES[kill % len(SIZES)])
            assert channel.put(survivor) is AchStatus.OK, f"kill {kill}: the next put failed"
            after = channel.get(last=True)
            assert (after.status, after.data) == (AchStatus.OK, survivor)
    finally:
        stop.set()
        verifier.join(10)
    good, torn = results.recv()
    channel.close()
    assert torn == 0
    assert good > KILLS
    assert mid_put >= KILLS // 2, f"only {mid_put} of {KILLS} kills landed mid-put"


def _read_then_stall(ns: ShmNamespace, name: str) -> None:
    with ns.open(name) as channel:
        channel.get(last=True)
        os.kill(os.getpid(), signal.SIGSTOP)
        channel.get(last=True)


def _wait_forever(ns: ShmNamespace, name: str, ready: multiprocessing.synchronize.Event) -> None:
    with ns.open(name) as channel:
        channel.flush()
        ready.set()
        while True:
            channel.get(wait=True)


def test_stalled_and_dead_readers_never_slow_a_writer(shm_ns: ShmNamespace) -> None:
    frames = 5000
    with shm_ns.create("readers", 16, 64) as writer, shm_ns.open("readers") as reader:
        writer.put(b"first")
        stalled = FORK.Process(target=_read_then_stall, args=(shm_ns, "readers"))
        ready = FORK.Event()
        waiting = FORK.Process(target=_wait_forever, args=(shm_ns, "readers", ready))
        stalled.start()
        waiting.start()
        assert ready.wait(5)
        writer.put(b"wake the waiting reader")
        os.kill(waiting.pid, signal.SIGKILL)  # dies somewhere inside get(wait=True)
        waiting.join(5)
        deadline = time.monotonic() + 5
        while not _is_stopped(stalled.pid) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert _is_stopped(stalled.pid)

        start = time.monotonic()
        for i in range(frames):
            assert writer.put(i.to_bytes(4, "little") * 16) is AchStatus.OK
        elapsed = time.monotonic() - start
        assert elapsed < 2, f"{frames} puts took {elapsed:.2f} s with a stalled and a dead reader"

        newest = reader.get(last=True)
        assert (newest.status, newest.data) == (AchStatus.MISSED_FRAME, (frames - 1).to_bytes(4, "little") * 16)
        os.kill(stalled.pid, signal.SIGCONT)
        stalled.join(5)
        assert stalled.exitcode == 0


def _is_stopped(pid: int) -> bool:
    with open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()[0] == "T"


def test_a_reader_racing_a_writer_never_sees_a_torn_frame(shm_ns: ShmNamespace) -> None:
    """The reader lags behind on purpose: each frame it asks for is the next one to be overwritten."""
    with shm_ns.create("race", 2, 64 * 1024) as reader:
        writer = FORK.Process(target=_put_forever, args=(shm_ns, "race", 1))
        writer.start()
        good = torn = 0
        deadline = time.monotonic() + 5.0  # a loaded machine reads slower: count reads, not seconds
        try:
            while time.monotonic() < deadline and good < 300:
                result = reader.get(wait=True, timeout=0.1)
                if result.data is not None:
                    good += _intact(result.data)
                    torn += not _intact(result.data)
        finally:
            os.kill(writer.pid, signal.SIGKILL)
            writer.join(5)
    assert torn == 0
    assert good > 100
