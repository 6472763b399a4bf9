"""Every `hubo-drc` command given a user's mistake, run as the user runs it: exit 2, one line, no traceback.

Each case runs the installed `hubo-drc` script in a subprocess (this tree first on PYTHONPATH) and
checks the one line on stderr names the problem, and that nothing was created or written where
the mistake would have led.
"""

from __future__ import annotations

import os
import subprocess
import sys
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from lowlevel.channel import ShmNamespace
from lowlevel.daemon import create_channels
from lowlevel.messages import HUBO_REF

REPO = Path(__file__).resolve().parents[1]
SCRIPT = Path(sys.executable).with_name("hubo-drc")
STAND = str(REPO / "missions/stand.yaml")


@dataclass(frozen=True)
class Place:
    """Where the mistakes point: a temporary directory and three channel prefixes in /dev/shm."""

    tmp: Path
    empty: str  # a prefix with no channels
    foreign: str  # hubo-ref and hubo-state are files that are not channels
    daemon: str  # the daemon's channels, as a running daemon leaves them

    def fill(self, word: str) -> str:
        return word.format(tmp=self.tmp, empty=self.empty, foreign=self.foreign, daemon=self.daemon)


@pytest.fixture(scope="module")
def place(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Place]:
    tmp = tmp_path_factory.mktemp("mistakes")
    (tmp / "dir").mkdir()
    (tmp / "file.txt").write_text("not a directory\n")
    (tmp / "garbage.yaml").write_bytes(bytes(range(256)) * 4)
    (tmp / "notxml.xml").write_text("this is not XML\n")
    (tmp / "bad_mission.yaml").write_text(
        "schema_version: 1\nname: bad\ntree:\n  action: {wait: , params: {duration: 3 weeks}}\n"
    )
    tag = uuid.uuid4().hex[:10]
    p = Place(tmp, f"mistake-{tag}-empty-", f"mistake-{tag}-foreign-", f"mistake-{tag}-daemon-")
    shm = ShmNamespace(prefix=p.foreign)
    for name in (HUBO_REF, "hubo-state", "junk"):
        with open(shm.path(name), "wb") as f:
            f.write(os.urandom(300))
    os.mkdir(shm.path("folder"))
    for channel in create_channels(ShmNamespace(prefix=p.daemon)):
        channel.close()
    yield p
    os.rmdir(shm.path("folder"))
    for prefix in (p.empty, p.foreign, p.daemon):
        for entry in Path("/dev/shm").glob(f"{prefix}*"):
            entry.unlink()


def hubo_drc(*argv: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": "egl"}
    return subprocess.run(
        [str(SCRIPT), *argv], env=env, capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL, cwd=REPO
    )


# (command line, what the one line must say). {tmp}, {empty}, {foreign}, {daemon} as in Place.
MISTAKES: list[tuple[list[str], str]] = [
    ([], "the following arguments are required: COMMAND"),
    (["frobnicate"], "invalid choice: 'frobnicate'"),
    # the mission author's commands
    (["validate"], "the following arguments are required: mission"),
    (["validate", "{tmp}/missing.yaml"], "missing.yaml: no such file"),
    (["validate", "{tmp}/dir"], "dir: is a directory, not a regular file"),
    (["validate", "{tmp}/garbage.yaml"], "garbage.yaml:2:118: not UTF-8 text"),
    (["validate", "{tmp}/bad_mission.yaml"], "weeks"),
    (["nodes", "extra"], "unrecognized arguments: extra"),
    (["schema", "--out", "{tmp}/dir"], "cannot write the schema"),
    (["schema", "--out", "{tmp}/nowhere/schema.json"], "cannot write the schema"),
    (["world"], "the following arguments are required: ACTION"),
    (["world", "show"], "give a FILE or --random SEED"),
    (["world", "show", "{tmp}/missing.yaml"], "missing.yaml: no such file"),
    (["world", "show", "{tmp}/dir"], "argument file: {tmp}/dir: is a directory, not a regular file"),
    (["world", "show", "/dev/zero"], "argument file: /dev/zero: is a character device, not a regular file"),
    (["validate", "/dev/zero"], "argument mission: /dev/zero: is a character device, not a regular file"),
    (["world", "show", "{tmp}/garbage.yaml"], "garbage.yaml:2:118: not UTF-8 text"),
    (["world", "show", "--random", "-1"], "argument --random: expected a whole number in [0, 4294967295], got -1"),
    (["world", "show", "--random", "4294967296"], "argument --random: expected a whole number in [0, 4294967295]"),
    (["world", "show", "--random", "two"], "argument --random: expected a whole number, got 'two'"),
    # running missions
    (["run", "{tmp}/missing.yaml"], "argument mission: {tmp}/missing.yaml: no such file"),
    (["run", "{tmp}/dir"], "argument mission: {tmp}/dir: is a directory, not a regular file"),
    (["run", "{tmp}/bad_mission.yaml", "--out", "{tmp}/run-bad"], "weeks"),
    (["run", STAND, "--world", "{tmp}/missing.yaml"], "argument --world: {tmp}/missing.yaml: no such file"),
    (
        ["run", STAND, "--world", "{tmp}/garbage.yaml", "--out", "{tmp}/run-garbage"],
        "garbage.yaml:2:118: not UTF-8 text",
    ),
    (["run", STAND, "--seed", "-1"], "argument --seed: expected a whole number in [0, 4294967295], got -1"),
    (["run", STAND, "--seed", "1e30"], "argument --seed: expected a whole number, got '1e30'"),
    (["run", STAND, "--out", "{tmp}/file.txt"], "argument --out: {tmp}/file.txt: exists and is not a directory"),
    (["run", STAND, "--out", "{tmp}/file.txt/run"], "file.txt is not a directory"),
    (["run", STAND, "--rrd", "{tmp}/dir"], "argument --rrd: {tmp}/dir: is a directory"),
    (["run", STAND, "--rrd", "{tmp}/nowhere/x.rrd"], "argument --rrd: {tmp}/nowhere/x.rrd: no such directory"),
    (["run", STAND, "--realtime", "--rrd", "{tmp}/x.rrd"], "--rrd and --spawn record a lock-step run"),
    (["launch", "{tmp}/missing.yaml"], "argument mission: {tmp}/missing.yaml: no such file"),
    (["launch", STAND, "--restarts", "-1"], "argument --restarts: expected a whole number in [0, 1000], got -1"),
    (["launch", STAND, "--kill", "executive@nan"], "argument --kill: expected a finite number"),
    (["launch", STAND, "--kill", "executive@-2"], "expected a duration in seconds >= 0, got '-2'"),
    (["launch", STAND, "--kill", "executive"], "argument --kill: expected NAME@WHEN"),
    (["launch", STAND, "--kill", "camera@3"], "no process 'camera'; the processes are sim, daemon, supervisor"),
    (["launch", STAND, "--kill", "sim@turn"], "--kill sim@turn: the mission 'stand' has no node 'turn'"),
    (["launch", STAND, "--restart-delay", "-1"], "argument --restart-delay: expected a duration in seconds >= 0"),
    (["run", STAND, "--resume", "{tmp}/missing"], "argument --resume: {tmp}/missing: no such directory"),
    (["run", STAND, "--resume", "{tmp}/dir"], "no checkpoint there"),
    (["run", STAND, "--resume", "{tmp}/dir", "--seed", "3"], "--resume runs the checkpoint's world"),
    (["launch", STAND, "--seed", "x"], "argument --seed: expected a whole number, got 'x'"),
    (["launch", STAND, "--out", "{tmp}/file.txt"], "exists and is not a directory"),
    (["executive"], "the following arguments are required: mission"),
    (["executive", "{tmp}/dir"], "not a regular file"),
    (["executive", STAND, "--prefix", "a/b"], "argument --prefix: prefix 'a/b': use only A-Z a-z 0-9 - _ ."),
    (["executive", STAND, "--prefix", "../"], "argument --prefix: prefix '../'"),
    (["executive", STAND, "--prefix", "x" * 200], "prefix is 200 characters long; at most 128"),
    (["executive", STAND, "--seed", "-3"], "argument --seed: expected a whole number in [0,"),
    # channels
    (["ach"], "the following arguments are required: ACTION"),
    (["ach", "ls", "--dir", "/nonexistent"], "argument --dir: /nonexistent: no such directory"),
    (["ach", "ls", "--dir", "{tmp}/file.txt"], "argument --dir: {tmp}/file.txt: not a directory"),
    (["ach", "ls", "--prefix", "a/b"], "argument --prefix: prefix 'a/b'"),
    (["ach", "mk", "bad/name", "--prefix", "{empty}"], "characters '/' are not allowed"),
    (["ach", "mk", "x" * 64, "--prefix", "{empty}"], "at most 63 are allowed"),
    (
        ["ach", "mk", "huge", "--frames", "100000000", "--size", "100000000", "--prefix", "{empty}"],
        "100000000 frames x 100000000 B needs a 30 PB file; /dev/shm has",
    ),
    (["ach", "mk", "x", "--frames", "abc", "--prefix", "{empty}"], "argument --frames: expected a whole number"),
    (["ach", "mk", "x", "--size", "99999999999", "--prefix", "{empty}"], "argument --size: expected a whole number in"),
    (["ach", "mk", "x", "--mode", "999", "--prefix", "{empty}"], "--mode '999': expected octal permission bits"),
    (["ach", "mk", "junk", "--prefix", "{foreign}"], "already exists"),
    (["ach", "cat", "missing", "--prefix", "{empty}"], "no such channel"),
    (["ach", "cat", "folder", "--prefix", "{foreign}"], "a directory, not a channel file"),
    (["ach", "rm", "folder", "--prefix", "{foreign}"], "a directory, not a channel file"),
    (["ach", "info", "junk", "--prefix", "{foreign}"], "300 bytes, not a channel file"),
    (["ach", "cat", "hubo-ref", "--prefix", "{daemon}", "--timeout", "-1"], "argument --timeout: expected a duration"),
    (["ach", "cat", "hubo-ref", "--prefix", "{daemon}", "--count", "0"], "argument --count: expected a whole number"),
    # hubo-console
    (["console", "--prefix", "../", "status"], "argument --prefix: prefix '../'"),
    (["console", "--prefix", "{empty}", "status"], "is `hubo-drc daemon` running"),
    (["console", "--prefix", "{foreign}", "status"], "not a channel file"),
    (["console", "--prefix", "{daemon}", "goto", "RSP", "99"], "goto RSP 99: outside RSP's range ["),
    (["console", "--prefix", "{daemon}", "goto", "RSP", "-1e300"], "outside RSP's range"),
    (["console", "--prefix", "{daemon}", "goto", "XYZ", "0"], "unknown joint 'XYZ'"),
    (["console", "--prefix", "{daemon}", "goto", "RSP", "abc"], "goto angle must be a number, got 'abc'"),
    (["console", "--prefix", "{daemon}", "goto", "RSP", "nan"], "goto angle must be finite"),
    (["console", "--prefix", "{daemon}", "goto", "RSP"], "usage: goto JOINT RAD"),
    (["console", "--prefix", "{daemon}", "beep", "RSP", "-1"], "beep duration must be in (0, 25.5] s, got -1"),
    (["console", "--prefix", "{daemon}", "ctrl", "RSP", "maybe"], "on or off, got 'maybe'"),
    (["console", "--prefix", "{daemon}", "home", "RSP", "LSP"], "home takes one joint"),
    (["console", "--prefix", "{daemon}", "frobnicate"], "unknown command 'frobnicate'"),
    (["console", "--prefix", "{daemon}", "goto", "'RSP", "0"], 'unknown joint "\'RSP"'),
    (["console", "--prefix", "{daemon}", "--model", "{tmp}/notxml.xml", "status"], "cannot read the robot model"),
    (
        ["console", "--prefix", "{daemon}", "--model", "{tmp}/dir", "status"],
        "argument --model: {tmp}/dir: is a directory, not a regular file",
    ),
    # the real-time processes
    (["daemon", "--prefix", "a/b"], "argument --prefix: prefix 'a/b'"),
    (["daemon", "--duration", "0"], "argument --duration: expected a duration in seconds > 0, got '0'"),
    (["daemon", "--duration", "-1"], "argument --duration: expected a duration in seconds > 0"),
    (["daemon", "--duration", "inf"], "argument --duration: expected a finite number, got 'inf'"),
    (["daemon", "--duration", "soon"], "argument --duration: expected a number, got 'soon'"),
    (["daemon", "--model", "{tmp}/missing.xml"], "argument --model: {tmp}/missing.xml: no such file"),
    (["daemon", "--model", "{tmp}/notxml.xml"], "cannot read the robot model"),
    (["daemon", "--stats", "{tmp}/dir"], "argument --stats: {tmp}/dir: is a directory"),
    (["daemon", "--stats", "{tmp}/nowhere/daemon.json"], "no such directory"),
    (["daemon", "--prefix", "{empty}", "--interface", "nosuch"], "--interface 'nosuch' is not a python-can interface"),
    (["daemon", "--prefix", "{foreign}", "--duration", "1"], "daemon: channel 'hubo-ref'"),
    (["supervisor", "--prefix", "../x"], "argument --prefix: prefix '../x'"),
    (["supervisor", "--limiter", "fast"], "argument --limiter: invalid choice: 'fast'"),
    (["supervisor", "--duration", "-5"], "argument --duration: expected a duration in seconds > 0"),
    (["supervisor", "--model", "{tmp}/notxml.xml"], "cannot read the robot model"),
    (["supervisor", "--stats", "{tmp}/dir"], "is a directory"),
    (["supervisor", "--prefix", "{foreign}", "--duration", "1"], "supervisor: channel 'hubo-ref'"),
    (["sim", "--world", "{tmp}/missing.yaml"], "argument --world: {tmp}/missing.yaml: no such file"),
    (["sim", "--world", "{tmp}/dir"], "not a regular file"),
    (["sim", "--world", "{tmp}/garbage.yaml"], "garbage.yaml:2:118: not UTF-8 text"),
    (["sim", "--prefix", "sp ace"], "argument --prefix: prefix 'sp ace'"),
    (["sim", "--duration", "nan"], "argument --duration: expected a finite number"),
    (["sim", "--out", "{tmp}/dir"], "argument --out: {tmp}/dir: is a directory"),
]


@pytest.mark.parametrize("argv, says", MISTAKES, ids=[" ".join(a)[:60] or "(nothing)" for a, _ in MISTAKES])
def test_a_mistake_exits_2_with_one_line_naming_it(place: Place, argv: list[str], says: str) -> None:
    before = sorted(p.name for p in place.tmp.iterdir())
    # only this module's prefixes: another test worker's channels come and go meanwhile
    ours = place.empty.removesuffix("empty-") + "*"
    shm_before = sorted(p.name for p in Path("/dev/shm").glob(ours))
    done = hubo_drc(*(place.fill(word) for word in argv))
    assert "Traceback" not in done.stderr, done.stderr
    assert done.returncode == 2, done.stderr
    lines = done.stderr.splitlines()
    assert len(lines) == 1, done.stderr
    assert place.fill(says) in lines[0]
    assert lines[0].startswith("hubo-drc")
    assert done.stdout == ""
    assert sorted(p.name for p in place.tmp.iterdir()) == before, "a mistake left files behind"
    assert sorted(p.name for p in Path("/dev/shm").glob(ours)) == shm_before, "a mistake changed channels"


def test_goto_out_of_range_writes_nothing_to_hubo_ref(place: Place) -> None:
    with ShmNamespace(prefix=place.daemon).open(HUBO_REF) as ref:
        before = ref.info().last_seq
        assert hubo_drc("console", "--prefix", place.daemon, "goto", "RSP", "99").returncode == 2
        assert ref.info().last_seq == before


def test_output_to_a_closed_pipe_ends_quietly() -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": "egl"}
    proc = subprocess.Popen([str(SCRIPT), "nodes"], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=REPO)
    proc.stdout.close()  # the reader is gone before the command writes a byte
    _, err = proc.communicate(timeout=120)
    assert err == b""
    assert proc.returncode == 141
