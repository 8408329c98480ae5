"""A participant's progress on disk, so a session resumes after a crash from the last completed
trial: an append-only JSON-lines file, one line per completed trial or survey, each line
flushed and fsynced before the session moves on (and the end of a person's practice period); a rig fault (a trial the
rig interrupted and
ran again) is a line too, for the record.

The first line is the plan (participant, condition, seeds, round order); a resumed session
checks that it is running the same plan. A line cut short by a crash (the last one) is ignored:
that trial was not completed, so it runs again.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

from services.study.protocol import ParticipantPlan

__all__ = ["Progress"]

log = logging.getLogger("sc.study")


def plan_record(plan: ParticipantPlan) -> dict:
    return {
        "kind": "plan",
        "participant": plan.participant,
        "index": plan.index,
        "condition": plan.condition,
        "seed": plan.seed,
        "study_seed": plan.study_seed,
        "rounds": [{"alpha": r.alpha, "objects": list(r.objects)} for r in plan.rounds],
    }


@dataclass
class Progress:
    """What a participant has completed, backed by ``path``."""

    path: Path
    trials: dict[tuple[int, str], dict] = field(default_factory=dict)  # (round, object) -> measures
    surveys: dict[int, dict[str, int]] = field(default_factory=dict)  # round -> item -> response
    faults: list[dict] = field(default_factory=list)  # rig faults (the trials were run again)
    practice_s: float | None = None  # the practice period's length, once it is over (a person's session)

    @classmethod
    def open(cls, path: Path, plan: ParticipantPlan) -> "Progress":
        """Load ``path`` (if any) for ``plan``; raise ValueError if it holds another plan."""
        progress = cls(path)
        expected = plan_record(plan)
        if not path.exists() or path.stat().st_size == 0:
            path.parent.mkdir(parents=True, exist_ok=True)
            progress._append(expected)
            return progress
        lines = path.read_text().splitlines()
        for n, line in enumerate(lines, start=1):
            try:
                record = json.loads(line)
            except json.JSONDecodeError:
                if n == len(lines):  # the crash cut the last line: that step runs again
                    log.warning("%s: last line incomplete (a crash mid-write); it is redone", path)
                    break
                raise ValueError(f"{path}: line {n} is not JSON: the progress file is damaged")
            kind = record.get("kind")
            if n == 1:
                if record != expected:
                    raise ValueError(
                        f"{path}: holds the plan of another study or participant "
                        f"({record.get('participant')}, study seed {record.get('study_seed')}); "
                        "use another --out or the same --study-seed"
                    )
            elif kind == "trial":
                progress.trials[(record["round"], record["object"])] = record["measures"]
            elif kind == "survey":
                progress.surveys[record["round"]] = record["answers"]
            elif kind == "practice":
                progress.practice_s = record["seconds"]
            elif kind == "fault":
                progress.faults.append({k: v for k, v in record.items() if k != "kind"})
        if lines and not lines[-1].endswith("}"):
            progress._rewrite()  # drop the cut line so appends start on a clean line
        return progress

    def done_trial(self, round_: int, obj: str) -> bool:
        return (round_, obj) in self.trials

    def add_trial(self, round_: int, obj: str, measures: dict) -> None:
        self.trials[(round_, obj)] = measures
        self._append({"kind": "trial", "round": round_, "object": obj, "measures": measures})

    def add_fault(self, fault: dict) -> None:
        """A rig fault (a trial run again): kept in the file for the record, never resumed from."""
        self.faults.append(fault)
        self._append({"kind": "fault", **fault})

    def add_practice(self, seconds: float) -> None:
        """The practice period is over: a resumed session does not practise again."""
        self.practice_s = seconds
        self._append({"kind": "practice", "seconds": round(seconds, 3)})

    def add_survey(self, round_: int, answers: dict[str, int]) -> None:
        self.surveys[round_] = answers
        self._append({"kind": "survey", "round": round_, "answers": answers})

    def _append(self, record: dict) -> None:
        with open(self.path, "a") as f:
            f.write(json.dumps(record) + "\n")
            f.flush()
            os.fsync(f.fileno())

    def _rewrite(self) -> None:
        lines = self.path.read_text().splitlines()
        good = [line for line in lines if line.endswith("}")]
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text("".join(line + "\n" for line in good))
        tmp.replace(self.path)
