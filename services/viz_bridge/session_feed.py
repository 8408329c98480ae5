"""The study runner's ``SessionStatus`` as the bridge's pages see it.

The runner (service ``study``) publishes its session's status on ``study/session`` on every change
and about twice a second. ``SessionFeed`` keeps the newest, taken only from the study's own
sessions (common.senders: a stranger's is counted in ``counters["foreign_session"]`` and
dropped), and hands each one to its listeners: the experimenter's console (console.py) and the
web view, which forwards what the participant's pages need (phase, pad, practice time left) to
the headset client over its WebSocket and answers ``GET /session`` for the tutorial and survey
pages (tutorial_page.py). No I/O of its own.
"""

from __future__ import annotations

import threading
import time
from typing import Callable

from common.keys import Topic
from common.messages import SessionStatus
from common.service import Node

__all__ = ["SessionFeed", "wire", "STUDY", "public_view"]

#: The service whose session status is taken.
STUDY = "study"


def public_view(status: SessionStatus | None, age_s: float | None) -> dict:
    """What a participant's page may see of the session: its phase, pad and practice time left
    (not who the participant is, nor the round's alpha)."""
    if status is None:
        return {"phase": "", "pad": "", "practice_left_s": 0.0, "age_s": None}
    return {
        "phase": status.phase,
        "pad": status.pad,
        "practice_left_s": status.practice_left_s,
        "age_s": None if age_s is None else round(age_s, 1),
    }


class SessionFeed:
    """The newest SessionStatus (thread-safe) and who wants each one."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self.received = 0
        self._lock = threading.Lock()
        self._status: SessionStatus | None = None
        self._at = 0.0
        self._listeners: list[Callable[[SessionStatus], None]] = []

    def listen(self, listener: Callable[[SessionStatus], None]) -> None:
        """Call ``listener(status)`` (on zenoh's thread: hand over, return) with every status."""
        self._listeners.append(listener)

    def on_status(self, status: SessionStatus) -> None:
        with self._lock:
            self.received += 1
            self._status, self._at = status, self.clock()
        for listener in self._listeners:
            listener(status)

    def current(self) -> tuple[SessionStatus | None, float | None]:
        """The newest status and how long ago it came (s), or (None, None)."""
        with self._lock:
            if self._status is None:
                return None, None
            return self._status, self.clock() - self._at


def wire(node: Node, feed: SessionFeed) -> None:
    """Subscribe ``feed`` to the study's session status (call before ``node.announce()``)."""
    node.subscribe(Topic.SESSION, feed.on_status, only_from=STUDY)
