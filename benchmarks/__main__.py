"""`python -m benchmarks [NAME ...]` (`make bench`): every benchmark, one after another, each in its own process.

Each benchmark writes its own stamped section of benchmarks/RESULTS.md. One that fails without
writing a new section loses its old one: a figure in RESULTS.md is either current or gone.
NAME picks the benchmarks whose module name contains it (`python -m benchmarks can ik`).
"""

from __future__ import annotations

import pkgutil
import subprocess
import sys
import time
from pathlib import Path

from benchmarks.results import RESULTS_PATH, read_sections, remove_section


def main() -> int:
    here = Path(__file__).parent
    names = sorted(m.name for m in pkgutil.iter_modules([str(here)]) if m.name.startswith("bench_"))
    if len(sys.argv) > 1:
        unknown = [arg for arg in sys.argv[1:] if not any(arg in n for n in names)]
        if unknown:
            print(
                f"python -m benchmarks: no benchmark matches {', '.join(unknown)} (there are: {', '.join(names)})",
                file=sys.stderr,
            )
            return 2
        names = [n for n in names if any(arg in n for arg in sys.argv[1:])]
    failed = []
    for name in names:
        print(f"\n=== {name} ===", flush=True)
        before = read_sections().get(name)
        t0 = time.monotonic()
        code = subprocess.run([sys.executable, "-m", f"benchmarks.{name}"]).returncode
        print(f"=== {name}: exit {code} after {time.monotonic() - t0:.0f} s ===", flush=True)
        if code != 0:
            failed.append(name)
            if before is not None and read_sections().get(name) == before:
                remove_section(name)
                print(f"{name} failed: its old section of {RESULTS_PATH} is removed", flush=True)
    if failed:
        print(f"\nfailed: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
