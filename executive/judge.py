"""The judge: whether one run of the valve task counts as done, and if not, which skill failed and why.

`judge(result)` reads a run's `result.json` (as a dict) and says OK only when every rule holds:
the mission's outcome is success; the robot did not fall; the referee saw no self-collision
contact and no actuator at its force limit; a wheel turned in the requested direction to within
5 deg of the request; a lever ended at least 88 deg down of a 90 deg request (its stop is 90).
Supervisor refusals are counted, never a failure by themselves. A failed run is classified by the
skill (and node) it failed in and a cause from a small fixed set. It is the one definition of OK
for the tests, the benchmarks and `hubo-drc campaign`; it reads a result and must not run,
change or re-score anything else.
"""

from __future__ import annotations

import enum
import re
import signal
from dataclasses import dataclass
from typing import Any

from executive.skill_catalogue import SKILLS

WHEEL_TOLERANCE_DEG = 5.0  # a wheel is turned when it is this close to the requested angle
LEVER_SHORT_DEG = 2.0  # a lever is down when it is at most this short of the request (88 of 90: its stop)
_TURN_KINDS = {"turn_valve": "wheel", "push_lever": "lever"}
SKILL_KINDS = frozenset(name for name, _ in SKILLS)
_REFUSED = re.compile(r"refused \((\w+)")


class Cause(enum.StrEnum):
    """Why a run failed, in words a reader groups failures by."""

    CRASHED = "crashed"
    FELL = "fell"
    INTERRUPTED = "interrupted"
    TIMEOUT = "timeout"
    NOT_FOUND = "not found"
    REFUSED_BALANCE = "refused by balance"
    REFUSED_SELF_COLLISION = "refused by self-collision"
    REFUSED_TORQUE = "refused by torque"
    REFUSED_JOINT_LIMITS = "refused by joint limits"
    REFUSED_OTHER = "refused by the supervisor"
    UNREACHABLE = "out of reach"
    SELF_COLLISION = "self-collision"
    FORCE_LIMIT = "force limit"
    TURNED_SHORT = "turned short"
    TURNED_OVER = "turned over"
    WRONG_WAY = "turned the wrong way"
    SKILL_FAILED = "skill failed"


_REFUSAL_CAUSES = {
    "balance": Cause.REFUSED_BALANCE,
    "self_collision": Cause.REFUSED_SELF_COLLISION,
    "torque": Cause.REFUSED_TORQUE,
    "joint_limits": Cause.REFUSED_JOINT_LIMITS,
}


@dataclass(frozen=True)
class Failure:
    """One broken rule: why, its cause, and the skill kind and tree node it broke in (None when no
    single one is to blame)."""

    reason: str
    cause: Cause
    skill: str | None
    node: str | None


@dataclass(frozen=True)
class Verdict:
    ok: bool
    failures: tuple[Failure, ...]  # every broken rule, the deciding one first; empty when ok
    refusals: int = 0  # supervisor refusals over the run: shown, not judged
    valve: str | None = None  # "wheel" or "lever" when the mission turns a valve

    @property
    def reasons(self) -> tuple[str, ...]:
        return tuple(f.reason for f in self.failures)

    @property
    def failure(self) -> Failure | None:
        """The deciding failure: what a report groups this run by."""
        return self.failures[0] if self.failures else None

    @property
    def causes(self) -> tuple[Cause, ...]:
        return tuple(f.cause for f in self.failures)


class _Rules:
    def __init__(self) -> None:
        self.failures: list[Failure] = []

    def broke(self, reason: str, cause: Cause, node: tuple[str | None, str | None]) -> None:
        self.failures.append(Failure(reason, cause, *node))


def judge(result: dict[str, Any]) -> Verdict:
    """The verdict on one run's result.json; a missing section (an older result) raises KeyError."""
    rules = _Rules()
    outcome, reason = result["outcome"], _first_line(result["reason"])
    referee, valve = result["referee"], result["valve"]
    refusals = sum(result["supervisor"]["refusals"].values())
    if outcome != "success":
        rules.broke(f"outcome {outcome}: {reason}", _cause_of_text(result), _culprit(result))
    if result["fell"] and Cause.FELL not in (f.cause for f in rules.failures):
        fall = result.get("fall") or {}
        rules.broke(
            f"fell at {fall.get('time_s', float('nan')):.2f} s: {fall.get('reason', '')}".rstrip(": "),
            Cause.FELL,
            _culprit(result) if outcome != "success" else _last_skill(result),
        )
    if referee["self_collision_cycles"] > 0:
        rules.broke(
            f"self-collision contact in {referee['self_collision_cycles']} cycles "
            f"({_top(referee.get('self_collision_pairs', {}))})",
            Cause.SELF_COLLISION,
            (None, None),
        )
    if referee["torque_limit_cycles"] > 0:
        rules.broke(
            f"an actuator at its force limit in {referee['torque_limit_cycles']} cycles "
            f"({_top(referee.get('torque_limit_actuators', {}))})",
            Cause.FORCE_LIMIT,
            _most_cycles(referee.get("torque_limit_cycles_by_skill", {})),
        )
    kind = _valve_kind(result)
    if kind is not None and valve["requested_deg"] is not None:
        _judge_turn(rules, kind, float(valve["requested_deg"]), valve["turned_deg"], _turning_node(result))
    return Verdict(not rules.failures, tuple(rules.failures), refusals, kind)


def crashed(returncode: int | None, stderr_tail: str) -> Verdict:
    """The verdict on a world whose process died without a result (a crash, a kill, an exception)."""
    if returncode is not None and returncode < 0:
        how = (
            f"killed by {signal.Signals(-returncode).name}"
            if -returncode in signal.valid_signals()
            else f"killed by signal {-returncode}"
        )
    elif returncode is None:
        how = "lost (no exit code)"
    else:
        how = f"exit code {returncode}"
    last = _first_line(stderr_tail.strip().splitlines()[-1]) if stderr_tail.strip() else "no output"
    return Verdict(False, (Failure(f"the world process crashed ({how}): {last}", Cause.CRASHED, None, None),))


def _judge_turn(
    rules: _Rules, kind: str, requested: float, turned: float | None, node: tuple[str | None, str | None]
) -> None:
    if turned is None:
        rules.broke(f"no valve in the world to turn {requested:g} deg", Cause.NOT_FOUND, node)
        return
    if kind == "lever":
        if turned < requested - LEVER_SHORT_DEG:
            rules.broke(
                f"lever at {turned:.1f} deg, short of {requested - LEVER_SHORT_DEG:g} deg (requested {requested:g})",
                Cause.TURNED_SHORT,
                node,
            )
        return
    error = turned - requested
    if abs(error) <= WHEEL_TOLERANCE_DEG:
        return
    if turned * requested < 0 and abs(turned) > WHEEL_TOLERANCE_DEG:
        cause, word = Cause.WRONG_WAY, "the wrong way"
    elif abs(turned) < abs(requested):
        cause, word = Cause.TURNED_SHORT, "short"
    else:
        cause, word = Cause.TURNED_OVER, "over"
    rules.broke(
        f"wheel turned {turned:.1f} deg of {requested:g} requested: {word} by more than {WHEEL_TOLERANCE_DEG:g} deg",
        cause,
        node,
    )


def _cause_of_text(result: dict[str, Any]) -> Cause:
    """The cause of a failed or aborted mission, from its flags and its reason text."""
    text = result["reason"]
    if result.get("interrupted"):
        return Cause.INTERRUPTED
    if result["fell"] and text.startswith("fell"):
        return Cause.FELL
    refused = _REFUSED.search(text)
    if refused:
        return _REFUSAL_CAUSES.get(refused.group(1), Cause.REFUSED_OTHER)
    lowered = text.lower()
    if "not found" in lowered or "no fresh valve" in lowered:
        return Cause.NOT_FOUND
    if "timed out" in lowered or "budget" in lowered or re.search(r"\bnot \w+ after\b", lowered):
        return Cause.TIMEOUT
    if "reach" in lowered:
        return Cause.UNREACHABLE
    return Cause.SKILL_FAILED


def _culprit(result: dict[str, Any]) -> tuple[str | None, str | None]:
    """The skill a failed mission failed in: the skill its reason names (the executive's reason
    starts with the failed node's name; a node's budget is named `<node> budget`), else the last
    skill that failed or was halted while running, else the last node of any kind that failed."""
    kinds = {name: rec["kind"] for name, rec in result.get("nodes", {}).items()}
    named = result["reason"].split(": ", 1)[0]
    for name in (named, named.removesuffix(" budget")):
        if kinds.get(name) in SKILL_KINDS:
            return kinds[name], name
    last_skill = last_any = None
    for t in result.get("history", []):
        kind = kinds.get(t["node"])
        if t["from"] == "running" and t["to"] in ("failure", "invalid") and kind in SKILL_KINDS:
            last_skill = (kind, t["node"])
        if t["to"] == "failure":
            last_any = (kind, t["node"])
    return last_skill or last_any or (None, None)


def _most_cycles(by_skill: dict[str, int]) -> tuple[str | None, str | None]:
    """The skill that ran while most of the cycles counted happened (None if none did)."""
    kind, cycles = max(by_skill.items(), key=lambda kv: kv[1], default=(None, 0))
    return (kind, None) if cycles > 0 else (None, None)


def _last_skill(result: dict[str, Any]) -> tuple[str | None, str | None]:
    skills = [(a["kind"], a["node"]) for a in result.get("attempts", []) if a["kind"] in SKILL_KINDS]
    return skills[-1] if skills else (None, None)


def _valve_kind(result: dict[str, Any]) -> str | None:
    """Wheel or lever, from the turning skill in the mission's tree (None: the mission turns nothing)."""
    for rec in result.get("nodes", {}).values():
        if rec["kind"] in _TURN_KINDS:
            return _TURN_KINDS[rec["kind"]]
    return None


def _turning_node(result: dict[str, Any]) -> tuple[str | None, str | None]:
    for name, rec in result.get("nodes", {}).items():
        if rec["kind"] in _TURN_KINDS:
            return rec["kind"], name
    return None, None


def _top(counts: dict[str, int], n: int = 3) -> str:
    best = sorted(counts.items(), key=lambda kv: -kv[1])[:n]
    return ", ".join(f"{k} {v}" for k, v in best) or "no detail"


def _first_line(text: str) -> str:
    return text.split("\n", 1)[0]
