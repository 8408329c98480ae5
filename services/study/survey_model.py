"""The simulated participant's survey answers: a stated, simple MODEL that exercises the survey
pipeline (recording, tables, SUS scoring, the statistics). It is not a finding and must never be
read as one: usability and predictability are what people report, and only people can.

The model, per round, from that round's trials (``TrialMeasures.as_dict`` rows):
- *predictability*: the share of the round's input ticks the operator left to the assistance
  (its acceptance, 0-100 %) maps to 1..5 (``1 + 4 * acceptance / 100``), plus one step of seeded
  noise; an operator who let the robot move more is modelled as having found it predictable.
- *usability* (SUS): every item answered toward "good" by how the round went (the share of
  objects grasped without failure), around the neutral 3, with seeded noise per item.
"""

from __future__ import annotations

import random

from services.study.surveys import PREDICTABILITY_ITEMS, SUS_ITEMS

__all__ = ["simulated_answers", "round_answers"]


def _likert(x: float) -> int:
    return int(min(5, max(1, round(x))))


def simulated_answers(alpha: float, trials: list[dict], rng: random.Random) -> dict[str, int]:
    """Item -> response for one round (see the module docstring for the model)."""
    done = [t for t in trials if t.get("success")]
    clean = sum(1 for t in done if t.get("failures", 0) == 0) / max(1, len(trials))
    answers: dict[str, int] = {}
    for i, (item, _) in enumerate(SUS_ITEMS, start=1):
        good = 3.0 + 1.5 * (clean - 0.5) * 2 + rng.gauss(0.0, 0.7)  # 1.5 .. 4.5 before noise
        answers[item] = _likert(good if i % 2 == 1 else 6.0 - good)  # even items are worded negatively
    if alpha > 0.0:
        acceptance = sum(t.get("acceptance_pct", 0.0) for t in done) / max(1, len(done))
        for item, _ in PREDICTABILITY_ITEMS:
            answers[item] = _likert(1.0 + 4.0 * acceptance / 100.0 + rng.gauss(0.0, 0.6))
    return answers


def round_answers(participant_seed: int, round_index: int, alpha: float, trials: list[dict]) -> dict[str, int]:
    """The simulated participant's answers after one round: seeded by the participant and the
    round alone, so a resumed session, another rig and the in-process study answer alike."""
    return simulated_answers(alpha, trials, random.Random(f"survey/{participant_seed}/{round_index}"))
