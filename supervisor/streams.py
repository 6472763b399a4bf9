"""Streamed groups (a walk): each cycle's posture checked as it arrives, then put in the reference
with its velocity and acceleration clamped.

A stream skips the limiter: its posture is the next reference. A walking stream carries its plan,
and its balance is judged as a walk, not as a stance: the planned ZMP inside the planned support
polygon shrunk by the ZMP margin, and the measured (foot FT) ZMP inside the soles in contact, within
a tolerance. It changes the groups only through the arbiter, and refuses only through its `refuse`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from supervisor.arbitration import GROUP_INDEX, SLOTS, Arbiter, Breach, Stop
from supervisor.balance import signed_distance
from supervisor.reference_guard import Inputs, ReferenceGuard
from supervisor.requests import GROUPS, Answer, Guarantee, MotionRequest, StreamPlan, Verdict
from supervisor.robot_model import shrink_polygon


@dataclass(frozen=True)
class Measured:
    """The robot as hubo-state has it this cycle: its configuration (IMU tilt) and foot-FT ZMP."""

    q: np.ndarray
    zmp: np.ndarray | None


class Streams:
    """Takes streamed postures and shapes them into the reference."""

    def __init__(
        self,
        arbiter: Arbiter,
        guard: ReferenceGuard,
        v_max: np.ndarray,
        period_s: float,
        accel_max_rad_s2: float,
        measured_zmp_tolerance_m: float,
    ) -> None:
        self.arbiter, self.guard = arbiter, guard
        self.v_max = np.asarray(v_max, float)
        self.period_s, self.accel_max, self.zmp_tolerance = period_s, accel_max_rad_s2, measured_zmp_tolerance_m
        self.walk_zmp_margin = math.nan  # the last walking stream's planned ZMP margin

    def walk_plan(self) -> StreamPlan | None:
        """The plan of the walk streaming the legs now, if one is."""
        legs = self.arbiter.groups["legs"]
        return legs.plan if legs.streaming else None

    def take(self, now_s: float, req: MotionRequest, group: str, inputs: Inputs, measured: Measured) -> Answer | None:
        """Check this cycle's streamed posture; it becomes the group's reference from the next cycle.
        Answered on its first posture and on a refusal (which ends the stream), not every cycle."""
        arb = self.arbiter
        g = arb.groups[group]
        assert req.postures is not None  # validated by the arbiter
        idx = GROUP_INDEX[group]
        posture = req.postures[0, SLOTS[idx]]
        plan = req.plan

        def refuse(guarantee: Guarantee, detail: str, subject: str = "", amount: float = 0.0) -> Answer:
            return arb.refuse(req.seq, req.requester, Breach(guarantee, detail, subject, amount), group, Stop.STREAM)

        if plan is not None:
            values = np.concatenate([np.ravel(plan.zmp_xy), np.ravel(plan.polygon), np.ravel(plan.tilt)])
            if not np.all(np.isfinite(values)):
                return refuse(Guarantee.INPUT, "the stream plan's ZMP, support polygon or tilt is not finite")
        full = arb.goal.copy()
        full[idx] = posture
        self.guard.checking = Guarantee.SELF_COLLISION
        pair = self.guard.collision.first_collision(self.guard.configuration(full))
        if pair is not None:
            return refuse(
                Guarantee.SELF_COLLISION,
                f"streamed {group} posture brings {pair[0]} and {pair[1]} into contact",
                f"{pair[0]}-{pair[1]}",
            )
        if plan is not None:
            self.guard.checking = Guarantee.BALANCE
            balance = self.guard.balance
            margin = balance.config.zmp_margin_m
            planned = signed_distance(shrink_polygon(np.asarray(plan.polygon, float), margin), plan.zmp_xy)
            self.walk_zmp_margin = planned
            if planned < 0.0:
                return refuse(
                    Guarantee.BALANCE,
                    f"planned ZMP {-planned:.3f} m outside the planned support polygon shrunk by {margin:g} m",
                    "planned support polygon",
                    -planned,
                )
            if not inputs.feet or measured.zmp is None:
                return refuse(
                    Guarantee.BALANCE,
                    f"no foot in contact (foot FT below {balance.config.contact_force_n:g} N): the walk has no support",
                    "support",
                )
            real = self.guard.robot.support_polygon(measured.q, inputs.feet)
            inside = signed_distance(real, measured.zmp)
            tol = self.zmp_tolerance
            if inside < -tol:
                return refuse(
                    Guarantee.BALANCE,
                    f"measured ZMP (foot FT) {-inside:.3f} m outside the soles in "
                    f"contact ({' and '.join(inputs.feet)}; tolerance {tol:g} m)",
                    "measured ZMP",
                    -inside,
                )
        first = not g.streaming
        g.times = g.postures = None
        g.stream, g.plan, g.stream_seq, g.scale = posture.copy(), plan, req.seq, 1.0
        arb.goal[idx] = posture
        g.claim(req.requester, now_s + max(self.period_s, req.lease_s))
        if first:
            g.stream_note = ("accepted",)
            kind = "a walk (planned ZMP checked)" if plan is not None else "a posture stream"
            return Answer(req.seq, req.requester, Verdict.ACCEPTED, detail=f"{group} streaming {kind}")
        return None

    def apply(
        self, q: np.ndarray, v: np.ndarray, a: np.ndarray, v_sent: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[Answer], tuple[np.ndarray, np.ndarray] | None]:
        """Put each streamed posture in the limiter's (q, v, a), its velocity and acceleration clamped
        (from `v_sent`, the velocity of the reference last sent); a clamp is answered SHAPED, naming
        the joint, when it changes. Also returns the (v, a) the limiter must restart from while a group
        streams (None when none does): the streamed joints at rest, so that when the stream ends it holds them where they are instead
        of braking from the walk's speed at its comfort limits."""
        arb = self.arbiter
        streamed = [name for name, g in arb.groups.items() if g.streaming]
        if not streamed:
            return q, v, a, [], None
        q, v, a = np.array(q, float), np.array(v, float), np.array(a, float)
        dt, a_max = self.period_s, self.accel_max
        rest_v, rest_a = v.copy(), a.copy()
        told = []
        for name in streamed:
            g, idx = arb.groups[name], GROUP_INDEX[name]
            assert g.stream is not None
            held = arb.reference[idx]
            want_v = (g.stream - held) / dt
            v_max = self.v_max[idx]
            new_v = np.clip(np.clip(want_v, v_sent[idx] - a_max * dt, v_sent[idx] + a_max * dt), -v_max, v_max)
            q[idx] = np.clip(held + new_v * dt, arb.lower[idx], arb.upper[idx])
            a[idx] = (new_v - v_sent[idx]) / dt
            v[idx] = new_v
            rest_v[idx] = rest_a[idx] = 0.0
            off = np.abs(new_v - want_v)
            if off.max() <= 1e-9:
                g.stream_note = ("accepted",)
                continue
            j = int(np.argmax(off))
            joint = GROUPS[name][j]
            by = "velocity" if abs(new_v[j]) >= v_max[j] - 1e-9 else "acceleration"
            note = ("shaped", joint, by)
            if g.stream_note != note:
                g.stream_note = note
                told.append(
                    Answer(
                        g.stream_seq,
                        g.owner,
                        Verdict.SHAPED,
                        Guarantee.JOINT_LIMITS,
                        joint,
                        float(off[j] * dt),
                        f"{name} stream: {joint} {by} clamped ({want_v[j]:.2f} rad/s asked, {new_v[j]:.2f} rad/s sent)",
                    )
                )
        return q, v, a, told, (rest_v, rest_a)
