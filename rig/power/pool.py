"""The pool: simulated participants run once per condition, from which every study is drawn.

Running every simulated study afresh costs a study's participants each time (500 studies of
N = 36 would be 18,000 participant sessions, about 30 core-hours). Instead ``pool`` participants
per condition each run the whole protocol once, with the in-process study engine
(``rig.inprocess_study.run_participant``: the rig's cores, the same trials the multi-process rig
gives), and a study of N draws N / 3 of each condition's pool (``rig.power.draws``).

Pool participant (condition c, j) is an independent person: its seed is that of participant
3 j + c of a study with the power run's seed (``plan_participant``), its operator that seed's draw
from the population, its object orders its own; its round order is the j-th of the six orders of
the assisted rounds (every order as often as the pool size allows, as the protocol deals them).
A pool entry is a function of (seed, condition, j, population, objects, max attempt) alone, so
it is the same on any worker, and one entry is one task.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from common.messages import Condition
from services.input.population import Population
from services.recorder.tables import trial_row
from services.study.protocol import CONDITIONS, ORDERS, ParticipantPlan, Round, plan_participant

__all__ = ["PoolEntry", "PoolKey", "pool_keys", "pool_plan", "run_pool_entry"]


@dataclass(frozen=True, order=True)
class PoolKey:
    """One pool participant: its condition and its index within that condition's pool."""

    condition: Condition
    index: int

    @property
    def name(self) -> str:
        return f"{CONDITIONS.index(self.condition)}-{self.index:04d}"


@dataclass(frozen=True)
class PoolEntry:
    """What a pool participant did: its rows of the study's two tables (``trials.csv`` and
    ``surveys.csv`` columns as the recorder's table writers give them), participant column unset."""

    key: PoolKey
    trials: tuple[dict[str, str], ...]
    answers: tuple[dict, ...]
    sim_s: float

    def as_json(self) -> dict:
        return {
            "condition": self.key.condition,
            "index": self.key.index,
            "trials": list(self.trials),
            "answers": list(self.answers),
            "sim_s": self.sim_s,
        }

    @staticmethod
    def from_json(doc: dict) -> "PoolEntry":
        return PoolEntry(
            PoolKey(doc["condition"], int(doc["index"])),
            tuple(doc["trials"]),
            tuple(doc["answers"]),
            float(doc["sim_s"]),
        )


def pool_keys(per_condition: int) -> list[PoolKey]:
    """Every pool participant, the first of each condition first (so a cut-short pool stays balanced)."""
    return [PoolKey(c, j) for j in range(per_condition) for c in CONDITIONS]


def pool_plan(seed: int, key: PoolKey, objects: tuple[str, ...]) -> ParticipantPlan:
    """The protocol of pool participant ``key`` (module docstring)."""
    base = plan_participant(seed, 3 * key.index + CONDITIONS.index(key.condition), objects)
    alphas = (0.0,) + ORDERS[key.index % len(ORDERS)]
    rounds = tuple(Round(i, a, base.rounds[i].objects) for i, a in enumerate(alphas))
    return replace(base, participant=key.name, condition=key.condition, rounds=rounds)


def run_pool_entry(
    seed: int, key: PoolKey, population: Population, objects: tuple[str, ...], max_attempt_s: float
) -> PoolEntry:
    """Run pool participant ``key`` through the whole protocol in this process (a Dask task)."""
    from rig.inprocess_study import run_participant  # the rig's cores: imported where the task runs

    plan = pool_plan(seed, key, objects)
    trials, answers, sim_s = run_participant(plan, max_attempt_s, people=population)
    return PoolEntry(key, tuple(trial_row(t) for t in trials), tuple(answers), sim_s)
