"""The post-round surveys: the System Usability Scale after every round, and the paper's two
predictability items after every round with alpha > 0. Items, scoring and a terminal prompt (the
web page of ``--survey web`` asks the same items: services/study/web_survey.py).

SUS (Brooke, 1996): ten statements answered on 1 (strongly disagree) .. 5 (strongly agree);
odd items count (response - 1), even items (5 - response); the sum times 2.5 is 0-100. The
wording below is Brooke's, with "system" read as "the robot control system" for the
participant.

Predictability (the paper, "Measures"): two 5-point Likert items, "I understood why the robot
moved the way it did" and "I found the robot's movement predictable" (Cronbach's alpha 0.869 in
the paper); the scale is their mean.
"""

from __future__ import annotations

from typing import Callable, Mapping, TextIO

__all__ = [
    "SUS_ITEMS",
    "PREDICTABILITY_ITEMS",
    "SCALE_LABELS",
    "items_for",
    "sus_score",
    "predictability",
    "ask_terminal",
]

SUS_ITEMS: tuple[tuple[str, str], ...] = (
    ("sus1", "I think that I would like to use this system frequently."),
    ("sus2", "I found the system unnecessarily complex."),
    ("sus3", "I thought the system was easy to use."),
    ("sus4", "I think that I would need the support of a technical person to be able to use this system."),
    ("sus5", "I found the various functions in this system were well integrated."),
    ("sus6", "I thought there was too much inconsistency in this system."),
    ("sus7", "I would imagine that most people would learn to use this system very quickly."),
    ("sus8", "I found the system very cumbersome to use."),
    ("sus9", "I felt very confident using the system."),
    ("sus10", "I needed to learn a lot of things before I could get going with this system."),
)
PREDICTABILITY_ITEMS: tuple[tuple[str, str], ...] = (
    ("pred1", "I understood why the robot moved the way it did."),
    ("pred2", "I found the robot's movement predictable."),
)
#: The labels of answers 1..5 (the terminal prompt and the web page show them).
SCALE_LABELS: tuple[str, str, str, str, str] = ("strongly disagree", "disagree", "neutral", "agree", "strongly agree")
SCALE = ", ".join(f"{i} = {label}" for i, label in enumerate(SCALE_LABELS, start=1))


def items_for(alpha: float) -> tuple[tuple[str, str], ...]:
    """The items asked after a round at ``alpha``: SUS always, predictability when assisted."""
    return SUS_ITEMS + (PREDICTABILITY_ITEMS if alpha > 0.0 else ())


def _check(item: str, response: int) -> None:
    if not (isinstance(response, int) and 1 <= response <= 5):
        raise ValueError(f"{item}: response {response!r} is outside 1..5")


def sus_score(responses: Mapping[str, int]) -> float:
    """The SUS score (0-100) of one answer sheet (``sus1``..``sus10`` -> 1..5)."""
    total = 0
    for i, (item, _) in enumerate(SUS_ITEMS, start=1):
        if item not in responses:
            raise ValueError(f"{item}: missing from the SUS answers")
        r = responses[item]
        _check(item, r)
        total += (r - 1) if i % 2 == 1 else (5 - r)
    return total * 2.5


def predictability(responses: Mapping[str, int]) -> float:
    """The predictability scale (1-5): the mean of the two items."""
    values = []
    for item, _ in PREDICTABILITY_ITEMS:
        if item not in responses:
            raise ValueError(f"{item}: missing from the predictability answers")
        _check(item, responses[item])
        values.append(responses[item])
    return sum(values) / len(values)


def ask_terminal(alpha: float, read: Callable[[str], str] = input, out: TextIO | None = None) -> dict[str, int]:
    """Ask a participant at a terminal; re-asks until each answer is 1-5. Returns item -> response."""
    import sys

    out = out or sys.stdout
    print(f"\nAbout the robot control you just used ({SCALE}):", file=out, flush=True)
    answers: dict[str, int] = {}
    for item, text in items_for(alpha):
        while True:
            reply = read(f"  {text} [1-5]: ").strip()
            if reply.isdigit() and 1 <= int(reply) <= 5:
                answers[item] = int(reply)
                break
            print("    please answer with a number from 1 to 5", file=out, flush=True)
    return answers
