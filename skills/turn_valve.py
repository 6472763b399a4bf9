"""The `turn_valve` skill: turn a handwheel counter-clockwise by a requested angle in grasp - turn -
release - regrasp cycles (a lever is handed to `skills.push_lever.PushLever`).

Each turn step moves the held grasp site along the rim's circle, seated on it as the grasp left it,
as far as the waist and the arm reach (the whole-body IK, solved point by point, stops where it
cannot follow) or what is left to turn, as one timed trajectory per group. Each grasp takes the
rim perception saw before the arm rose in front of it, at a rim angle clear of the spokes.

The angle turned is read at rest, by perception's spoke angle, counted from before the hand first
touched the rim (a grasp handed over brings its reading from then: its check pull has turned the
wheel already): after every grasp (the check pull turns a held wheel), and after every arc, once
the fingers have opened on the rim and a few fresh detections agree. While the hand turns the wheel
the tracker lags and the arm hides spokes; at rest the reading is good to a degree or two. (Read
before the hand backs off: backed off towards the camera, the forearm hides every spoke.)
`skills.turn_count` unwraps it against the hand's travel. Each arc starts where the hand holds the
rim and is planned to what is left plus the arm's lag (half of it on the last, short arc: a wheel
turned past the request cannot be turned back); the skill succeeds on a reading within `tolerance`
(2 deg), turns the rest in another cycle if short by more, and falls back on the calibrated hand
travel, saying so, when perception does not confirm it at rest.

A hand that travels while the wheel does not (read at rest) is slipping: the skill lets go and
regrasps, the fingers closed further. Without a reading at rest no slip is judged (the angle seen
while the hand moved lags the wheel and would read as one): the hand's travel counts, a rest
miss. A wheel that holds the hand back (too stiff for the arm and wrist) fails the skill safely:
the motion is stopped, the hand opened, and the reason says how far it got and what the
supervisor reported about the torques.

What it must not do: read the simulator (the valve angle is perception's), hold the rim by
anything but the fingers' friction, or write hubo-ref.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pinocchio as pin

from perception.tracker import ValveEstimate
from skills.blackboard import BlackboardContract
from skills.grasp import Grasp, rim_of, seated_pose
from skills.hand import (
    FINGERS_CLOSED,
    FINGERS_OPEN,
    Manipulator,
    Rim,
    finger_positions,
    hand_ft,
    rim_angle_clear_of_spokes,
)
from skills.phases import PhaseMachine
from skills.push_lever import PushLever
from skills.skill import Skill, SkillStatus
from skills.turn_valve_phases import TRANSITIONS, Phase
from skills.turn_count import TurnCount, wrap
from skills.turn_valve_config import (
    ARC_STEP_RAD,
    BACKOFF_SHARES,
    GOAL_KEYS,
    GRIP_STEP,
    HELD_KEYS,
    PUSH_MORE_RAD,
    SHORT_ARC_RAD,
    TurnValveParams,
)


class TurnValve(Skill):
    name = "turn_valve"
    doc = (
        "Turn the handwheel counter-clockwise by `angle` in grasp-turn-release-regrasp cycles, the angle "
        "read by perception (spokes) at rest after each release and unwrapped against the hand's travel; "
        "slip -> regrasp; a lever is pushed by push_lever."
    )
    Params = TurnValveParams
    blackboard = BlackboardContract(reads=("valve",), optional_reads=("grasp",))

    def __init__(self, ctx, params: Any = None):
        super().__init__(ctx, params)
        self.phases = PhaseMachine(TRANSITIONS, Phase.LOOK)
        self._handlers = {
            Phase.PLAN: self._tick_plan,
            Phase.TURNING: self._tick_turning,
            Phase.LETGO: self._tick_letgo,
            Phase.BACKOFF: self._tick_backoff,
            Phase.REST: self._tick_rest,
        }
        self.m: Manipulator | None = None
        self._clear(None, None)

    def _clear(self, valve: ValveEstimate | None, held: Mapping[str, Any] | None) -> None:
        """Every figure of the turn at its start (a run's goal: the valve, the rim held already)."""
        self.valve = valve
        self.held = held
        self.rim: Rim | None = None
        self.grip = self.params.finger_force_scale  # the fingers' target while turning, a share of closed
        self.delegate: Skill | None = None
        self.child: Grasp | None = None
        self.pregrasp_joints: dict[str, float] | None = None  # the first grasp's, the regrasps' IK seed
        self.cycles = 0
        self.slips = 0
        self.fz_peak = 0.0
        self.count = TurnCount()  # the turn, from perception's spoke angle and the hand's travel
        self.min_arc = 0.0  # rad: the next arc's least (a short arc the wheel held back, pushed again)
        self.done = ""  # the success reason, once the turn is read within tolerance (the hand backs off)
        self.holding = False  # the fingers closed on the rim after a grasp, the arc not yet turned
        self.plan: dict[str, float] = {}  # the arc sent: where it began, how long, what was seen then
        self.fz0 = 0.0  # the wrist's fz as the arc began

    @property
    def phase(self) -> Phase:
        return self.phases.phase

    def on_start(self, goal: dict[str, Any]) -> None:
        unknown = sorted(set(goal) - set(GOAL_KEYS))
        if unknown:
            raise ValueError(f"turn_valve: unknown goal keys {unknown}; it takes {', '.join(GOAL_KEYS)} (optional)")
        valve = goal.get("valve")
        if valve is not None and not isinstance(valve, ValveEstimate):
            raise ValueError(f"turn_valve: goal valve must be a perception ValveEstimate, got {type(valve).__name__}")
        held = goal.get("grasp")
        if held is not None:
            missing = [k for k in HELD_KEYS if k not in held] if isinstance(held, Mapping) else list(HELD_KEYS)
            if missing:
                raise ValueError(f"turn_valve: goal grasp must be grasp's output, missing {', '.join(missing)}")
        self._clear(valve, held)
        self.m = Manipulator(self.ctx)
        if held is not None:
            self.rim = Rim.of(held["centre"], held["normal"], held["radius_m"])
            # the grasp's groups pass to this skill at once: their leases run out a second after
            # the grasp's last word, and a hand left to its lease stops gripping
            self.m.held |= set(self.m.arm_groups)
            self._grip()
            if "spoke_angle_before_deg" in held:
                # the grasp's check pull turned the wheel before this skill began: the turn counts
                # from the grasp's reading before the hand touched the rim, the pull being the
                # first rest's hand travel
                self.count.origin = math.radians(held["spoke_angle_before_deg"])
                self.count.spokes = int(held.get("spokes", 1))
                pull = math.radians(held["pull_travel_deg"])
                self.count.hand_moved(pull, pull)
                self.holding = True
        self.phases.restart(Phase.LOOK, self.ctx.clock())
        self.figures.update(cycles=0, slips=0, regrasps=0, rest_readings=0, rest_misses=0)

    @property
    def turned_deg(self) -> float:
        """The turn measured so far (the resume hook: the executive checkpoints it, and a restarted
        run asks for what remains of the mission's angle)."""
        return math.degrees(self.count.turned)

    @property
    def rest_reading(self) -> tuple[float, float, float] | None:
        """The last reading at rest: (the turn then in deg, perception's spoke angle then in rad, the
        spoke pitch in rad); None before the first (the resume hook: a restarted run measures the
        turn since by perception's spoke angle against it)."""
        c = self.count
        if c.origin is None:
            return None
        return math.degrees(c.at_rest), c.origin + c.at_rest, c.period

    def _grip(self) -> None:
        self.m.fingers(FINGERS_CLOSED * self.grip)

    # --- the cycle ----------------------------------------------------------------------------------

    def on_tick(self, now_s: float) -> SkillStatus:
        if self.phase is Phase.LEVER:
            status = self.delegate.tick(now_s)
            if status is not SkillStatus.RUNNING:
                self.figures.update(self.delegate.figures)
                self.outputs.update(self.delegate.outputs)
                return (
                    self.succeed(self.delegate.reason)
                    if status is SkillStatus.SUCCESS
                    else self.fail(self.delegate.reason)
                )
            return SkillStatus.RUNNING
        # only the spoke angle: the rim's place stays what was seen before the arm rose (see grasp)
        self.count.track(self.ctx.perception.estimate(now_s))
        if self.phase is Phase.GRASP:
            self.m.keepalive()  # the grasp reads the answers; the groups it has not taken yet stay ours
            return self._tick_grasp(now_s)
        refused = self.m.poll()
        if refused:
            return self._stop(f"the supervisor refused the {self.phase} motion: {refused[0]}")
        if self.phase is Phase.LOOK:
            return self._tick_look(now_s)
        state = self.ctx.state()
        if state is None:
            return SkillStatus.RUNNING
        return self._handlers[self.phase](now_s, state)

    def _tick_look(self, now_s: float) -> SkillStatus:
        est = self.ctx.perception.estimate(now_s)
        told_lever = getattr(self.ctx.target, "kind", None) == "lever" or (
            self.valve is not None and self.valve.kind == "lever"
        )
        if told_lever and (est is None or est.kind == "lever"):
            return self._delegate_lever()  # push_lever looks for the handle itself, low and to the right
        if est is None:
            if self.phases.elapsed(now_s) > 5.0:
                return self._stop("no valve in view: perception has no estimate to measure the turn by")
            return SkillStatus.RUNNING
        if est.kind == "lever":
            return self._delegate_lever()
        if self.rim is None:
            self.rim = rim_of(est)  # seen before the arm rises in front of it
        self._enter_rest(now_s)  # the origin of the turn: the first reading at rest
        return SkillStatus.RUNNING

    def _delegate_lever(self) -> SkillStatus:
        self.m.release_all()
        self.delegate = PushLever(self.ctx, {"angle": min(self.params.angle, 90.0)})
        self.delegate.start({} if self.valve is None else {"valve": self.valve})
        self.phases.advance(Phase.LEVER, self.ctx.clock(), "the valve is a lever")
        return SkillStatus.RUNNING

    def _start_grasp(self, now_s: float, standoff: float | None) -> None:
        params: dict[str, float] = {"rim_angle": self.params.grasp_angle}
        if standoff is not None:
            params["pregrasp"] = standoff
        self.child = Grasp(self.ctx, params)
        self.child.start({})
        phi = math.radians(self.params.grasp_angle)
        est = self.ctx.perception.estimate(now_s)
        if est is not None and est.kind == "wheel" and est.spoke_count:
            phi = rim_angle_clear_of_spokes(phi, est.angle_rad, est.spoke_count)
        # the check pull turns a held wheel by up to its length along the rim: with less left than
        # that, it pulls against the turn (no arc takes an overshoot back) and the next arc turns on
        left = math.radians(self.params.angle) - self.count.turned
        pull_turn = self.child.params.pull / self.rim.radius_m + math.radians(self.params.tolerance)
        self.child.aim_at(self.rim, phi, self.pregrasp_joints, pull_sense=-1.0 if left < pull_turn else 1.0)
        self.phases.advance(Phase.GRASP, now_s, "a grasp" if standoff is None else "a regrasp")

    def _tick_grasp(self, now_s: float) -> SkillStatus:
        status = self.child.tick(now_s)
        if status is SkillStatus.RUNNING:
            return status
        if status is SkillStatus.FAILURE:
            return self.fail(
                f"grasp failed after {math.degrees(self.count.turned):.0f} deg turned: {self.child.reason}"
            )
        self.held = self.child.outputs["grasp"]
        # the grasp's check pull turned the held wheel along: part of this cycle's hand travel
        pull = math.radians(self.held["pull_travel_deg"])
        self.count.hand_moved(pull, pull)
        self.pregrasp_joints = self.pregrasp_joints or self.child.pregrasp_joints
        self.m.seed = dict(self.child.m.seed)
        self.m.held |= self.child.m.held
        if self.grip < 1.0:
            self._grip()
        # the pull turned the wheel by some share of the hand's travel (the grip's and the arm's
        # compliance take up the rest): the arc is planned from a reading at rest, the hand holding
        self.holding = True
        self._enter_rest(now_s)
        return SkillStatus.RUNNING

    def _tick_plan(self, now_s: float, state: np.ndarray) -> SkillStatus:
        site = self.m.site_pose(state)
        # the arc starts where the hand holds the rim: the grasp's check pull moved it along
        phi0 = math.radians(self.held.get("measured_rim_angle_deg", self.held["rim_angle_deg"]))
        remaining = math.radians(self.params.angle) - self.count.turned
        # The arm's lag behind the plan is measured on the long arcs and is shorter on the short
        # one that ends the turn: that arc adds half of it, since a wheel turned short takes one
        # more cycle and a wheel turned past the request cannot be turned back.
        lag = self.count.lag if remaining + self.count.lag >= math.radians(self.params.step) else self.count.lag / 2
        want = min(math.radians(self.params.step), max(remaining + lag, self.min_arc))
        seed = self.m.start_seed(state)
        T = self.m.ik.robot_from_odom(state)
        results, times, t = [], [], 0.0
        n = max(2, int(math.ceil(want / ARC_STEP_RAD)))
        for k in range(1, n + 1):
            phi = phi0 + want * k / n
            res = self.m.ik.solve(
                seed,
                self._commanded(phi),
                T,
                self.rim.centre,
                max_iterations=150 if k == 1 else 80,
            )
            if res is None:
                break
            seed = {**seed, **res.joints}
            t += (want / n) / math.radians(self.params.turn_rate)
            results.append(res)
            times.append(t)
        arc = want * len(results) / n
        if arc < 0.5 * min(want, math.radians(8.0)):
            return self._stop(
                f"the arm cannot turn the rim from {math.degrees(phi0):.0f} deg "
                f"(IK stops after {math.degrees(arc):.0f} deg)"
            )
        self.m.send_trajectory(times, [r.joints for r in results])
        self.plan = {
            "phi0": phi0,
            "arc": arc,
            "duration": times[-1],
            "site_angle0": self.rim.angle_of(site.translation),
            "unwrapped0": self.count.unwrapped,
        }
        self.fz0 = hand_ft(state)[2]
        if not self.min_arc:  # a push again is part of the same cycle
            self.cycles += 1
        self.figures["cycles"] = self.cycles
        self.phases.advance(Phase.TURNING, now_s, f"an arc of {math.degrees(arc):.0f} deg sent")
        return SkillStatus.RUNNING

    def _commanded(self, phi: float) -> pin.SE3:
        """The pose to command for the grasp site to hold the rim at `phi` as the grasp left it
        seated there (its seat against the grasp pose, which turns with the hand), with what the
        grasp's servo added to take up the arm's sag (without it the arm sags off the held rim,
        which holds it up: the arm then pushes on the wheel and the wheel on the robot)."""
        pose, zero = seated_pose(self.rim, phi, self.held), (0.0, 0.0, 0.0)
        offset = np.asarray(self.held.get("command_offset_m", zero), float)
        rotation = pin.exp3(np.asarray(self.held.get("command_rotation", zero), float))
        return pin.SE3(rotation @ pose.rotation, pose.translation + offset)

    def _tick_turning(self, now_s: float, state: np.ndarray) -> SkillStatus:
        self.fz_peak = max(self.fz_peak, abs(hand_ft(state)[2] - self.fz0))
        if self.phases.elapsed(now_s) < self.plan["duration"] + 0.6:
            return SkillStatus.RUNNING
        site = self.m.site_pose(state)
        hand = wrap(self.rim.angle_of(site.translation) - self.plan["site_angle0"], 2.0 * math.pi)
        # perception's angle while moving, of the turns its angle allows modulo the spoke pitch the
        # one nearest the hand's travel: logged only (it lags the wheel while the hand moves it)
        motion = hand + wrap(self.count.unwrapped - self.plan["unwrapped0"] - hand, self.count.period)
        if hand < 0.3 * self.plan["arc"] and self.plan["arc"] < SHORT_ARC_RAD:
            # the arm's compliance took up the whole arc: push again from the same grip, further
            self.min_arc = self.plan["arc"] + PUSH_MORE_RAD
            self.figures["pushes_again"] = self.figures.get("pushes_again", 0) + 1
            self.ctx.log(
                "INFO",
                f"turn_valve: the wheel held the hand on a {math.degrees(self.plan['arc']):.0f} deg "
                f"arc; pushing {math.degrees(self.min_arc):.0f} deg",
            )
            self.phases.advance(Phase.PLAN, now_s, "the wheel held the hand back: push again")
            return SkillStatus.RUNNING
        self.min_arc = 0.0
        self.count.hand_moved(hand, self.plan["arc"])
        self.count.confirmed = False
        self.figures.update(
            hand_turned_deg=round(math.degrees(self.count.hand_turned), 1), peak_turn_force_n=round(self.fz_peak, 1)
        )
        self.ctx.log(
            "INFO",
            f"turn_valve: cycle {self.cycles}: planned {math.degrees(self.plan['arc']):.0f} deg, "
            f"hand {math.degrees(hand):.0f} deg, seen moving {math.degrees(motion):.0f} deg",
        )
        if hand < 0.3 * self.plan["arc"]:
            status = self.m.client.status()
            joint = "" if status is None else bytes(status["torque_joint"]).decode(errors="replace") or "a joint"
            torque = (
                "" if status is None else f"; peak torque {float(status['max_torque_ratio']):.2f}x of {joint}'s limit"
            )
            return self._stop(
                f"the wheel does not move: the hand got {math.degrees(hand):.0f} of "
                f"{math.degrees(self.plan['arc']):.0f} deg along the rim (turning force "
                f"{self.fz_peak:.0f} N{torque}); turned {math.degrees(self.count.turned):.0f} deg"
            )
        return self._let_go(now_s)

    def _let_go(self, now_s: float) -> SkillStatus:
        self.holding = False
        self.m.fingers(FINGERS_OPEN)
        self.phases.advance(Phase.LETGO, now_s, "the fingers open")
        return SkillStatus.RUNNING

    def _tick_letgo(self, now_s: float, state: np.ndarray) -> SkillStatus:
        if float(np.max(finger_positions(state))) > 0.3 and self.phases.elapsed(now_s) < 1.5:
            return SkillStatus.RUNNING
        self._enter_rest(now_s)
        return SkillStatus.RUNNING

    def _back_off(self, now_s: float, state: np.ndarray) -> SkillStatus:
        site = self.m.site_pose(state)
        T = self.m.ik.robot_from_odom(state)
        for share in BACKOFF_SHARES:
            # the palm's y faces into the wheel while it holds the rim: back off against it
            back = pin.SE3(site.rotation, site.translation - share * self.params.regrasp_standoff * site.rotation[:, 1])
            res = self.m.ik.solve(self.m.start_seed(state), back, T, self.rim.centre)
            if res is not None:
                break
        else:
            return self._stop("the hand cannot back off the rim (out of reach); the hand is open")
        self.m.send_posture(res, speed_scale=0.6)
        self.phases.advance(Phase.BACKOFF, now_s, "the open hand off the rim")
        return SkillStatus.RUNNING

    def _tick_backoff(self, now_s: float, state: np.ndarray) -> SkillStatus:
        if self.phases.elapsed(now_s) < 1.0:
            return SkillStatus.RUNNING
        if self.done:
            self.figures["turn_s"] = round(self.elapsed(now_s), 2)
            return self.succeed(self.done)
        self.figures["regrasps"] = self.figures.get("regrasps", 0) + 1
        self._start_grasp(now_s, self.params.regrasp_standoff)
        return SkillStatus.RUNNING

    # --- reading the angle at rest --------------------------------------------------------------------

    def _enter_rest(self, now_s: float) -> None:
        self.count.begin_rest()
        self.phases.advance(Phase.REST, now_s, "the hand still: read the angle")

    def _tick_rest(self, now_s: float, state: np.ndarray) -> SkillStatus:
        reading = self.count.rest_reading(self.params.rest_detections)
        if reading is None and self.phases.elapsed(now_s) < self.params.rest_timeout:
            return SkillStatus.RUNNING
        if self.count.origin is None:
            return self._at_origin(now_s, reading)
        self._count_turn(reading, held=self.holding)
        turned_deg = math.degrees(self.count.turned)
        if self.holding:
            # the rim held after a grasp: turn what is left, or let go if the pull turned it
            if turned_deg >= self.params.angle - self.params.tolerance:
                return self._let_go(now_s)
            self.phases.advance(Phase.PLAN, now_s, "the rim held: turn what is left")
            return SkillStatus.RUNNING
        how = "read at rest" if self.count.confirmed else "by the hand's travel (perception did not confirm it at rest)"
        self.figures.update(turned_deg=round(turned_deg, 1))
        if turned_deg >= self.params.angle - self.params.tolerance:
            over = turned_deg - self.params.angle
            past = f", {over:.0f} deg past the request" if over > self.params.tolerance else ""
            # the hand backs off before the skill ends: a finger caught on the rim opens only
            # once it is off it (the back-offs between cycles drag the wheel by under 0.1 deg)
            self.done = (
                f"turned {turned_deg:.0f} deg {how} (hand {math.degrees(self.count.hand_turned):.0f} deg) "
                f"in {self.cycles} cycle(s), {self.slips} slip(s){past}; the hand is open, off the rim"
            )
            return self._back_off(now_s, state)
        if self.cycles >= self.params.max_cycles:
            return self._stop(
                f"turned only {turned_deg:.0f} of {self.params.angle:g} deg ({how}) in {self.cycles} cycles"
            )
        return self._back_off(now_s, state)

    def _at_origin(self, now_s: float, reading: float | None) -> SkillStatus:
        """The first reading: where the turn is counted from (the newest estimate if none settles)."""
        if reading is None:
            if self.count.last_angle is None:
                return self._stop("no valve in view: perception has no spoke angle to measure the turn by")
            self.ctx.log(
                "WARN",
                "turn_valve: perception's spoke angle did not settle before the turn; "
                "counting from its newest estimate",
            )
            reading = self.count.last_angle
        self.count.origin = reading
        self.figures["rest_readings"] += 1
        if self.held is not None:
            self.phases.advance(Phase.PLAN, now_s, "the rim held already")
        else:
            self._start_grasp(now_s, None)
        return SkillStatus.RUNNING

    def _count_turn(self, reading: float | None, held: bool = False) -> None:
        """Count the turn at rest (see `TurnCount.count`); a slip closes the regrasp's fingers further."""
        counted = self.count.count(reading, held, self.params.slip_ratio)
        self.figures["rest_readings" if counted.read else "rest_misses"] += 1
        if counted.slipped:
            self.slips += 1
            self.grip = min(self.grip + GRIP_STEP, 1.0)
            self.figures.update(slips=self.slips, grip=round(self.grip, 2))
            self.ctx.log(
                "WARN",
                f"turn_valve: slip: the hand moved {math.degrees(counted.hand_rad):.0f} deg, "
                f"the wheel {math.degrees(counted.wheel_rad):.0f} deg; regrasping, the fingers "
                f"{self.grip:.0%} closed",
            )
        self.ctx.log(
            "INFO",
            f"turn_valve: at rest after cycle {self.cycles}: "
            f"{math.degrees(self.count.turned):.1f} deg turned ({'read' if counted.read else 'predicted'})",
        )

    def _stop(self, why: str) -> SkillStatus:
        """Fail safely: stop the arm where it is, open the hand, give the groups back (the hand's
        lease runs out a second later, time enough for the drive to open it off the rim)."""
        for g in self.m.arm_groups:
            if g in self.m.held:
                self.m.client.cancel(g)
        self.m.held -= set(self.m.arm_groups)
        if self.m.hand_group in self.m.held:
            self.m.fingers(FINGERS_OPEN)
            self.m.held.discard(self.m.hand_group)
        self.figures["refusals"] = len(self.m.refusals)
        return self.fail(why)

    def on_halt(self) -> None:
        if self.delegate is not None:
            self.delegate.halt()
        if self.child is not None:
            self.child.halt()
        if self.m is not None:
            self.m.release_all()
