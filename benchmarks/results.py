"""The shared writer of benchmarks/RESULTS.md: each benchmark's tables in its own stamped section.

A benchmark makes a `Report` when it starts (which stamps it with the commit, the date and the
machine, load average included), adds its `Table`s (each printed as it is added) and writes the
report at the end. Writing replaces that benchmark's own section of RESULTS.md and leaves every
other section as it was, so `python -m benchmarks.bench_x` alone updates only bench_x's figures.
It measures nothing and judges nothing: the figures, their baselines and notes are the callers'.
"""

from __future__ import annotations

import fcntl
import os
import platform
import re
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime, UTC
from pathlib import Path

BENCHMARKS_DIR = Path(__file__).resolve().parent
RESULTS_PATH = BENCHMARKS_DIR / "RESULTS.md"
REPO_ROOT = BENCHMARKS_DIR.parent

PREAMBLE = """\
# Benchmark results

Written by `make bench` (`python -m benchmarks`); `python -m benchmarks.<name>` rewrites only its
own section. Each section names the commit (`+dirty`: the tracked files differed from it), the
date and the machine its figures came from. Ratios against a baseline measured in the same run,
and counts, are the figures to compare; absolute times hold only for the machine named, and a
load average above the core count means other work shared the CPU. Do not edit by hand.
"""

_SECTION = re.compile(r"<!-- begin (?P<name>[\w.-]+) -->\n.*?<!-- end (?P=name) -->\n", re.DOTALL)
Cell = str | int | float


@dataclass(frozen=True)
class Table:
    """One table of a benchmark: what it measures and against what (`note`), its columns and rows.

    Cells are text or numbers; a float is written with 4 significant digits, so a benchmark that
    wants another precision formats the cell itself.
    """

    title: str
    columns: Sequence[str]
    rows: Sequence[Sequence[Cell]]
    note: str

    def __post_init__(self) -> None:
        if not self.columns:
            raise ValueError(f"table {self.title!r}: no columns")
        for k, row in enumerate(self.rows):
            if len(row) != len(self.columns):
                raise ValueError(
                    f"table {self.title!r}, row {k}: {len(row)} cells for "
                    f"{len(self.columns)} columns {list(self.columns)}"
                )

    def markdown(self) -> str:
        lines = [f"### {self.title}", "", self.note, "", _line(self.columns), _line(["---"] * len(self.columns))]
        lines += [_line([_cell(c) for c in row]) for row in self.rows]
        return "\n".join(lines) + "\n"


def _cell(value: Cell) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _line(cells: Sequence[str]) -> str:
    return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"


@dataclass(frozen=True)
class Stamp:
    """Where a section's figures came from."""

    commit: str
    date: str
    cpu: str
    cores: int
    python: str
    load_average: float

    def line(self) -> str:
        return (
            f"commit `{self.commit}`, {self.date}; {self.cpu}, {self.cores} cores, "
            f"Python {self.python}, load average {self.load_average:.2f} at start"
        )


def _git(repo: Path, *args: str) -> subprocess.CompletedProcess[str] | None:
    try:
        return subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return None


def commit_id(repo: Path = REPO_ROOT) -> str:
    """`git rev-parse --short HEAD`, with `+dirty` when a tracked file (RESULTS.md aside) differs from it."""
    head = _git(repo, "rev-parse", "--short", "HEAD")
    if head is None or head.returncode != 0:
        return "unknown (not a git checkout)"
    # RESULTS.md is what the benchmarks write: it must not mark the runs after the first one dirty.
    status = _git(
        repo, "status", "--porcelain", "--untracked-files=no", "--", ".", ":(top,exclude)benchmarks/RESULTS.md"
    )
    dirty = status is None or status.returncode != 0 or bool(status.stdout.strip())
    return head.stdout.strip() + ("+dirty" if dirty else "")


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def take_stamp() -> Stamp:
    return Stamp(
        commit=commit_id(),
        date=datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        cpu=cpu_model(),
        cores=os.cpu_count() or 1,
        python=platform.python_version(),
        load_average=os.getloadavg()[0],
    )


def read_sections(path: Path = RESULTS_PATH) -> dict[str, str]:
    """Every benchmark's section of a RESULTS.md, by benchmark name (empty when the file is absent)."""
    if not path.exists():
        return {}
    return {m["name"]: m[0] for m in _SECTION.finditer(path.read_text(encoding="utf-8"))}


class _Locked:
    """An exclusive lock on the results file's folder while a section is replaced."""

    def __init__(self, path: Path):
        self._dir = path.parent

    def __enter__(self) -> None:
        self._fd = os.open(self._dir, os.O_RDONLY)
        fcntl.flock(self._fd, fcntl.LOCK_EX)

    def __exit__(self, *exc: object) -> None:
        fcntl.flock(self._fd, fcntl.LOCK_UN)
        os.close(self._fd)


def _rewrite(path: Path, name: str, section: str | None) -> None:
    """Put `section` in place of `name`'s (or drop it when None), sections in name order."""
    with _Locked(path):
        sections = read_sections(path)
        if section is None:
            sections.pop(name, None)
        else:
            sections[name] = section
        text = PREAMBLE + "".join(f"\n{sections[k]}" for k in sorted(sections))
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)


def remove_section(name: str, path: Path = RESULTS_PATH) -> None:
    """Drop a benchmark's section: its figures are not current."""
    _rewrite(path, name, None)


@dataclass
class Report:
    """One benchmark's section: stamped when made, its tables printed as they come, written once."""

    name: str
    summary: str
    path: Path = RESULTS_PATH
    stamp: Stamp = field(default_factory=take_stamp)
    tables: list[Table] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not re.fullmatch(r"[\w.-]+", self.name):
            raise ValueError(f"report name {self.name!r}: letters, digits, '_', '.' and '-' only")
        print(f"## {self.name}\n\n{self.summary}\n\n{self.stamp.line()}\n", flush=True)

    def add(self, table: Table) -> None:
        self.tables.append(table)
        print(table.markdown(), flush=True)

    def section(self) -> str:
        body = "\n".join(t.markdown() for t in self.tables)
        return (
            f"<!-- begin {self.name} -->\n## {self.name}\n\n{self.summary}\n\n{self.stamp.line()}\n\n"
            f"{body}<!-- end {self.name} -->\n"
        )

    def write(self) -> Path:
        if not self.tables:
            raise ValueError(f"report {self.name!r}: no tables to write")
        _rewrite(self.path, self.name, self.section())
        print(f"wrote section {self.name} of {self.path}", file=sys.stderr, flush=True)
        return self.path
