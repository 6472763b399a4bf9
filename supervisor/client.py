"""The skills' side of the supervisor: send motion requests, read the answers and the status.

A `SupervisorClient` belongs to one requester (a skill, the executive, a test); it packs requests
onto `supervisor-requests` and keeps its own cursor on `supervisor-answers`, returning only the
answers addressed to it. It never writes hubo-ref and decides nothing.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence

import numpy as np

from lowlevel.ach_status import AchStatus
from lowlevel.channel import Channel
from supervisor.requests import (
    ANSWERS,
    REQUESTS,
    STATUS,
    STATUS_DTYPE,
    Answer,
    MotionRequest,
    RequestKind,
    StreamPlan,
    posture_vector,
)

#: A stream's default lease: four 5 ms cycles, so a streamer that misses a few cycles is held at once.
STREAM_LEASE_S = 0.02


class SupervisorClient:
    def __init__(self, requester: str, requests: Channel, answers: Channel, status: Channel, clock=time.monotonic):
        if not requester or len(requester.encode()) > 32:
            raise ValueError(f"requester name must be 1-32 bytes, got {requester!r}")
        self.requester = requester
        self._requests, self._answers, self._status = requests, answers, status
        self._clock = clock
        self._seq = 0
        self._answers.flush()  # only answers to requests made from now on

    @classmethod
    def open(cls, requester: str, namespace, clock=time.monotonic) -> SupervisorClient:
        return cls(requester, namespace.open(REQUESTS), namespace.open(ANSWERS), namespace.open(STATUS), clock)

    def _send(
        self,
        kind: RequestKind,
        group: str | None = None,
        times=None,
        postures=None,
        speed_scale: float = 1.0,
        lease_s: float = 0.5,
        plan: StreamPlan | None = None,
        with_groups: tuple[str, ...] = (),
    ) -> int:
        self._seq += 1
        req = MotionRequest(
            self.requester,
            kind,
            group,
            times,
            postures,
            speed_scale,
            lease_s,
            self._seq,
            self._clock(),
            plan,
            with_groups,
        )
        status = self._requests.put(req.to_bytes())
        if status is not AchStatus.OK:
            raise RuntimeError(f"{REQUESTS}: put failed ({status.name})")
        return self._seq

    def target(self, group: str, joints: Mapping[str, float], speed_scale: float = 1.0, lease_s: float = 0.5) -> int:
        """Move a group's joints to a posture; returns the request's sequence number."""
        return self._send(
            RequestKind.TARGET, group, np.zeros(1), posture_vector(dict(joints))[None, :], speed_scale, lease_s
        )

    def trajectory(
        self,
        group: str,
        times: Sequence[float],
        postures: Sequence[Mapping[str, float]],
        lease_s: float = 0.5,
        with_groups: Sequence[str] = (),
    ) -> int:
        """A timed sequence of postures (times in s from the start, increasing) for `group` and
        the groups `with_groups` names, judged and played together as one whole-body path."""
        return self._send(
            RequestKind.TRAJECTORY,
            group,
            np.asarray(times, float),
            np.array([posture_vector(dict(p)) for p in postures]),
            1.0,
            lease_s,
            with_groups=tuple(with_groups),
        )

    def stream(
        self, group: str, joints: Mapping[str, float], plan: StreamPlan | None = None, lease_s: float = STREAM_LEASE_S
    ) -> int:
        """This cycle's posture for a group, the reference for the supervisor's next cycle.

        `plan` (the planned ZMP and support polygon) makes the supervisor judge balance as a walk.
        """
        return self._send(
            RequestKind.STREAM, group, np.zeros(1), posture_vector(dict(joints))[None, :], 1.0, lease_s, plan
        )

    def cancel(self, group: str) -> int:
        return self._send(RequestKind.CANCEL, group)

    def keepalive(self, group: str, lease_s: float = 0.5) -> int:
        return self._send(RequestKind.KEEPALIVE, group, lease_s=lease_s)

    def estop(self) -> int:
        return self._send(RequestKind.ESTOP)

    def reset(self) -> int:
        return self._send(RequestKind.RESET)

    def answers(self) -> list[Answer]:
        """New answers addressed to this requester, oldest first."""
        out: list[Answer] = []
        while True:
            got = self._answers.get()
            if got.status not in (AchStatus.OK, AchStatus.MISSED_FRAME) or got.data is None:
                return out
            answer = Answer.from_bytes(got.data)
            if answer.requester == self.requester:
                out.append(answer)

    def status(self) -> np.ndarray | None:
        got = self._status.get(last=True, copy=True)
        return None if got.data is None else np.frombuffer(got.data, STATUS_DTYPE)[0]
