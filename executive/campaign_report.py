"""A campaign's `report.md` and `hubo-drc campaign compare`: the success rate with its 95 % Wilson
interval, a table per world, per skill, and of failures by skill and cause, the plots linked.

The report's first section (what ran, where, when) is the only part that depends on the machine
or the pool: everything after it follows from the judged worlds alone. It formats; it judges
nothing (the entries carry the judge's verdicts).
"""

from __future__ import annotations

import statistics
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path

from scipy.stats import binomtest

from executive.campaign_store import CampaignFile, WorldEntry
from executive.judge import LEVER_SHORT_DEG, WHEEL_TOLERANCE_DEG

REPORT = "report.md"
RESULTS_HEADING = "## Success rate"
NO_SKILL = "(whole run)"
_JUDGE_RULE = (
    f"OK: the mission succeeds, no fall, no self-collision contact, no actuator at its force limit, "
    f"a wheel turned in the requested direction to within {WHEEL_TOLERANCE_DEG:g} deg of the request, "
    f"a lever at most {LEVER_SHORT_DEG:g} deg short of it (88 of 90 deg). Refusals are counted, not judged."
)


def wilson_95(ok: int, n: int) -> tuple[float, float] | None:
    """The 95 % Wilson score interval of a success rate (None for no worlds)."""
    if n == 0:
        return None
    ci = binomtest(ok, n).proportion_ci(confidence_level=0.95, method="wilson")
    return float(ci.low), float(ci.high)


def rate_text(ok: int, n: int) -> str:
    ci = wilson_95(ok, n)
    if ci is None:
        return "no worlds judged"
    return f"{ok} of {n} worlds OK: {100 * ok / n:.1f} % (95 % Wilson interval {100 * ci[0]:.1f}-{100 * ci[1]:.1f} %)"


def write_report(out: Path, campaign: CampaignFile, plots: list[Path]) -> Path:
    path = out / REPORT
    path.write_text(report_text(campaign, [p.relative_to(out) for p in plots]))
    return path


def report_text(campaign: CampaignFile, plots: list[Path]) -> str:
    t, worlds = campaign.totals, campaign.worlds
    lines = [
        "# Campaign report",
        "",
        f"- mission: {t.mission}",
        f"- faults: {t.faults['source'] if t.faults else 'none'}",
        f"- commit: {t.commit}",
        f"- machine: {t.machine['processor']}, {t.machine['cpus']} CPUs, python {t.machine['python']} "
        f"({t.machine['host']}); worlds ran on {', '.join(t.machine['world_hosts']) or '-'}",
        f"- pool: {t.pool}",
        f"- finished: {t.finished}, this run's wall time {t.wall_time_s:.0f} s"
        + ("" if t.complete else "; **incomplete**: interrupted, run again with the same --out to resume"),
    ]
    if t.held_out_seeds:
        lines.append("- held-out seeds (random_world 1000-1199) included: for reporting only, never for tuning")
    lines += [
        "",
        RESULTS_HEADING,
        "",
        f"**{rate_text(t.ok, t.worlds)}**",
        "",
        _JUDGE_RULE,
        f"Supervisor refusals over all worlds: {t.refusals}.",
        "",
    ]
    lines += _world_table(worlds) + [""] + _skill_table(worlds) + [""] + _failure_table(worlds)
    if plots:
        lines += ["", "## Plots", ""] + [f"![{p.stem.replace('_', ' ')}]({p.as_posix()})" for p in plots]
    return "\n".join(lines) + "\n"


def _world_table(worlds: list[WorldEntry]) -> list[str]:
    rows = [
        "## Worlds",
        "",
        "| world | valve | verdict | outcome | turned / requested | falls | self-collision | force limit "
        "| refusals | sim time | failed in | cause |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for w in worlds:
        turned = (
            "-" if w.requested_deg is None or w.turned_deg is None else f"{w.turned_deg:.1f} / {w.requested_deg:g} deg"
        )
        rows.append(
            f"| {w.id} | {w.valve or '-'} | {'OK' if w.ok else 'FAILED'} | {w.outcome} | {turned} | {w.falls} "
            f"| {w.self_collision_cycles} | {w.torque_limit_cycles} | {w.refusals_total} | {w.sim_time_s:.1f} s "
            f"| {_skill(w) if not w.ok else '-'} | {w.cause or '-'} |"
        )
    return rows


def skill_rows(worlds: list[WorldEntry]) -> list[tuple[str, int, int, int, float | None]]:
    """Per skill kind: worlds it ran in, attempts, successful attempts, median simulated time of a success."""
    kinds = list(dict.fromkeys(a.kind for w in worlds for a in w.attempts))
    rows = []
    for kind in kinds:
        ran = [w for w in worlds if any(a.kind == kind for a in w.attempts)]
        tries = [a for w in ran for a in w.attempts if a.kind == kind]
        won = [a.duration_s for a in tries if a.outcome == "success"]
        rows.append((kind, len(ran), len(tries), len(won), statistics.median(won) if won else None))
    return rows


def _skill_table(worlds: list[WorldEntry]) -> list[str]:
    rows = [
        "## Skills",
        "",
        "Worlds it ran in, its attempts, the attempts that succeeded, and the median simulated time of a success.",
        "",
        "| skill | worlds | attempts | successes | median time |",
        "|---|---|---|---|---|",
    ]
    table = skill_rows(worlds)
    for kind, ran, tries, won, median in table:
        rows.append(f"| {kind} | {ran} | {tries} | {won} | {'-' if median is None else f'{median:.1f} s'} |")
    return rows if table else rows[:3] + ["No skill ran (the mission has no skill leaves)."]


def _failure_table(worlds: list[WorldEntry]) -> list[str]:
    groups: dict[tuple[str, str], list[str]] = defaultdict(list)
    for w in worlds:
        if not w.ok:
            groups[(_skill(w), w.cause or "-")].append(w.id)
    rows = ["## Failures by skill and cause", ""]
    if not groups:
        return rows + ["No failures."]
    rows += ["| skill | cause | worlds | which |", "|---|---|---|---|"]
    for (skill, cause), ids in sorted(groups.items(), key=lambda kv: (-len(kv[1]), kv[0])):
        rows.append(f"| {skill} | {cause} | {len(ids)} | {', '.join(ids)} |")
    return rows


def _skill(w: WorldEntry) -> str:
    return f"{w.skill} ({w.node})" if w.skill and w.node and w.node != w.skill else (w.skill or NO_SKILL)


def compare_text(a: CampaignFile, b: CampaignFile, name_a: str, name_b: str) -> str:
    """Which worlds changed verdict from campaign A to campaign B, and the two success rates."""
    wa, wb = {w.id: w for w in a.worlds}, {w.id: w for w in b.worlds}
    lines = [
        f"A {name_a}: {rate_text(a.totals.ok, a.totals.worlds)}",
        f"B {name_b}: {rate_text(b.totals.ok, b.totals.worlds)}",
    ]
    both = [i for i in wa if i in wb]
    changed = [i for i in both if wa[i].ok != wb[i].ok]
    lines.append(f"changed verdict: {len(changed)} of {len(both)} worlds in both")
    lines += [f"  {i}: {_verdict(wa[i])} -> {_verdict(wb[i])}" for i in changed]
    lines += _only("only in A", (i for i in wa if i not in wb)) + _only("only in B", (i for i in wb if i not in wa))
    return "\n".join(lines)


def _verdict(w: WorldEntry) -> str:
    return "OK" if w.ok else f"FAILED ({_skill(w)}: {w.cause})"


def _only(label: str, ids: Iterable[str]) -> list[str]:
    ids = list(ids)
    return [f"{label}: {', '.join(ids)}"] if ids else []
