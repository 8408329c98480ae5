"""The simulated operator's own model as a goal estimator: the best any estimator can do on the
operator family (bench/inference_quality.py), a reference row, not something the rig can run.

The simulated operator (services/input/simulated.py) draws its object's grasp uniformly, then
every decision period picks an action by ``SimulatedOperator.action_probabilities`` toward its
next keypoint, as it saw the arm ``reaction_delay_s`` earlier. The oracle knows all of that but
the grasp: for every grasp of the scene it replays the approach's states through a copy of the
operator heading for that grasp, forced to press what the real operator pressed, and adds up
log p(recorded decision | that grasp). The posterior over objects (uniform over objects, then
over each object's grasps, exactly how the operator draws) is then exact for this operator:
calibrated by construction, and as sharp as the evidence allows. Where even it puts a wrong
object above 0.5, the approach is ambiguous to anyone watching the same commands.

Exact at alpha 0 (the operator family): with assistance, the operator's hand-over decisions
draw noise the oracle does not know, so it has no row on the recorded family.

A decision the hypothesis cannot produce (the real operator closed the gripper where the
hypothesis would move, or the other way round) gets probability ``IMPOSSIBLE``, not 0, so that
one odd decision does not end a hypothesis for good.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np

from common.geometry import pose_arrays
from common.messages import RobotState, Scene
from services.input.simulated import OperatorConfig, SimulatedOperator

__all__ = ["CLOSE", "LoggedOperator", "hypotheses", "oracle_probabilities"]

#: A decision is (action index 0-11, its speed fraction), (CLOSE, 0) for closing the gripper, or
#: None for one that pressed nothing (a hand-over).
CLOSE = -1
Decision = tuple[int, float] | None
IMPOSSIBLE = 1e-6
#: How far a decision's speed fraction may be from the hypothesis's and still be its.
SPEED_TOLERANCE = 1e-6


class LoggedOperator(SimulatedOperator):
    """The simulated operator, keeping each decision as (stamp_ns, (action, speed fraction) |
    (CLOSE, 0) | None) in ``decisions`` (cleared when an attempt begins)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.decisions: list[tuple[int, Decision]] = []

    def _begin(self, instruction) -> None:
        super()._begin(instruction)
        self.decisions = []

    def _decide(self, t: int) -> None:
        self._taken: tuple[int, float] | None = None
        super()._decide(t)
        self.decisions.append((t, (CLOSE, 0.0) if self.phase == "closing" else self._taken))

    def _take(self, action: int, fractions: np.ndarray, t: int) -> None:
        self._taken = (action, float(fractions[action]))
        super()._take(action, fractions, t)


class _Hypothesis(SimulatedOperator):
    """The operator heading for one given grasp, pressing what it is told, scoring each decision."""

    def __init__(
        self, scene: Scene, config: OperatorConfig, object_id: str, grasp_index: int, observed: dict[int, Decision]
    ) -> None:
        super().__init__(scene, config, seed=0)
        self.instruct(object_id)
        self._use_grasp(self._objects[object_id].grasps[grasp_index], 0)
        self.observed, self.log_likelihood = observed, 0.0
        self.impossible = 0  # decisions this grasp could not have made

    def _decide(self, t: int) -> None:
        if t not in self.observed:  # the operator made no decision then (it was closing)
            return
        seen = self.observed[t]
        super()._decide(t)
        if self.phase == "closing" and (seen is None or seen[0] != CLOSE):
            # this grasp would close here, the operator did not: go on as it did
            self._impossible()
            self.phase, self.attempts = "reaching", self.attempts - 1
            if seen is not None:
                p, q = pose_arrays(self._seen[0].pose)
                self._press(seen, self.action_probabilities(p, q, self._keypoints[self.keypoint_index]), t)

    def _choose(self, p: Sequence[float], q: Sequence[float], target, t: int) -> None:
        seen = self.observed.get(t)
        if seen is None or seen[0] == CLOSE:  # it closed (or let go) where this would move
            self._impossible()
            self._action = None
            return
        self._press(seen, self.action_probabilities(p, q, target), t)

    def _impossible(self) -> None:
        self.impossible += 1
        self.log_likelihood += np.log(IMPOSSIBLE)

    def _press(self, seen: tuple[int, float], rule: tuple[np.ndarray, np.ndarray], t: int) -> None:
        """Score the operator's (action, speed) under this grasp's rule, then press it. The speed
        is a function of the distance left (OperatorConfig.fine_horizon_s): one that differs
        from this grasp's says the operator heads elsewhere."""
        (action, fraction), (prob, fractions) = seen, rule
        self.log_likelihood += float(np.log(max(prob[action], 1e-300)))
        if abs(fractions[action] - fraction) > SPEED_TOLERANCE:
            self._impossible()
        fractions = fractions.copy()
        fractions[action] = fraction
        self._take(action, fractions, t)


def hypotheses(
    scene: Scene, states: list[RobotState], decisions: list[tuple[int, Decision]], config: OperatorConfig | None = None
) -> Iterator[tuple[list[_Hypothesis], np.ndarray]]:
    """Every grasp's hypothesis (scene order) and the log prior of each, advanced through
    ``states`` one at a time: yields after each state."""
    config = config or OperatorConfig()
    observed = dict(decisions)
    hyps = [_Hypothesis(scene, config, obj.id, k, observed) for obj in scene.objects for k in range(len(obj.grasps))]
    log_prior = np.array([-np.log(len(scene.objects) * len(obj.grasps)) for obj in scene.objects for _ in obj.grasps])
    for state in states:
        for hyp in hyps:
            hyp.command(state)
        yield hyps, log_prior


def oracle_probabilities(
    scene: Scene, states: list[RobotState], decisions: list[tuple[int, Decision]], config: OperatorConfig | None = None
) -> np.ndarray:
    """(T, G) object probabilities after each of ``states`` (the states the operator answered,
    in order) given its ``decisions`` (LoggedOperator.decisions of that approach)."""
    goal_of = np.array([g for g, obj in enumerate(scene.objects) for _ in obj.grasps])
    out = np.empty((len(states), len(scene.objects)))
    for t, (hyps, log_prior) in enumerate(hypotheses(scene, states, decisions, config)):
        joint = log_prior + np.array([h.log_likelihood for h in hyps])
        z = np.exp(joint - joint.max())
        out[t] = np.bincount(goal_of, weights=z, minlength=len(scene.objects)) / z.sum()
    return out
