"""The manual and the README name only what exists: every repository path they mention
(``services/robot_sim/limits.py``, ``bench/study.py``) is a file or folder of the checkout, and
every dotted name (``common.keys.BLOCKING``, ``common.measures.TrialLog``) imports. A file moved or
renamed fails here with the page's stale mention, not silently in a reader's hands."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOPS = "common|services|rig|analysis|bench|tests|deploy|docs"
PAGES = [*sorted((ROOT / "docs").glob("*.md")), ROOT / "README.md"]


def _mentions(pattern: str) -> dict[str, str]:
    """mention -> the first page that has it."""
    found: dict[str, str] = {}
    for page in PAGES:
        for match in re.findall(pattern, page.read_text()):
            found.setdefault(match, page.name)
    return found


def _resolves(dotted: str) -> bool:
    parts = dotted.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ImportError:
            continue
        try:
            for attr in parts[k:]:
                obj = getattr(obj, attr)
        except AttributeError:
            return False
        return True
    return False


def test_every_path_the_pages_mention_exists():
    paths = _mentions(rf"(?<![\w/.<-])((?:{TOPS})/[\w./-]*\w)")
    assert len(paths) > 50
    missing = sorted(f"{page}: {path}" for path, page in paths.items() if not (ROOT / path).exists())
    assert missing == []


def test_every_dotted_name_the_pages_mention_imports():
    names = _mentions(r"`((?:common|services|rig|analysis)(?:\.\w+)+)`")
    assert len(names) > 5
    missing = sorted(f"{page}: {name}" for name, page in names.items() if not _resolves(name))
    assert missing == []
