"""The paper's protocol for one participant, derived from the study's seed alone (no I/O).

- **Condition** (between subjects): participants are taken in blocks of three, and each block
  holds every condition once in a seeded random order, so any multiple of three participants is
  exactly balanced (27 give 9 per condition) and a study stopped early is off by at most one.
- **Rounds** (within subjects): pure teleoperation (alpha 0) first, then 0.25, 0.5 and 0.99 in
  one of their 3! = 6 orders. Within each condition the orders are dealt in turn (one per block)
  from a seeded shuffle of the six, so every order appears as evenly as the count allows: with 9
  participants per condition each order once and three of them twice.
- **Objects**: every object once per round, in a random order of the participant's own seed.
- **Seeds**: each participant's seed comes from the study seed and the participant's index, so
  a study is reproducible from (study seed, participant index) and any participant can be
  re-run alone.
"""

from __future__ import annotations

import itertools
import random
from dataclasses import dataclass

from common.messages import Condition

__all__ = [
    "CONDITIONS",
    "STUDY_ALPHAS",
    "ASSISTED",
    "TRIAL_IDS_PER_PARTICIPANT",
    "Round",
    "ParticipantPlan",
    "plan_participant",
    "plan_study",
]

CONDITIONS: tuple[Condition, ...] = ("none", "goal", "goal+trajectory")
#: The paper's controllers: alpha 0 (pure teleoperation, always first) and three levels of assistance.
ASSISTED = (0.25, 0.5, 0.99)
STUDY_ALPHAS = (0.0,) + ASSISTED
ORDERS = tuple(itertools.permutations(ASSISTED))
#: Trial ids a participant may use (16 trials of at most 4 attempts, each run again after at most
#: 5 rig faults, take at most 384); up to 999 participants stay well within a trial id's range.
TRIAL_IDS_PER_PARTICIPANT = 10_000


@dataclass(frozen=True)
class Round:
    """One round: its index (0 is the teleoperation baseline), alpha, and the object order."""

    index: int
    alpha: float
    objects: tuple[str, ...]


@dataclass(frozen=True)
class ParticipantPlan:
    """Everything the protocol fixes for one participant."""

    participant: str
    index: int
    condition: Condition
    seed: int
    study_seed: int
    rounds: tuple[Round, ...]

    @property
    def alphas(self) -> list[float]:
        return [r.alpha for r in self.rounds]

    def trials(self) -> list[tuple[Round, str]]:
        """(round, object) in the order they are run."""
        return [(r, obj) for r in self.rounds for obj in r.objects]

    @property
    def first_trial_id(self) -> int:
        """Where this participant's trial ids begin: (index + 1) * ``TRIAL_IDS_PER_PARTICIPANT``,
        so they are the same whichever rig runs the participant and after whom."""
        return (self.index + 1) * TRIAL_IDS_PER_PARTICIPANT


def participant_id(index: int) -> str:
    """P01, P02, ... (index from 0)."""
    return f"P{index + 1:02d}"


def _condition(study_seed: int, index: int) -> Condition:
    block = list(CONDITIONS)
    random.Random(f"condition/{study_seed}/{index // 3}").shuffle(block)
    return block[index % 3]


def _order(study_seed: int, index: int, condition: str) -> tuple[float, ...]:
    # The k-th participant of this condition: count the earlier ones (a block holds one of each).
    k = index // 3
    orders = list(ORDERS)
    random.Random(f"orders/{study_seed}/{condition}").shuffle(orders)
    return orders[k % len(orders)]


def plan_participant(
    study_seed: int, index: int, objects: tuple[str, ...] = ("A", "B", "C", "D"), participant: str | None = None
) -> ParticipantPlan:
    """The plan of the ``index``-th participant (0-based) of the study with ``study_seed``."""
    if index < 0:
        raise ValueError(f"participant index: {index} is negative")
    if not objects:
        raise ValueError("objects: at least one object is needed")
    condition = _condition(study_seed, index)
    seed = random.Random(f"seed/{study_seed}/{index}").randrange(2**31)
    rng = random.Random(seed)
    alphas = (0.0,) + _order(study_seed, index, condition)
    rounds = []
    for i, alpha in enumerate(alphas):
        order = list(objects)
        rng.shuffle(order)
        rounds.append(Round(i, alpha, tuple(order)))
    return ParticipantPlan(participant or participant_id(index), index, condition, seed, study_seed, tuple(rounds))


def plan_study(
    study_seed: int, participants: int, objects: tuple[str, ...] = ("A", "B", "C", "D")
) -> list[ParticipantPlan]:
    """Plans of participants 0 .. participants-1."""
    return [plan_participant(study_seed, i, objects) for i in range(participants)]
