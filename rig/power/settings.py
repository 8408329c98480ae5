"""What a power run is, with each default and its range (``rig power``'s flags)."""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass, field

from common.config import check_ranges
from services.input.population import FITTED, Population
from services.input.population_file import load_population, population_document

__all__ = ["PowerSettings"]


@dataclass(frozen=True)
class PowerSettings:
    """``participants``: the study sizes N (multiples of 3: N / 3 per condition), default the
    paper's 27 and its neighbours 9, 18, 36. ``studies`` (500) simulated studies per N.
    ``alpha_level`` (0.05): the significance level; at most the analysis' own 0.05, at which it
    decides to run a post hoc test. ``pool`` (60) simulated participants per condition, each run
    once (rig/power/pool.py): the cost of a run is mostly theirs (about 6 core-s each), and the
    power's interval narrows as the pool grows. ``seed`` (0): of the pool's participants and of
    the draws. ``objects``, ``max_attempt_s``: the protocol's, as ``rig study``'s flags.
    ``population``: a population file (``rig fit``'s), or None for the fitted default."""

    participants: tuple[int, ...] = (9, 18, 27, 36)
    studies: int = 500
    alpha_level: float = 0.05
    pool: int = 60
    seed: int = 0
    objects: tuple[str, ...] = ("A", "B", "C", "D")
    max_attempt_s: float = 60.0
    population: str | None = None
    _people: Population = field(default=FITTED, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_ranges(
            self,
            {
                "studies": (1, 100_000),
                "alpha_level": (1e-6, 0.05),
                "pool": (1, 100_000),
                "max_attempt_s": (1.0, 3600.0),
            },
        )
        bad = [n for n in self.participants if n <= 0 or n % 3]
        if bad or not self.participants:
            raise ValueError(
                f"participants: {bad or 'none'}: each N must be a positive multiple of 3 (N / 3 per condition)"
            )
        if not self.objects:
            raise ValueError("objects: at least one object per round")
        if self.population is not None:
            object.__setattr__(self, "_people", load_population(self.population))

    @property
    def people(self) -> Population:
        return self._people

    def fingerprint(self) -> dict:
        """What the results depend on (the cache's key): the population by its content."""
        doc = {
            k: v
            for k, v in asdict(self).items()
            if k not in ("_people", "population", "alpha_level", "studies", "participants")
        }
        doc["population"] = hashlib.sha256(repr(population_document(self.people)).encode()).hexdigest()[:16]
        return doc
