"""Parameter recovery of ``rig fit`` (rig/fit.py), small: two simulated participants drawn from a
known population (bench/fit_recovery.py's TRUTH), run through the protocol on the multi-process
rig (``rig study --population``, objects A only) and recorded by the real recorder; then fitted
from the recordings alone. Study seed 4 makes them one goal+trajectory and one goal participant.

Tolerances: the timing within 4 SE of the truth (its SE is the feasible set's SD: the truth lies
within sqrt(3) SE of the estimate when it is in the set); every other parameter within 3 SE on the
log scale it is fitted on (and within a factor 2, so that a wide SE cannot hide a wrong estimate).
The larger run's table (bias, RMSE, coverage) is in docs/fit.md.
"""

from __future__ import annotations

import math
import tomllib

import pytest

from bench.fit_recovery import TRUTH, record_study
from rig.__main__ import main as rig_main
from rig.fit import main_fit
from services.input.population_file import load_population

#: The study and the fit take about 25 + 10 s of CPU; the timeout leaves room for a loaded machine.
pytestmark = pytest.mark.timeout(600)

STUDY_SEED = 4  # P01 goal+trajectory, P02 goal (services/study/protocol.py's assignment)


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    out = tmp_path_factory.mktemp("fit_recovery")
    recordings = record_study(out, participants=2, objects="A", study_seed=STUDY_SEED, rigs=2)
    fits = main_fit([str(recordings)], str(out / "population.toml"), workers=2)
    return fits, out / "population.toml"


def test_the_fit_recovers_the_simulated_participants_parameters(fitted):
    fits, _ = fitted
    assert [f.condition for f in fits] == ["goal+trajectory", "goal"]
    for f in fits:
        truth = TRUTH.draw(f.seed)
        assert f.not_identified == [], f.name
        assert f.mismatches == 0, f"{f.name}: the fitted model does not reproduce every tick"
        assert f.unexplained_changes == 0, f.name
        for name, est in f.estimates.items():
            true, se = getattr(truth, name), f.se[name]
            assert se > 0, (f.name, name)
            if name in ("decision_period_s", "reaction_delay_s"):
                assert abs(est - true) <= 4 * se, (f.name, name, true, est, se)
            else:
                assert abs(math.log(est / true)) <= 3 * se / est, (f.name, name, true, est, se)
                assert 0.5 <= est / true <= 2.0, (f.name, name, true, est, se)


def test_a_wrong_condition_label_is_detectable_in_the_likelihood(fitted):
    fits, _ = fitted
    trajectory = next(f for f in fits if f.condition == "goal+trajectory")
    # Refitted under "none" (the display removed: the null model) it explains far less.
    assert trajectory.labels["goal+trajectory"] > trajectory.labels["none"] + 10.0, trajectory.labels
    for f in fits:  # the null model is nested in the fitted one: never better
        assert f.log_likelihood >= f.null_log_likelihood - 1e-6, (f.name, f.labels)


def test_rig_fit_writes_a_population_file_rig_power_can_read(fitted):
    fits, path = fitted
    population = load_population(path)
    assert {"beta", "decision_period_s", "reaction_delay_s", "switch_cost", "evidence_rate"} <= set(
        population.distributions
    )
    doc = tomllib.loads(path.read_text())
    assert [p["name"] for p in doc["participants"]] == [f.name for f in fits]
    assert all(set(p["se"]) == set(p["estimates"]) for p in doc["participants"])
    assert doc["fit"]["log_likelihood_per_tick"] > doc["fit"]["null_log_likelihood_per_tick"]
    assert "evidence_against" in doc["fit"]["not_identified"]  # reported as kept at its default
    # A participant of the population drawn from the file has the fitted median beta's order.
    assert (
        0.5 * population.beta.median
        < population.draw(0).beta
        < 2.0 * population.beta.median * math.exp(3 * population.beta.sigma)
    )


def test_rig_fit_names_a_recording_it_cannot_read(tmp_path, capsys):
    missing = tmp_path / "participant-P09.mcap"
    assert rig_main(["fit", str(missing), "--out", str(tmp_path / "p.toml")]) == 2
    assert str(missing) in capsys.readouterr().err
    not_mcap = tmp_path / "notes.mcap"
    not_mcap.write_text("not an MCAP file")
    assert rig_main(["fit", str(not_mcap), "--out", str(tmp_path / "p.toml")]) == 2
    assert str(not_mcap) in capsys.readouterr().err
    assert not (tmp_path / "p.toml").exists()
