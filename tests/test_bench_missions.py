"""bench_missions' section of RESULTS.md, made from a campaign's campaign.json."""

from __future__ import annotations

from pathlib import Path

from benchmarks.bench_missions import campaign_argv, out_dir, report


def world(seed: int, valve: str, ok: bool, skill: str | None = None, cause: str | None = None) -> dict:
    return {"id": f"seed{seed}", "seed": seed, "valve": valve, "ok": ok, "skill": skill, "cause": cause}


def campaign(worlds: list[dict], held_out: bool) -> dict:
    ok = sum(w["ok"] for w in worlds)
    return {
        "worlds": worlds,
        "totals": {
            "worlds": len(worlds),
            "ok": ok,
            "success_rate": ok / len(worlds),
            "wilson_95": [0.2, 0.9],
            "refusals": 4,
            "wall_time_s": 600.0,
            "pool": "this machine, 2 worlds at a time",
            "commit": "0123456789abcdef",
            "held_out_seeds": held_out,
        },
    }


def test_the_section_counts_worlds_by_valve_and_failures_by_skill_and_cause():
    worlds = [
        world(1000, "wheel", True),
        world(1001, "wheel", False, "release", "refused by self-collision"),
        world(1002, "lever", False, "push_lever", "turned short"),
        world(1003, "wheel", False, "release", "refused by self-collision"),
        world(1004, "lever", False, None, "force limit"),
    ]
    rep = report(campaign(worlds, held_out=True), Path("runs/h"))
    assert rep.name == "bench_missions.held_out" and "seeds 1000-1004" in rep.summary
    rate, by_valve, failures = rep.tables
    assert rate.rows[0][:3] == [5, 1, "20.0 %"] and rate.rows[0][-1] == "0123456"
    assert sorted(by_valve.rows) == [["lever", 2, 0], ["wheel", 3, 1]]
    assert failures.rows[0] == ["release", "refused by self-collision", 2, "seed1001, seed1003"]
    assert ["(whole run)", "force limit", 1, "seed1004"] in failures.rows
    assert report(campaign(worlds[:1], held_out=False), Path("runs/t")).name == "bench_missions"


def test_the_campaign_flags_pass_through_and_name_where_it_writes():
    assert out_dir(campaign_argv([])) == Path("runs/bench_missions")
    args = campaign_argv(["--seeds", "1000-1019", "--out=runs/held"])
    assert args.count("--seeds") == 1 and out_dir(args) == Path("runs/held")
