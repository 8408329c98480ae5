"""A fixed synthetic study for the analysis tests: the two tidy tables the recorder will write.

27 participants (9 per condition) x 4 rounds (alpha 0 first, then the other three in a seeded
order) x 4 objects, with built-in effects: completion effort falls with alpha, acceptance and
predictability rise with the visualization (goal+trajectory most), SUS a little. One object is
skipped after four failures, so not every row is a success.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

CONDITIONS = ("none", "goal", "goal+trajectory")
ALPHAS = (0.0, 0.25, 0.5, 0.99)
OBJECTS = ("A", "B", "C", "D")


def synthetic_study(seed: int = 11, per_condition: int = 9) -> tuple[pd.DataFrame, pd.DataFrame]:
    rng = np.random.default_rng(seed)
    trials, surveys = [], []
    vis_accept = {"none": 0.0, "goal": 6.0, "goal+trajectory": 25.0}
    vis_sus = {"none": 0.0, "goal": 2.0, "goal+trajectory": 10.0}
    vis_pred = {"none": 0.0, "goal": 0.1, "goal+trajectory": 1.0}
    number = 0
    for condition in CONDITIONS:
        for _ in range(per_condition):
            number += 1
            pid = f"P{number:02d}"
            person_effort = rng.normal(0, 15)
            person_accept = rng.normal(0, 8)
            person_sus = rng.normal(0, 10)
            person_pred = rng.normal(0, 0.5)
            order = [0.0] + list(rng.permutation(ALPHAS[1:]))
            for rnd, alpha in enumerate(order, start=1):
                for obj in OBJECTS:
                    failures = int(min(rng.poisson(0.4), 4))
                    success = failures < 4
                    effort = max(0.0, 90 - 45 * alpha + person_effort + rng.normal(0, 12))
                    accept = float(
                        np.clip(30 + vis_accept[condition] + 15 * alpha + person_accept + rng.normal(0, 8), 0, 100)
                    )
                    trials.append(
                        {
                            "participant": pid,
                            "condition": condition,
                            "round": rnd,
                            "alpha": alpha,
                            "object": obj,
                            "success": int(success),
                            "failures": failures,
                            "completion_effort": round(effort) if success else "",
                            "acceptance_pct": round(accept, 3) if success else "",
                            "time_to_grasp_s": round(float(rng.uniform(20, 80)), 2) if success else "",
                            "mode_switches": int(rng.integers(0, 12)),
                            "time_to_correct_goal_s": round(float(rng.uniform(1, 10)), 2) if rng.random() < 0.9 else "",
                        }
                    )
                usability = 60 + vis_sus[condition] + 8 * alpha + person_sus
                for i in range(1, 11):
                    level = 1 + 4 * usability / 100 if i % 2 else 5 - 4 * usability / 100
                    response = int(np.clip(round(level + rng.normal(0, 0.8)), 1, 5))
                    surveys.append(
                        {
                            "participant": pid,
                            "condition": condition,
                            "alpha": alpha,
                            "item": f"sus{i}",
                            "response": response,
                        }
                    )
                if alpha > 0:
                    latent = 2.3 + vis_pred[condition] + 0.3 * alpha + person_pred
                    for item in ("pred1", "pred2"):
                        response = int(np.clip(round(latent + rng.normal(0, 0.6)), 1, 5))
                        surveys.append(
                            {
                                "participant": pid,
                                "condition": condition,
                                "alpha": alpha,
                                "item": item,
                                "response": response,
                            }
                        )
    # one skipped object (four failures, no success) that the aggregation must leave out
    trials[5].update(success=0, failures=4, completion_effort="", acceptance_pct="", time_to_grasp_s="")
    return pd.DataFrame(trials), pd.DataFrame(surveys)


def write_study(directory: Path, trials: pd.DataFrame, surveys: pd.DataFrame) -> tuple[Path, Path]:
    t, s = directory / "trials.csv", directory / "surveys.csv"
    trials.to_csv(t, index=False)
    surveys.to_csv(s, index=False)
    return t, s
