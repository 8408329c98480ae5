"""The rig's cores wired in one process: the same chain as the zenoh lockstep protocol, with no
network in between, for fast and deterministic batch simulation (pilot studies, regression,
the manipulation check).

Per tick k: RobotState k -> the viz bridge's core (IntentHolograms) follows it -> simulated
operator answers it (UserCommand) -> inference observes it (Belief) -> arbiter blends
(RobotCommand, AssistPlan) -> the viz core turns the plan into holograms -> simulator steps ->
its grasp events go to the viz core too. Every change the viz core returns is wrapped in a
HologramScene exactly as ``services/viz_bridge/node.py`` publishes it and applied to the
operator's headset view at once, and a keyframe every 1 / ``keyframe_hz`` s of message time, as
the node sends; each attempt opens with the trial_start event the orchestrator would send, with
the trial's condition, and the trial ends with its trial_end (or skip). So the operator sees the
holograms of the previous tick's plan, as it would over the wire, and never the plan itself.
Deterministic: one seeded operator, no threads, no clocks but the simulator's.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import msgspec

from common.messages import Hologram, Scene, TrialEvent
from rig.measures import MAX_FAILURES, TrialLog, TrialMeasures
from services.arbiter.arbiter import Arbiter
from services.arbiter.config import ArbiterConfig
from services.inference.config import InferenceConfig
from services.inference.estimator import GoalEstimator
from services.input.simulated import OperatorConfig, SimulatedOperator
from services.robot_sim.config import SimConfig
from services.robot_sim.sim import ArmSim
from services.viz_bridge.config import VizConfig
from services.viz_bridge.holograms import IntentHolograms

__all__ = ["TrialSettings", "run_trial"]


@dataclass(frozen=True)
class TrialSettings:
    """One trial's set-up. ``max_attempt_s``: sim time one attempt may take before it counts as
    a failed grasp (the operator gave up); 60 s is several times a typical teleoperated grasp."""

    object: str
    alpha: float = 0.0
    seed: int = 0
    condition: str = "none"
    max_attempt_s: float = 60.0
    sim: SimConfig = field(default_factory=SimConfig)
    inference: InferenceConfig = field(default_factory=InferenceConfig)
    arbiter: ArbiterConfig = field(default_factory=ArbiterConfig)
    operator: OperatorConfig = field(default_factory=OperatorConfig)
    viz: VizConfig | None = None  # None: VizConfig(condition=condition)


def run_trial(scene: Scene, settings: TrialSettings, trial_id: int = 1) -> TrialMeasures:
    """Run one grasp of ``settings.object`` to success or to the protocol's failure limit."""
    sim = ArmSim(scene, settings.sim)
    operator = SimulatedOperator(scene, settings.operator, seed=settings.seed)
    estimator = GoalEstimator(scene, settings.inference)
    arbiter = Arbiter(scene, dataclasses.replace(settings.arbiter, alpha=settings.alpha))
    viz = IntentHolograms(scene, settings.viz or VizConfig(condition=settings.condition))
    headset = _Headset(viz, operator)
    log = TrialLog(settings.object, settings.alpha, settings.seed)
    max_ticks = int(settings.max_attempt_s / sim.dt)
    seq = 0
    event = dict(trial_id=trial_id, object=settings.object, alpha=settings.alpha, condition=settings.condition)
    while log.failures < MAX_FAILURES and not log.done:
        state = sim.reset(trial_id)
        estimator.reset(trial_id)
        arbiter.reset(trial_id)
        operator.instruct(settings.object, settings.condition)
        headset.show(viz.on_trial(TrialEvent(kind="trial_start", attempt=log.failures, **event)), state.stamp_ns)
        failures_before = log.failures
        for _ in range(max_ticks):
            seq += 1
            state = msgspec.structs.replace(state, seq=seq)
            log.on_state(state)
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
            if log.done or log.failures > failures_before:
                break
        else:
            log.failures += 1  # the attempt ran out of time: a failed grasp
    end = "trial_end" if log.done else "skip"
    headset.show(viz.on_trial(TrialEvent(kind=end, attempt=log.failures, success=log.done, **event)), state.stamp_ns)
    return log.measures()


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
        if self.next_keyframe_ns is None or stamp_ns >= self.next_keyframe_ns or stamp_ns < self.next_keyframe_ns - self.period_ns:
            self.operator.see(msgspec.structs.replace(self.viz.keyframe(), stamp_ns=stamp_ns))
            self.next_keyframe_ns = stamp_ns + self.period_ns
