"""A simulated operator: a model of a person grasping the instructed object.

It answers every RobotState with a UserCommand (the lockstep protocol), but like a person it
changes its mind only every ``decision_period_s`` of message time, and each decision sees
the arm as it was ``reaction_delay_s`` earlier. It wears the headset: ``see`` applies the viz
bridge's HologramScene messages to a ``HeadsetView`` (services/input/display.py), and that
view, with the arm's motion, is all it knows of the assistant. A decision:

1. reads the display: which object the goal sphere is around, and whether the ghost grippers
   end at a grasp of its own object (any of its grasps is one it accepts);
2. advances along the chosen grasp's keypoints (approach, pre-grasp, grasp) when the arm is
   within tolerance of the current one or a later one;
3. at the grasp pose, closes the gripper (and, if the object is not held ``confirm_s``
   later, reopens and tries again);
4. may hand over control (withhold input) by a leaky evidence accumulator, below;
5. otherwise picks an action of the modal action set U by a noisy Boltzmann-rational rule
   toward the keypoint (``OperatorConfig`` documents the rule), switching modes first when
   the action belongs to the other mode (one active tick, counted in ``mode_switches``).

Hand-over. At each decision (dt = decision_period_s) the operator looks at the arm's motion
m = applied_twist - own command (what the arm did that the operator did not ask for, as of
reaction_delay_s ago) and at the display, and updates its evidence L that the assistant is
doing what it wants:

    moving by itself:  max_i |m_i| / speed_i > assist_threshold
    toward:            progress(m) = [d(x, ref) - d(x + m dt, ref)] / (linear_speed dt) >= handover_min_progress
    k = 1 + goal_gain [sphere around my object] + trajectory_gain [ghosts end at a grasp of my object]
    r = +evidence_rate k (toward)   or   -evidence_against k (moving by itself, not toward)   or 0
    L <- clip(L exp(-dt / evidence_leak_s) + r dt + evidence_noise sqrt(dt) N(0, 1) [moving], 0, evidence_max)

where ref is the next ghost when the ghosts are accepted, else the operator's own next
keypoint, and d is pose_distance. A sphere around another object, or ghosts that end at no
grasp of its object, vetoes: L = 0. The operator lets go when L >= handover_threshold while the
arm moves by itself toward ref, and takes control back when L < resume_threshold or the arm
stops moving by itself. Letting the arm go along ghosts of another grasp of its object is
accepting that grasp: the operator carries on along it (from the next ghost) when it takes
control back. With nothing displayed (condition none, or no goal yet) k = 1, so it
needs the longest stretch of motion before letting go; at alpha = 0 nothing moves the arm by
itself and it never lets go. The assistant's AssistPlan is not an input: it is the
assistant's internal state, not something a participant perceives. (The plan used to gate
"something is assisting"; now the self-motion must itself make progress toward the
reference, which is what rules out the arm's own clipping at a joint limit or the table,
whose difference to the command opposes the command.)

All randomness comes from one seeded numpy Generator, so the same seed, the same states and
the same display give the same command stream.
"""

from __future__ import annotations

import bisect
import itertools
import math
import zlib
from collections import deque
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from common import quat_math as qm
from common.geometry import ActionSet, pose_arrays
from common.keypoints import advance
from common.messages import ZERO_TWIST, HologramScene, Pose, RobotState, Scene, UserCommand
from services.input.display import HeadsetView
from services.input.operator_config import OperatorConfig
from services.input.source import Modal

__all__ = ["SimulatedOperator", "OperatorConfig", "Cues", "attempt_seed"]


class _Seen(NamedTuple):
    """What the operator remembers of one state: when, where the gripper was, how the arm
    moved, and what the operator itself had commanded for the tick that produced it."""

    stamp_ns: int
    pose: Pose  # converted to arrays only when a decision needs it
    applied: tuple
    own: tuple


class _Instruction(NamedTuple):
    """What ``instruct`` was told (see there)."""

    object: str
    condition: str
    seed: int | None
    config: OperatorConfig | None


def attempt_seed(seed: int, round_: int, object_id: str, attempt: int) -> int:
    """The seed of one attempt's simulated operator: from the participant's (or trial's) seed,
    the round, the object and the attempt (its failed grasps so far), never from what ran
    before, so an attempt is the same whichever rig runs it, after whichever trials, and when it
    runs again after a rig fault. The in-process study and the operator on the rig both use it."""
    words = [_ATTEMPT_STREAM, seed % 2**64, round_, attempt, zlib.crc32(object_id.encode())]
    return int(np.random.SeedSequence(words).generate_state(1, np.uint64)[0])


#: Keeps attempts' streams apart from every other use of the same integers as seeds.
_ATTEMPT_STREAM = 0xA77E_3917


class Cues(NamedTuple):
    """What one decision read off the display."""

    sphere_on_mine: bool = False
    sphere_elsewhere: bool = False
    ghosts_to_mine: bool = False  # the last ghost is at a grasp pose of my object
    ghosts_elsewhere: bool = False
    next_ghost: Waypoint | None = None
    ghost_grasp: str | None = None  # the grasp of my object the ghosts lead to ("B/top")
    next_index: int = 0  # the next ghost's keypoint index in that grasp

    @property
    def veto(self) -> bool:
        """The display shows the assistant going for something I do not want."""
        return self.sphere_elsewhere or self.ghosts_elsewhere


Waypoint = tuple[qm.Vec3, qm.Quat]


def _floats(pose) -> Waypoint:
    """(position, orientation) of a message Pose as float tuples (pose_arrays' numbers)."""
    return tuple(map(float, pose.position)), tuple(map(float, pose.orientation))  # type: ignore[return-value]


def _rotation_error(q: qm.Quat, q_target: qm.Quat) -> qm.Vec3:
    """Rotation vector (base_link) taking q to q_target: tau turns by exp(w dt) * q."""
    return qm.log(qm.mul_vec(q_target, qm.conj(q)))


class SimulatedOperator:
    """See the module docstring. ``scene`` gives the objects' grasps; ``seed`` the Generator."""

    name = "simulated"

    def __init__(self, scene: Scene, config: OperatorConfig | None = None, seed: int = 0) -> None:
        self.scene = scene
        self._configure(config or OperatorConfig())
        self.rng = np.random.default_rng(seed)
        self._objects = {obj.id: obj for obj in scene.objects}
        self._object_poses = {obj.id: obj.pose for obj in scene.objects}
        self.view = HeadsetView()
        self._seen: deque[_Seen] = deque()
        self._last_stamp = -1
        self._last_trial = 0
        self._pending: tuple[int, _Instruction] | None = None  # (trial_id, what to begin at its first state)
        self.object: str | None = None
        self.condition = "none"
        self.grasp: str | None = None
        self._keypoints: list[tuple[np.ndarray, np.ndarray]] = []
        self.keypoint_index = 0
        self.phase = "idle"  # idle | reaching | closing | done
        self.attempts = 0
        self.handovers = 0  # decisions spent hands-off
        self.releases = 0  # times it let go
        self.evidence = 0.0  # L, the hand-over evidence (module docstring)
        self._handing_over = False
        self.cues = Cues()
        self._fresh_hands()

    def _configure(self, config: OperatorConfig) -> None:
        """Take ``config``'s parameters (a participant's, ``--population``) for what comes next."""
        self.config = c = config
        self.modal = Modal(linear_speed=c.linear_speed, angular_speed=c.angular_speed)
        self.actions = ActionSet(c.linear_speed, c.angular_speed)
        self._unit = [tuple(u) for u in self.actions.twists.tolist()]
        self._speed = (float(c.linear_speed),) * 3 + (float(c.angular_speed),) * 3

    def _fresh_hands(self) -> None:
        """Nothing pressed, nothing remembered, the pad in position mode."""
        c = self.config
        self.modal = Modal(linear_speed=c.linear_speed, angular_speed=c.angular_speed)
        self._own = ZERO_TWIST
        self._seen.clear()
        self._next_decision: int | None = None
        self._action: int | None = None
        self._deflection: list[float] = [0.0] * 6
        self._quiet_until = 0
        self._closed_at = 0

    # --- trials ---
    def instruct(
        self,
        object_id: str,
        condition: str = "none",
        seed: int | None = None,
        trial_id: int | None = None,
        config: OperatorConfig | None = None,
    ) -> None:
        """Start a trial: grasp ``object_id``. Picks one of the object's grasps at random and
        starts from its first keypoint. ``condition`` is only recorded (for logs): what the
        operator knows of the assistant comes from the display (``see``) and the arm.

        ``seed`` (``attempt_seed``): the attempt's randomness is a fresh Generator of it, and the
        operator starts with fresh hands (nothing pressed or remembered, position mode), so the
        attempt does not depend on what came before it (None: the stream goes on). ``config``:
        the participant's parameters from now on. ``trial_id``: the attempt begins at the first
        RobotState of that trial (the simulator's reset into it), not now; until then the
        operator is idle. So on a rig that ticks between trials, the ticks between the
        announcement and the reset leave nothing behind."""
        if object_id not in self._objects:
            raise ValueError(f"object_id: {object_id!r} is not in the scene (objects: {', '.join(self._objects)})")
        instruction = _Instruction(object_id, condition, seed, config)
        if trial_id is None:
            self._begin(instruction)
        else:
            self.stop()
            self._pending = (int(trial_id), instruction)

    def _begin(self, instruction: "_Instruction") -> None:
        self._pending = None
        if instruction.config is not None:
            self._configure(instruction.config)
        if instruction.seed is not None:
            self.rng = np.random.default_rng(instruction.seed)
            self._fresh_hands()
        grasps = self._objects[instruction.object].grasps
        grasp = grasps[int(self.rng.integers(len(grasps)))]
        self.object, self.condition = instruction.object, instruction.condition
        self._use_grasp(grasp, 0)
        self.attempts, self.handovers, self.releases = 0, 0, 0
        self.evidence, self._handing_over, self.cues = 0.0, False, Cues()
        self.phase, self._action, self._next_decision = "reaching", None, None

    def _use_grasp(self, grasp, index: int) -> None:
        self.grasp = f"{self.object}/{grasp.id}"
        self._keypoints = [pose_arrays(kp.pose) for kp in grasp.keypoints]  # arrays: ``target``
        # The same as float tuples, for the decisions (plain floats: a dozen numbers a decision).
        self._waypoints = [_floats(kp.pose) for kp in grasp.keypoints]
        self._kp = [w[0] for w in self._waypoints]
        self._kq = [w[1] for w in self._waypoints]
        self.keypoint_index = min(max(index, 0), len(self._keypoints) - 1)

    def see(self, scene: HologramScene) -> None:
        """Apply one HologramScene from the viz bridge to the headset view (changes or a
        keyframe, in the order sent). Lifetimes count in message time (the newest state)."""
        self.view.apply(scene, max(self._last_stamp, 0))

    def stop(self) -> None:
        """End the trial: no more input until the next ``instruct`` (or its trial's first state)."""
        self.object, self.phase, self._action = None, "idle", None

    @property
    def instructed(self) -> str | None:
        """The object it was last told to grasp: its attempt begun, or to begin at its trial's first state."""
        return self._pending[1].object if self._pending is not None else self.object

    @property
    def pending_trial(self) -> int | None:
        """The trial whose first state will begin the instructed attempt (None: none pending)."""
        return self._pending[0] if self._pending is not None else None

    @property
    def target(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(position, quaternion) of the keypoint the operator is heading for, if any."""
        if self.object is None or self.phase != "reaching":
            return None
        return self._keypoints[self.keypoint_index]

    @property
    def done(self) -> bool:
        """True once the gripper closed at the grasp pose and the object is held."""
        return self.phase == "done"

    # --- the per-state answer ---
    def command(self, state: RobotState) -> UserCommand:
        """The command answering ``state`` (state_seq and stamp_ns copied from it)."""
        t = state.stamp_ns
        if self._pending is not None and state.trial_id == self._pending[0]:
            self._begin(self._pending[1])  # the simulator was reset into the instructed trial
        if t < self._last_stamp or state.trial_id != self._last_trial:
            # The simulator was reset (a new trial, or its clock restarted): what was seen
            # before is void, and the person reacts to the new scene after the delay again.
            self._seen.clear()
            self._next_decision, self._action = None, None
        self._last_stamp, self._last_trial = t, state.trial_id
        self._remember(state)
        if state.object_poses:
            self._object_poses.update(state.object_poses)
        self.view.expire(t)
        deflection = self._tick(state, t)
        cmd = self.modal.command(deflection, self.name, state_seq=state.seq, stamp_ns=t)
        self._own = cmd.twist
        return cmd

    def _remember(self, state: RobotState) -> None:
        self._seen.append(_Seen(state.stamp_ns, state.gripper_pose, state.applied_twist, self._own))
        horizon = state.stamp_ns - int(self.config.reaction_delay_s * 1e9)
        while len(self._seen) >= 2 and self._seen[1].stamp_ns <= horizon:
            self._seen.popleft()

    def _tick(self, state: RobotState, t: int) -> list[float] | None:
        """Deflection for this tick (None: no motion)."""
        c = self.config
        if self.phase in ("idle", "done"):
            return None
        if self.phase == "closing":
            if t - self._closed_at >= int(c.confirm_s * 1e9):
                if state.held_object == self.object:
                    self.phase = "done"
                else:  # missed: open again and keep adjusting
                    self.modal.request_gripper("open")
                    self.phase, self._next_decision = "reaching", t + int(c.reaction_delay_s * 1e9)
            return None
        if self._next_decision is None:  # first state of the trial: react after the delay
            self._next_decision = t + int(c.reaction_delay_s * 1e9)
        if t >= self._next_decision:
            self._next_decision += int(c.decision_period_s * 1e9)
            self._next_decision = max(self._next_decision, t + 1)
            self._decide(t)
            if self.phase != "reaching":
                return None
        if t < self._quiet_until or self._action is None:
            return None
        return self._deflection

    # --- decisions ---
    def _decide(self, t: int) -> None:
        c = self.config
        seen = self._seen[0]
        p, q = _floats(seen.pose)
        self.cues = self._read_display()
        last = len(self._keypoints) - 1
        # Past every keypoint the arm is at (the assistant may have carried it past several,
        # or it started there): a person heads for what comes next, never back.
        for j in range(last, self.keypoint_index - 1, -1):
            if self._within(p, q, self._waypoints[j], c.waypoint_tolerance_m, c.waypoint_tolerance_rad):
                self.keypoint_index = min(j + 1, last)
                break
        self.keypoint_index = advance(
            p,
            q,
            self._kp,
            self._kq,
            self.keypoint_index,
            c.waypoint_tolerance_m,
            c.waypoint_tolerance_rad,
            c.bypass_radius_m,
        )
        target = self._waypoints[self.keypoint_index]
        if self.keypoint_index == last and self._within(p, q, target, c.grasp_tolerance_m, c.grasp_tolerance_rad):
            self.modal.request_gripper("close")
            self.phase, self._closed_at, self._action = "closing", t, None
            self.attempts += 1
            return
        if self._hands_over(seen, p, q, target):
            self.handovers += 1
            self._action = None
            return
        self._choose(p, q, target, t)

    @staticmethod
    def _within(p: qm.Vec3, q: qm.Quat, target: Waypoint, tol_m: float, tol_rad: float) -> bool:
        return qm.dist3(target[0], p) <= tol_m and qm.angle_between(q, target[1]) <= tol_rad

    def _fractions(self, p: qm.Vec3, q: qm.Quat, target: Waypoint) -> list[float]:
        """Fine speed of each of the 12 actions: slower along axes with little error left."""
        c = self.config
        error = [abs(a - b) for a, b in zip(target[0], p)] + [abs(v) for v in _rotation_error(q, target[1])]
        lo = c.fine_min_fraction
        per_axis = [min(max(e / (s * c.fine_horizon_s), lo), 1.0) for e, s in zip(error, self._speed)]
        return [f for f in per_axis for _ in range(2)]

    def action_probabilities(
        self, p: np.ndarray | Sequence[float], q: np.ndarray | Sequence[float], target: tuple[np.ndarray, np.ndarray]
    ) -> tuple[np.ndarray, np.ndarray]:
        """(probability of each of the 12 actions, its speed fraction) at the pose (p, q) heading
        for ``target``: the decision rule of OperatorConfig. bench/operator_oracle.py scores
        recorded decisions with it."""
        prob, fractions = self._rule(p, q, target)
        return np.array(prob), np.array(fractions)

    def _rule(self, p, q, target) -> tuple[list[float], list[float]]:
        """``action_probabilities`` as lists, computed in plain floats: the operations of the
        numpy rule (tau and pose_distance of common.geometry, numpy's sum) in their order."""
        c = self.config
        p, q = tuple(map(float, p)), tuple(map(float, q))
        target = (tuple(map(float, target[0])), tuple(map(float, target[1])))
        fractions = self._fractions(p, q, target)
        d0 = qm.pose_distance(p, q, target[0], target[1], c.w_rot)
        reward = []
        for unit, fraction in zip(self._unit, fractions):
            p1, q1 = qm.tau(p, q, [u * fraction for u in unit], c.decision_period_s)
            reward.append(d0 - qm.pose_distance(p1, q1, target[0], target[1], c.w_rot))
        best = max(reward)
        scale = best if best > 1e-12 else max(map(abs, reward)) or 1.0
        utility = [r / scale for r in reward]
        other = 6 if self.modal.mode == "position" else 0
        for i in range(other, other + 6):
            utility[i] -= c.switch_cost
        top = max(utility)
        prob = [math.exp(c.beta * (u - top)) for u in utility]
        total = qm.pairwise_sum(prob)
        return [x / total for x in prob], fractions

    def _choose(self, p: qm.Vec3, q: qm.Quat, target: Waypoint, t: int) -> None:
        prob, fractions = self._rule(p, q, target)
        self._take(self._draw(prob), fractions, t)

    def _draw(self, prob: list[float]) -> int:
        """An action drawn with probabilities ``prob``: the draw ``rng.choice(len(prob), p=prob)``
        makes (one uniform, the first cumulative probability above it, numpy's cumsum and
        normalization), without its argument checks, so the stream and the choices stay those
        of choice."""
        u = self.rng.random()
        cdf = list(itertools.accumulate(prob))
        last = cdf[-1]
        return bisect.bisect_right([x / last for x in cdf], u)

    def _take(self, action: int, fractions, t: int) -> None:
        """Press ``action`` from now on (switching modes first when it is of the other mode)."""
        c = self.config
        if ActionSet.mode_of(action) != self.modal.mode:
            self.modal.toggle_mode()
            self._quiet_until = t + max(int(c.mode_switch_s * 1e9), 1)
        self._action = action
        self._deflection = [0.0] * 6
        self._deflection[action // 2] = (1.0 if action % 2 == 0 else -1.0) * float(fractions[action])

    def _read_display(self) -> Cues:
        """What the headset shows about the assistant, judged against the operator's object:
        ghosts whose last one (the grasp pose) lies within the ghost tolerance of a grasp pose
        of its object lead to a grasp it accepts; ghosts ending anywhere else contradict it."""
        c = self.config
        view, mine = self.view, self.object
        on = view.sphere_object(self._object_poses)
        sphere_on_mine, sphere_elsewhere = on is not None and on == mine, on is not None and on != mine
        ghosts = view.ghosts()
        if not ghosts or mine is None:
            return Cues(sphere_on_mine, sphere_elsewhere)
        gp, gq = _floats(ghosts[-1])
        for grasp in self._objects[mine].grasps:
            if self._within(gp, gq, _floats(grasp.keypoints[-1].pose), c.ghost_tolerance_m, c.ghost_tolerance_rad):
                break
        else:
            return Cues(sphere_on_mine, sphere_elsewhere, ghosts_elsewhere=True)
        return Cues(
            sphere_on_mine, sphere_elsewhere, True, False, _floats(ghosts[0]), f"{mine}/{grasp.id}", view.ghost_ids()[0]
        )

    def _hands_over(self, seen: _Seen, p: qm.Vec3, q: qm.Quat, target: Waypoint) -> bool:
        """Withhold input this decision? The evidence accumulator of the module docstring."""
        c = self.config
        cues, dt = self.cues, c.decision_period_s
        if cues.veto:
            self.evidence, self._handing_over = 0.0, False
            return False
        ref = cues.next_ghost if cues.next_ghost is not None else target
        applied, own = tuple(map(float, seen.applied)), tuple(map(float, seen.own))
        moving = max(abs(a - o) / s for a, o, s in zip(applied, own, self._speed)) > c.assist_threshold
        level = self.evidence * math.exp(-dt / c.evidence_leak_s)
        toward = False
        if moving:
            d0 = qm.pose_distance(p, q, ref[0], ref[1], c.w_rot)
            progress = [
                (d0 - qm.pose_distance(*qm.tau(p, q, u, dt), ref[0], ref[1], c.w_rot)) / (c.linear_speed * dt)
                for u in (applied, own)
            ]
            toward = bool(progress[0] >= c.handover_min_progress and progress[0] > progress[1])
            k = c.multiplier(cues.sphere_on_mine, cues.ghosts_to_mine and cues.next_ghost is not None)
            rate = c.evidence_rate * k if toward else -c.evidence_against * k
            level += rate * dt + c.evidence_noise * math.sqrt(dt) * float(self.rng.standard_normal())
        self.evidence = min(max(level, 0.0), c.evidence_max)
        if self._handing_over:
            self._handing_over = moving and self.evidence >= c.resume_threshold
        elif moving and toward and self.evidence >= c.handover_threshold:
            self._handing_over = True
            self.releases += 1
        if self._handing_over and cues.ghost_grasp not in (None, self.grasp):
            # Letting the arm follow the ghosts is accepting their grasp: carry on along it.
            assert self.object is not None  # it has keypoints: it follows a grasp of its object
            grasp = next(g for g in self._objects[self.object].grasps if f"{self.object}/{g.id}" == cues.ghost_grasp)
            self._use_grasp(grasp, cues.next_index)
        return self._handing_over
