"""SUS scoring against answer sheets worked by hand (Brooke's rule: odd items r - 1, even items
5 - r, sum x 2.5)."""

from __future__ import annotations

import pytest

from analysis.sus import sus_score


def test_all_threes_is_fifty():
    # every item contributes 2: 10 x 2 = 20, x 2.5 = 50
    assert sus_score([3] * 10) == 50.0


def test_best_possible_is_hundred():
    # strongly agree (5) with the positive odd items, strongly disagree (1) with the negative even ones
    assert sus_score([5, 1] * 5) == 100.0


def test_worst_possible_is_zero():
    assert sus_score([1, 5] * 5) == 0.0


def test_a_mixed_sheet():
    # sheet: sus1..sus10 = 4 2 5 1 3 2 4 3 5 2
    # odd  items (r - 1): sus1 4->3, sus3 5->4, sus5 3->2, sus7 4->3, sus9 5->4  = 16
    # even items (5 - r): sus2 2->3, sus4 1->4, sus6 2->3, sus8 3->2, sus10 2->3 = 15
    # (16 + 15) x 2.5 = 77.5
    sheet = [4, 2, 5, 1, 3, 2, 4, 3, 5, 2]
    assert sus_score(sheet) == 77.5
    assert sus_score({f"sus{i}": r for i, r in enumerate(sheet, start=1)}) == 77.5


def test_another_mixed_sheet():
    # 2 4 1 5 3 3 2 4 1 5: odd 1 + 0 + 2 + 1 + 0 = 4, even 1 + 0 + 2 + 1 + 0 = 4; 8 x 2.5 = 20
    assert sus_score([2, 4, 1, 5, 3, 3, 2, 4, 1, 5]) == 20.0


def test_bad_sheets_are_refused():
    with pytest.raises(ValueError, match="sus4"):
        sus_score([3, 3, 3, 6, 3, 3, 3, 3, 3, 3])
    with pytest.raises(ValueError, match="10 responses"):
        sus_score([3] * 9)
    with pytest.raises(ValueError, match="sus10"):
        sus_score({f"sus{i}": 3 for i in range(1, 10)})
