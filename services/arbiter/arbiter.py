"""The arbiter core: one RobotState, the latest UserCommand and Belief in; the blended
RobotCommand and the AssistPlan out. No I/O, so the node, the batch simulation and the tests
step the same object.

Per step:
- u_h is the user's twist, or zero when the user command is missing or older than
  ``user_timeout_s`` (message time, against the state's stamp). Gripper requests come from the
  user alone and each UserCommand's request is forwarded once: a tick that reuses the same
  command (no newer input yet) sends ``none``, so a single press never closes twice.
- Fallback to pure teleoperation (u* = u_h, no u_r) when inference's liveliness token is gone,
  no belief has arrived, or the belief is older than ``belief_timeout_s``; the plan says why.
- Otherwise the assistive controller plans. With a target, u* = alpha u_r + (1 - alpha) u_h.
  Without one (no goal above the threshold, or an object already held) u_h passes through, or
  is scaled by (1 - alpha) with ``literal_blend`` (the paper's formula with u_r = 0).
- A RobotState whose trial_id differs from the previous state's (the simulator was reset into
  another trial) restarts the plan, like ``reset``: a missed or late TrialEvent cannot carry
  keypoint progress from one trial into the next.
- Every twist that leaves is finite and within the speed limits, whatever arrived: a
  non-finite twist becomes zero, and the linear and angular parts are clipped to their limits.
"""

from __future__ import annotations

import math

from common.messages import AssistPlan, Belief, GripperRequest, Message, RobotCommand, RobotState, Scene, UserCommand
from services.arbiter.assist import AssistDecision, AssistiveController
from services.arbiter.blend import Twist6, blend
from services.arbiter.config import ArbiterConfig

__all__ = ["Arbiter", "FALLBACK_REASONS"]

_ZERO: Twist6 = (0.0,) * 6

#: Why assistance can be off, as written in AssistPlan.fallback_reason.
FALLBACK_REASONS = ("inference_gone", "no_belief", "belief_stale")


class _MessageAge:
    """Age, in message time, of the latest message of one stream.

    Normally now - stamp. A stamp ahead of the state being answered comes from another clock
    (a live source stamping wall time, or a message from before a simulator reset); such a
    message is aged from the state stamp at which it was first seen, so a source that goes
    quiet still turns stale instead of looking fresh forever."""

    def __init__(self) -> None:
        self._key: tuple[int, int] | None = None
        self._first_seen_ns = 0

    def age_ns(self, msg: Message, now_ns: int) -> int:
        key = (msg.seq, msg.stamp_ns)
        if key != self._key or now_ns < self._first_seen_ns:
            self._key, self._first_seen_ns = key, now_ns
        if msg.stamp_ns <= now_ns:
            return now_ns - msg.stamp_ns
        return now_ns - self._first_seen_ns


class Arbiter:
    """Blends the assistive controller's u_r with the user's u_h (paper, "Blending")."""

    def __init__(self, scene: Scene, config: ArbiterConfig | None = None) -> None:
        self._config = config or ArbiterConfig()
        self._alpha = self._config.alpha
        self.controller = AssistiveController(scene, self._config)
        # The decision for the last (state, belief) pair; the epoch bumps on every plan reset.
        self._plan_for: tuple[RobotState, Belief, int] | None = None
        self._plan: AssistDecision | None = None
        self._plan_epoch = 0
        self.trial_id = 0
        self.last_decision: AssistDecision | None = None
        self._last_user: UserCommand | None = None  # whose gripper request was already forwarded
        self._state_trial: int | None = None  # trial_id of the last state seen
        self._user_age = _MessageAge()
        self._belief_age = _MessageAge()
        # (first index, speed limit, a squared norm below which a part is surely within it: 1e-9
        # under limit^2, far more than the few ulps by which _safe's exact test can differ)
        self._parts = tuple(
            (lo, limit, limit * limit * (1.0 - 1e-9))
            for lo, limit in ((0, self._config.linear_speed), (3, self._config.angular_speed))
        )

    @property
    def config(self) -> ArbiterConfig:
        return self._config

    @property
    def alpha(self) -> float:
        """The arbitration factor in use (the config's until ``set_alpha``)."""
        return self._alpha

    def set_alpha(self, alpha: float) -> None:
        """Set the arbitration factor for the coming steps (per round of the study)."""
        if not (
            isinstance(alpha, (int, float))
            and not isinstance(alpha, bool)
            and math.isfinite(alpha)
            and 0.0 <= alpha <= 1.0
        ):
            raise ValueError(f"alpha: {alpha!r} is outside [0, 1]")
        self._alpha = float(alpha)

    def reset(self, trial_id: int = 0) -> None:
        """Start trial ``trial_id``: the assistant forgets its target and keypoint progress."""
        self.trial_id = int(trial_id)
        self.reset_plan()
        self._user_age = _MessageAge()
        self._belief_age = _MessageAge()

    def reset_plan(self) -> None:
        """Forget the target and keypoint progress (a successful grasp ends the plan)."""
        self.controller.reset()
        self.last_decision = None
        self._plan_epoch += 1

    # --- one step ---
    def prepare(self, state: RobotState, belief: Belief | None, inference_alive: bool = True) -> str | None:
        """Compute (and keep) the assistant's decision for ``state`` and ``belief`` ahead of
        the next ``step``: the node calls it when a belief arrives, so that a user command
        arriving next is answered with a blend alone (the latency path). Returns the target
        goal that decision assists toward (None: no assistance)."""
        if self._fallback_reason(belief, state.stamp_ns, inference_alive) is None:
            decision = self._decide(state, belief)
            return decision.target_goal if decision else None
        return None

    def _decide(self, state: RobotState, belief: Belief | None) -> AssistDecision | None:
        """controller.plan for (state, belief), computed once per pair of message objects: u_r
        depends on the gripper pose and the belief only, not on the user's command. Identity,
        not seq, is the key: messages built in process all carry seq 0."""
        if state.held_object is not None or belief is None:
            return None
        held = self._plan_for
        if held is None or held[0] is not state or held[1] is not belief or held[2] != self._plan_epoch:
            self._plan_for = (state, belief, self._plan_epoch)
            self._plan = self.controller.plan(belief, state.gripper_pose)
        return self._plan

    def step(
        self, state: RobotState, user: UserCommand | None, belief: Belief | None, inference_alive: bool = True
    ) -> tuple[RobotCommand, AssistPlan]:
        """The command answering ``state`` and the plan behind it."""
        c = self._config
        now = state.stamp_ns
        if state.trial_id != self._state_trial:
            # The simulator was reset into another trial: whatever the trial events said (or
            # if one was missed), the plan starts over with the simulator's trial.
            if self._state_trial is not None:
                self.trial_id = state.trial_id
                self.reset_plan()
            self._state_trial = state.trial_id
        u_h, gripper = self._user_input(user, now)
        reason = self._fallback_reason(belief, now, inference_alive)
        decision = self._decide(state, belief) if reason is None else None
        self.last_decision = decision

        u_r = None
        u_star: tuple[float, ...]
        if decision is not None:
            u_r = self._safe(decision.u_r)
            u_star = blend(u_r, u_h, self._alpha)
        elif reason is None and c.literal_blend:
            rest = 1.0 - self._alpha
            u_star = tuple(rest * x for x in u_h)
        else:
            u_star = u_h
        u_star = self._safe(u_star)

        command = RobotCommand(
            twist=u_star,
            gripper=gripper,
            state_seq=state.seq,
            user_seq=user.seq if user is not None else 0,
            alpha=self._alpha,
            stamp_ns=now,
        )
        plan = AssistPlan(
            target_goal=decision.target_goal if decision else None,
            grasp_ids=list(decision.grasp_ids) if decision else [],
            grasp_distribution=[min(1.0, max(0.0, w)) for w in decision.grasp_distribution] if decision else [],
            most_likely_grasp=decision.most_likely_grasp if decision else None,
            remaining_keypoints=list(decision.remaining_keypoints) if decision else [],
            u_r=u_r,
            u_h=u_h,
            u_star=u_star,
            alpha=self._alpha,
            fallback=reason is not None,
            fallback_reason=reason,
            trial_id=self.trial_id,
            state_seq=state.seq,
            stamp_ns=now,
        )
        return command, plan

    def _user_input(self, user: UserCommand | None, now: int) -> tuple[Twist6, GripperRequest]:
        """u_h (sanitized) and the gripper request to forward."""
        if user is None:
            return _ZERO, "none"
        first_time = user is not self._last_user and user != self._last_user
        self._last_user = user
        if self._user_age.age_ns(user, now) > self._config.user_timeout_s * 1e9:
            return _ZERO, "none"
        return self._safe(user.twist), (user.gripper if first_time else "none")

    def _fallback_reason(self, belief: Belief | None, now: int, inference_alive: bool) -> str | None:
        if not inference_alive:
            return "inference_gone"
        if belief is None:
            return "no_belief"
        if self._belief_age.age_ns(belief, now) > self._config.belief_timeout_s * 1e9:
            return "belief_stale"
        return None

    def _safe(self, u: object) -> Twist6:
        """A twist that is finite and within the speed limits, as six floats: non-finite or
        malformed input becomes zero (it carries no usable direction); each part is clipped to
        its limit, keeping its direction. Plain floats: six numbers are cheaper without numpy."""
        try:
            vals = [float(x) for x in u]  # type: ignore[attr-defined]  # u is anything: TypeError below
        except (TypeError, ValueError):
            return _ZERO
        if len(vals) != 6 or not all(map(math.isfinite, vals)):
            return _ZERO
        for lo, limit, clear in self._parts:
            x, y, z = vals[lo : lo + 3]
            if x * x + y * y + z * z < clear:
                continue  # well inside the limit: the exact test below would keep it too
            m = max(abs(x), abs(y), abs(z))
            if m > 0.0:
                unit = [x / m, y / m, z / m]  # scaled first so the norm cannot overflow
                n = math.sqrt(sum(v * v for v in unit))
                if m * n > limit:
                    vals[lo : lo + 3] = [v * (limit / n) for v in unit]
        return tuple(vals)  # type: ignore[return-value]
