"""Put -> get latency of shared-memory channels across processes, against os.pipe in the same run.

One writer (this process) sends time-stamped messages at a fixed rate; 1, 2, 4 or 8 reader
processes wait for each one (channel: `get(wait=True)`; pipe: a blocking `os.read`, one pipe
per reader) and record arrival minus stamp on the shared monotonic clock. The pipe rows are
the baseline: every channel figure is also given as a ratio to the pipe at the same fan-out.
Run: `python -m benchmarks.bench_channels` (about 15 s). It must not be imported by the
project's code.
"""

from __future__ import annotations

import argparse
import gc
import multiprocessing
import multiprocessing.connection
import multiprocessing.synchronize
import os
import statistics
import struct
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

from benchmarks.results import Report, Table
from lowlevel.ach_status import AchStatus
from lowlevel.channel import ShmNamespace

FORK = multiprocessing.get_context("fork")
MESSAGE = struct.Struct("<qq48x")  # stamp (ns), index, padding: 64 bytes
FAN_OUTS = (1, 2, 4, 8)
WARM_UP = 50  # first messages per run, dropped (page faults, first wake-ups)
READ_TIMEOUT_S = 2.0


@dataclass(frozen=True)
class Run:
    transport: str
    readers: int
    latencies_us: list[float]
    missed: int

    @property
    def mean(self) -> float:
        return statistics.fmean(self.latencies_us)

    @property
    def p99(self) -> float:
        ordered = sorted(self.latencies_us)
        return ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))]

    @property
    def max(self) -> float:
        return max(self.latencies_us)


def _channel_reader(
    prefix: str,
    name: str,
    count: int,
    barrier: multiprocessing.synchronize.Barrier,
    conn: multiprocessing.connection.Connection,
) -> None:
    gc.disable()
    latencies, missed = [], 0
    with ShmNamespace(prefix=prefix).open(name) as channel:
        channel.flush()
        barrier.wait()
        while True:
            result = channel.get(wait=True, timeout=READ_TIMEOUT_S)
            now = time.monotonic_ns()
            if result.data is None:
                break
            stamp, index = MESSAGE.unpack(result.data)
            latencies.append(now - stamp)
            missed += result.status is AchStatus.MISSED_FRAME
            if index == count - 1:
                break
    conn.send((latencies, missed))


def _pipe_reader(
    fd: int, count: int, barrier: multiprocessing.synchronize.Barrier, conn: multiprocessing.connection.Connection
) -> None:
    gc.disable()
    latencies = []
    barrier.wait()
    while True:
        data = os.read(fd, MESSAGE.size)
        now = time.monotonic_ns()
        stamp, index = MESSAGE.unpack(data)
        latencies.append(now - stamp)
        if index == count - 1:
            break
    conn.send((latencies, 0))


def _paced_writes(count: int, rate_hz: float, send: Callable[[int], None]) -> None:
    period = 1.0 / rate_hz
    start = time.monotonic() + period
    for index in range(count):
        delay = start + index * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        send(index)


def _collect(
    transport: str,
    readers: int,
    conns: list[multiprocessing.connection.Connection],
    processes: list[multiprocessing.Process],
) -> Run:
    latencies: list[float] = []
    missed = 0
    for conn, process in zip(conns, processes, strict=True):
        if not conn.poll(READ_TIMEOUT_S * 5):
            raise RuntimeError(f"{transport} reader {process.pid} sent no results")
        values, reader_missed = conn.recv()
        latencies += [ns / 1000 for ns in values[WARM_UP:]]
        missed += reader_missed
        process.join(5)
    return Run(transport, readers, latencies, missed)


def _bench_pipe(readers: int, count: int, rate_hz: float) -> Run:
    pipes = [os.pipe() for _ in range(readers)]
    barrier = FORK.Barrier(readers + 1)
    conns, processes = [], []
    for read_fd, _ in pipes:
        parent, child = FORK.Pipe()
        process = FORK.Process(target=_pipe_reader, args=(read_fd, count, barrier, child))
        process.start()
        conns.append(parent)
        processes.append(process)
    barrier.wait()
    write_fds = [write_fd for _, write_fd in pipes]

    def send(index: int) -> None:
        message = MESSAGE.pack(time.monotonic_ns(), index)
        for fd in write_fds:
            os.write(fd, message)

    try:
        _paced_writes(count, rate_hz, send)
        return _collect("pipe", readers, conns, processes)
    finally:
        for read_fd, write_fd in pipes:
            os.close(read_fd)
            os.close(write_fd)


def _bench_channel(ns: ShmNamespace, readers: int, count: int, rate_hz: float) -> Run:
    name = f"bench-{readers}"
    with ns.create(name, 16, MESSAGE.size) as channel:
        barrier = FORK.Barrier(readers + 1)
        conns, processes = [], []
        for _ in range(readers):
            parent, child = FORK.Pipe()
            process = FORK.Process(target=_channel_reader, args=(ns.prefix, name, count, barrier, child))
            process.start()
            conns.append(parent)
            processes.append(process)
        barrier.wait()

        def send(index: int) -> None:
            channel.put(MESSAGE.pack(time.monotonic_ns(), index))

        try:
            _paced_writes(count, rate_hz, send)
            return _collect("channel", readers, conns, processes)
        finally:
            ns.unlink(name)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_channels", description=__doc__.split("\n")[0])
    parser.add_argument("--messages", type=int, default=1000, help="messages per run (default 1000)")
    parser.add_argument("--rate", type=float, default=1000.0, help="messages per second (default 1000)")
    args = parser.parse_args(argv)
    if args.messages <= WARM_UP or args.rate <= 0:
        parser.error(f"--messages must exceed {WARM_UP} and --rate must be positive")

    report = Report(
        "bench_channels",
        "Ach-style shared-memory channels (`python -m benchmarks.bench_channels`): "
        "put -> get latency from one writer to 1-8 reader processes, against os.pipe.",
    )
    ns = ShmNamespace(prefix=f"bench-{os.getpid()}-")
    runs: list[tuple[Run, Run]] = []
    gc.disable()
    try:
        for readers in FAN_OUTS:
            runs.append(
                (_bench_pipe(readers, args.messages, args.rate), _bench_channel(ns, readers, args.messages, args.rate))
            )
    finally:
        gc.enable()
        for name in ns.list():
            ns.unlink(name)

    rows = []
    for pipe, channel in runs:
        for run in (pipe, channel):
            rows.append(
                (
                    f"1/{run.readers}",
                    run.transport,
                    f"{run.mean:.1f}",
                    f"{run.p99:.1f}",
                    f"{run.max:.1f}",
                    run.missed,
                    f"{run.mean / pipe.mean:.2f}",
                    f"{run.p99 / pipe.p99:.2f}",
                    f"{run.max / pipe.max:.2f}",
                )
            )
    report.add(
        Table(
            "Put -> get latency across processes (µs)",
            (
                "writers/readers",
                "transport",
                "mean µs",
                "p99 µs",
                "max µs",
                "missed",
                "mean vs pipe",
                "p99 vs pipe",
                "max vs pipe",
            ),
            rows,
            f"{args.messages} messages of {MESSAGE.size} B at {args.rate:g} Hz per run, the first {WARM_UP} dropped; "
            "readers wait on the channel (`get(wait=True)`) or block on a pipe; the baseline is one os.pipe per "
            "reader at the same fan-out, in the same run.",
        )
    )
    report.write()
    return 0


if __name__ == "__main__":
    sys.exit(main())
