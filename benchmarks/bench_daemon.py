"""hubo-daemon in real time: deadline misses and wake-up jitter over 60 s, with the simulated robot.

Starts `hubo-drc sim` and `hubo-drc daemon` as separate processes on their own shared-memory
prefix, lets them run (`--seconds`, default 60), and reports (benchmarks/RESULTS.md) the daemon's cycle count against the
200 Hz deadlines it had (`expected_cycles`), deadlines skipped, late cycles (woke over 1 ms after
the deadline), p99 and max wake-up jitter, lost replies and the bus utilisation the daemon saw,
beside the robot's fall status and the machine's load average, which real-time figures depend on. Run: `python -m benchmarks.bench_daemon`.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np

from benchmarks.results import Report, Table
from lowlevel.ach_status import ChannelError
from lowlevel.channel import Channel, ShmNamespace
from lowlevel.messages import HUBO_STATE, HUBO_STATE_DTYPE, from_bytes

STARTUP_TIMEOUT_S = 60.0


def _open_when_made(namespace: ShmNamespace, daemon: subprocess.Popen) -> Channel:
    """hubo-state once the daemon has made it: a loaded machine can take seconds to start a process."""
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    while True:
        try:
            return namespace.open(HUBO_STATE)
        except ChannelError:
            if daemon.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(
                    f"hubo-daemon made no {HUBO_STATE} channel within {STARTUP_TIMEOUT_S:g} s "
                    f"(exit code {daemon.poll()})"
                ) from None
            time.sleep(0.2)


def _policy(figures: dict) -> str:
    """How the kernel scheduled a process's loop, as its figures say (SCHED_FIFO 80, or why not)."""
    sched = figures.get("scheduling", {})
    text = f"{sched.get('policy', '?')} {sched.get('priority', '')}".strip()
    return f"{text} ({sched['refused']})" if sched.get("refused") else text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    args = ap.parse_args()
    if args.seconds <= 0:
        ap.error(f"--seconds must be positive, got {args.seconds:g}")
    report = Report(
        "bench_daemon",
        "hubo-daemon in real time (`python -m benchmarks.bench_daemon`): `hubo-drc sim` and "
        "`hubo-drc daemon` as separate processes on the wall clock, joined by shared-memory channels.",
    )
    prefix = f"bench-{uuid.uuid4().hex[:8]}-"
    load_before = os.getloadavg()  # real-time figures depend on what else the machine runs
    env = dict(os.environ, MUJOCO_GL="egl")
    cli = [sys.executable, "-m", "executive.cli"]
    with tempfile.TemporaryDirectory() as tmp:
        sim_out, daemon_out = Path(tmp) / "sim.json", Path(tmp) / "daemon.json"
        sim = subprocess.Popen(
            [*cli, "sim", "--prefix", prefix, "--duration", str(args.seconds + 3), "--out", str(sim_out)],
            env=env,
            stdout=subprocess.DEVNULL,
        )
        daemon = None
        try:
            time.sleep(1.0)
            daemon = subprocess.Popen(
                [*cli, "daemon", "--prefix", prefix, "--duration", str(args.seconds), "--stats", str(daemon_out)],
                env=env,
                stdout=subprocess.DEVNULL,
            )
            state = _open_when_made(ShmNamespace(prefix=prefix), daemon)
            utilisation = []
            while daemon.poll() is None:
                got = state.get(last=True, copy=True)
                if got.data is not None:
                    utilisation.append(from_bytes(got.data, HUBO_STATE_DTYPE)["bus"]["utilisation"].copy())
                time.sleep(0.5)
            state.close()
            sim.wait(timeout=60)
            d = json.loads(daemon_out.read_text())
            s = json.loads(sim_out.read_text())
        finally:
            for process in (daemon, sim):
                if process is not None and process.poll() is None:
                    process.terminate()
                    process.wait(timeout=30)
            for f in Path("/dev/shm").glob(f"{prefix}*"):
                f.unlink()
    load_after = os.getloadavg()
    expected = d["expected_cycles"]
    u = np.array(utilisation) if utilisation else np.zeros((1, 2))
    rows = [
        ("wall time (s)", f"{args.seconds:.0f}"),
        (
            "load average (1 min) before / after",
            f"{load_before[0]:.2f} / {load_after[0]:.2f} on {os.cpu_count()} cores",
        ),
        ("daemon / sim scheduling", f"{_policy(d)} / {_policy(s)}"),
        ("daemon cycles / deadlines at 200 Hz", f"{d['cycles']}/{expected}"),
        ("cycles kept (goal >= 0.999)", f"{d['cycles'] / max(1, expected):.4f}"),
        ("deadlines skipped (a cycle overran into them)", f"{d['missed_deadlines']}"),
        ("late cycles (woke > 1 ms after the deadline)", f"{d['late_cycles']}"),
        ("late cycles, fraction (goal <= 0.001)", f"{d['late_cycles'] / max(1, d['cycles']):.4f}"),
        ("wake-up jitter p99 (ms, goal <= 1)", f"{d['jitter_p99_ms']:.3f}"),
        ("wake-up jitter max (ms)", f"{d['jitter_max_ms']:.3f}"),
        ("replies lost (all boards)", f"{sum(d['lost_replies'].values())}"),
        ("bus use lower / upper (mean %)", f"{100 * u[:, 0].mean():.1f} / {100 * u[:, 1].mean():.1f}"),
        ("sim: late 1 ms ticks", f"{s['late_ticks']}"),
        ("robot fell", f"{s['fell']}"),
    ]
    report.add(
        Table(
            f"Daemon and simulated robot, {args.seconds:g} s of wall time",
            ("figure", "value"),
            rows,
            "Cycles kept against the daemon's own count of 200 Hz deadlines (the baseline), skipped deadlines, late "
            "wake-ups, jitter, lost board replies and bus use as the daemon saw them, beside the robot's fall status "
            "and the load average (figures on a shared machine are pessimistic).",
        )
    )
    report.write()


if __name__ == "__main__":
    main()
