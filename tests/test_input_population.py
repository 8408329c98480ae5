"""The simulated participant population: seeded, reproducible draws within plausible ranges, and
fitted constants that still reproduce the paper's alpha = 0 completion effort."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.scene import load_scene
from rig.inprocess import TrialSettings, run_trial
from services.input.operator_config import OperatorConfig
from services.input.population import FIT, FITTED, PAPER_BASELINE, Lognormal, Population, draw, participant_seed

SCENE = load_scene()


def test_draws_are_seeded_reproducible_and_differ_between_participants():
    a, b = draw(7), draw(7)
    assert a == b and isinstance(a, OperatorConfig)
    others = [draw(s) for s in range(30)]
    assert len({(c.beta, c.decision_period_s, c.reaction_delay_s) for c in others}) == 30
    # Only the skill parameters vary; everything else is the default operator's.
    default = OperatorConfig()
    for c in others:
        assert c.handover_threshold == default.handover_threshold and c.goal_gain == default.goal_gain


def test_parameters_stay_in_their_ranges_and_follow_their_distributions():
    configs = [draw(s) for s in range(400)]
    for name, dist in (
        ("beta", FITTED.beta),
        ("decision_period_s", FITTED.decision_period_s),
        ("reaction_delay_s", FITTED.reaction_delay_s),
    ):
        values = np.array([getattr(c, name) for c in configs])
        assert np.all((values >= dist.lo) & (values <= dist.hi)), name
        logs = np.log(values)
        assert np.median(values) == pytest.approx(dist.median, rel=0.08), name
        assert np.std(logs) == pytest.approx(dist.sigma, abs=0.03 + 0.15 * dist.sigma), name


def test_a_bad_distribution_is_refused():
    with pytest.raises(ValueError, match="lognormal"):
        Lognormal(median=5.0, sigma=0.1, lo=0.5, hi=2.0)
    assert Lognormal(2.0, 0.0, 0.5, 50.0).at(3.0) == 2.0
    assert Population(beta=Lognormal(2.0, 1.0, 1.0, 3.0)).config(np.array([9.0, 0.0, 0.0])).beta == 3.0


def test_the_recorded_fit_matches_the_paper_within_its_stated_tolerance():
    """The fit's own check (FIT, printed by bench/fit_population.py): alpha-0 effort mean within
    5 % and SD within 15 % of the paper's M = 88.77, SD = 35.85."""
    m, sd = FIT["achieved"]
    assert FIT["target"] == PAPER_BASELINE == (88.77, 35.85)
    assert abs(m - 88.77) <= 0.05 * 88.77 and abs(sd - 35.85) <= 0.15 * 35.85


@pytest.mark.timeout(300)
def test_the_fitted_constants_still_reproduce_the_recorded_participants():
    """Re-run the participants whose alpha-0 effort the fit recorded (4 grasps each, in process):
    each within 10 % of the record, so a change elsewhere that moves the baseline (robot_sim,
    the operator) says the population must be re-fitted (the command is in population.py)."""
    objects = [o.id for o in SCENE.objects]
    for pid, recorded in zip(FIT["check"]["ids"], FIT["check"]["effort"]):
        efforts = [
            run_trial(SCENE, TrialSettings(obj, 0.0, participant_seed(pid, k), "none", operator=draw(pid)))
            for k, obj in enumerate(objects)
        ]
        assert all(m.success for m in efforts)
        mean = float(np.mean([m.completion_effort for m in efforts]))
        print(f"participant {pid}: {mean:.2f} (recorded {recorded})")
        assert math.isclose(mean, recorded, rel_tol=0.10), (pid, mean, recorded)
