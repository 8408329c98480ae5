"""Where a participant's recording lives: ``DIR/participant-ID.mcap``, then ``participant-ID.2.mcap``, ...

A recorder started for a participant whose file already exists (a restart after a crash, or a
second sitting) never touches the earlier file: it creates the first free segment
``participant-ID.N.mcap`` (N = 2, 3, ...), with an exclusive create so that two recorders can
never share one. A participant's recording is all of its segments in segment order, which is
also the order they were written in; any segment's path names the participant.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import BinaryIO, Iterable

__all__ = ["check_participant", "segment_path", "parse_segment", "create_segment", "segments_of", "expand_recordings"]

_ID_RE = re.compile(r"^[A-Za-z0-9_-]+$")
_FILE_RE = re.compile(r"^participant-(?P<id>[A-Za-z0-9_-]+?)(?:\.(?P<n>[0-9]+))?\.mcap$")


def check_participant(participant: str) -> str:
    """``participant`` if it is letters, digits, '_' or '-' (a file-name chunk), else ValueError."""
    if not _ID_RE.match(participant):
        raise ValueError(f"participant: {participant!r} must be letters, digits, '_' or '-'")
    return participant


def segment_path(out: Path, participant: str, n: int = 1) -> Path:
    """Segment ``n`` (1 is the first) of ``participant`` in ``out``."""
    name = f"participant-{check_participant(participant)}" + ("" if n == 1 else f".{n}") + ".mcap"
    return Path(out) / name


def parse_segment(path: Path) -> tuple[str, int] | None:
    """(participant, segment number) of a recording's file name, or None if it is not one."""
    m = _FILE_RE.match(Path(path).name)
    if not m:
        return None
    n = int(m.group("n")) if m.group("n") else 1
    return (m.group("id"), n) if n >= 1 else None


def create_segment(out: Path, participant: str) -> tuple[Path, int, BinaryIO]:
    """Create the first free segment of ``participant`` in ``out`` (made if missing): returns
    (path, segment number, the file opened for binary writing). Exclusive: never reuses a file."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    n = 1
    while True:
        path = segment_path(out, participant, n)
        try:
            return path, n, open(path, "xb")
        except FileExistsError:
            n += 1


def segments_of(out: Path, participant: str) -> list[Path]:
    """Every segment of ``participant`` in ``out``, in segment order."""
    found = [
        (parsed[1], p)
        for p in Path(out).glob(f"participant-{check_participant(participant)}*.mcap")
        if (parsed := parse_segment(p)) is not None and parsed[0] == participant
    ]
    return [p for _, p in sorted(found)]


def expand_recordings(paths: Iterable[Path | str]) -> dict[str, list[Path]]:
    """Participant -> its segments in order, from files and directories: a directory stands for
    every recording in it, a segment's path for every segment of that participant beside it.
    A file whose name is not a segment's is taken as a participant of its own (its stem)."""
    out: dict[str, list[Path]] = {}
    for raw in paths:
        path = Path(raw)
        if path.is_dir():
            names = sorted({parsed[0] for p in path.glob("participant-*.mcap") if (parsed := parse_segment(p))})
            for participant in names:
                _merge(out, participant, segments_of(path, participant))
        elif not path.exists():
            raise FileNotFoundError(f"recording {str(path)!r} does not exist")
        elif (parsed := parse_segment(path)) is not None:
            _merge(out, parsed[0], segments_of(path.parent, parsed[0]))
        else:
            _merge(out, path.stem, [path])
    return out


def _merge(out: dict[str, list[Path]], participant: str, paths: list[Path]) -> None:
    have = out.setdefault(participant, [])
    have.extend(p for p in paths if p not in have)
