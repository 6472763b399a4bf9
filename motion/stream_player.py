"""The stream player: plays timed postures through the supervisor, one STREAM request per group
every control cycle, for motions faster than the supervisor's own trajectory generation allows (a
throw's pitch, a motion-capture clip played at its own pace).

A skill hands it a `Score` (each group's postures every `period_s` from `start_s`) and the
supervisor client the groups are owned by; `step(now)` runs at 200 Hz after the supervisor (the
runner's or the executive process's loop) and sends the sample due now. The supervisor still
judges every streamed posture (joint limits, velocity and acceleration bounds, self-collision,
balance, torque) and shapes or refuses it; the answers go to the client's owner, the skill. When
the score ends, the player cancels its groups, so the supervisor holds them where they are.

It must not plan or judge motions, nor read the simulator: it only keeps time and sends.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from supervisor.client import SupervisorClient
from supervisor.requests import GROUPS


@dataclass(frozen=True)
class Score:
    """Each group's postures (n, k: the group's joints in `GROUPS` order) every `period_s`, the
    first at `start_s` (the run's clock)."""

    start_s: float
    period_s: float
    groups: dict[str, np.ndarray]

    def __post_init__(self) -> None:
        if not (math.isfinite(self.start_s) and self.period_s > 0 and math.isfinite(self.period_s)):
            raise ValueError(
                f"score: start {self.start_s!r} s and period {self.period_s!r} s must be finite, period > 0"
            )
        if not self.groups:
            raise ValueError("score: no groups to play")
        lengths = set()
        for group, postures in self.groups.items():
            if group not in GROUPS:
                raise ValueError(f"score: unknown joint group {group!r}; groups: {', '.join(GROUPS)}")
            shape = np.shape(postures)
            if len(shape) != 2 or shape[1] != len(GROUPS[group]) or shape[0] < 1:
                raise ValueError(f"score: {group} needs (n, {len(GROUPS[group])}) postures, got {shape}")
            if not np.all(np.isfinite(postures)):
                raise ValueError(f"score: {group} has a non-finite posture")
            lengths.add(shape[0])
        if len(lengths) != 1:
            raise ValueError(f"score: every group needs the same number of postures, got {sorted(lengths)}")

    @property
    def samples(self) -> int:
        return len(next(iter(self.groups.values())))

    @property
    def end_s(self) -> float:
        return self.start_s + self.period_s * (self.samples - 1)


class StreamPlayer:
    """Streams one score at a time; `step(now)` every control cycle."""

    name = "stream_player"

    def __init__(self) -> None:
        self._score: Score | None = None
        self._client: SupervisorClient | None = None
        self.sent = 0  # samples sent of the score under way (or the last one)

    @property
    def playing(self) -> bool:
        return self._score is not None

    @property
    def score(self) -> Score | None:
        """The score under way (None when nothing plays)."""
        return self._score

    def play(self, score: Score, client: SupervisorClient) -> None:
        """Start `score` (replacing any under way) with the groups owned by `client`'s requester."""
        self._score, self._client, self.sent = score, client, 0

    def stop(self) -> None:
        """Stop now: the groups are cancelled and the supervisor holds them where they are."""
        if self._score is not None and self._client is not None:
            for group in self._score.groups:
                self._client.cancel(group)
        self._score = None

    def step(self, now_s: float) -> None:
        score, client = self._score, self._client
        if score is None or client is None:
            return
        k = round((now_s - score.start_s) / score.period_s)
        if k < 0:
            return
        if k >= score.samples:
            self.stop()
            return
        for group, postures in score.groups.items():
            client.stream(group, dict(zip(GROUPS[group], map(float, postures[k]), strict=True)))
        self.sent = k + 1
