"""What the supervisor sends: `hubo-ref`, its answers on `supervisor-answers`, its status on
`supervisor-status`, and the counts it keeps of them. It decides nothing: it writes what it is given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from lowlevel.channel import Channel
from lowlevel.joints import HUBO_JOINT_COUNT
from lowlevel.messages import HUBO_REF_DTYPE, REF, to_bytes
from supervisor.arbitration import SLOTS, GroupState
from supervisor.reference_guard import Figures
from supervisor.requests import GROUP_NAMES, STATUS_DTYPE, Answer, Verdict

#: Answers kept in `SupervisorStats.history`.
HISTORY = 200


@dataclass
class SupervisorStats:
    refusals: int = 0
    held_stale: int = 0
    vetoed_references: int = 0
    last_veto: str = ""
    last_refusal: str = ""
    faults: int = 0  # cycles held because something could not be computed or read
    last_fault: str = ""
    history: list[Answer] = field(default_factory=list)


class Output:
    """The supervisor's three output channels and its counts."""

    def __init__(self, ref: Channel, answers: Channel, status: Channel) -> None:
        self.ref_channel, self.answer_channel, self.status_channel = ref, answers, status
        self.stats = SupervisorStats()
        self._answer_seq = 0
        self._ref = np.zeros((), HUBO_REF_DTYPE)
        self._ref["mode"][:] = REF
        self._slots = np.zeros(HUBO_JOINT_COUNT)
        self.status = np.zeros((), STATUS_DTYPE)
        self.status["min_self_distance_m"] = math.nan

    def answer(self, now_s: float, answer: Answer) -> None:
        self._answer_seq += 1
        if answer.verdict is Verdict.REFUSED:
            self.stats.refusals += 1
            self.stats.last_refusal = str(answer)
        self.stats.history.append(answer)
        del self.stats.history[:-HISTORY]
        self.answer_channel.put(answer.to_bytes(self._answer_seq, now_s))

    def answer_all(self, now_s: float, answers: list[Answer]) -> None:
        for a in answers:
            self.answer(now_s, a)

    def write_ref(self, now_s: float, joints: np.ndarray) -> None:
        r = self._ref
        r["seq"] += 1
        r["time"] = now_s
        self._slots[SLOTS] = joints
        r["ref"] = self._slots
        self.ref_channel.put(to_bytes(r))

    def set_measured_zmp(self, zmp: np.ndarray | None) -> None:
        s = self.status
        s["zmp_measured_xy"] = zmp if zmp is not None else (math.nan, math.nan)
        s["zmp_disagreement_m"] = float(np.linalg.norm(zmp - s["zmp_model_xy"])) if zmp is not None else math.nan

    def set_figures(self, figures: Figures) -> None:
        s = self.status
        s["com_margin_m"], s["zmp_margin_m"] = figures.com_margin_m, figures.zmp_margin_m
        s["zmp_model_xy"] = figures.zmp_xy
        s["capture_margin_m"] = figures.capture_margin_m
        s["max_torque_ratio"] = figures.max_torque_ratio
        s["torque_joint"] = figures.torque_joint.encode()

    def publish_status(
        self,
        now_s: float,
        reference: np.ndarray,
        groups: dict[str, GroupState],
        estop: bool,
        ankle_balance: bool,
        feet: tuple[str, ...],
        self_distance_m: float | None,
    ) -> None:
        """`self_distance_m` None: keep the last one published."""
        s = self.status
        s["seq"] += 1
        s["time"] = now_s
        s["reference"][SLOTS] = reference
        if self_distance_m is not None:
            s["min_self_distance_m"] = self_distance_m
        for i, name in enumerate(GROUP_NAMES):
            s["owners"][i] = groups[name].owner.encode()
        s["estop"], s["ankle_balance"] = int(estop), int(ankle_balance)
        s["feet"] = int("rightFoot" in feet) | int("leftFoot" in feet) << 1
        s["refusals"] = self.stats.refusals
        s["last_refusal"] = self.stats.last_refusal.encode()[:200]
        self.status_channel.put(s.tobytes())
