"""Results of a power run kept in its ``--out`` folder as they arrive, so an interrupted run
resumes where it stopped.

``settings.json`` holds what the results depend on (the population file's content, the seed, the
pool, the objects, ...): a folder written with other settings is refused, naming what differs,
rather than mixed. Results are JSON lines appended and flushed one at a time (``pool.jsonl``: a
pool participant's tables; ``studies.jsonl``: one study's outcome); a run killed mid-line leaves
a torn last line, which the next run drops (and runs that task again).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Iterator

__all__ = ["ResultCache", "CacheMismatch"]


class CacheMismatch(ValueError):
    """The folder holds results of other settings."""


class ResultCache:
    def __init__(self, out: Path, settings: dict) -> None:
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        settings = json.loads(json.dumps(settings))  # as it reads back (tuples are lists)
        path = self.out / "settings.json"
        if path.exists():
            old = json.loads(path.read_text())
            differ = sorted(k for k in set(old) | set(settings) if old.get(k) != settings.get(k))
            if differ:
                raise CacheMismatch(
                    f"{self.out} holds a power run with other settings ({', '.join(differ)} differ): "
                    "use another --out, or delete the folder to start again"
                )
        else:
            tmp = path.with_suffix(".tmp")
            tmp.write_text(json.dumps(settings, indent=2, sort_keys=True))
            tmp.replace(path)

    def read(self, name: str) -> Iterator[dict]:
        """Every complete line of ``name`` (a torn last line is dropped and cut off the file, so the
        lines appended next stay whole)."""
        path = self.out / name
        if not path.exists():
            return
        data = path.read_bytes()
        end = data.rfind(b"\n") + 1
        if end < len(data):
            with open(path, "r+b") as f:
                f.truncate(end)
        for line in data[:end].splitlines():
            yield json.loads(line)

    def append(self, name: str, doc: dict) -> None:
        with open(self.out / name, "ab") as f:
            f.write(json.dumps(doc, separators=(",", ":")).encode() + b"\n")
            f.flush()
            os.fsync(f.fileno())
