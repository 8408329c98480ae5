"""Reading, validating and aggregating the study's two tidy CSV tables.

Per-trial table (one row per object per round per participant), header line first, any column
order, extra columns ignored:

==========================  =================================================================
participant                 participant id (any non-empty text)
condition                   none | goal | goal+trajectory (the same on all of a participant's rows)
round                       0, 1, ... as the rig numbers them (one round per alpha; alpha 0 is the first)
alpha                       0 | 0.25 | 0.5 | 0.99 (the same on all rows of a round)
object                      object id (unique within a round)
success                     1/0 or true/false: the object was grasped
failures                    failed grasp attempts on the object (integer >= 0)
completion_effort           user actions of the grasp (number >= 0); required when success, else may be empty
acceptance_pct              % of the grasp's trajectory with no user input (0..100); required when success
time_to_grasp_s             seconds (>= 0); required when success
mode_switches               integer >= 0
time_to_correct_goal_s      seconds (>= 0), or empty when inference never named the object
==========================  =================================================================

Optional: a ``complete`` column (true/false, as services.recorder.tables writes it: false when a
recorder restart fell inside the trial). Such trials stay in the analysis and are named in its
notes.

Survey table (one row per item answered):

==========================  =================================================================
participant, condition      as in the per-trial table (the condition must agree with it)
alpha                       the round's controller
item                        sus1 .. sus10 after every round; pred1, pred2 after rounds with alpha > 0
response                    integer 1..5
==========================  =================================================================

Aggregation, per participant x alpha: completion effort and acceptance are the mean over that
round's successful grasps (failed or skipped objects contribute no trajectory, as in the paper);
a round with no successful grasp has no value, and since a mixed ANOVA needs every level of each
participant, that participant leaves those two measures' analyses (listed in the results as
dropped). SUS is the standard score of the round's sheet; predictability the mean of pred1 and
pred2. Grasp failures are summed per participant over all rounds (the one-way ANOVA's unit).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .design import ALPHAS, CONDITIONS, LIKERT, PRED_ITEMS, SUS_ITEMS, alpha_label, match_alpha
from .errors import AnalysisError
from .sus import sus_score

__all__ = ["SURVEY_COLUMNS", "StudyData", "TRIAL_COLUMNS", "load", "prepare", "read_table"]

TRIAL_COLUMNS: tuple[str, ...] = (
    "participant",
    "condition",
    "round",
    "alpha",
    "object",
    "success",
    "failures",
    "completion_effort",
    "acceptance_pct",
    "time_to_grasp_s",
    "mode_switches",
    "time_to_correct_goal_s",
)
SURVEY_COLUMNS: tuple[str, ...] = ("participant", "condition", "alpha", "item", "response")

_TRUE = {"1", "true", "yes"}
_FALSE = {"0", "false", "no"}


@dataclass
class StudyData:
    """The validated tables and what the statistics need from them."""

    trials: pd.DataFrame  # typed per-trial rows
    surveys: pd.DataFrame  # typed survey rows
    participants: pd.Series  # participant -> condition, in first-seen order
    values: dict[str, pd.DataFrame]  # measure -> participant, condition, alpha, value (NaN: no value)
    failures: pd.DataFrame  # participant, condition, failures (total over the rounds)
    pred_items: pd.DataFrame  # one row per predictability sheet: participant, condition, alpha, pred1, pred2


def read_table(path: str | Path, columns: tuple[str, ...], what: str) -> tuple[list[dict[str, str]], list[int]]:
    """The rows of a CSV file as dicts of stripped strings, and each row's line number."""
    path = Path(path)
    try:
        handle = open(path, newline="", encoding="utf-8-sig")
    except FileNotFoundError:
        raise AnalysisError(f"{path}: no such file ({what})") from None
    except OSError as e:
        raise AnalysisError(f"{path}: cannot read it: {e.strerror}") from None
    with handle:
        try:
            reader = csv.reader(handle)
            header = next(reader, None)
            if header is None:
                raise AnalysisError(f"{path}: empty file; a {what} starts with a header line: {', '.join(columns)}")
            header = [h.strip() for h in header]
            missing = [c for c in columns if c not in header]
            if missing:
                raise AnalysisError(
                    f"{path}: missing column{'s' if len(missing) > 1 else ''} {', '.join(repr(c) for c in missing)}"
                    f" (a {what} needs: {', '.join(columns)})"
                )
            rows, lines = [], []
            for fields in reader:
                if not any(f.strip() for f in fields):
                    continue
                if len(fields) != len(header):
                    raise AnalysisError(
                        f"{path} line {reader.line_num}: {len(fields)} fields, the header has {len(header)}"
                    )
                rows.append({h: f.strip() for h, f in zip(header, fields)})
                lines.append(reader.line_num)
        except UnicodeDecodeError:
            raise AnalysisError(f"{path}: not UTF-8 text") from None
        except csv.Error as e:
            raise AnalysisError(f"{path}: not a CSV table ({e})") from None
    if not rows:
        raise AnalysisError(f"{path}: no data rows, only the header")
    return rows, lines


class _Cells:
    """Typed parsing of one table's cells, with errors naming the file, line, column and value."""

    def __init__(self, path: str | Path):
        self.path = str(path)

    def fail(self, line: int, column: str, value: str, expected: str) -> AnalysisError:
        shown = repr(value) if value else "an empty cell"
        return AnalysisError(f"{self.path} line {line}, column '{column}': {shown} is not {expected}")

    def text(self, row, line, column) -> str:
        if not row[column]:
            raise self.fail(line, column, "", "allowed: it needs a value")
        return row[column]

    def condition(self, row, line) -> str:
        value = row["condition"]
        if value not in CONDITIONS:
            raise self.fail(line, "condition", value, f"a known condition ({' | '.join(CONDITIONS)})")
        return value

    def alpha(self, row, line) -> float:
        value = row["alpha"]
        try:
            a = match_alpha(float(value))
        except ValueError:
            a = None
        if a is None:
            raise self.fail(line, "alpha", value, f"one of the design's alphas ({', '.join(map(alpha_label, ALPHAS))})")
        return a

    def integer(self, row, line, column, lo: int | None = 0, hi: int | None = None) -> int:
        value = row[column]
        try:
            number = float(value)
            ok = number == int(number)
        except (ValueError, OverflowError):
            ok = False
        if not ok or (lo is not None and number < lo) or (hi is not None and number > hi):
            span = f"{lo}..{hi}" if hi is not None else f">= {lo}"
            raise self.fail(line, column, value, f"an integer {span}")
        return int(number)

    def number(self, row, line, column, lo: float = 0.0, hi: float | None = None, required: bool = True) -> float:
        value = row[column]
        if not value:
            if not required:
                return math.nan
            raise AnalysisError(
                f"{self.path} line {line}, column '{column}': empty, but a successful grasp's row needs a value"
            )
        try:
            number = float(value)
            ok = math.isfinite(number)
        except ValueError:
            ok = False
        if not ok or number < lo or (hi is not None and number > hi):
            span = f"between {lo:g} and {hi:g}" if hi is not None else f">= {lo:g}"
            raise self.fail(line, column, value, f"a number {span}")
        return number

    def boolean(self, row, line, column) -> bool:
        value = row[column].lower()
        if value in _TRUE:
            return True
        if value in _FALSE:
            return False
        raise self.fail(line, column, row[column], "1/0 or true/false")


def _parse_trials(path, rows, lines) -> pd.DataFrame:
    cells = _Cells(path)
    out = []
    for row, line in zip(rows, lines):
        success = cells.boolean(row, line, "success")
        out.append(
            {
                "line": line,
                "participant": cells.text(row, line, "participant"),
                "condition": cells.condition(row, line),
                "round": cells.integer(row, line, "round", lo=0),
                "alpha": cells.alpha(row, line),
                "object": cells.text(row, line, "object"),
                "success": success,
                "failures": cells.integer(row, line, "failures"),
                "completion_effort": cells.number(row, line, "completion_effort", required=success),
                "acceptance_pct": cells.number(row, line, "acceptance_pct", hi=100.0, required=success),
                "time_to_grasp_s": cells.number(row, line, "time_to_grasp_s", required=success),
                "mode_switches": cells.integer(row, line, "mode_switches"),
                "time_to_correct_goal_s": cells.number(row, line, "time_to_correct_goal_s", required=False),
                "complete": cells.boolean(row, line, "complete") if row.get("complete") else True,
            }
        )
    df = pd.DataFrame(out)
    # measures of a grasp that did not succeed are not the paper's measures: drop them
    df.loc[~df["success"], ["completion_effort", "acceptance_pct"]] = np.nan

    _one_condition_each(path, df)
    for (p, r), g in df.groupby(["participant", "round"], sort=False):
        if g["alpha"].nunique() > 1:
            shown = " and ".join(alpha_label(a) for a in sorted(g["alpha"].unique()))
            raise AnalysisError(
                f"{path}: participant {p} round {r} has rows with alpha {shown} (lines "
                f"{', '.join(map(str, g['line']))}); a round uses one controller"
            )
    rounds = df.drop_duplicates(["participant", "round"])
    for (p, a), g in rounds.groupby(["participant", "alpha"], sort=False):
        if len(g) > 1:
            raise AnalysisError(
                f"{path}: participant {p} has alpha {alpha_label(a)} in rounds "
                f"{', '.join(map(str, g['round']))}; the design has one round per alpha"
            )
    dup = df[df.duplicated(["participant", "round", "object"], keep=False)]
    if len(dup):
        first = dup.iloc[0]
        same = dup[
            (dup["participant"] == first["participant"])
            & (dup["round"] == first["round"])
            & (dup["object"] == first["object"])
        ]
        raise AnalysisError(
            f"{path}: participant {first['participant']} round {first['round']} object "
            f"{first['object']} appears twice (lines {', '.join(map(str, same['line']))});"
            " one row per object per round"
        )
    _all_levels(path, df)
    return df


def _one_condition_each(path, df: pd.DataFrame) -> None:
    for p, g in df.groupby("participant", sort=False):
        if g["condition"].nunique() > 1:
            shown = " and ".join(sorted(g["condition"].unique()))
            raise AnalysisError(
                f"{path}: participant {p} has rows in conditions {shown}; visualization is a"
                " between-participants factor (one condition per participant)"
            )


def _all_levels(path, df: pd.DataFrame) -> None:
    present = set(df["condition"])
    absent = [c for c in CONDITIONS if c not in present]
    if absent:
        raise AnalysisError(
            f"{path}: no participant in condition{'s' if len(absent) > 1 else ''} {', '.join(repr(c) for c in absent)};"
            f" the analysis compares all three ({', '.join(CONDITIONS)})"
        )
    alphas = set(df["alpha"])
    absent = [alpha_label(a) for a in ALPHAS if a not in alphas]
    if absent:
        raise AnalysisError(
            f"{path}: no round with alpha {', '.join(absent)}; the analysis compares all four"
            f" controllers ({', '.join(map(alpha_label, ALPHAS))})"
        )


def _parse_surveys(path, rows, lines, participants: pd.Series, rounds: set, trials_path) -> pd.DataFrame:
    cells = _Cells(path)
    items = SUS_ITEMS + PRED_ITEMS
    out = []
    for row, line in zip(rows, lines):
        participant = cells.text(row, line, "participant")
        condition = cells.condition(row, line)
        alpha = cells.alpha(row, line)
        item = row["item"]
        if item not in items:
            raise cells.fail(
                line, "item", item, f"a known item ({SUS_ITEMS[0]}..{SUS_ITEMS[-1]}, {', '.join(PRED_ITEMS)})"
            )
        if item in PRED_ITEMS and alpha == 0:
            raise AnalysisError(
                f"{path} line {line}: item '{item}' at alpha 0; the predictability items are"
                " asked only after rounds with alpha > 0"
            )
        if participant not in participants.index:
            raise AnalysisError(f"{path} line {line}: participant {participant} has no rows in {trials_path}")
        if participants[participant] != condition:
            raise AnalysisError(
                f"{path} line {line}: participant {participant} is in condition '{condition}' here"
                f" but '{participants[participant]}' in {trials_path}"
            )
        if (participant, alpha) not in rounds:
            raise AnalysisError(
                f"{path} line {line}: participant {participant} has no round with alpha"
                f" {alpha_label(alpha)} in {trials_path}"
            )
        out.append(
            {
                "line": line,
                "participant": participant,
                "condition": condition,
                "alpha": alpha,
                "item": item,
                "response": cells.integer(row, line, "response", *LIKERT),
            }
        )
    df = pd.DataFrame(out)
    dup = df[df.duplicated(["participant", "alpha", "item"], keep=False)]
    if len(dup):
        f = dup.iloc[0]
        same = dup[(dup["participant"] == f["participant"]) & (dup["alpha"] == f["alpha"]) & (dup["item"] == f["item"])]
        raise AnalysisError(
            f"{path}: participant {f['participant']} answered {f['item']} at alpha "
            f"{alpha_label(f['alpha'])} twice (lines {', '.join(map(str, same['line']))})"
        )
    for scale in (SUS_ITEMS, PRED_ITEMS):
        sheet = df[df["item"].isin(scale)]
        for (p, a), g in sheet.groupby(["participant", "alpha"], sort=False):
            missing = [i for i in scale if i not in set(g["item"])]
            if missing:
                raise AnalysisError(
                    f"{path}: participant {p} at alpha {alpha_label(a)} lacks item"
                    f"{'s' if len(missing) > 1 else ''} {', '.join(missing)}"
                    f" (answered {', '.join(i for i in scale if i not in missing)})"
                )
    return df


def _grid(participants: pd.Series, alphas, values: dict) -> pd.DataFrame:
    """participant x alpha rows, NaN where ``values`` has no (participant, alpha) entry."""
    rows = [
        {"participant": p, "condition": c, "alpha": a, "value": values.get((p, a), np.nan)}
        for p, c in participants.items()
        for a in alphas
    ]
    return pd.DataFrame(rows)


def prepare(trials: pd.DataFrame, surveys: pd.DataFrame) -> StudyData:
    """Aggregate validated tables into the per-participant values the statistics use."""
    participants = trials.drop_duplicates("participant").set_index("participant")["condition"]
    ok = trials[trials["success"]]
    per = ok.groupby(["participant", "alpha"])
    values: dict[str, pd.DataFrame] = {}
    for measure, column in (("completion_effort", "completion_effort"), ("acceptance", "acceptance_pct")):
        values[measure] = _grid(participants, ALPHAS, per[column].mean().to_dict())

    sus = {}
    sheets = surveys[surveys["item"].isin(SUS_ITEMS)]
    for (p, a), g in sheets.groupby(["participant", "alpha"]):
        sus[(p, a)] = sus_score(dict(zip(g["item"], g["response"])))
    values["sus"] = _grid(participants, ALPHAS, sus)

    pred = surveys[surveys["item"].isin(PRED_ITEMS)]
    wide = (
        pred.pivot_table(index=["participant", "alpha"], columns="item", values="response", aggfunc="first")
        .reindex(columns=list(PRED_ITEMS))
        .reset_index()
    )
    wide.columns.name = None
    wide.insert(1, "condition", wide["participant"].map(participants))
    predictability = {
        (r.participant, r.alpha): float(np.mean([getattr(r, i) for i in PRED_ITEMS])) for r in wide.itertuples()
    }
    values["predictability"] = _grid(participants, tuple(a for a in ALPHAS if a > 0), predictability)

    failures = trials.groupby("participant", sort=False)["failures"].sum()
    failures = pd.DataFrame(
        {"participant": failures.index, "condition": failures.index.map(participants), "failures": failures.to_numpy()}
    )
    return StudyData(trials, surveys, participants, values, failures, wide)


def load(trials_path: str | Path, surveys_path: str | Path) -> StudyData:
    """Read, validate and aggregate the two tables; AnalysisError names what is wrong."""
    rows, lines = read_table(trials_path, TRIAL_COLUMNS, "per-trial table")
    trials = _parse_trials(trials_path, rows, lines)
    participants = trials.drop_duplicates("participant").set_index("participant")["condition"]
    rows, lines = read_table(surveys_path, SURVEY_COLUMNS, "survey table")
    rounds = set(zip(trials["participant"], trials["alpha"]))
    surveys = _parse_surveys(surveys_path, rows, lines, participants, rounds, trials_path)
    return prepare(trials, surveys)
