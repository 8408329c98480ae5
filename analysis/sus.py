"""System Usability Scale scoring (Brooke 1996).

Ten 5-point items, 1 = strongly disagree ... 5 = strongly agree. The odd items are worded
positively and score ``response - 1``, the even items negatively and score ``5 - response``; the
ten contributions (0..4 each) are summed and multiplied by 2.5, giving 0..100.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from .design import LIKERT, SUS_ITEMS

__all__ = ["sus_score"]


def sus_score(responses: Mapping[str, int] | Sequence[int]) -> float:
    """SUS score of one answer sheet: ``{"sus1": r1, ..., "sus10": r10}`` or ``[r1, ..., r10]``."""
    if isinstance(responses, Mapping):
        missing = [item for item in SUS_ITEMS if item not in responses]
        if missing:
            raise ValueError(f"SUS sheet lacks item(s) {', '.join(missing)}")
        values = [responses[item] for item in SUS_ITEMS]
    else:
        values = list(responses)
        if len(values) != len(SUS_ITEMS):
            raise ValueError(f"a SUS sheet has {len(SUS_ITEMS)} responses, not {len(values)}")
    lo, hi = LIKERT
    total = 0
    for number, r in enumerate(values, start=1):
        if int(r) != r or not lo <= r <= hi:
            raise ValueError(f"SUS item sus{number}: response {r!r} is not an integer {lo}..{hi}")
        total += (r - 1) if number % 2 == 1 else (5 - r)
    return total * 2.5
