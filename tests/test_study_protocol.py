"""The protocol's assignment and ordering rules, and the surveys' scoring (hand-worked)."""

from __future__ import annotations

import itertools
import random
from collections import Counter

import pytest

from services.study.progress import Progress
from services.study.protocol import ASSISTED, CONDITIONS, plan_participant, plan_study
from services.study.survey_model import simulated_answers
from services.study.surveys import ask_terminal, items_for, predictability, sus_score


def test_alpha_zero_comes_first_and_every_object_once_per_round():
    for plan in plan_study(5, 12):
        assert plan.alphas[0] == 0.0
        assert sorted(plan.alphas[1:]) == list(ASSISTED)
        assert [r.index for r in plan.rounds] == [0, 1, 2, 3]
        for r in plan.rounds:
            assert sorted(r.objects) == ["A", "B", "C", "D"]


def test_conditions_are_balanced_in_every_block_of_three():
    plans = plan_study(11, 27)
    assert Counter(p.condition for p in plans) == {c: 9 for c in CONDITIONS}
    for block in range(9):
        assert {p.condition for p in plans[3 * block : 3 * block + 3]} == set(CONDITIONS)
    # a study stopped early is off by at most one per condition
    for n in range(1, 27):
        counts = Counter(p.condition for p in plans[:n])
        assert max(counts.values()) - min(counts.get(c, 0) for c in CONDITIONS) <= 1


def test_round_orders_are_counterbalanced_within_each_condition():
    plans = plan_study(3, 27)
    for condition in CONDITIONS:
        orders = Counter(tuple(p.alphas[1:]) for p in plans if p.condition == condition)
        assert set(orders) == set(itertools.permutations(ASSISTED))  # all six orders
        assert sorted(orders.values()) == [1, 1, 1, 2, 2, 2]  # 9 participants: as even as can be
    # and the first assisted level is not always the same overall
    assert len({p.alphas[1] for p in plans}) == 3


def test_plans_are_reproducible_from_the_study_seed_and_differ_between_seeds():
    assert plan_study(7, 6) == plan_study(7, 6)
    assert plan_participant(7, 4) == plan_study(7, 6)[4]  # any participant can be re-run alone
    assert plan_study(7, 6) != plan_study(8, 6)
    seeds = [p.seed for p in plan_study(7, 27)]
    assert len(set(seeds)) == 27
    orders = {p.rounds[1].objects for p in plan_study(7, 27)}
    assert len(orders) > 5  # object orders are random per participant


def test_bad_plan_arguments_name_the_problem():
    with pytest.raises(ValueError, match="index"):
        plan_participant(0, -1)
    with pytest.raises(ValueError, match="objects"):
        plan_participant(0, 0, ())


# --- surveys ---


def test_sus_scoring_against_hand_worked_examples():
    neutral = {f"sus{i}": 3 for i in range(1, 11)}
    assert sus_score(neutral) == 50.0  # every item contributes 2: 20 x 2.5
    best = {f"sus{i}": 5 if i % 2 else 1 for i in range(1, 11)}
    assert sus_score(best) == 100.0
    worst = {f"sus{i}": 1 if i % 2 else 5 for i in range(1, 11)}
    assert sus_score(worst) == 0.0
    # Brooke's worked example shape: odd 4,5,4,4,5 -> 3+4+3+3+4 = 17; even 2,1,2,1,2 -> 3+4+3+4+3 = 17
    mixed = {
        "sus1": 4,
        "sus2": 2,
        "sus3": 5,
        "sus4": 1,
        "sus5": 4,
        "sus6": 2,
        "sus7": 4,
        "sus8": 1,
        "sus9": 5,
        "sus10": 2,
    }
    assert sus_score(mixed) == (17 + 17) * 2.5 == 85.0
    with pytest.raises(ValueError, match="sus7: missing"):
        sus_score({k: v for k, v in neutral.items() if k != "sus7"})
    with pytest.raises(ValueError, match="sus3: response 6"):
        sus_score(dict(neutral, sus3=6))


def test_predictability_items_only_after_assisted_rounds():
    assert [i for i, _ in items_for(0.0)] == [f"sus{i}" for i in range(1, 11)]
    assert [i for i, _ in items_for(0.5)][-2:] == ["pred1", "pred2"]
    assert predictability({"pred1": 2, "pred2": 5}) == 3.5


def test_terminal_prompt_re_asks_until_the_answer_is_1_to_5():
    import io

    replies = iter(["7", "x", "4"] + ["3"] * 11)
    out = io.StringIO()
    answers = ask_terminal(0.25, read=lambda _prompt: next(replies), out=out)
    assert answers["sus1"] == 4 and len(answers) == 12
    assert out.getvalue().count("please answer with a number from 1 to 5") == 2


def test_the_survey_model_is_seeded_and_within_the_scale():
    trials = [{"success": True, "failures": 0, "acceptance_pct": 60.0}] * 4
    a = simulated_answers(0.5, trials, random.Random(1))
    assert a == simulated_answers(0.5, trials, random.Random(1))
    assert set(a) == {i for i, _ in items_for(0.5)} and all(1 <= v <= 5 for v in a.values())
    low = [{"success": True, "failures": 0, "acceptance_pct": 0.0}] * 4
    high = [{"success": True, "failures": 0, "acceptance_pct": 100.0}] * 4
    rng = random.Random(2)
    lo = sum(predictability(simulated_answers(0.5, low, rng)) for _ in range(50))
    hi = sum(predictability(simulated_answers(0.5, high, rng)) for _ in range(50))
    assert hi > lo + 100  # the stated model: predictability follows acceptance


# --- progress ---


def test_progress_resumes_and_ignores_a_line_cut_by_a_crash(tmp_path):
    plan = plan_participant(1, 0)
    path = tmp_path / "P01.progress.jsonl"
    p = Progress.open(path, plan)
    p.add_trial(0, "A", {"success": True})
    p.add_trial(0, "B", {"success": False})
    p.add_survey(0, {"sus1": 3})
    with open(path, "a") as f:
        f.write('{"kind": "trial", "round": 0, "obj')  # killed mid-write
    again = Progress.open(path, plan)
    assert set(again.trials) == {(0, "A"), (0, "B")} and again.surveys == {0: {"sus1": 3}}
    again.add_trial(0, "C", {"success": True})
    assert set(Progress.open(path, plan).trials) == {(0, "A"), (0, "B"), (0, "C")}
    with pytest.raises(ValueError, match="another study or participant"):
        Progress.open(path, plan_participant(2, 0))
