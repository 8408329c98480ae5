"""How a service follows the study's trials: each announcement acted on once, each acknowledged.

The orchestrator announces a trial with a ``trial_start`` TrialEvent and starts the attempt
only when every service it needs has answered with a ``TrialAck``; until then it publishes the
same announcement again. ``TrialFollower`` is the service's side of that handshake:

- a ``trial_start`` is handed to ``on_start`` once per announcement, identified by
  (trial_id, stamp_ns): the orchestrator stamps an announcement once and repeats it unchanged,
  so a repeat is recognised, while a restarted orchestrator (a new stamp) is obeyed even if
  its trial ids collide with the old one's;
- every ``trial_start`` that arrives, repeat or not, is acknowledged after ``on_start`` has
  returned, so an acknowledgement means "instructed", not merely "received";
- every other event kind goes to ``on_other``.
"""

from __future__ import annotations

import threading
from typing import Callable

from common.keys import Topic
from common.messages import TrialAck, TrialEvent
from common.service import Node

__all__ = ["TrialFollower"]


class TrialFollower:
    """Subscribes ``node`` to the trial events and acknowledges each trial_start."""

    def __init__(self, node: Node, on_start: Callable[[TrialEvent], None],
                 on_other: Callable[[TrialEvent], None] | None = None) -> None:
        self.name = node.name
        self._on_start, self._on_other = on_start, on_other
        self._lock = threading.Lock()
        self.current: tuple[int, int] | None = None  # (trial_id, stamp_ns) of the trial in force
        self.repeats = 0  # announcements that arrived again (the orchestrator re-announced)
        self._acks = node.publisher(Topic.TRIAL_ACK)
        node.subscribe(Topic.TRIAL_EVENT, self._on_event)

    @property
    def trial_id(self) -> int:
        """The trial this service was last instructed for (0 before any)."""
        return self.current[0] if self.current else 0

    def _on_event(self, event: TrialEvent) -> None:
        if event.kind != "trial_start":
            if self._on_other:
                self._on_other(event)
            return
        with self._lock:
            announcement = (event.trial_id, event.stamp_ns)
            if announcement != self.current:
                self._on_start(event)
                self.current = announcement
            else:
                self.repeats += 1
        self._acks.put(TrialAck(service=self.name, trial_id=event.trial_id, trial_stamp_ns=event.stamp_ns))
