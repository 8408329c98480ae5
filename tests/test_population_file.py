"""Population files: what `rig fit` writes, `rig power` reads; a file of the default draws the
default's participants, and a bad file names its field."""

from __future__ import annotations

import pytest

from services.input.population import FITTED, Lognormal, Population
from services.input.population_file import PopulationFileError, load_population, write_population


def test_the_default_population_round_trips_through_a_file_to_the_same_participants(tmp_path):
    path = tmp_path / "population.toml"
    write_population(path, FITTED, fit={"note": "kept for people, ignored by the loader"})
    loaded = load_population(path)
    assert loaded == FITTED
    assert [loaded.draw(s) for s in range(20)] == [FITTED.draw(s) for s in range(20)]


def test_more_varying_parameters_keep_the_first_three_draws_and_vary_the_rest(tmp_path):
    more = Population(beta=FITTED.beta, more=(("switch_cost", Lognormal(0.3, 0.5, 0.01, 5.0)),))
    path = tmp_path / "p.toml"
    write_population(path, more)
    loaded = load_population(path)
    assert loaded == more
    for s in range(10):
        a, b = loaded.draw(s), FITTED.draw(s)
        assert (a.beta, a.decision_period_s, a.reaction_delay_s) == (b.beta, b.decision_period_s, b.reaction_delay_s)
    assert len({loaded.draw(s).switch_cost for s in range(10)}) == 10


@pytest.mark.parametrize(
    "text, says",
    [
        ("", "no [parameters.NAME]"),
        ("[parameters.gain]\nmedian = 1.0\nsigma = 0.1\nlo = 0.5\nhi = 2.0\n", "gain]: not an OperatorConfig field"),
        ("[parameters.beta]\nmedian = 1.0\nsigma = 0.1\n", "needs the numbers lo, hi"),
        ("[parameters.beta]\nmedian = 9.0\nsigma = 0.1\nlo = 0.5\nhi = 2.0\n", "must lie in"),
        ('[parameters.beta]\ndistribution = "normal"\nmedian = 1.0\nsigma = 0.1\nlo = 0.5\nhi = 2.0\n', "lognormal"),
        ("[parameters.beta]\nmedian = 1.0\nsigma = 0.1\nlo = 0.5\nhi = 2.0\n[fixed]\nbeta = 3.0\n", "both varying"),
        ("[parameters.beta]\nmedian = 1.0\nsigma = 0.1\nlo = 0.5\nhi = 2.0\n[fixed]\nconfirm_s = -1.0\n", "confirm_s"),
    ],
)
def test_a_bad_file_names_the_field(tmp_path, text, says):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(PopulationFileError, match=says.replace("[", r"\[").replace("]", r"\]")):
        load_population(path)


def test_a_fixed_first_parameter_is_a_point_mass(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text(
        "[parameters.beta]\nmedian = 2.0\nsigma = 0.1\nlo = 0.5\nhi = 9.0\n[fixed]\nreaction_delay_s = 0.3\n"
    )
    loaded = load_population(path)
    assert {loaded.draw(s).reaction_delay_s for s in range(5)} == {0.3}
    assert loaded.decision_period_s == FITTED.decision_period_s
