"""The rig's cores wired in one process: the same chain as the zenoh lockstep protocol, with no
network in between, for fast and deterministic batch simulation (pilot studies, regression,
the manipulation check).

Per tick k: RobotState k -> simulated operator answers it (UserCommand) -> inference observes it
(Belief) -> arbiter blends (RobotCommand, AssistPlan) -> simulator steps. The operator sees the
AssistPlan of the previous tick, as it would over the wire.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import msgspec

from common.messages import AssistPlan, Scene
from rig.measures import MAX_FAILURES, TrialLog, TrialMeasures
from services.arbiter.arbiter import Arbiter
from services.arbiter.config import ArbiterConfig
from services.inference.config import InferenceConfig
from services.inference.estimator import GoalEstimator
from services.input.simulated import OperatorConfig, SimulatedOperator
from services.robot_sim.config import SimConfig
from services.robot_sim.sim import ArmSim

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


def run_trial(scene: Scene, settings: TrialSettings, trial_id: int = 1) -> TrialMeasures:
    """Run one grasp of ``settings.object`` to success or to the protocol's failure limit."""
    sim = ArmSim(scene, settings.sim)
    operator = SimulatedOperator(scene, settings.operator, seed=settings.seed)
    estimator = GoalEstimator(scene, settings.inference)
    arbiter = Arbiter(scene, dataclasses.replace(settings.arbiter, alpha=settings.alpha))
    log = TrialLog(settings.object, settings.alpha, settings.seed)
    max_ticks = int(settings.max_attempt_s / sim.dt)
    seq = 0
    while log.failures < MAX_FAILURES and not log.done:
        state = sim.reset(trial_id)
        estimator.reset(trial_id)
        arbiter.reset(trial_id)
        operator.instruct(settings.object, settings.condition)
        plan: AssistPlan | None = None
        failures_before = log.failures
        for _ in range(max_ticks):
            seq += 1
            state = msgspec.structs.replace(state, seq=seq)
            log.on_state(state)
            user = msgspec.structs.replace(operator.command(state, plan), seq=seq)
            log.on_user(user)
            belief = estimator.observe(user, state)
            log.on_belief(belief)
            command, plan = arbiter.step(state, user, belief)
            result = sim.step(command)
            state = result.state
            for event in result.events:
                log.on_grasp(event)
            if log.done or log.failures > failures_before:
                break
        else:
            log.failures += 1  # the attempt ran out of time: a failed grasp
    return log.measures()
