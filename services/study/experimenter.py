"""The experimenter's controls of a participant's session, as the study runner takes them.

The console (``/experimenter`` on the viz bridge) publishes an ``ExperimenterAction`` for each
press; the runner takes them from the viz bridge's session only (a stranger's are counted and
dropped, common.senders) and each ``action_id`` once (the console may send a press again):

- ``start_practice``, ``start_round``, ``start_trial``: what the runner waits for before the
  practice period, before each round and (with ``--confirm-trials``) before each trial; a press
  counts only while the runner waits for it, so a double click never starts the next round too.
- ``end_practice``: ends the practice period early.
- ``pause`` / ``resume``: the rig holds (robot_sim holds the arm, the arbiter's alpha 0) and
  the running attempt's clock stops, recorded as TrialEvents ``pause`` and ``resume``
  (services/study/orchestrator.py ``hold``); taken in order by one worker thread, because each is a
  round trip to two services.
- ``redo_trial``: the running trial is a rig fault with the experimenter's reason and runs
  again; ``skip_object``: the running object is skipped, recorded as the experimenter's skip
  (a RigFault naming the reason after the trial's ``skip``), not as failures.
- ``reregister_headset``: the viz bridge acts on it itself (its headset clients open the
  registration); the runner only logs it. ``end_session``: the session stops, as Ctrl-C would
  (run the same command again to resume).

Every press is in the recording as it arrived (the recorder records ``study/experimenter``),
and what the runner did with it in the trial events and faults it caused.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import OrderedDict
from typing import TYPE_CHECKING, Callable

from common.keys import Topic
from common.messages import ExperimenterAction
from common.service import Node
from services.study.orchestrator import Orchestrator, RigNotReady

__all__ = ["Experimenter", "WAITED", "CONSOLE_SERVICE", "paced_by_console"]

if TYPE_CHECKING:
    from services.study.status import StatusBoard

log = logging.getLogger("sc.study")

#: The session that speaks for the console (its page is served by the viz bridge).
CONSOLE_SERVICE = "viz_bridge"
#: Actions the runner waits for.
WAITED = ("start_practice", "start_round", "start_trial")
#: action_ids remembered for telling a repeat (bounded).
REMEMBERED = 1024


class Experimenter:
    """Takes the console's actions for ``orchestrator``'s session; ``stop`` is set by end_session."""

    def __init__(self, node: Node, orchestrator: Orchestrator, stop: threading.Event) -> None:
        self.orch, self.stop = orchestrator, stop
        self.practice_ended = threading.Event()
        self.last_action = ""  # action_id of the newest action taken
        self.taken: list[ExperimenterAction] = []
        self.on_hold: Callable[[bool], None] | None = None  # after a pause or resume took effect
        self.ignored = 0  # presses of a control nobody waited for, or with no trial running
        self._seen: OrderedDict[str, None] = OrderedDict()
        self._lock = threading.Condition()
        self._waiting: str | None = None
        self._pressed = False
        self._holds: queue.SimpleQueue[bool | None] = queue.SimpleQueue()
        self._worker = threading.Thread(target=self._hold_loop, name="experimenter-hold", daemon=True)
        self._worker.start()
        node.subscribe(Topic.EXPERIMENTER, self._on_action, only_from=CONSOLE_SERVICE)

    def _on_action(self, action: ExperimenterAction) -> None:
        with self._lock:
            if action.action_id in self._seen:
                return  # a repeat of a press already taken
            self._seen[action.action_id] = None
            while len(self._seen) > REMEMBERED:
                self._seen.popitem(last=False)
            self.taken.append(action)
            self.last_action = action.action_id
            kind = action.action
            if kind in WAITED:
                if self._waiting == kind:
                    self._pressed = True
                    self._lock.notify_all()
                else:
                    self.ignored += 1
                    log.info(
                        "experimenter: %s pressed while the session waits for %s: ignored",
                        kind,
                        self._waiting or "nothing",
                    )
                return
        log.info("experimenter: %s%s", kind, f" ({action.reason})" if action.reason else "")
        if kind in ("pause", "resume"):
            self._holds.put(kind == "pause")
        elif kind in ("redo_trial", "skip_object"):
            if not self.orch.request("redo" if kind == "redo_trial" else "skip", action.reason):
                self.ignored += 1
                log.info("experimenter: %s with no trial running: ignored", kind)
        elif kind == "end_practice":
            self.practice_ended.set()
        elif kind == "end_session":
            self.stop.set()
            with self._lock:
                self._lock.notify_all()

    def wait_for(self, kind: str, timeout: float | None = None) -> bool:
        """Wait for the experimenter's ``kind`` press (one of WAITED); False when the session was
        stopped (or ``timeout`` s passed) first."""
        if kind not in WAITED:
            raise ValueError(f"kind: {kind!r} is not one of {', '.join(WAITED)}")
        end = None if timeout is None else time.monotonic() + timeout
        with self._lock:
            self._waiting, self._pressed = kind, False
            try:  # in slices: ``stop`` may be set by a signal handler, which cannot notify
                while not (self._pressed or self.stop.is_set()):
                    if end is not None and time.monotonic() >= end:
                        break
                    self._lock.wait(0.1)
                return self._pressed and not self.stop.is_set()
            finally:
                self._waiting, self._pressed = None, False

    @property
    def waiting_for(self) -> str:
        with self._lock:
            return self._waiting or ""

    def wait_resumed(self) -> bool:
        """Block while the rig is paused; False when the session was stopped first."""
        while self.orch.paused and not self.stop.is_set():
            self.stop.wait(0.05)
        return not self.stop.is_set()

    def _hold_loop(self) -> None:
        while True:
            paused = self._holds.get()
            if paused is None:
                return
            if paused == self.orch.paused:
                continue  # pause while paused, resume while running: nothing to do
            try:
                self.orch.hold(paused)
                if self.on_hold:
                    self.on_hold(paused)
            except RigNotReady as exc:  # robot_sim or the arbiter did not answer: the rig's fault shows elsewhere
                log.error("experimenter: %s failed: %s", "pause" if paused else "resume", exc)

    def close(self) -> None:
        self._holds.put(None)
        self._worker.join(timeout=5.0)


def paced_by_console(
    node: Node, orchestrator: Orchestrator, plan, stop: threading.Event, pad: str
) -> tuple["Experimenter", "StatusBoard"]:
    """The Experimenter and the StatusBoard of a person's session of ``plan`` (``pad``: the
    mapping the tutorial draws, '' for the keyboard); close both when the session ends."""
    from common.messages import SessionStatus
    from services.study.status import StatusBoard

    board = StatusBoard(
        node,
        SessionStatus(
            participant=plan.participant,
            condition=plan.condition,
            phase="starting",
            trials_total=len(plan.trials()),
            pad=pad,
        ),
    )
    return Experimenter(node, orchestrator, stop), board
