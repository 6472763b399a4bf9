"""Every answer the supervisor gives, to any requester: for loggers, result files and tests.

An `AnswerLog` keeps its own cursor on `supervisor-answers` (from when it was opened) and returns
the answers published since the last call, oldest first, whoever they were for. It reads only.
"""

from __future__ import annotations

from lowlevel.ach_status import AchStatus
from supervisor.requests import ANSWERS, Answer


class AnswerLog:
    def __init__(self, namespace):
        self._ch = namespace.open(ANSWERS)
        self._ch.flush()
        self.missed = 0  # answers overwritten before they were read (the ring is 256 deep)

    def new(self) -> list[Answer]:
        out: list[Answer] = []
        while True:
            got = self._ch.get()
            if got.status is AchStatus.MISSED_FRAME:
                self.missed += 1
            if got.status not in (AchStatus.OK, AchStatus.MISSED_FRAME) or got.data is None:
                return out
            out.append(Answer.from_bytes(got.data))
