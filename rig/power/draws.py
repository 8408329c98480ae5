"""Studies drawn from the pool: which pool participants make up study i of size N.

A study of N participants (a multiple of three, N / 3 per condition, as the protocol balances
them) takes N / 3 participants of each condition's pool, drawn with replacement: the pool stands
for the population (a bootstrap), so each study's participants are independent draws from the
pool's distribution, and statsmodels' analytic power at the pool's own effect size is what the
draws must reproduce (rig/power/analytic.py). Study i of size N is a function of (seed, N, i)
alone, whatever else runs, so a resumed or distributed run draws the same studies.
"""

from __future__ import annotations

import numpy as np

from rig.power.pool import PoolKey
from services.study.protocol import CONDITIONS

__all__ = ["study_members"]

#: Keeps the draws' streams apart from every other use of the same integers as seeds.
_STREAM = 0x90_3E12


def study_members(seed: int, participants: int, study: int, per_condition: int) -> list[PoolKey]:
    """The pool participants of study ``study`` of size ``participants``, condition by condition."""
    if participants % 3 or participants <= 0:
        raise ValueError(f"participants: {participants} must be a positive multiple of 3 (N / 3 per condition)")
    rng = np.random.default_rng([_STREAM, seed, participants, study])
    n = participants // 3
    return [PoolKey(c, int(j)) for c in CONDITIONS for j in rng.integers(per_condition, size=n)]
