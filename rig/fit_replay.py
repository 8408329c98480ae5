"""Replaying a recorded attempt through the simulated operator's own model, forced to do what the
participant did, and keeping what each decision's likelihood needs (``rig fit``).

As bench/operator_oracle.py does, a copy of SimulatedOperator heading for one grasp of the
instructed object (the participant's grasp is unknown: the fit mixes over the object's grasps)
answers the recorded states, sees the recorded holograms, and at each of its decisions presses
what the participant's commands show it pressed (the first motion before its next decision, a
gripper close, or nothing: a hand-over). Everything the parameters of the decision rule and the
hand-over model do not change is then fixed by the data, so each decision leaves:

- an ``ActionRow``: the 12 actions' normalised rewards R(u) / R_best, which ones are of the other
  mode, and the set the participant chose from (one action, or a whole mode when only the mode
  switch is visible): p = softmax(beta (R - switch_cost [other mode]));
- a ``HandoverRow``: what the accumulator reads at that decision (self-motion, toward which
  reference, the display's cues) and whether the participant let go (no input while reaching).

The timing parameters are fixed for a replay (``rig/fit_timing.py`` finds them): every tick the
copy's command must equal the recorded one, and a tick where it does not is counted in
``mismatches`` (the fit scores it ``IMPOSSIBLE``: the timing or the grasp cannot be right).
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

from common import quat_math as qm
from common.geometry import ActionSet
from common.messages import HologramScene, RobotState, Scene, UserCommand
from rig.fit_recording import Attempt
from services.input.simulated import OperatorConfig, SimulatedOperator

__all__ = ["ActionRow", "HandoverRow", "RealtimeReplay", "Replay", "replay_attempt"]

#: How far a recorded speed fraction may be from the model's and still be its (float noise).
SPEED_TOLERANCE = 1e-6
TWIST_TOLERANCE = 1e-9


@dataclass(frozen=True)
class ActionRow:
    utility: tuple[float, ...]  # R(u) / R_best, the 12 actions
    other_mode: tuple[bool, ...]  # the actions that need a mode switch first
    chosen: tuple[bool, ...]  # what the participant pressed (one action, or every action of a mode)


@dataclass(frozen=True)
class HandoverRow:
    moving: bool  # the arm moves by itself (assist_threshold)
    toward_ghost: bool  # ... toward the next ghost (or the own keypoint when no ghosts are accepted)
    toward_own: bool  # ... toward the operator's own next keypoint
    sphere_on_mine: bool
    sphere_elsewhere: bool
    ghosts_to_mine: bool  # ghosts lead to a grasp of my object, a next ghost to head to
    ghosts_elsewhere: bool
    handing_over: bool  # observed: nothing pressed at this decision


class Replay(SimulatedOperator):
    """See the module docstring: one grasp hypothesis of one attempt."""

    #: Lockstep: every tick and every speed must be the model's (``RealtimeReplay``: neither).
    exact = True

    def __init__(self, scene: Scene, config: OperatorConfig, attempt: Attempt, grasp_index: int) -> None:
        super().__init__(scene, config, seed=0)
        self.instruct(attempt.object)
        self._use_grasp(self._objects[attempt.object].grasps[grasp_index], 0)
        states = attempt.states
        self._stamps = [s.stamp_ns for s in states]
        self._recorded = [attempt.commands[s.seq] for s in states]
        self.actions_rows: list[ActionRow] = []
        self.handover_rows: list[HandoverRow] = []
        self.impossible = 0  # decisions this grasp could not have made
        self.mismatches = 0  # ticks whose command this copy does not reproduce
        self.decisions = 0
        self._obs: tuple = ("none",)

    def run(self, steps: list[RobotState | HologramScene]) -> Replay:
        for step in steps:
            if isinstance(step, HologramScene):
                self.see(step)
            else:
                mine, theirs = self.command(step), self._recorded[bisect.bisect_left(self._stamps, step.stamp_ns)]
                if self.exact and (
                    mine.mode != theirs.mode
                    or mine.gripper != theirs.gripper
                    or any(abs(a - b) > TWIST_TOLERANCE for a, b in zip(mine.twist, theirs.twist))
                ):
                    self.mismatches += 1
        return self

    # --- what the participant did at a decision at t ---
    def _observe(self, t: int) -> tuple:
        i = bisect.bisect_left(self._stamps, t)
        if self._recorded[i].gripper == "close":
            return ("close",)
        end = self._next_decision if self._next_decision is not None else t + 1
        j = i
        while j < len(self._stamps) and self._stamps[j] < end:
            twist = self._recorded[j].twist
            if any(twist):
                return ("act",) + self._action_of(twist)
            j += 1
        if self._recorded[i].mode != self.modal.mode:
            return ("mode", self._recorded[i].mode)
        if t < self._quiet_until:
            return ("unseen",)  # still switching modes: whatever it chose never showed
        return ("none",)

    def _action_of(self, twist) -> tuple[int, float]:
        axis = max(range(6), key=lambda k: abs(twist[k]))
        return 2 * axis + (0 if twist[axis] > 0 else 1), abs(twist[axis]) / self._speed[axis]

    def _decide(self, t: int) -> None:
        self._obs = self._observe(t)
        self.decisions += 1
        super()._decide(t)
        if self.phase == "closing" and self._obs[0] != "close":
            # this grasp would close here, the participant did not: go on as it did
            self.impossible += 1
            self.phase, self.attempts = "reaching", self.attempts - 1
            self.modal.gripper_opened()
            self.modal._gripper_edge = "none"
            if self._obs[0] in ("act", "mode"):
                pose = self._seen[0].pose
                self._choose(
                    tuple(map(float, pose.position)),
                    tuple(map(float, pose.orientation)),
                    self._waypoints[self.keypoint_index],
                    t,
                )

    def _choose(self, p, q, target, t: int) -> None:
        kind = self._obs[0]
        if kind in ("close", "none"):  # it closed (or let go) where this grasp would move
            self.impossible += 1
            self._action = None
            return
        utility, fractions = self._utilities(p, q, target)
        other = [ActionSet.mode_of(a) != self.modal.mode for a in range(12)]
        if kind == "act":
            action, fraction = self._obs[1], self._obs[2]
            chosen = [a == action for a in range(12)]
            if self.exact and abs(fractions[action] - fraction) > SPEED_TOLERANCE:
                self.impossible += 1  # the speed says it heads elsewhere
            fractions = list(fractions)
            fractions[action] = fraction
        else:  # only the mode is known ("mode"), or nothing ("unseen"): the best of that mode stands in
            mode = self._obs[1] if kind == "mode" else self.modal.mode
            chosen = [ActionSet.mode_of(a) == mode for a in range(12)]
            action = max((a for a in range(12) if chosen[a]), key=lambda a: utility[a])
        if kind != "unseen":
            self.actions_rows.append(ActionRow(tuple(utility), tuple(other), tuple(chosen)))
        self._take(action, fractions, t)

    def _utilities(self, p, q, target) -> tuple[list[float], list[float]]:
        """SimulatedOperator._rule's normalised rewards (before the switch cost and beta)."""
        c = self.config
        target = (tuple(map(float, target[0])), tuple(map(float, target[1])))
        fractions = self._fractions(p, q, target)
        d0 = qm.pose_distance(p, q, target[0], target[1], c.w_rot)
        reward = []
        for unit, fraction in zip(self._unit, fractions):
            p1, q1 = qm.tau(p, q, tuple(u * fraction for u in unit), c.decision_period_s)
            reward.append(d0 - qm.pose_distance(p1, q1, target[0], target[1], c.w_rot))
        best = max(reward)
        scale = best if best > 1e-12 else max(map(abs, reward)) or 1.0
        return [r / scale for r in reward], fractions

    def _hands_over(self, seen, p, q, target) -> bool:
        """The accumulator's inputs at this decision (SimulatedOperator._hands_over without its
        noise), and the participant's answer: let go iff it pressed nothing."""
        c, cues, dt = self.config, self.cues, self.config.decision_period_s
        handing = self._obs[0] == "none"
        applied, own = tuple(map(float, seen.applied)), tuple(map(float, seen.own))
        moving = max(abs(a - o) / s for a, o, s in zip(applied, own, self._speed)) > c.assist_threshold

        def toward(ref) -> bool:
            d0 = qm.pose_distance(p, q, ref[0], ref[1], c.w_rot)
            progress = [
                (d0 - qm.pose_distance(*qm.tau(p, q, u, dt), ref[0], ref[1], c.w_rot)) / (c.linear_speed * dt)
                for u in (applied, own)
            ]
            return bool(progress[0] >= c.handover_min_progress and progress[0] > progress[1])

        to_own = moving and toward(target)
        to_ghost = (moving and toward(cues.next_ghost)) if cues.next_ghost is not None else to_own
        self.handover_rows.append(
            HandoverRow(
                moving,
                to_ghost,
                to_own,
                cues.sphere_on_mine,
                cues.sphere_elsewhere,
                cues.ghosts_to_mine and cues.next_ghost is not None,
                cues.ghosts_elsewhere,
                handing,
            )
        )
        self._handing_over = handing
        if handing and not cues.veto and cues.ghost_grasp not in (None, self.grasp):
            # Letting the arm follow the ghosts is accepting their grasp: carry on along it.
            grasp = next(
                g for g in self._objects[self.object or ""].grasps if f"{self.object}/{g.id}" == cues.ghost_grasp
            )
            self._use_grasp(grasp, cues.next_index)
        return handing


class RealtimeReplay(Replay):
    """A real-time attempt (``Attempt.realtime``): a person's command changes are not on the
    model's decision ticks, and its commands lag the states they answer by the input's own
    period and the transport. So the model keeps its clock (``decision_period_s`` and
    ``reaction_delay_s`` at their values: a real-time recording does not identify them, see
    docs/fit.md), and what the participant chose at a decision is read from the window up to the
    next one: a gripper close anywhere in it (only in it: looking into the next window took the
    next decision's close early, an impossible take-back at every attempt's end), else what it
    held for most of the window: an action (a twist's dominant axis and sign, as the inference's
    observation model reads a command; its speed is not scored), a mode switch alone, or nothing
    (a hand-over). No tick is required to reproduce the recorded command."""

    exact = False

    def command(self, state: RobotState) -> UserCommand:
        # The self-motion the hand-over reads is the arm's against what the participant pressed
        # as the state was made: the command in force over its tick (logged before the next
        # state), not the older one the arm applied (the input's lag would read as self-motion
        # at every change; with the applied one the hand-over rate came out a third of the truth).
        self._own = own = self._recorded[bisect.bisect_left(self._stamps, state.stamp_ns)].twist
        cmd = super().command(state)
        self._own = own
        return cmd

    def _observe(self, t: int) -> tuple:
        i = bisect.bisect_left(self._stamps, t)
        end = self._next_decision if self._next_decision is not None else t + int(self.config.decision_period_s * 1e9)
        window = self._recorded[i : max(bisect.bisect_left(self._stamps, end), i + 1)]
        if any(c.gripper == "close" for c in window):
            return ("close",)
        held: dict[int, int] = {}
        for c in window:
            key = self._action_of(c.twist)[0] if any(c.twist) else -1
            held[key] = held.get(key, 0) + 1
        top = max(held, key=lambda k: held[k])
        if top >= 0:
            return ("act", top, 1.0)
        if window[-1].mode != self.modal.mode:
            return ("mode", window[-1].mode)
        if t < self._quiet_until:
            return ("unseen",)
        return ("none",)


def replay_attempt(scene: Scene, config: OperatorConfig, attempt: Attempt) -> list[Replay]:
    """Every grasp hypothesis of ``attempt`` (the instructed object's grasps, in scene order)."""
    grasps = next(obj for obj in scene.objects if obj.id == attempt.object).grasps
    kind = RealtimeReplay if attempt.realtime else Replay
    return [kind(scene, config, attempt, k).run(attempt.steps) for k in range(len(grasps))]
