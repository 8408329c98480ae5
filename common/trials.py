"""How a service follows the study's trials: each announcement acted on once, each acknowledged,
and nothing acted on that the running study did not send.

The orchestrator announces a trial with a ``trial_start`` TrialEvent and starts the attempt
only when every service it needs has answered with a ``TrialAck``; until then it publishes the
same announcement again. ``TrialFollower`` is the service's side of that handshake:

- a ``trial_start`` is handed to ``on_start`` once per announcement, identified by
  (trial_id, stamp_ns): the orchestrator stamps an announcement once and repeats it unchanged,
  so a repeat is recognised, while a restarted orchestrator (a new stamp) is obeyed even if
  its trial ids collide with the old one's;
- every ``trial_start`` that is acted on, repeat or not, is acknowledged after ``on_start`` has
  returned, so an acknowledgement means "instructed", not merely "received";
- every other event kind goes to ``on_other``.

Trial events are checked against the running study before anything acts on them (a stray
``round_end`` once stopped the simulated operator mid-trial and lost the attempt):

- sender: only the study's registered session (``common.senders``; any sender while no study
  is registered on the rig);
- a ``trial_start`` must name an object of the scene (when the follower knows the scene); one
  that does not is not acknowledged, so the orchestrator reports the rig fault by name;
- ``trial_end`` and ``skip`` must name the trial in force;
- a ``round_end`` between a trial_start and its end is out of protocol (the study sends it
  after the round's last trial ended) and is refused; a ``round_start`` then is taken: only a
  study that restarted mid-trial sends one (``services.study`` resuming), and the trial it
  interrupted is over.

A rejected event is counted in ``node.counters`` (``rejected_trial_event`` and
``rejected_trial_event_<reason>``) and logged at most every 5 s; it never raises. So is an
``on_start`` that raises ValueError (bad content the checks above did not catch).
"""

from __future__ import annotations

import threading
from typing import Callable, Iterable

from common.keys import Topic
from common.messages import TrialAck, TrialEvent
from common.service import Node
from common.throttle import Throttle

__all__ = ["TrialFollower", "STUDY_SERVICE"]

#: The service whose trial events are obeyed (the orchestrator's node: rig, rig study, services.study).
STUDY_SERVICE = "study"


class TrialFollower:
    """Subscribes ``node`` to the trial events and acknowledges each trial_start.
    ``objects``: the scene's object ids (None: any object is taken)."""

    def __init__(
        self,
        node: Node,
        on_start: Callable[[TrialEvent], None],
        on_other: Callable[[TrialEvent], None] | None = None,
        objects: Iterable[str] | None = None,
    ) -> None:
        self.name = node.name
        self.node = node
        self._on_start, self._on_other = on_start, on_other
        self.objects = frozenset(objects) if objects is not None else None
        self._lock = threading.Lock()
        self.current: tuple[int, int] | None = None  # (trial_id, stamp_ns) of the trial in force
        self.running = False  # between the trial in force's start and its end
        self.repeats = 0  # announcements that arrived again (the orchestrator re-announced)
        self._warn = Throttle()
        self._acks = node.publisher(Topic.TRIAL_ACK)
        node.subscribe(Topic.TRIAL_EVENT, self._on_event, only_from=STUDY_SERVICE)

    @property
    def trial_id(self) -> int:
        """The trial this service was last instructed for (0 before any)."""
        return self.current[0] if self.current else 0

    @property
    def rejected(self) -> int:
        return self.node.counters["rejected_trial_event"]

    def _on_event(self, event: TrialEvent) -> None:
        if event.kind != "trial_start":
            with self._lock:
                reason = self._check_other(event)
                if reason is None and event.kind in ("trial_end", "skip", "round_start"):
                    self.running = False
            if reason is not None:
                self._reject(event, reason)
            elif self._on_other:
                self._on_other(event)
            return
        if self.objects is not None and event.object is not None and event.object not in self.objects:
            self._reject(event, "unknown_object")
            return
        with self._lock:
            announcement = (event.trial_id, event.stamp_ns)
            if announcement != self.current:
                try:
                    self._on_start(event)
                except ValueError as exc:  # bad content: counted, not a traceback per repeat
                    self._reject(event, "refused", str(exc))
                    return
                self.current, self.running = announcement, True
            else:
                self.repeats += 1
        self._acks.put(TrialAck(service=self.name, trial_id=event.trial_id, trial_stamp_ns=event.stamp_ns))

    def _check_other(self, event: TrialEvent) -> str | None:
        """Why ``event`` (not a trial_start) is not the running study's, or None."""
        if event.kind in ("trial_end", "skip"):
            if self.current is None or event.trial_id != self.current[0]:
                return "not_the_trial_in_force"
            return None
        if self.running and event.kind == "round_end":  # the study sends it only after the round's trials
            return "round_end_during_trial"
        return None

    def _reject(self, event: TrialEvent, reason: str, detail: str = "") -> None:
        counters = self.node.counters
        counters["rejected_trial_event"] += 1
        counters[f"rejected_trial_event_{reason}"] += 1
        if self._warn.ready():
            obj = repr(event.object)[:40]
            self.node.log.warning(
                "ignored trial event %s (trial %d, object %s): %s%s (%d rejected so far)",
                event.kind,
                event.trial_id,
                obj,
                reason.replace("_", " "),
                f": {detail[:200]}" if detail else "",
                counters["rejected_trial_event"],
            )
