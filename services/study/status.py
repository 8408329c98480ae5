"""What a participant's session is doing, for the experimenter's console and the participant's
pages: a ``SessionStatus`` on ``study/session``, published on every change of phase and about
twice a second besides (so a console opened late, or a restarted viz bridge, is up to date
within half a second). The running attempt's time comes from the orchestrator's progress
callback and goes out with the next periodic publication, not on every robot state."""

from __future__ import annotations

import threading

import msgspec

from common.keys import Topic
from common.messages import SessionStatus
from common.service import Node

__all__ = ["StatusBoard", "PERIOD_S"]

#: Wall-clock period (s) of the publication between changes.
PERIOD_S = 0.5


class StatusBoard:
    """Holds the session's SessionStatus and publishes it; ``close()`` stops the periodic thread."""

    def __init__(self, node: Node, status: SessionStatus, period_s: float = PERIOD_S) -> None:
        self._pub = node.publisher(Topic.SESSION)
        self._lock = threading.Lock()
        self.status = status
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(period_s,), name="session-status", daemon=True)
        self._thread.start()

    def update(self, publish: bool = True, **fields) -> SessionStatus:
        """Change ``fields`` (SessionStatus's); publish at once unless ``publish`` is False."""
        with self._lock:
            self.status = msgspec.structs.replace(self.status, **fields)
            status = self.status
        if publish:
            self._pub.put(status)
        return status

    def _run(self, period_s: float) -> None:
        while not self._stop.wait(period_s):
            with self._lock:
                status = self.status
            self._pub.put(status)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
