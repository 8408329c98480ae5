"""Tidy tables from recordings alone: one row per trial, one row per survey answer.

``python -m services.recorder.tables RECORDING... [--trials trials.csv] [--surveys surveys.csv]``:
RECORDING is a segment file or a directory of them (a segment stands for every segment of its
participant, read in order; see ``segments``). Without ``--trials`` nor ``--surveys`` the trials
table goes to standard output; ``-`` names standard output too. A summary per participant
(trials, unfinished trials, segments and whether each was finished or cut) goes to standard error.

Trials table (``TRIAL_COLUMNS``), one row per finished trial (trial_end or skip) in the order
run: participant, condition, round, alpha, object, success, failures, completion_effort,
acceptance_pct, time_to_grasp_s, mode_switches, time_to_correct_goal_s (the live orchestrator's
``TrialMeasures``, see ``services.recorder.measures``), then grasp, input_ticks, active_ticks,
seed, trial_ids (the attempts' trial ids, ``;``-separated) and complete (false when a recorder
restart or a cut fell inside the trial, so some of its messages are missing). Empty cells are
None (e.g. no grasp); booleans are ``true``/``false``.

Faults table (``FAULT_COLUMNS``), one row per trial the rig interrupted (a ``RigFault``: a
service went away; the trial was run again from its start, and its row in the trials table is
that run's): participant, condition, round, alpha, object, trial_ids (the interrupted run's
attempts), attempt (its failed grasps, discarded with it), service, reason.

Survey table (``SURVEY_COLUMNS``): participant, condition, alpha, item, response. From the
recordings, one row per SurveyResponse message (``study/survey``); ``write_surveys(path, rows)``
writes rows given directly, each a mapping (or an object with those attributes, such as a
SurveyResponse) with the keys participant (str), condition (none|goal|goal+trajectory),
alpha (float), item (e.g. ``sus3``, ``pred1``) and response (int 1-5); other keys are ignored.
"""

from __future__ import annotations

import argparse
import csv
import io
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping, Sequence, TextIO

from common.keys import Topic
from services.recorder.measures import RecordedFault, RecordedTrial, recorded_trials
from services.recorder.read import SegmentInfo, messages
from services.recorder.recording import channel_of
from services.recorder.segments import expand_recordings

__all__ = [
    "TRIAL_COLUMNS",
    "SURVEY_COLUMNS",
    "FAULT_COLUMNS",
    "trial_row",
    "fault_row",
    "write_trials",
    "write_faults",
    "write_surveys",
    "survey_rows",
    "read_participant",
    "tables_from_recordings",
    "main",
]

TRIAL_COLUMNS = (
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
    "grasp",
    "input_ticks",
    "active_ticks",
    "seed",
    "trial_ids",
    "complete",
)
SURVEY_COLUMNS = ("participant", "condition", "alpha", "item", "response")
FAULT_COLUMNS = ("participant", "condition", "round", "alpha", "object", "trial_ids", "attempt", "service", "reason")
_SURVEY_TOPICS = tuple(channel_of(t) for t in Topic if t.name == "SURVEY")


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def trial_row(trial: RecordedTrial) -> dict[str, str]:
    """The trials-table row of one recorded trial."""
    mm = trial.measures
    values = dict(
        mm.as_dict(),
        participant=trial.participant,
        condition=trial.condition,
        round=trial.round,
        trial_ids=";".join(map(str, trial.trial_ids)),
        complete=trial.complete,
    )
    return {c: _cell(values[c]) for c in TRIAL_COLUMNS}


def fault_row(fault: RecordedFault) -> dict[str, str]:
    """The faults-table row of one recorded rig fault."""
    f = fault.fault
    values = dict(
        participant=fault.participant,
        condition=f.condition,
        round=f.round,
        alpha=f.alpha,
        object=f.object,
        trial_ids=";".join(map(str, f.trial_ids)),
        attempt=f.attempt,
        service=f.service,
        reason=f.reason,
    )
    return {c: _cell(values[c]) for c in FAULT_COLUMNS}


@contextmanager
def _opened(path: Path | str | TextIO) -> Iterator[TextIO]:
    if isinstance(path, io.TextIOBase) or hasattr(path, "write"):
        yield path  # type: ignore[misc]
    elif str(path) == "-":
        yield sys.stdout
    else:
        with open(path, "w", newline="") as f:
            yield f


def _write_rows(path: Path | str | TextIO, columns: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> int:
    """Write a CSV table of ``columns`` (header first); return the number of rows."""
    with _opened(path) as f:
        w = csv.DictWriter(f, columns, lineterminator="\n")
        w.writeheader()
        n = 0
        for row in rows:
            w.writerow(row)
            n += 1
    return n


def write_trials(path: Path | str | TextIO, trials: Iterable[RecordedTrial]) -> int:
    """Write the trials table; return the number of rows."""
    return _write_rows(path, TRIAL_COLUMNS, (trial_row(t) for t in trials))


def write_faults(path: Path | str | TextIO, faults: Iterable[RecordedFault]) -> int:
    """Write the faults table; return the number of rows."""
    return _write_rows(path, FAULT_COLUMNS, (fault_row(f) for f in faults))


def _get(row: Any, key: str) -> Any:
    return row[key] if isinstance(row, Mapping) else getattr(row, key)


def write_surveys(path: Path | str | TextIO, rows: Iterable[Mapping[str, Any] | Any]) -> int:
    """Write the survey table from ``rows`` (see the module docstring); return the number of rows."""
    with _opened(path) as f:
        w = csv.DictWriter(f, SURVEY_COLUMNS, lineterminator="\n")
        w.writeheader()
        n = 0
        for row in rows:
            w.writerow({c: _cell(_get(row, c)) for c in SURVEY_COLUMNS})
            n += 1
    return n


def survey_rows(paths: Iterable[Path | str]) -> list[Any]:
    """The SurveyResponse messages of the segments ``paths``, in recorded order (none while the
    rig has no survey topic)."""
    if not _SURVEY_TOPICS:
        return []
    return [msg for _, msg in messages(paths, _SURVEY_TOPICS)]


def read_participant(job: tuple[list[Path], float]) -> tuple[list[RecordedTrial], list[Any], list[RecordedFault]]:
    """One participant's recorded trials, survey answers and rig faults from its segments, for
    ``(paths, max_attempt_s)``: one picklable job of a process pool (``rig study``'s tables)."""
    paths, max_attempt_s = job
    faults: list[RecordedFault] = []
    return recorded_trials(paths, max_attempt_s=max_attempt_s, faults=faults), survey_rows(paths), faults


def tables_from_recordings(
    recordings: Iterable[Path | str],
    trials: Path | str | TextIO | None = None,
    surveys: Path | str | TextIO | None = None,
    report: TextIO | None = None,
) -> tuple[int, int]:
    """Write the trials table to ``trials`` and the survey table to ``surveys`` (either may be
    None: not written) from ``recordings`` (files or directories, grouped by participant, each
    participant's segments in order); ``report`` gets a line per participant. Returns the rows
    written (trials, surveys)."""
    groups = expand_recordings(recordings)
    found: list[RecordedTrial] = []
    answers: list[Any] = []
    for participant, paths in groups.items():
        infos: list[SegmentInfo] = []
        mine = recorded_trials(paths, infos=infos)
        found += mine
        if report is not None:
            segs = ", ".join(f"{i.path.name} {'finished' if i.complete else 'cut: ' + str(i.error)}" for i in infos)
            print(
                f"{participant}: {len(mine)} trials ({sum(not t.complete for t in mine)} incomplete); {segs}",
                file=report,
            )
        if surveys is not None:
            answers += survey_rows(paths)
    n_trials = write_trials(trials, found) if trials is not None else 0
    n_surveys = write_surveys(surveys, answers) if surveys is not None else 0
    return n_trials, n_surveys


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m services.recorder.tables",
        description="Per-trial and survey tables (CSV) from recordings alone.",
    )
    p.add_argument(
        "recordings",
        nargs="+",
        metavar="RECORDING",
        help="segment files or directories (a segment stands for every segment of its participant)",
    )
    p.add_argument("--trials", metavar="CSV", help="write the per-trial table here ('-': standard output)")
    p.add_argument("--surveys", metavar="CSV", help="write the survey table here ('-': standard output)")
    args = p.parse_args(argv)
    trials = args.trials or ("-" if not args.surveys else None)
    try:
        tables_from_recordings(args.recordings, trials, args.surveys, report=sys.stderr)
    except (FileNotFoundError, ValueError) as exc:
        p.error(str(exc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
