"""Compacts a finished .rrd recording in place with rerun's own optimiser (`rerun rrd optimize`).

The SDK cuts chunks on a wall-clock tick, and a lock-step run goes slower than real time, so a run's
recording holds hundreds of chunks of a row or two, each carrying its own schema; merging them
makes the file about a third smaller and quicker to open. It must never lose a recording: it
writes the compacted file beside the original, checks it with `rerun rrd verify`, and only then
replaces the original; on any failure the original stays as written and the reason is returned.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

TIMEOUT_S = 600.0  # a `make run` recording takes seconds; a stuck optimiser must not hang the run


def _rerun(*args: str) -> subprocess.CompletedProcess:
    # the CLI that ships with rerun-sdk, from this interpreter's environment: no PATH lookup
    return subprocess.run([sys.executable, "-m", "rerun_cli", *args], capture_output=True, text=True, timeout=TIMEOUT_S)


def _last_line(text: str) -> str:
    lines = [line for line in text.strip().splitlines() if line.strip()]
    return lines[-1] if lines else "no output"


def compact_rrd(path: Path) -> str | None:
    """Merge the recording's chunks in place; None when done, else why the original was kept."""
    path = Path(path)
    tmp = path.with_name(path.name + ".compacting")
    try:
        done = _rerun("rrd", "optimize", "--profile", "live", str(path), "-o", str(tmp))
        if done.returncode != 0:
            return f"rerun rrd optimize failed on {path}: {_last_line(done.stderr)}"
        checked = _rerun("rrd", "verify", str(tmp))
        if checked.returncode != 0:
            return f"the compacted {path} did not verify: {_last_line(checked.stderr)}"
        os.replace(tmp, path)
        return None
    except (OSError, subprocess.TimeoutExpired) as e:
        return f"could not compact {path}: {e}"
    finally:
        tmp.unlink(missing_ok=True)
