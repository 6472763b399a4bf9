"""`hubo-drc campaign`: worlds chosen and checked before anything runs, each world run in its own
process and judged, campaign.json / report.md / plots written, resume, Ctrl-C, a crashed world,
compare, and the Ray pool giving the local pool's report. The end-to-end ones run two worlds of a
0.2 s mission (tests/data/campaign_blink.yaml) in the real stack and are slow (about a minute here).
"""

from __future__ import annotations

import json
import os
import re
import shlex
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from executive.campaign_report import RESULTS_HEADING, rate_text, wilson_95
from executive.campaign_worlds import FAULT_KEYS, dir_worlds, load_faults, seed_worlds
from executive.cli import main
from lowlevel.errors import UserError

REPO = Path(__file__).resolve().parents[1]
BLINK = str(REPO / "tests" / "data" / "campaign_blink.yaml")
STAND_3S = str(REPO / "tests" / "data" / "campaign_stand_3s.yaml")
#: Fields of a world's entry that depend on the machine, the pool or --keep-recordings, not on the run.
_PLACE_FIELDS = ("wall_time_s", "host", "recording")


def _campaign(out: Path, *flags: str) -> int:
    return main(["campaign", BLINK, "--seeds", "0-1", "--out", str(out), *flags])


def _worlds(out: Path) -> list[dict]:
    return json.loads((out / "campaign.json").read_text())["worlds"]


def _judged_part(out: Path) -> tuple[list[dict], str]:
    """What two campaigns of the same worlds must agree on, wherever they ran."""
    worlds = [{k: v for k, v in w.items() if k not in _PLACE_FIELDS} for w in _worlds(out)]
    report = (out / "report.md").read_text()
    return worlds, report[report.index(RESULTS_HEADING) :]


# --- fast: arguments, worlds, faults, figures ---------------------------------------------------------


@pytest.mark.parametrize(
    "flags, says",
    [
        (["--seeds", "9-2"], "--seeds 9-2: the last seed 2 is below the first 9"),
        (["--seeds", "ten"], "--seeds: expected A-B or A"),
        ([], "--seeds A-B (random worlds) or --worlds DIR"),
        (["--seeds", "0-1", "--jobs", "0"], "--jobs must be at least 1"),
        (["--worlds", "no/such/dir"], "--worlds no/such/dir: no such directory"),
    ],
)
def test_bad_arguments_are_one_line_errors_and_nothing_runs(tmp_path, capsys, flags, says):
    out = tmp_path / "out"
    assert main(["campaign", BLINK, *flags, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert says in err and "Traceback" not in err
    assert not out.exists()


def test_a_bad_mission_is_refused_before_any_world_runs(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["campaign", str(tmp_path / "missing.yaml"), "--seeds", "0-1", "--out", str(out)]) == 2
    assert "missing.yaml: no such mission file" in capsys.readouterr().err
    assert not out.exists()


def test_without_a_mission_each_world_gets_the_shipped_mission_for_its_valve():
    worlds = seed_worlds(range(0, 6), None, None)
    assert {w.valve for w in worlds} == {"wheel", "lever"}  # seeds 0-5 hold both kinds
    for w in worlds:
        assert w.mission == REPO / "missions" / f"valve_{w.valve}.yaml"
        assert w.source == f"random_world({w.world.seed})" and w.id == f"seed{w.world.seed}"


def test_a_worlds_directory_gives_one_world_per_file_by_name(tmp_path):
    (tmp_path / "near.yaml").write_text("valve: {type: lever, position: [1.2, 0.0, 0.9]}\n")
    (tmp_path / "far.yml").write_text("valve: {type: wheel, position: [2.2, 0.3, 1.1]}\n")
    (tmp_path / "notes.txt").write_text("not a world\n")
    worlds = dir_worlds(tmp_path, None, None)
    assert [(w.id, w.valve) for w in worlds] == [("far", "wheel"), ("near", "lever")]
    assert worlds[1].source == str(tmp_path / "near.yaml") and worlds[1].features()["height_m"] == 0.9
    (tmp_path / "empty.yaml").write_text("valve: null\n")
    with pytest.raises(UserError, match=r"empty.yaml: the world has no valve, so no shipped mission fits it"):
        dir_worlds(tmp_path, None, None)
    assert len(dir_worlds(tmp_path, Path(BLINK), None)) == 3  # with a MISSION, any world will do


def test_faults_lay_their_keys_on_every_world_and_leave_the_rest(tmp_path):
    path = tmp_path / "lossy.yaml"
    path.write_text("bus:\n  drop_rate: 0.05\nsensors:\n  imu_gyro_noise_rad_s: 0.01\n")
    faults = load_faults(path)
    plain, lossy = seed_worlds(range(3, 5), None, None), seed_worlds(range(3, 5), None, faults)
    for a, b in zip(plain, lossy, strict=True):
        assert b.world.bus.drop_rate == 0.05 and b.world.sensors.imu_gyro_noise_rad_s == 0.01
        assert b.world.bus.corrupt_rate == a.world.bus.corrupt_rate  # fields the file leaves out stay
        assert b.world.sensors.ft_force_noise_n == a.world.sensors.ft_force_noise_n
        assert b.world.valve == a.world.valve and b.world.lighting == a.world.lighting
    assert "bus" in FAULT_KEYS and "sensors" in FAULT_KEYS and "valve" not in FAULT_KEYS


def test_a_faults_file_that_changes_the_scene_or_is_wrong_says_where(tmp_path):
    scene = tmp_path / "scene.yaml"
    scene.write_text("bus:\n  drop_rate: 0.05\nlighting:\n  scale: 0.5\n")
    with pytest.raises(UserError, match=r"scene.yaml:3:1: lighting: a faults file sets only fault"):
        load_faults(scene)
    bad = tmp_path / "bad.yaml"
    bad.write_text("bus:\n  drop_rate: 0.9\n")
    with pytest.raises(UserError, match=r"bad.yaml:2:\d+: bus.drop_rate"):
        load_faults(bad)


def test_the_wilson_interval_is_the_known_one():
    # 8 of 10: the 95 % Wilson score interval is 0.4902-0.9433 (Wilson 1927; Newcombe 1998, table I).
    lo, hi = wilson_95(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)
    assert wilson_95(0, 0) is None
    assert rate_text(8, 10) == "8 of 10 worlds OK: 80.0 % (95 % Wilson interval 49.0-94.3 %)"


def test_ray_missing_says_how_to_get_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # as on a machine without the cluster extra
    assert _campaign(tmp_path / "out", "--ray") == 2
    assert "pip install 'hubo-drc[cluster]'" in capsys.readouterr().err


# --- slow: whole campaigns on the real stack ------------------------------------------------------------


@pytest.fixture(scope="module")
def local_campaign(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("campaign") / "local"
    assert _campaign(out, "--jobs", "2") == 0
    return out


@pytest.mark.slow
def test_a_campaign_judges_every_world_and_writes_its_report(local_campaign):
    worlds = _worlds(local_campaign)
    assert [w["id"] for w in worlds] == ["seed0", "seed1"]
    for w in worlds:
        assert w["ok"] is True and w["reasons"] == [] and w["outcome"] == "success"
        assert w["falls"] == 0 and w["self_collision_cycles"] == 0 and w["torque_limit_cycles"] == 0
        assert w["sim_time_s"] > 1.0 and w["wall_time_s"] > 0 and w["valve"] in ("wheel", "lever")
        assert w["recording"] is None  # OK worlds keep no recording
        assert (local_campaign / w["result"]).exists()
        assert not (local_campaign / "worlds" / w["id"] / "recording.rrd").exists()
    totals = json.loads((local_campaign / "campaign.json").read_text())["totals"]
    assert totals["ok"] == 2 and totals["complete"] is True and totals["wilson_95"] == [0.3424, 1.0]
    assert re.fullmatch(r"[0-9a-f]{40}(\+dirty)?", totals["commit"]) and totals["machine"]["cpus"] >= 1
    report = (local_campaign / "report.md").read_text()
    assert "2 of 2 worlds OK: 100.0 % (95 % Wilson interval 34.2-100.0 %)" in report
    for png in re.findall(r"\]\((plots/[\w.]+\.png)\)", report):
        assert (local_campaign / png).stat().st_size > 1000
    assert "plots/worlds_by_distance_m.png" in report and "plots/worlds_by_valve_type.png" in report


@pytest.mark.slow
def test_running_again_skips_the_judged_worlds(local_campaign, capsys):
    before = {p: p.stat().st_mtime_ns for p in local_campaign.glob("worlds/*/entry.json")}
    assert _campaign(local_campaign, "--jobs", "2") == 0
    out = capsys.readouterr().out
    assert "2 already judged (skipped)" in out and "started" not in out  # no world process ran
    assert {p: p.stat().st_mtime_ns for p in local_campaign.glob("worlds/*/entry.json")} == before


@pytest.mark.slow
def test_resuming_with_other_faults_is_refused(local_campaign, tmp_path, capsys):
    faults = tmp_path / "lossy.yaml"
    faults.write_text("bus:\n  drop_rate: 0.05\n")
    assert _campaign(local_campaign, "--faults", str(faults)) == 2
    assert "seed0 was judged with faults None" in capsys.readouterr().err


@pytest.mark.slow
def test_faults_reach_every_world_process(tmp_path):
    faults = tmp_path / "lossy.yaml"
    faults.write_text("bus:\n  drop_rate: 0.05\n")
    out = tmp_path / "out"
    assert main(["campaign", BLINK, "--seeds", "0-0", "--faults", str(faults), "--out", str(out)]) == 0
    [w] = _worlds(out)
    result = json.loads((out / w["result"]).read_text())
    for bus in ("lower", "upper"):  # about 5 % of each bus's frames dropped
        assert 0.03 < result["bus"][bus]["frames_dropped"] / result["bus"][bus]["frames_sent"] < 0.07
    totals = json.loads((out / "campaign.json").read_text())["totals"]
    assert totals["faults"] == {"source": str(faults), "sections": {"bus": {"drop_rate": 0.05}}}
    assert w["faults"] is not None


@pytest.mark.slow
def test_compare_names_the_worlds_that_changed_verdict(local_campaign, tmp_path, capsys):
    other = tmp_path / "other"
    (other).mkdir()
    campaign = json.loads((local_campaign / "campaign.json").read_text())
    campaign["worlds"][1].update(
        ok=False, reasons=["outcome aborted: x"], skill="approach", node="walk_up", cause="timeout"
    )
    campaign["totals"].update(ok=1, failed=1)
    (other / "campaign.json").write_text(json.dumps(campaign))
    assert main(["campaign", "compare", str(local_campaign), str(other)]) == 0
    out = capsys.readouterr().out
    assert "2 of 2 worlds OK: 100.0 %" in out and "1 of 2 worlds OK: 50.0 % (95 % Wilson interval 9.5-90.5 %)" in out
    assert "changed verdict: 1 of 2 worlds" in out and "seed1: OK -> FAILED (approach (walk_up): timeout)" in out
    assert "seed0" not in out.split("changed verdict")[1]
    assert main(["campaign", "compare", str(local_campaign)]) == 2


@pytest.mark.slow
def test_the_ray_pool_gives_the_local_pool_s_report(local_campaign, tmp_path):
    pytest.importorskip("ray", reason="Ray is the optional extra: pip install 'hubo-drc[cluster]'")
    out = tmp_path / "ray"
    assert _campaign(out, "--ray", "--jobs", "2", "--keep-recordings") == 0
    assert _judged_part(out) == _judged_part(local_campaign)
    assert "local Ray instance" in json.loads((out / "campaign.json").read_text())["totals"]["pool"]
    for w in _worlds(out):  # shipped back from the Ray worker's scratch directory
        assert (out / w["recording"]).stat().st_size > 0


@pytest.mark.slow
def test_ctrl_c_keeps_the_finished_worlds_and_says_how_to_resume(tmp_path):
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    args = ["campaign", STAND_3S, "--seeds", "0-1", "--jobs", "1", "--out", str(out)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "executive.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=REPO,
        # as started in the background of a shell without job control: SIGINT inherited ignored
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
    )
    # Interrupted once the second world has started (the first is judged by then, with one job):
    # waiting for the first world's files instead races the second world to its end, and so does
    # a world shorter than a loaded machine's pause between the line and the signal (a blink).
    assert proc.stdout is not None
    seen = []
    for line in proc.stdout:
        seen.append(line)
        if line.strip().startswith("started seed1"):
            break
    proc.send_signal(signal.SIGINT)
    rest, stderr = proc.communicate(timeout=120)
    stdout = "".join(seen) + rest
    assert proc.returncode == 1, stderr
    assert [w["id"] for w in _worlds(out)] == ["seed0"]
    assert json.loads((out / "campaign.json").read_text())["totals"]["complete"] is False
    assert not (out / "worlds" / "seed1" / "entry.json").exists()
    resume = stdout.split("resume with: ")[1].strip()
    assert "--out" in resume and "--seeds 0-1" in resume
    assert main(shlex.split(resume)[1:]) == 0
    assert [w["id"] for w in _worlds(out)] == ["seed0", "seed1"]


def _kill_world_processes_of(parent: int, stop: threading.Event) -> None:
    """SIGKILL the world processes this test's campaign starts (children of this process only)."""
    while not stop.is_set():
        for stat in Path("/proc").glob("[0-9]*/stat"):
            try:
                ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
                cmdline = (stat.parent / "cmdline").read_bytes()
            except (OSError, ValueError, IndexError):
                continue
            if ppid == parent and b"executive.campaign_world" in cmdline:
                os.kill(int(stat.parent.name), signal.SIGKILL)
        time.sleep(0.1)


@pytest.mark.slow
def test_a_crashed_world_process_is_judged_crashed_with_its_stderr(tmp_path):
    stop = threading.Event()
    killer = threading.Thread(target=_kill_world_processes_of, args=(os.getpid(), stop), daemon=True)
    killer.start()
    try:
        assert main(["campaign", BLINK, "--seeds", "0-0", "--out", str(tmp_path)]) == 0
    finally:
        stop.set()
        killer.join()
    [w] = _worlds(tmp_path)
    assert w["ok"] is False and w["outcome"] == "crashed" and w["cause"] == "crashed"
    assert "killed by SIGKILL" in w["reasons"][0] and w["stderr_tail"] is not None
    assert "| (whole run) | crashed | 1 | seed0 |" in (tmp_path / "report.md").read_text()
