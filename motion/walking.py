"""The walking pattern generator: footsteps, ZMP preview and swing feet turned into leg joint targets.

`WalkingController` walks the robot to a target stance (x, y, yaw): it plans footsteps, schedules
them (about 1 s per step: double then single support), builds the ZMP reference they imply, runs
Kajita's preview controller for the centre of mass, moves the swing foot, and solves the legs'
inverse kinematics with the pelvis placed so the whole-body COM (the robot model's, upper body as
measured) is where the preview wants it. `step(now, state)` returns the 12 leg joint targets and
the planned ZMP with the support polygon it must stay in, for the supervisor's ZMP guard.

Two model-based corrections make a stiff position-controlled robot do what the pendulum plans:
- the swing leg: holding the whole-body COM on the pendulum's path makes the upper body counter
  the swinging leg, and the angular momentum of that exchange moves the real ZMP by centimetres;
  the preview is given a reference with that (predicted, linearised) shift taken out;
- servo sag: each leg joint's reference is offset by the torque the planned load puts on it over
  the servo's stiffness, so the joint ends where the IK put it.

Where the robot is comes from dead reckoning: the feet are where the plan put them (they do not
slip on flat ground). A new target (`retarget`) re-plans from the next step on; `stop` finishes
the step under way, closes the feet side by side and stands. The controller plans and times;
the model-based parts (COM placement, the swing leg's gain, servo sag) are `motion.walking_body`'s,
its data `motion.walking_types`'. It computes targets only: it never writes hubo-ref or talks to
the supervisor (its caller sends the targets).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from lowlevel.joints import HUBO2PLUS_JOINTS, JOINT_SLOTS
from lowlevel.messages import FT_LEFT_FOOT, FT_RIGHT_FOOT, HUBO_STATE_DTYPE
from motion.footsteps import SIDES, Footstep, Side, Stance, other, plan_footsteps, stance_of, wrap_angle
from motion.leg_ik import FOOT_FRAMES, LEG_JOINTS
from motion.swing import min_jerk, placed_pose, swing_acceleration, swing_pose
from motion.walking_body import WalkingBody, rot2
from motion.walking_types import ScheduledStep, WalkingConfig, WalkingOutput, WalkStatus
from motion.zmp_preview import PreviewController, SupportPhase, ZmpReference, preview_gains
from supervisor.robot_model import RobotModel, convex_hull

LEG_JOINT_NAMES: tuple[str, ...] = LEG_JOINTS["right"] + LEG_JOINTS["left"]
#: Below this normal force (N) a foot's FT reading carries no centre of pressure (the supervisor's figure).
CONTACT_FORCE_N = 30.0
_COM_ITERATIONS = 1  # warm-started from the last cycle, whose offset changes by well under 1 mm a cycle


def _check_state(state: np.ndarray | None) -> np.ndarray:
    if state is None:
        raise ValueError("walking: no hubo-state yet (the daemon has published none)")
    if not isinstance(state, np.ndarray) or state.dtype != HUBO_STATE_DTYPE:
        raise ValueError("walking: measured state must be a hubo-state record (HUBO_STATE_DTYPE)")
    return state


def _yaw_of(rotation: np.ndarray) -> float:
    return math.atan2(rotation[1, 0], rotation[0, 0])


class WalkingController:
    """Walks to target stances; call `step` every control cycle (it also holds the robot when stopped).

    The world frame is the dead-reckoning frame: the robot starts at `initial_stance` and the
    feet stay where they were put. Requests (`start`, `retarget`, `stop`) take effect at once,
    timed from the last `step`; targets are validated before anything changes.
    """

    def __init__(
        self, robot: RobotModel, config: WalkingConfig = WalkingConfig(), initial_stance: Stance = Stance(0.0, 0.0, 0.0)
    ):
        if not isinstance(initial_stance, Stance):
            raise ValueError(f"walking: initial_stance must be a Stance, got {initial_stance!r}")
        self.robot, self.config = robot, config
        self._initial_stance = initial_stance
        self._sole_outline = {side: self._outline(side) for side in SIDES}
        self._zmp_point = {side: self._support_point(side) for side in SIDES}
        self.body = WalkingBody(robot, config, self._zmp_point)
        self._polygons: dict[tuple[Footstep, ...], np.ndarray] = {}
        self._status = WalkStatus.STOPPED
        self._feet: dict[Side, Footstep] = {}  # where the feet stood when the controller started
        self._steps: list[ScheduledStep] = []
        self._target: Stance | None = None
        self._preview: PreviewController | None = None
        self._ref: ZmpReference | None = None
        self._swing_shift = ZmpReference([0.0], np.zeros((1, 2)))
        self._swing_gain: dict[Side, np.ndarray] = {}
        self._t0 = 0.0  # time of the preview controller's sample 0
        self._samples = 0
        self._now: float | None = None
        self._settled_s = -math.inf
        self._measured_pelvis_height = config.pelvis_height_m
        self._pelvis_com_offset = np.zeros(2)
        self.com_height_m = math.nan  # known once the first step() has read the robot

    # --- geometry of the soles --------------------------------------------------------------------

    def _outline(self, side: Side) -> np.ndarray:
        """The sole's outline in its foot frame (x-y)."""
        q = self.robot.neutral()
        world = self.robot.support_polygon(q, [FOOT_FRAMES[side]])
        foot = self.robot.frame_placement(FOOT_FRAMES[side])
        return np.array([foot.actInv(np.array([p[0], p[1], foot.translation[2]]))[:2] for p in world])

    def _support_point(self, side: Side) -> np.ndarray:
        """Where the ZMP goes under a supporting foot (foot frame): the sole's middle, moved inward."""
        outline = self._sole_outline[side]
        inward = -1.0 if side == "left" else 1.0
        return 0.5 * (outline.min(axis=0) + outline.max(axis=0)) + np.array([0.0, inward * self.config.zmp_inward_m])

    def _polygon(self, feet: list[Footstep]) -> np.ndarray:
        """Hull of the soles of `feet` (world x-y); cached, since it changes only when a foot lands or lifts."""
        key = tuple(feet)
        if key not in self._polygons:
            pts = [np.array([f.x, f.y]) + rot2(f.yaw) @ p for f in feet for p in self._sole_outline[f.side]]
            self._polygons = {key: convex_hull(np.array(pts))}
        return self._polygons[key]

    # --- status -----------------------------------------------------------------------------------

    @property
    def status(self) -> WalkStatus:
        return self._status

    @property
    def target(self) -> Stance | None:
        """The stance the walk under way goes to (the last one asked for)."""
        return self._target

    @property
    def steps(self) -> tuple[ScheduledStep, ...]:
        """The whole schedule since the controller started (steps taken and to come)."""
        return tuple(self._steps)

    def current_step(self) -> int:
        """Index of the step under way at the last `step` call, -1 when none is.

        A step is under way from the moment the ZMP starts sliding onto its stance foot (before
        that, a first step is only waiting out the start hold) until its swing foot lands.
        """
        if self._now is None:
            return -1
        return self._step_at(self._now)

    def _step_at(self, t: float) -> int:
        for st in self._steps:
            if st.swing_s - self.config.double_support_s <= t < st.end_s:
                return st.index
        return -1

    def stance(self) -> Stance:
        """Where the robot stands by dead reckoning: the stance of the feet as last placed."""
        self._require_initialised("stance")
        feet = self._placed_feet(self._now)
        return stance_of(feet["right"], feet["left"], self.config.limits)

    def planted_foot(self) -> Footstep | None:
        """The one foot on the floor while the other swings, where it was placed; None while both
        stand (the body is then placed by both feet, as `stance`)."""
        self._require_initialised("planted_foot")
        t = self._now
        for st in self._steps:
            if st.swing_s <= t < st.end_s:
                return self._placed_feet(t)[st.stance.side]
        return None

    # --- requests ---------------------------------------------------------------------------------

    def start(self, target: Stance) -> None:
        """Start walking from standing to `target`; ValueError for a bad or unreachable target."""
        if self._status is not WalkStatus.STOPPED:
            raise RuntimeError(f"walking: start() while {self._status.value}; use retarget() to change the target")
        self._require_initialised("start")
        self._replan(self._checked(target), WalkStatus.WALKING)

    def retarget(self, target: Stance) -> None:
        """Walk to `target` instead, re-planned from the next step on (the step under way is kept).

        From standing it is the same as `start`. ValueError (and no change) for a bad target.
        """
        self._require_initialised("retarget")
        self._replan(self._checked(target), WalkStatus.WALKING)

    def stop(self) -> None:
        """Finish the step under way, put the other foot beside it, and stand.

        A first step still waiting out its start hold is not taken: the robot just stands.
        """
        self._require_initialised("stop")
        if self._status is WalkStatus.STOPPED:
            return
        i = self.current_step()
        if i < 0:
            if any(st.end_s > self._now for st in self._steps):  # a first step waiting out its hold
                self._replan(None, WalkStatus.STOPPING)
            return
        landed = self._steps[i].footstep
        limits = self.config.limits
        s = 1.0 if landed.side == "left" else -1.0
        self._replan(limits.sole_middle(landed).compose(0.0, -s * 0.5 * limits.width_m), WalkStatus.STOPPING)

    @staticmethod
    def _checked(target: Stance) -> Stance:
        if not isinstance(target, Stance):
            raise ValueError(f"walking: target must be a Stance, got {target!r}")
        return target

    def _require_initialised(self, what: str) -> None:
        if self._preview is None:
            raise RuntimeError(f"walking: {what}() before the first step(): the controller has not read the robot")

    # --- planning ---------------------------------------------------------------------------------

    def _placed_feet(self, t: float) -> dict[Side, Footstep]:
        """Where the feet stand once every step that ends by time t has landed."""
        feet = dict(self._feet)
        for st in self._steps:
            if st.end_s <= t:
                feet[st.footstep.side] = st.footstep
        return feet

    def _replan(self, target: Stance | None, status: WalkStatus) -> None:
        """Keep the step under way, plan the rest to `target` (None: no more steps).

        Nothing changes if planning fails (the planner raises before any state is touched).
        """
        cfg = self.config
        now = self._now
        i = self.current_step()
        if i >= 0:
            kept = self._steps[: i + 1]
            start = kept[-1].end_s
            feet = self._placed_feet(start)
            first_swing: Side | None = other(kept[-1].footstep.side)
            swing_at = start + cfg.double_support_s
        else:
            kept = [st for st in self._steps if st.end_s <= now]
            # Steps still waiting out their start hold are dropped, with their part of the reference;
            # after the last step has landed, the slide to the middle of the feet is kept.
            cut = now if len(kept) < len(self._steps) else max(now, self._ref.end_s)
            pending = self._steps[len(kept) :]
            if target is None and pending and now > pending[0].swing_s - cfg.double_support_s - cfg.start_hold_s:
                # A stop once the next weight shift is inside the hold before it: the preview is
                # already moving the COM for it, and a reference pulled back to the middle at once
                # would throw the planned ZMP far outside the feet. The shift onto the stance foot
                # is kept (no foot lifts), then the ZMP slides back between the feet.
                cut = max(now, pending[0].swing_s)
            start = now
            feet = self._placed_feet(now)
            first_swing = None
            # From standing or settling: the new plan must enter the preview window gently.
            swing_at = max(now + cfg.start_hold_s, cut) + cfg.double_support_s
        if target is None:
            footsteps = []
            target = stance_of(feet["right"], feet["left"], cfg.limits)
        else:
            footsteps = plan_footsteps(feet["right"], feet["left"], target, cfg.limits, first_swing)
        new_steps: list[ScheduledStep] = []
        for k, fs in enumerate(footsteps):
            end = swing_at + cfg.single_support_s
            new_steps.append(
                ScheduledStep(len(kept) + k, fs, feet[fs.side], feet[other(fs.side)], start, swing_at, end)
            )
            feet[fs.side] = fs
            start, swing_at = end, end + cfg.double_support_s
        # Each step's double support slides the ZMP onto its stance foot; the end, between the feet.
        phases = [
            SupportPhase(
                st.swing_s - cfg.double_support_s, cfg.double_support_s, tuple(self.body.foot_point(st.stance))
            )
            for st in new_steps
        ]
        end = new_steps[-1].end_s if new_steps else (start if i >= 0 else cut)
        centre = 0.5 * (self.body.foot_point(feet["right"]) + self.body.foot_point(feet["left"]))
        phases.append(SupportPhase(end, cfg.final_transition_s, (float(centre[0]), float(centre[1]))))
        self._ref = self._ref.continued(cut if i < 0 else kept[-1].end_s, phases)
        self._steps = kept + new_steps
        self._swing_shift = self._swing_shift_reference(self._steps)
        self._target = target
        self._settled_s = end + cfg.final_transition_s + cfg.settle_s
        self._status = status

    def _swing_shift_reference(self, steps: list[ScheduledStep]) -> ZmpReference:
        """The ZMP shift the swing legs' motion will cause, sampled over every swing (zero elsewhere)."""
        cfg = self.config
        times, shifts = [0.0], [np.zeros(2)]
        if cfg.swing_momentum:
            n = max(2, int(round(cfg.single_support_s / cfg.dt_s)))
            s = np.linspace(0.0, 1.0, n + 1)
            for st in steps:
                acc = swing_acceleration(st.lift_off, st.footstep, s, cfg.single_support_s, cfg.swing)
                rot = rot2(st.stance.yaw)
                gain = self._swing_gain[st.footstep.side]
                # The gain is taken in the stance foot's frame; the accelerations are the world's.
                local = np.column_stack([acc[:, :2] @ rot, acc[:, 2]])
                times.extend(st.swing_s + s * cfg.single_support_s)
                shifts.extend((local @ gain.T) @ rot.T)
        order = np.argsort(times, kind="stable")
        return ZmpReference(np.asarray(times)[order], np.asarray(shifts)[order])

    # --- the cycle --------------------------------------------------------------------------------

    def _initialise(self, now: float, state: np.ndarray) -> None:
        """Place the robot as measured (joints) at the initial stance, its COM at rest."""
        joints = {n: float(state["joint"]["pos"][JOINT_SLOTS[n]]) for n in HUBO2PLUS_JOINTS}
        if not all(math.isfinite(v) for v in joints.values()):
            raise ValueError("walking: the measured joint positions are not finite")
        self.body.upper_body = {n: v for n, v in joints.items() if n not in LEG_JOINT_NAMES}
        q = self.robot.configuration(joints)  # pelvis at the origin, upright
        pin.framesForwardKinematics(self.robot.model, self.body.data, q)
        local_feet = {}
        for side in SIDES:
            m = self.body.data.oMf[self.robot.frame_id(FOOT_FRAMES[side])]
            local_feet[side] = Footstep(side, float(m.translation[0]), float(m.translation[1]), _yaw_of(m.rotation))
        local = stance_of(local_feet["right"], local_feet["left"], self.config.limits)
        for side in SIDES:
            self._feet[side] = Footstep.at(side, self._initial_stance.compose(*local.relative(local_feet[side].pose)))
        self._measured_pelvis_height = -float(
            np.mean([self.body.data.oMf[self.robot.frame_id(FOOT_FRAMES[s])].translation[2] for s in SIDES])
        )
        com_local = self.body.com(q)
        dx, dy, _ = local.relative(Stance(float(com_local[0]), float(com_local[1]), 0.0))
        com_world = self._initial_stance.compose(dx, dy)
        px, py, _ = local.relative(Stance(0.0, 0.0, 0.0))
        pelvis_world = self._initial_stance.compose(px, py)
        self._pelvis_com_offset = np.array([pelvis_world.x - com_world.x, pelvis_world.y - com_world.y])
        # The pendulum's height is the COM's at the walking height (the pelvis carries it up or down).
        self.com_height_m = float(com_local[2] + self.config.pelvis_height_m)
        cfg = self.config
        gains = preview_gains(self.com_height_m, cfg.dt_s, cfg.preview_s, cfg.q_error, cfg.r_jerk)
        self._preview = PreviewController.at_rest(gains, (com_world.x, com_world.y))
        self._ref = ZmpReference([now], np.array([[com_world.x, com_world.y]]))
        self._swing_gain = {side: self.body.swing_gain(side) for side in SIDES}
        self._t0, self._samples, self._now, self._settled_s = now, 0, now, now

    def _advance_preview(self, now: float) -> None:
        dt = self.config.dt_s
        ahead = dt * np.arange(1, self._preview.horizon + 1)
        while self._t0 + (self._samples + 1) * dt <= now + 1e-9:
            t = self._t0 + self._samples * dt
            self._preview.advance(self._pendulum_reference(np.array(t)), self._pendulum_reference(t + ahead))
            self._samples += 1

    def _pendulum_reference(self, t: np.ndarray) -> np.ndarray:
        """What the pendulum's ZMP must do for the whole robot's ZMP to follow the footsteps."""
        return self._ref.sample(t) - self._swing_shift.sample(t)

    def _feet_at(self, t: float) -> tuple[dict[Side, pin.SE3], tuple[Side, ...]]:
        """Planned foot frames at time t and the feet meant to be on the floor."""
        feet = self._placed_feet(t)
        poses = {side: placed_pose(feet[side]) for side in SIDES}
        for st in self._steps:
            if st.swing_s <= t < st.end_s:
                phase = (t - st.swing_s) / (st.end_s - st.swing_s)
                poses[st.footstep.side] = swing_pose(st.lift_off, st.footstep, phase, self.config.swing)
                return poses, (st.stance.side,)
        return poses, SIDES

    def _blend_in(self, t: float) -> float:
        """0 -> 1 over the first start hold: the walking posture and the sag correction come in smoothly."""
        cfg = self.config
        return min_jerk((t - self._t0) / max(cfg.start_hold_s, cfg.dt_s))

    def _pelvis_height(self, t: float) -> float:
        """The walking height, reached from the measured one over the first start hold."""
        return self._measured_pelvis_height + self._blend_in(t) * (
            self.config.pelvis_height_m - self._measured_pelvis_height
        )

    def _measured_zmp(self, state: np.ndarray, feet: dict[Side, pin.SE3]) -> np.ndarray | None:
        total, weighted = 0.0, np.zeros(2)
        for side, slot in (("right", FT_RIGHT_FOOT), ("left", FT_LEFT_FOOT)):
            ft = state["ft"][slot]
            fz = float(ft["fz"])
            if not (math.isfinite(fz) and fz >= CONTACT_FORCE_N):
                continue
            # hubo-state's foot FT: the moments the ankle exerts on the foot (the floor's, reversed).
            local = np.array([float(ft["my"]) / fz, -float(ft["mx"]) / fz, 0.0])
            weighted += fz * feet[side].act(local)[:2]
            total += fz
        return weighted / total if total > 0.0 else None

    def step(self, now_s: float, measured_state: np.ndarray | None) -> WalkingOutput:
        """One control cycle at time `now_s`: leg joint targets and the planned ZMP."""
        if not math.isfinite(now_s):
            raise ValueError(f"walking: time must be finite, got {now_s}")
        state = _check_state(measured_state)
        t = now_s
        if self._preview is None:
            self._initialise(t, state)
        elif t < self._now:
            raise ValueError(f"walking: time went back from {self._now:.4f} s to {now_s:.4f} s")
        self._now = t
        self._advance_preview(t)
        if self._status is not WalkStatus.STOPPED and t >= self._settled_s:
            self._status = WalkStatus.STOPPED
        elif self._status is WalkStatus.WALKING and not any(st.end_s > t for st in self._steps):
            self._status = WalkStatus.STOPPING
        feet, support = self._feet_at(t)
        index = self._step_at(t)
        pendulum = self._preview.state()
        yaw_r, yaw_l = _yaw_of(feet["right"].rotation), _yaw_of(feet["left"].rotation)
        pelvis_rot = pin.utils.rpyToMatrix(0.0, 0.0, yaw_r + 0.5 * wrap_angle(yaw_l - yaw_r))
        legs, pelvis, com, self._pelvis_com_offset = self.body.com_ik(
            pendulum.position, pelvis_rot, self._pelvis_height(t), feet, self._pelvis_com_offset, _COM_ITERATIONS
        )
        planned_zmp = pendulum.zmp + self._swing_shift.sample(t)
        sag = self.body.sag(legs, pelvis, support, feet, planned_zmp, pendulum.acceleration)
        placed = self._placed_feet(t)
        return WalkingOutput(
            time_s=t,
            status=self._status,
            step_index=index,
            steps_total=len(self._steps),
            support=support,
            joints={n: v + self._blend_in(t) * sag[n] for n, v in legs.items()},
            planned_zmp=planned_zmp,
            zmp_reference=self._ref.sample(t),
            support_polygon=self._polygon([placed[s] for s in support]),
            com=com,
            measured_zmp=self._measured_zmp(state, feet),
            pelvis=pelvis,
            feet=feet,
        )
