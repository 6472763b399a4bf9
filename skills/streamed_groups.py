"""The joint groups a skill owns while the stream player plays some of them: what the throw and the
motion-capture playback share (`skills.hand.Manipulator` is its sibling for the IK-driven arm).

A skill sends supervisor targets through `send`, hands a `Score` to the context's stream player
through `play`, and each tick calls `poll` (the first refusal, the shaped answers collected) and
`keepalive`, which renews the lease of every group it holds except those the player streams now
(a STREAM request is its own lease: a keepalive would hand the group back to target mode). When a
score ends the player cancels its groups, so `hand_back` forgets them; `release_all` stops the
player and cancels every group still held, leaving the supervisor holding the robot where it is.
It sends and keeps leases only: it plans nothing and reads no state.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

from lowlevel.joints import JOINT_SLOTS
from lowlevel.ref_filter import RefFilterConfig
from motion.stream_player import Score
from skills.context import SkillContext
from supervisor.requests import Verdict

#: A lease the skill renews every tick (20 Hz and up): long enough to ride out a slow tick, short
#: enough that a skill which died leaves its groups to the supervisor within half a second.
LEASE_S = 0.5
#: A reference the supervisor holds is passed to the boards as it is: on it to this (rad).
REFERENCE_TOLERANCE_RAD = 1e-4


class StreamedGroups:
    """One requester's groups: targets sent, a score played, leases kept, refusals collected."""

    def __init__(self, ctx: SkillContext, requester: str, lease_s: float = LEASE_S):
        self.ctx = ctx
        self.client = ctx.client(requester)
        self.client.answers()  # the answers to an earlier run are not this one's
        self.lease_s = lease_s
        self.held: set[str] = set()
        self.shaped: list[str] = []
        self.score: Score | None = None

    @property
    def playing(self) -> bool:
        """True while the context's player is playing a score."""
        return self.ctx.player.playing

    def streamed(self) -> set[str]:
        """The groups the player streams now (none once the score has ended)."""
        return set(self.score.groups) if self.score is not None and self.playing else set()

    def on_pose(self, state: np.ndarray, pose: Mapping[str, float], tolerance_rad: float) -> bool:
        """Every joint of `pose` at rest on it under the supervisor's control: measured within
        `tolerance_rad`, the supervisor's reference on it, the daemon past its startup hold (it
        runs `loop.cycles` cycles of `period_s`) and the motor boards following the supervisor's
        reference (hubo-state's board references). A stream must start only then: while the low
        level holds its own posture (its startup hold, a board's fault) the arm does not follow the
        supervisor, and a score started meanwhile is played in the references alone, the arm
        jumping to the score when the hold ends (at its motors' force limit, rocking the body),
        even when the pose is the posture the robot started in."""
        status = self.client.status()
        hold = RefFilterConfig()
        if status is None or int(state["loop"]["cycles"]) * hold.period_s < hold.startup_hold_s:
            return False
        slots = [JOINT_SLOTS[j] for j in pose]
        target = np.array(list(pose.values()))
        supervisor = np.asarray(status["reference"], float)[slots]
        boards = np.asarray(state["joint"]["ref"], float)[slots]
        measured = np.asarray(state["joint"]["pos"], float)[slots]
        return bool(
            np.all(np.abs(measured - target) <= tolerance_rad)
            and np.all(np.abs(supervisor - target) <= REFERENCE_TOLERANCE_RAD)
            and np.all(np.abs(boards - supervisor) <= REFERENCE_TOLERANCE_RAD)
        )

    def send(self, group: str, joints: Mapping[str, float], speed_scale: float = 1.0) -> None:
        """A supervisor target for `group` (the supervisor's own trajectory generation gets there)."""
        self.client.target(group, dict(joints), speed_scale, self.lease_s)
        self.held.add(group)

    def play(self, score: Score) -> None:
        """Stream `score` from its start time, its groups owned by this requester."""
        self.score = score
        self.ctx.player.play(score, self.client)
        self.held |= set(score.groups)

    def hand_back(self, groups: Iterable[str]) -> None:
        """Forget groups the supervisor already holds (a score that ended was cancelled by the player)."""
        self.held -= set(groups)

    def poll(self) -> str | None:
        """The first refusal since the last poll (None if none); shaped answers are kept in `shaped`.
        A lease that lapsed ("went quiet") on a group handed back is not a refusal of this run."""
        refused = None
        for answer in self.client.answers():
            if answer.verdict is Verdict.REFUSED and "went quiet" not in answer.detail:
                refused = refused or str(answer)
            elif answer.verdict is Verdict.SHAPED:
                self.shaped.append(str(answer))
        return refused

    def keepalive(self) -> None:
        """Renew the lease of every group held and not being streamed."""
        for group in sorted(self.held - self.streamed()):
            self.client.keepalive(group, self.lease_s)

    def release_all(self) -> None:
        """Stop the player and every group held (the supervisor holds them where they are)."""
        self.ctx.player.stop()
        for group in sorted(self.held):
            self.client.cancel(group)
        self.held.clear()
