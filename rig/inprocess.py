"""The rig's cores wired in one process: the same chain as the zenoh lockstep protocol, with no
network in between, for fast and deterministic batch simulation (pilot studies, regression,
the manipulation check, ``rig study --inprocess``).

Per tick k: RobotState k -> the viz bridge's core (IntentHolograms) follows it -> simulated
operator answers it (UserCommand) -> inference observes it (Belief) -> arbiter blends
(RobotCommand, AssistPlan) -> the viz core turns the plan into holograms -> simulator steps ->
its grasp events go to the viz core too. Every change the viz core returns is wrapped in a
HologramScene exactly as ``services/viz_bridge/node.py`` publishes it and applied to the
operator's headset view at once, and a keyframe every 1 / ``keyframe_hz`` s of message time, as
the node sends; each attempt opens with the trial_start event the orchestrator would send, with
the trial's condition, and the trial ends with its trial_end (or skip). So the operator answering
state k sees the holograms of the plan for state k - 1, as the lockstep rig's operator does (it
waits for them: services/input/node.py), and never the plan itself; each attempt begins at the
simulator's reset into it, with the attempt's own operator seed, as on the rig. Deterministic:
no threads, no clocks but the simulator's; and equal, trial for trial, to the multi-process
lockstep rig (tests/test_determinism.py).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import msgspec

from common.measures import MAX_FAILURES, TrialLog, TrialMeasures
from common.messages import Hologram, Scene, TrialEvent
from services.arbiter.arbiter import Arbiter
from services.arbiter.config import ArbiterConfig
from services.inference.config import InferenceConfig
from services.inference.estimator import GoalEstimator
from services.input.simulated import OperatorConfig, SimulatedOperator, attempt_seed
from services.robot_sim.config import SimConfig
from services.robot_sim.sim import ArmSim
from services.viz_bridge.config import VizConfig
from services.viz_bridge.holograms import IntentHolograms

__all__ = ["TrialSettings", "TrialRun", "run_trial", "run_attempts"]


@dataclass(frozen=True)
class TrialSettings:
    """One trial's set-up. ``max_attempt_s``: sim time one attempt may take before it counts as
    a failed grasp (the operator gave up); 60 s is several times a typical teleoperated grasp.
    ``seed``: the participant's (or the trial's) seed, from which each attempt's operator seed
    follows with ``round``, the object and the attempt (``attempt_seed``), as on the rig."""

    object: str
    alpha: float = 0.0
    seed: int = 0
    condition: str = "none"
    max_attempt_s: float = 60.0
    round: int = 0
    sim: SimConfig = field(default_factory=SimConfig)
    inference: InferenceConfig = field(default_factory=InferenceConfig)
    arbiter: ArbiterConfig = field(default_factory=ArbiterConfig)
    operator: OperatorConfig = field(default_factory=OperatorConfig)
    viz: VizConfig | None = None  # None: VizConfig(condition=condition)


@dataclass(frozen=True)
class TrialRun:
    """A trial's measures, the trial ids its attempts had, and the simulated seconds it took."""

    measures: TrialMeasures
    trial_ids: tuple[int, ...]
    sim_s: float = 0.0


def run_trial(scene: Scene, settings: TrialSettings, trial_id: int = 1) -> TrialMeasures:
    """Run one grasp of ``settings.object`` to success or to the protocol's failure limit."""
    return run_attempts(scene, settings, trial_id).measures


def run_attempts(scene: Scene, settings: TrialSettings, first_id: int = 1) -> TrialRun:
    """``run_trial``, with the trial ids of its attempts (``first_id``, ``first_id + 1``, ...).

    Each attempt: the simulator resets into its trial id, the cores are told of it as the
    orchestrator's trial_start tells them (the operator with the attempt's seed, to begin at the
    reset state), and the loop runs until the attempt's grasp succeeds or fails or its time runs
    out (``TrialLog``'s rules, as the orchestrator applies them: a grasp event is taken before the
    state after it)."""
    sim = ArmSim(scene, settings.sim)
    operator = SimulatedOperator(scene, settings.operator, seed=settings.seed)
    estimator = GoalEstimator(scene, settings.inference)
    arbiter = Arbiter(scene, dataclasses.replace(settings.arbiter, alpha=settings.alpha))
    viz = IntentHolograms(scene, settings.viz or VizConfig(condition=settings.condition))
    headset = _Headset(viz, operator)
    log = TrialLog(settings.object, settings.alpha, settings.seed, max_attempt_s=settings.max_attempt_s)
    ids: list[int] = []
    seq = 0
    event: dict[str, Any] = dict(
        round=settings.round,
        object=settings.object,
        alpha=settings.alpha,
        condition=settings.condition,
        seed=settings.seed,
    )
    while log.failures < MAX_FAILURES and not log.done:
        trial_id = first_id + len(ids)
        ids.append(trial_id)
        start = TrialEvent(kind="trial_start", trial_id=trial_id, attempt=log.failures, **event)
        estimator.reset(trial_id)
        arbiter.reset(trial_id)
        operator.instruct(
            settings.object,
            settings.condition,
            trial_id=trial_id,
            seed=attempt_seed(settings.seed, settings.round, settings.object, log.failures),
        )
        headset.show(viz.on_trial(start), sim.state.stamp_ns)
        state = sim.reset(trial_id)
        while True:
            seq += 1
            state = msgspec.structs.replace(state, seq=seq)
            log.on_state(state)
            if log.attempt_over(trial_id):
                break  # ran out of time
            headset.show(viz.on_state(state), state.stamp_ns)
            user = msgspec.structs.replace(operator.command(state), seq=seq)
            log.on_user(user)
            belief = estimator.observe(user, state)
            log.on_belief(belief)
            command, plan = arbiter.step(state, user, belief)
            headset.show(viz.on_plan(plan), state.stamp_ns)
            result = sim.step(command)
            state = result.state
            for grasp in result.events:
                log.on_grasp(grasp)
                headset.show(viz.on_grasp(grasp), state.stamp_ns)
            if log.done or log.attempt_over(trial_id):
                break
    end = TrialEvent(
        kind="trial_end" if log.done else "skip", trial_id=ids[-1], attempt=log.failures, success=log.done, **event
    )
    headset.show(viz.on_trial(end), state.stamp_ns)
    return TrialRun(log.measures(), tuple(ids), sim.time_ns * 1e-9)


class _Headset:
    """The viz bridge node's publishing, in process: each input's changes as one HologramScene,
    and a keyframe every 1 / keyframe_hz s of message time, applied to the operator's view."""

    def __init__(self, viz: IntentHolograms, operator: SimulatedOperator) -> None:
        self.viz, self.operator = viz, operator
        self.period_ns = int(1e9 / viz.config.keyframe_hz)
        self.next_keyframe_ns: int | None = None

    def show(self, items: list[Hologram], stamp_ns: int) -> None:
        if items:
            self.operator.see(msgspec.structs.replace(self.viz.changes(items), stamp_ns=stamp_ns))
        if (
            self.next_keyframe_ns is None
            or stamp_ns >= self.next_keyframe_ns
            or stamp_ns < self.next_keyframe_ns - self.period_ns
        ):
            self.operator.see(msgspec.structs.replace(self.viz.keyframe(), stamp_ns=stamp_ns))
            self.next_keyframe_ns = stamp_ns + self.period_ns
