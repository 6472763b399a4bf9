"""Simulated CAN bus: Hubo bus load at 200 Hz beside the thesis's 78 %, and bus throughput against python-can's `virtual`.

Reports (benchmarks/RESULTS.md) per-bus utilisation of the full hubo-daemon frame set (static bit count and a lock-step
run through the simulated bus), frames per cycle and stuffing overhead; then frames/s through
the in-process and shared-memory transports as ratios to python-can's own `virtual` interface,
measured in the same run. Run: `python -m benchmarks.bench_can`.
"""

from __future__ import annotations

import time
import uuid
from collections.abc import Callable

import can

from benchmarks.results import Report, Table
from lowlevel import board_map as bm
from lowlevel.can_cycle import frame_set_per_cycle
from lowlevel.can_timing import CONTROL_RATE_HZ, THESIS_UTILISATION, hubo_bus_load
from lowlevel.channel import ShmNamespace
from lowlevel.simcan import SimCanBus, SimCanHub

LOCKSTEP_CYCLES = 200
THROUGHPUT_FRAMES = 20_000
BATCH = 50
REPEATS = 3


def _lockstep_utilisation(cycles: int) -> dict[int, tuple[float, float]]:
    """Run the daemon's frame set through a hub at 200 Hz of simulated time: (mean, max) per bus."""
    now = [0.0]
    hub = SimCanHub(clock=lambda: now[0], cycle_period_s=1.0 / CONTROL_RATE_HZ)
    nodes = {bus: (SimCanBus(name, hub=hub), SimCanBus(name, hub=hub)) for bus, name in enumerate(bm.BUS_NAMES)}
    for k in range(cycles):
        now[0] = k / CONTROL_RATE_HZ
        for bus, frames in frame_set_per_cycle(k).items():
            daemon, boards = nodes[bus]
            for msg in frames:
                (boards if msg.is_rx else daemon).send(msg)
            for node in (daemon, boards):
                while node.recv(0) is not None:
                    pass
    out = {}
    for bus, (daemon, boards) in nodes.items():
        stats = hub.stats(bm.BUS_NAMES[bus])
        out[bus] = (stats.mean_cycle_utilisation, stats.max_cycle_utilisation)
        daemon.shutdown()
        boards.shutdown()
    return out


def _throughput(make_pair: Callable[[], tuple[can.BusABC, can.BusABC]], frames: list[can.Message]) -> float:
    """Frames/s from one node to another, sent and received in batches; best of REPEATS."""
    best = 0.0
    for _ in range(REPEATS):
        tx, rx = make_pair()
        try:
            t0 = time.perf_counter()
            for start in range(0, THROUGHPUT_FRAMES, BATCH):
                for k in range(start, start + BATCH):
                    tx.send(frames[k % len(frames)])
                for _ in range(BATCH):
                    if rx.recv(1.0) is None:
                        raise RuntimeError(f"{type(rx).__name__}: a frame went missing")
            best = max(best, THROUGHPUT_FRAMES / (time.perf_counter() - t0))
        finally:
            tx.shutdown()
            rx.shutdown()
    return best


def main() -> None:
    report = Report(
        "bench_can",
        "The simulated CAN bus (`python -m benchmarks.bench_can`): the Hubo frame set's load "
        f"on 1 Mbit/s buses beside the thesis's {THESIS_UTILISATION:.0%}, and frames/s through our "
        f"transports beside python-can's own `virtual` interface; python-can {can.__version__}.",
    )
    load = hubo_bus_load(cycles=50)
    lockstep = _lockstep_utilisation(LOCKSTEP_CYCLES)
    rows = []
    for bus, b in load.items():
        mean, peak = lockstep[bus]
        rows.append(
            (
                b.channel,
                b.frames,
                f"{b.bits:.0f}",
                f"{b.stuffing_overhead:.1%}",
                f"{b.utilisation:.1%}",
                f"{b.utilisation / THESIS_UTILISATION:.2f}",
                f"{b.worst_case_utilisation:.1%}",
                f"{mean:.1%} / {peak:.1%}",
            )
        )
    total = sum(b.frames for b in load.values())
    report.add(
        Table(
            f"Bus load at {CONTROL_RATE_HZ:.0f} Hz",
            (
                "bus",
                "frames/cycle",
                "bits/cycle",
                "stuffing",
                "utilisation",
                f"vs thesis {THESIS_UTILISATION:.0%}",
                "worst-case stuffing",
                f"lock-step run mean / max ({LOCKSTEP_CYCLES} cycles)",
            ),
            rows,
            f"The daemon's frame set per 5 ms cycle ({total} frames on both buses), CAN 2.0A lengths with the "
            "real bit stuffing of these payloads (worst case: every frame stuffed to the maximum); the baseline "
            "is the thesis's measured 78 %.",
        )
    )

    frames = list(frame_set_per_cycle()[bm.LOWER_BUS])
    channel = f"bench-{uuid.uuid4().hex[:8]}"
    prefix = f"achshm-bench-{uuid.uuid4().hex[:8]}-"

    def virtual_pair() -> tuple[can.BusABC, can.BusABC]:
        return (can.Bus(interface="virtual", channel=channel), can.Bus(interface="virtual", channel=channel))

    def hub_pair() -> tuple[can.BusABC, can.BusABC]:
        hub = SimCanHub()
        return SimCanBus("hubo-lower", hub=hub), SimCanBus("hubo-lower", hub=hub)

    def shm_pair() -> tuple[can.BusABC, can.BusABC]:
        return SimCanBus("hubo-lower", shm_prefix=prefix), SimCanBus("hubo-lower", shm_prefix=prefix)

    try:
        virtual = _throughput(virtual_pair, frames)
        inproc = _throughput(hub_pair, frames)
        shm = _throughput(shm_pair, frames)
    finally:
        namespace = ShmNamespace(prefix=prefix)
        for name in namespace.list():
            namespace.unlink(name)
    needed = total * CONTROL_RATE_HZ
    report.add(
        Table(
            "Throughput, one sender to one receiver",
            ("transport", "frames/s", "vs python-can virtual"),
            [
                (label, f"{rate:.0f}", f"{rate / virtual:.2f}")
                for label, rate in (
                    ("python-can virtual (baseline)", virtual),
                    ("hubosim in-process (lock-step)", inproc),
                    ("hubosim shared memory (real time)", shm),
                )
            ],
            f"{THROUGHPUT_FRAMES} Hubo lower-bus frames sent and received in batches of {BATCH}, best of {REPEATS}; "
            f"the baseline is python-can's `virtual` bus in the same run. The daemon needs {needed:.0f} frames/s of "
            f"simulated time: in-process runs {inproc / needed:.1f}x that.",
        )
    )
    report.write()


if __name__ == "__main__":
    main()
