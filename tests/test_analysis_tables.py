"""Input validation (clear errors naming the file, line, column and value) and the degenerate
data sets the analysis must describe rather than crash on."""

from __future__ import annotations

import pandas as pd
import pytest

from analysis import AnalysisError, analyze, load
from tests.analysis_synth import synthetic_study, write_study


@pytest.fixture
def tables():
    return synthetic_study()


def _load(tmp_path, trials, surveys):
    return load(*write_study(tmp_path, trials, surveys))


def _error(tmp_path, trials, surveys) -> str:
    with pytest.raises(AnalysisError) as e:
        _load(tmp_path, trials, surveys)
    return str(e.value)


def test_missing_column_is_named(tmp_path, tables):
    trials, surveys = tables
    msg = _error(tmp_path, trials.drop(columns="acceptance_pct"), surveys)
    assert "trials.csv" in msg and "missing column 'acceptance_pct'" in msg
    msg = _error(tmp_path, trials, surveys.drop(columns=["item", "response"]))
    assert "surveys.csv" in msg and "missing columns 'item', 'response'" in msg


def test_unknown_condition_is_named_with_its_line(tmp_path, tables):
    trials, surveys = tables
    trials.loc[3, "condition"] = "Goal"
    msg = _error(tmp_path, trials, surveys)
    assert (
        "trials.csv line 5, column 'condition': 'Goal' is not a known condition (none | goal | goal+trajectory)" in msg
    )
    trials, surveys = synthetic_study()
    surveys.loc[0, "condition"] = "trajectory"
    assert "surveys.csv line 2, column 'condition': 'trajectory'" in _error(tmp_path, trials, surveys)


@pytest.mark.parametrize(
    "column, value, expected",
    [
        ("alpha", "0.3", "column 'alpha': '0.3' is not one of the design's alphas (0, 0.25, 0.5, 0.99)"),
        ("success", "maybe", "column 'success': 'maybe' is not 1/0 or true/false"),
        ("failures", "-1", "column 'failures': '-1' is not an integer >= 0"),
        ("acceptance_pct", "120", "column 'acceptance_pct': '120' is not a number between 0 and 100"),
        ("completion_effort", "", "column 'completion_effort': empty, but a successful grasp's row needs a value"),
        ("round", "first", "column 'round': 'first' is not an integer >= 0"),
    ],
)
def test_bad_trial_values(tmp_path, tables, column, value, expected):
    trials, surveys = tables
    trials[column] = trials[column].astype(object)
    trials.loc[0, column] = value
    msg = _error(tmp_path, trials, surveys)
    assert "trials.csv line 2, " + expected in msg, msg


def test_design_errors(tmp_path, tables):
    trials, surveys = tables
    t = trials.copy()
    t.loc[t["participant"] == "P01", "condition"] = "goal"  # now P01 is also in the survey as none
    t.loc[0, "condition"] = "none"
    assert "participant P01 has rows in conditions goal and none" in _error(tmp_path, t, surveys)
    t = pd.concat([trials, trials.iloc[[0]]], ignore_index=True)
    assert "participant P01 round 1 object A appears twice (lines 2, 434)" in _error(tmp_path, t, surveys)
    t = trials[trials["condition"] != "goal"]
    s = surveys[surveys["condition"] != "goal"]
    assert "no participant in condition 'goal'; the analysis compares all three" in _error(tmp_path, t, s)
    t = trials.copy()
    t.loc[(t["participant"] == "P02") & (t["round"] == 2), "alpha"] = 0.0
    assert "participant P02 has alpha 0 in rounds 1, 2" in _error(tmp_path, t, surveys)


def test_survey_errors(tmp_path, tables):
    trials, surveys = tables
    s = surveys.copy()
    s.loc[0, "item"] = "sus11"
    assert "column 'item': 'sus11' is not a known item" in _error(tmp_path, trials, s)
    s = surveys.copy()
    s.loc[0, "response"] = 7
    assert "surveys.csv line 2, column 'response': '7' is not an integer 1..5" in _error(tmp_path, trials, s)
    s = surveys.drop(index=3)  # P01's sus4 at alpha 0
    assert "participant P01 at alpha 0 lacks item sus4" in _error(tmp_path, trials, s)
    s = pd.concat(
        [
            surveys,
            pd.DataFrame([{"participant": "P01", "condition": "none", "alpha": 0.0, "item": "pred1", "response": 3}]),
        ],
        ignore_index=True,
    )
    assert "item 'pred1' at alpha 0; the predictability items are asked only after rounds with alpha > 0" in _error(
        tmp_path, trials, s
    )
    s = surveys.copy()
    s.loc[s["participant"] == "P01", "condition"] = "goal"
    assert "participant P01 is in condition 'goal' here but 'none' in" in _error(tmp_path, trials, s)
    s = surveys.copy()
    s.loc[0, "participant"] = "P99"
    assert "participant P99 has no rows in" in _error(tmp_path, trials, s)
    t = trials[~((trials["participant"] == "P03") & (trials["alpha"] == 0.25))]
    assert "participant P03 has no round with alpha 0.25 in" in _error(tmp_path, t, surveys)


def test_files_that_are_not_tables(tmp_path):
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(AnalysisError, match="empty file"):
        load(tmp_path / "empty.csv", tmp_path / "empty.csv")
    with pytest.raises(AnalysisError, match="no such file"):
        load(tmp_path / "absent.csv", tmp_path / "absent.csv")


def test_a_round_without_success_leaves_that_participant_out_of_effort_and_acceptance(tmp_path, tables):
    trials, surveys = tables
    rows = (trials["participant"] == "P01") & (trials["alpha"] == 0.5)
    trials = trials.astype({c: object for c in ("completion_effort", "acceptance_pct", "time_to_grasp_s")})
    trials.loc[rows, ["success", "failures", "completion_effort", "acceptance_pct", "time_to_grasp_s"]] = [
        0,
        4,
        "",
        "",
        "",
    ]
    results = analyze(_load(tmp_path, trials, surveys))
    for name in ("completion_effort", "acceptance"):
        m = results["measures"][name]
        assert m["dropped"] == [{"participant": "P01", "condition": "none", "missing_alphas": [0.5]}]
        assert m["anova"]["controller"]["df2"] == 3 * 23
    assert results["measures"]["sus"]["dropped"] == []
    assert any("P01 (none) left out: no value at alpha 0.5" in n for n in results["notes"])


def test_a_condition_with_one_participant_is_reported_not_raised(tmp_path, tables):
    trials, surveys = tables
    keep = lambda df: df[(df["condition"] != "goal") | (df["participant"] == "P10")]  # noqa: E731
    results = analyze(_load(tmp_path, keep(trials), keep(surveys)))
    for m in results["measures"].values():
        assert m["anova"] is None
        assert m["note"] == (
            "condition 'goal' has 1 participant with complete data (P10); each condition needs at least 2"
        )
    assert results["failures"]["note"] == (
        "condition 'goal' has 1 participant with complete data (P10); each condition needs at least 2"
    )
    assert results["cronbach"]["alpha"] is not None


def test_zero_variance_is_reported_not_raised(tmp_path, tables):
    trials, surveys = tables
    surveys["response"] = 3
    trials["failures"] = 0
    trials["success"] = 1
    trials = trials.astype({"completion_effort": object, "acceptance_pct": object, "time_to_grasp_s": object})
    trials.loc[5, ["completion_effort", "acceptance_pct", "time_to_grasp_s"]] = [50, 50.0, 30.0]
    results = analyze(_load(tmp_path, trials, surveys))
    assert results["measures"]["sus"]["note"] == "every value is 50; there is no variance to analyse"
    assert results["measures"]["predictability"]["note"].endswith("every value is 3; there is no variance to analyse")
    assert results["failures"]["F"] is None and "every participant has 0" in results["failures"]["note"]
    assert results["cronbach"]["alpha"] is None and "same response on every sheet" in results["cronbach"]["note"]
    assert results["measures"]["acceptance"]["anova"]["visualization"]["F"] is not None


def test_no_variance_across_controllers_leaves_the_within_effects_undefined(tmp_path, tables):
    trials, surveys = tables
    # each participant's effort the same in every round: no within-participant variance at all
    per_person = trials.groupby("participant")["completion_effort"].transform(
        lambda s: pd.to_numeric(s, errors="coerce").mean()
    )
    trials = trials.astype({"completion_effort": object})
    ok = trials["success"] == 1
    trials.loc[ok, "completion_effort"] = per_person[ok].round(6)
    m = analyze(_load(tmp_path, trials, surveys))["measures"]["completion_effort"]
    assert m["anova"]["visualization"]["F"] is not None
    assert m["anova"]["controller"]["F"] is None and "F is undefined" in m["anova"]["controller"]["note"]
    assert not m["dunnett"]["controller"]["run"] and "undefined" in m["dunnett"]["controller"]["reason"]


def test_recorder_columns_are_accepted_and_incomplete_trials_named(tmp_path, tables):
    """services.recorder.tables writes true/false booleans, measures on failed grasps too, and extra
    columns (grasp, complete, ...)."""
    trials, surveys = tables
    trials = trials.astype({"completion_effort": object, "acceptance_pct": object})
    trials["success"] = trials["success"].map({1: "true", 0: "false"})
    trials.loc[5, ["completion_effort", "acceptance_pct"]] = [37, 12.5]  # a failed grasp's numbers: ignored
    trials["grasp"] = ""
    trials["complete"] = "true"
    trials.loc[7, "complete"] = "false"
    results = analyze(_load(tmp_path, trials, surveys))
    assert results["input"]["incomplete_trials"] == [{"participant": "P01", "round": 2, "object": "D"}]
    assert (
        "1 trial recorded incompletely (complete = false), kept in the analysis: P01 round 2 object D"
        in results["notes"]
    )
    reference = analyze(_load(tmp_path, *synthetic_study()))
    assert results["measures"]["acceptance"]["anova"] == reference["measures"]["acceptance"]["anova"]
