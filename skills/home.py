"""home: bring the robot back to the safe standing posture (`lowlevel.joints.HOME_POSTURE`) through the supervisor.

One joint target per group (every group, or those named), at a chosen fraction of the joint
speed limits; the supervisor shapes each into a limited trajectory and checks balance and
self-collision on the way. Done when every measured joint of those groups is within tolerance
of home, except the fingers: their boards are open-loop PWM (a reference is a duty cycle, home's
0 is "no drive"), so a finger has no position to reach and is commanded but not checked.
On success or failure the groups are released so the supervisor holds them where they are.

It moves the robot only through supervisor requests and reads only hubo-state: it must not write
hubo-ref or read the simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from lowlevel.joints import HOME_POSTURE, JOINT_SLOTS
from skills.params import param
from skills.skill import Skill, SkillStatus
from supervisor.requests import GROUPS, Verdict

LEASE_S = 0.5
HANDS = ("left_hand", "right_hand")


@dataclass(frozen=True)
class HomeParams:
    groups: str = param("all", "comma-separated joint groups to bring home, or all: " + ", ".join(GROUPS))
    speed_scale: float = param(0.3, "fraction of the joint speed limits", min=0.05, max=1.0)
    tolerance: float = param(
        1.0, "done when every body joint is this close to home (servo sag is ~0.2 deg)", unit="deg", min=0.2, max=20.0
    )
    timeout: float = param(15.0, "fail if home is not reached by then", unit="s", min=0.5, max=120.0)


def _groups_of(spec: str) -> tuple[str, ...]:
    names = tuple(GROUPS) if spec.strip() == "all" else tuple(g.strip() for g in spec.split(",") if g.strip())
    unknown = [g for g in names if g not in GROUPS]
    if unknown or not names:
        raise ValueError(
            f"home: groups {spec!r}: unknown group(s) {unknown or '(none given)'}; "
            f"expected all or some of {', '.join(GROUPS)}"
        )
    return tuple(dict.fromkeys(names))


class Home(Skill):
    name = "home"
    doc = "Move the named joint groups (default all) to the safe standing posture and wait until they are there."
    Params = HomeParams

    def __init__(self, ctx, params: Any = None):
        super().__init__(ctx, params)
        self.groups = _groups_of(self.params.groups)
        self._client = None
        self._owned: set[str] = set()
        self._requests: dict[int, str] = {}  # request sequence number -> its group

    def moves_legs(self) -> bool:
        return "legs" in self.groups

    def on_start(self, goal: dict[str, Any]) -> None:
        if goal:
            raise ValueError(f"{self.name}: takes no goal, got {sorted(goal)}")
        self._client = self.ctx.client(self.name)
        self._client.answers()  # an earlier run's answers are not this run's
        self._requests = {}
        for group in self.groups:
            joints = {j: HOME_POSTURE.get(j, 0.0) for j in GROUPS[group]}
            seq = self._client.target(group, joints, self.params.speed_scale, LEASE_S)
            self._requests[seq] = group
            self._owned.add(group)

    def on_tick(self, now_s: float) -> SkillStatus:
        for answer in self._client.answers():
            if answer.verdict is Verdict.REFUSED:
                group = self._requests.get(answer.request_seq, "?")
                self._owned.discard(group)
                self._release()
                return self.fail(f"supervisor refused {group} home: {answer}")
        worst = self._worst_error()
        if worst is not None and worst[1] <= 0.0:
            self.figures["max_error_deg"] = round(worst[2], 2)
            self.figures["time_s"] = round(self.elapsed(now_s), 3)
            self._release()
            return self.succeed(
                f"{', '.join(self.groups)} home in {self.elapsed(now_s):.1f} s "
                f"(largest error {worst[2]:.1f} deg, {worst[0]})"
            )
        if self.elapsed(now_s) > self.params.timeout:
            self._release()
            where = "no hubo-state" if worst is None else f"{worst[0]} is {worst[2]:.1f} deg from home"
            return self.fail(f"not home after {self.params.timeout:g} s: {where}")
        for group in self._owned:
            self._client.keepalive(group, LEASE_S)
        return SkillStatus.RUNNING

    def on_halt(self) -> None:
        self._release()

    def _worst_error(self) -> tuple[str, float, float] | None:
        """(joint, error minus its tolerance, error) in deg of the joint furthest out of tolerance;
        None without hubo-state."""
        state = self.ctx.state()
        if state is None:
            return None
        worst = ("no joint checked", -math.inf, 0.0)
        for group in self.groups:
            if group in HANDS:
                continue
            for j in GROUPS[group]:
                err = abs(math.degrees(float(state["joint"]["pos"][JOINT_SLOTS[j]]) - HOME_POSTURE.get(j, 0.0)))
                if err - self.params.tolerance > worst[1]:
                    worst = (j, err - self.params.tolerance, err)
        return worst

    def _release(self) -> None:
        """Cancel the groups still held: the supervisor stops them where they are and frees them."""
        if self._client is None:
            return
        for group in sorted(self._owned):
            self._client.cancel(group)
        self._owned.clear()
