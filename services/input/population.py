"""A population of simulated participants: each draws its skill parameters from distributions
fitted to the paper's alpha = 0 baseline, and nothing else.

A participant is an ``OperatorConfig`` whose

- ``beta`` (Boltzmann rationality: the operator's noise; a lower beta presses more wrong or
  roundabout directions) is lognormal with median and log-SD **fitted** so that the simulated
  alpha = 0 completion effort matches the paper's No-assistance baseline, M = 88.77, SD = 35.85
  user actions per successful grasp (Brooks & Szafir, "Analysis and Results": the Dunnett test's
  alpha = 0 baseline);
- ``decision_period_s`` (how often it changes its mind) is lognormal, median 0.15 s, log-SD 0.2
  (about 0.10-0.22 s for 95 % of participants), and ``reaction_delay_s`` lognormal, median
  0.25 s, log-SD 0.2 (0.17-0.37 s, the range of visuo-motor reaction times): **chosen, not
  fitted**. Two numbers (M, SD) identify two free parameters; these two spread the
  population in ways people differ and are held fixed so that the fit is well posed.

Every other parameter, including the hand-over model's (``OperatorConfig``), is the default:
the hand-over is what the visualizations must earn, so it is not fitted to any cell of the
paper. Every other cell of the paper (alpha 0.25 / 0.5 / 0.99, acceptance of assistance by
condition) is a prediction: ``bench/fit_population.py`` prints them beside the paper's values.

The measure: completion effort counts discrete user actions (``common/measures.py``: a new unit
action, a mode switch, a gripper press) over every attempt on the object; a participant's value
is the mean over its four alpha = 0 grasps (objects A-D), and the SD is across participants,
the unit of the paper's mixed ANOVA (F(3, 72)). It cannot be the SD across single grasps: a
single operator's grasps alone already vary by about 40 % of the mean at this effort.

The fitted constants below were produced by::

    .venv/bin/python bench/fit_population.py --seed 0

(``FIT`` records its output; ``tests/test_input_population.py`` re-runs a few participants.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from services.input.operator_config import OperatorConfig

__all__ = ["Lognormal", "Population", "FITTED", "FIT", "draw", "PAPER_BASELINE", "participant_seed"]

#: The paper's alpha = 0 completion effort (No assistance): M, SD (user actions per successful grasp).
PAPER_BASELINE = (88.77, 35.85)

#: Keeps participants' random streams apart from every other use of the same integer seed.
_STREAM = 0x5C_9A27


@dataclass(frozen=True)
class Lognormal:
    """median * exp(sigma * z), z ~ N(0, 1), clipped to [lo, hi] (a plausible human range)."""

    median: float
    sigma: float
    lo: float
    hi: float

    def __post_init__(self) -> None:
        if not (0.0 < self.lo <= self.median <= self.hi and 0.0 <= self.sigma <= 3.0):
            raise ValueError(
                f"lognormal: median {self.median} must lie in [lo {self.lo}, hi {self.hi}] "
                f"and sigma {self.sigma} in [0, 3]"
            )

    def at(self, z: float) -> float:
        return float(min(max(self.median * math.exp(self.sigma * z), self.lo), self.hi))


@dataclass(frozen=True)
class Population:
    """The distributions of the skill parameters; the rest of OperatorConfig is ``base``."""

    beta: Lognormal
    decision_period_s: Lognormal = Lognormal(0.15, 0.2, 0.06, 0.5)
    reaction_delay_s: Lognormal = Lognormal(0.25, 0.2, 0.1, 0.8)
    base: OperatorConfig = OperatorConfig()
    #: Further varying parameters (OperatorConfig field, distribution), e.g. from ``rig fit``:
    #: each takes the next standard normal, so the first three parameters' draws never change.
    more: tuple[tuple[str, Lognormal], ...] = ()

    def __post_init__(self) -> None:
        fields = set(OperatorConfig.__dataclass_fields__)
        for name, _ in self.more:
            if name not in fields or name in ("beta", "decision_period_s", "reaction_delay_s"):
                raise ValueError(
                    f"population parameter {name!r}: not a further OperatorConfig field "
                    f"(one of {', '.join(sorted(fields - {'beta', 'decision_period_s', 'reaction_delay_s'}))})"
                )

    @property
    def distributions(self) -> dict[str, Lognormal]:
        """Every varying parameter's distribution, in the order of the participant's normals."""
        return {
            "beta": self.beta,
            "decision_period_s": self.decision_period_s,
            "reaction_delay_s": self.reaction_delay_s,
            **dict(self.more),
        }

    def normals(self, seed: int) -> np.ndarray:
        """The participant's standard normals, one per varying parameter (``distributions``'
        order). A Generator's normals come in sequence, so the first three are the same for any
        number of parameters: a population with more varying parameters keeps its participants'
        beta, decision period and reaction delay."""
        return np.random.default_rng([_STREAM, int(seed)]).standard_normal(len(self.distributions))

    def config(self, z: np.ndarray) -> OperatorConfig:
        return replace(
            self.base, **{name: dist.at(float(z[i])) for i, (name, dist) in enumerate(self.distributions.items())}
        )

    def draw(self, seed: int) -> OperatorConfig:
        """Participant ``seed``: the same seed always gives the same participant."""
        return self.config(self.normals(seed))

    def with_beta(self, median: float, sigma: float) -> "Population":
        return replace(self, beta=replace(self.beta, median=median, sigma=sigma))


# --- the fit (bench/fit_population.py --seed 0; see the module docstring) -------------------

#: beta's fitted lognormal (the search's surrogate, 20 participants: M 88.5, SD 36.0).
FITTED = Population(beta=Lognormal(median=1.98, sigma=0.14, lo=0.5, hi=50.0))

#: What the fit printed: the target, what the fitted population achieved at alpha = 0 (the same
#: 20 participants at their exact betas, 4 grasps each), and the participants the test re-runs.
FIT: dict = {
    "command": ".venv/bin/python bench/fit_population.py --seed 0",
    "target": PAPER_BASELINE,
    "achieved": (88.20, 38.64),
    "participants": 20,
    "check": {"ids": [0, 1, 2], "effort": [90.25, 49.0, 56.75]},
}


def draw(seed: int, population: Population = FITTED) -> OperatorConfig:
    """One participant's OperatorConfig from the fitted population."""
    return population.draw(seed)


def participant_seed(participant: int, object_index: int) -> int:
    """The operator seed of a participant's grasp of the ``object_index``-th object (the same at
    every alpha: within-subjects, as in the paper)."""
    return 1000 * int(participant) + int(object_index)
