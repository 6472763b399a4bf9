"""benchmarks/results.py: the writer of benchmarks/RESULTS.md that every benchmark reports through."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks.results import Report, Table, commit_id, read_sections

REPO = Path(__file__).resolve().parents[1]


def _report(name: str, path: Path, value: str) -> Report:
    report = Report(name, f"{name}: what it measures.", path=path)
    report.add(
        Table(
            "speed",
            ("configuration", "x real time"),
            [("bare (baseline)", "1.00"), ("stack", value)],
            "Wall time against bare physics in the same run.",
        )
    )
    return report


def test_a_section_carries_its_stamp_and_tables(tmp_path: Path) -> None:
    path = tmp_path / "RESULTS.md"
    report = _report("bench_a", path, "0.57")
    report.write()
    text = path.read_text()
    assert text.startswith("# Benchmark results")
    section = read_sections(path)["bench_a"]
    head = subprocess.run(
        ["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
    ).stdout.strip()
    stamp = report.stamp
    assert stamp.commit.startswith(head)
    assert f"commit `{stamp.commit}`, {stamp.date}; {stamp.cpu}, {stamp.cores} cores, Python {stamp.python}" in section
    assert "| configuration | x real time |\n| --- | --- |\n| bare (baseline) | 1.00 |\n| stack | 0.57 |" in section
    assert "Wall time against bare physics in the same run." in section


def test_one_benchmark_rewrites_only_its_own_section(tmp_path: Path) -> None:
    path = tmp_path / "RESULTS.md"
    _report("bench_b", path, "0.40").write()
    _report("bench_a", path, "0.57").write()
    b_before = read_sections(path)["bench_b"]
    _report("bench_a", path, "0.61").write()
    sections = read_sections(path)
    assert list(sections) == ["bench_a", "bench_b"]
    assert sections["bench_b"] == b_before
    assert "| stack | 0.61 |" in sections["bench_a"] and "0.57" not in sections["bench_a"]
    assert path.read_text().count("# Benchmark results") == 1


def test_a_row_of_the_wrong_width_is_refused_naming_table_and_row() -> None:
    with pytest.raises(ValueError, match=r"table 'speed', row 1: 1 cells for 2 columns"):
        Table("speed", ("configuration", "x real time"), [("bare", "1.00"), ("stack",)], "note")


def test_the_commit_is_dirty_when_code_differs_but_not_for_results_md(tmp_path: Path) -> None:
    repo = tmp_path / "repo"
    (repo / "benchmarks").mkdir(parents=True)
    (repo / "code.py").write_text("x = 1\n")
    (repo / "benchmarks" / "RESULTS.md").write_text("# Benchmark results\n")
    git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "add", "."], check=True)
    subprocess.run([*git, "commit", "-qm", "one"], check=True)
    head = subprocess.run(
        [*git, "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
    ).stdout.strip()
    (repo / "benchmarks" / "RESULTS.md").write_text("# Benchmark results\n\nnew figures\n")
    assert commit_id(repo) == head
    (repo / "code.py").write_text("x = 2\n")
    assert commit_id(repo) == f"{head}+dirty"


def test_an_unknown_benchmark_name_is_a_one_line_error() -> None:
    run = subprocess.run(
        [sys.executable, "-m", "benchmarks", "no_such_bench"], capture_output=True, text=True, cwd=REPO
    )
    assert run.returncode == 2
    assert "no benchmark matches no_such_bench" in run.stderr and "bench_can" in run.stderr
    assert "Traceback" not in run.stderr
