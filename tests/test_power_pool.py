"""rig power's pool and draws: a pool participant is exactly the participant a fresh simulated
study would run (the in-process engine, the same tables), studies are drawn reproducibly, and the
results kept in --out let a run resume and refuse other settings."""

from __future__ import annotations

import io
import json

import pytest

from rig.inprocess_study import run_participant
from rig.power.cache import CacheMismatch, ResultCache
from rig.power.draws import study_members
from rig.power.interval import power_interval, wilson
from rig.power.pool import PoolKey, pool_keys, pool_plan, run_pool_entry
from rig.power.settings import PowerSettings
from services.input.population import FITTED, Lognormal, Population
from services.recorder.tables import trial_row, write_surveys
from services.study.protocol import CONDITIONS, ORDERS


def _csv(rows) -> str:
    out = io.StringIO()
    write_surveys(out, rows)
    return out.getvalue()


@pytest.mark.timeout(300)
def test_a_pool_participant_is_the_fresh_participant_of_its_plan_in_its_condition():
    """The pool's rows are the in-process study's own for the same plan; its condition, its own
    seed and the population's draw decide it, and another population gives another operator."""
    key = PoolKey("goal+trajectory", 1)
    entry = run_pool_entry(5, key, FITTED, ("A",), 60.0)
    plan = pool_plan(5, key, ("A",))
    assert plan.condition == "goal+trajectory" and plan.alphas == [0.0, *ORDERS[1]]
    trials, answers, sim_s = run_participant(plan, 60.0, people=FITTED)
    assert list(entry.trials) == [trial_row(t) for t in trials]
    assert _csv(entry.answers) == _csv(answers) and entry.sim_s == sim_s
    assert {r["condition"] for r in entry.trials} == {"goal+trajectory"}
    # Participants of the pool are different people: other seeds, each condition its own.
    seeds = {pool_plan(5, k, ("A",)).seed for k in pool_keys(4)}
    assert len(seeds) == 12
    skilled = Population(beta=Lognormal(6.0, 0.0, 0.5, 50.0))
    other = run_pool_entry(5, key, skilled, ("A",), 60.0)
    assert [r["completion_effort"] for r in other.trials] != [r["completion_effort"] for r in entry.trials]


def test_studies_are_drawn_per_condition_reproducibly_and_independently_of_each_other():
    a = study_members(3, 12, 7, per_condition=10)
    assert a == study_members(3, 12, 7, per_condition=10)
    assert [k.condition for k in a] == [c for c in CONDITIONS for _ in range(4)]
    assert all(0 <= k.index < 10 for k in a)
    others = [study_members(3, 12, i, per_condition=10) for i in range(30)]
    assert len({tuple(m) for m in others}) == 30
    # With replacement: over many studies some draw a pool participant twice (a bootstrap).
    assert any(len(set(m)) < len(m) for m in others)
    with pytest.raises(ValueError, match="multiple of 3"):
        study_members(3, 10, 0, per_condition=10)


def test_the_interval_holds_the_studies_error_and_grows_with_the_pools():
    hits = [True] * 60 + [False] * 40
    # Each study drew pool participants whose own share of hits differs a lot: a pool effect.
    members = [[PoolKey(c, i % 2) for c in CONDITIONS for _ in range(2)] for i in range(100)]
    hits_by_member = [i % 2 == 0 for i in range(100)]
    lo, hi = wilson(60, 100)
    plain = power_interval(hits, [[PoolKey(c, i % 7) for c in CONDITIONS for _ in range(2)] for i in range(100)], 50)
    assert plain.power == 0.6 and plain.lo <= lo + 1e-9 and plain.hi >= hi - 1e-9
    pooled = power_interval(hits_by_member, members, 2)
    assert pooled.pool_se > 0.1 and pooled.hi - pooled.lo > 2 * (hi - lo)


def test_results_are_kept_line_by_line_a_torn_line_is_dropped_and_other_settings_refused(tmp_path):
    settings = PowerSettings(pool=3, objects=("A",)).fingerprint()
    cache = ResultCache(tmp_path, settings)
    cache.append("studies.jsonl", {"participants": 6, "study": 0, "outcome": {}})
    with open(tmp_path / "studies.jsonl", "ab") as f:
        f.write(b'{"participants": 6, "stu')  # killed mid-line
    again = ResultCache(tmp_path, PowerSettings(pool=3, objects=("A",), studies=9, participants=(6,)).fingerprint())
    assert list(again.read("studies.jsonl")) == [{"participants": 6, "study": 0, "outcome": {}}]
    again.append("studies.jsonl", {"participants": 6, "study": 1, "outcome": {}})
    assert [d["study"] for d in again.read("studies.jsonl")] == [0, 1]
    with pytest.raises(CacheMismatch, match="pool"):
        ResultCache(tmp_path, PowerSettings(pool=4, objects=("A",)).fingerprint())
    json.loads((tmp_path / "settings.json").read_text())


@pytest.mark.parametrize(
    "kwargs, says",
    [
        ({"participants": (10,)}, "participants"),
        ({"alpha_level": 0.1}, "alpha_level"),
        ({"pool": 0}, "pool"),
        ({"studies": 0}, "studies"),
        ({"objects": ()}, "objects"),
    ],
)
def test_bad_settings_name_the_field(kwargs, says):
    with pytest.raises(ValueError, match=says):
        PowerSettings(**kwargs)
