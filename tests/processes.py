"""The processes a test's study started, read from /proc (the fault tests kill and stop them)."""

from __future__ import annotations

import os
from pathlib import Path


def children(root: int) -> dict[int, str]:
    """Every live process below ``root``: pid -> command line (a zombie has none)."""
    parents: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                ppid = int(Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            parents.setdefault(ppid, []).append(int(d))
    found, todo = {}, [root]
    while todo:
        for pid in parents.get(todo.pop(), []):
            try:
                found[pid] = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            todo.append(pid)
    return found


def recorder_pid(root: int) -> int:
    """The pid of the (first) recorder process below ``root``."""
    return next(p for p, cmd in children(root).items() if "-m services.recorder " in cmd)
