"""The experimenter's console, the bridge's side: what the page shows and what its presses do.

``Console`` has no I/O of its own (console_page.py serves it, ``wire`` connects it to the rig):

- what the page shows (``view()``): the study runner's newest SessionStatus (session_feed.py),
  the rig's health table as ``rig health`` prints it (common/health_table.py: per service alive,
  rates, rejections), and the rig faults the study's orchestrator published (newest first, the
  last ``FAULTS_KEPT``);
- what a press does (``take(text)``): the page's ``{"type": "action", "action": ..., "reason":
  ...}`` becomes one ``ExperimenterAction`` with a fresh ``action_id``, published on
  ``study/experimenter`` (a blocking topic: a press is never dropped on congestion), which the
  runner takes from this bridge's session only. redo_trial and skip_object need a reason.
  ``reregister_headset`` also puts the connected headset clients into registration
  (``request_registration``, set by the web view). Anything else the page sends is refused
  with a message for the page and counted in ``rejected_messages``; it never reaches the rig.

Which controls are enabled follows the runner's phase (``enabled``), on the page; the runner is
the authority and records what it did with each action (``SessionStatus.last_action``).
"""

from __future__ import annotations

import logging
import threading
import uuid
from collections import Counter, deque
from typing import Any, Callable, get_args

import msgspec
import zenoh

from common import codec, health_table
from common.context import RigFault, fault_key
from common.keys import Topic
from common.messages import ExperimenterAction, ExperimenterActionKind, SessionStatus, Text
from common.service import AliveSet, Node, Publisher
from common.throttle import Throttle
from services.viz_bridge.session_feed import STUDY, SessionFeed

__all__ = ["Console", "Refused", "wire", "enabled", "ACTIONS", "NEEDS_REASON", "FAULTS_KEPT"]

log = logging.getLogger("sc.viz_bridge.console")

ACTIONS: tuple[str, ...] = get_args(ExperimenterActionKind)
#: Actions that the runner records with the experimenter's words: a press without them is refused.
NEEDS_REASON = frozenset({"redo_trial", "skip_object"})
FAULTS_KEPT = 50


class Refused(Exception):
    """A page message that is not a press the bridge can publish (the message says why)."""


class _Press(msgspec.Struct, frozen=True, forbid_unknown_fields=True, tag_field="type", tag="action"):
    action: ExperimenterActionKind
    reason: Text = ""


def enabled(status: SessionStatus | None) -> dict[str, bool]:
    """Which controls make sense in ``status``'s phase (all but re-registration off without a runner)."""
    if status is None:
        return {a: a == "reregister_headset" for a in ACTIONS}
    phase, waiting = status.phase, status.waiting_for
    running = phase in ("trial", "paused")
    return {
        "start_practice": waiting == "start_practice",
        "end_practice": phase == "practice",
        "start_round": waiting == "start_round",
        "start_trial": waiting == "start_trial",
        "pause": phase in ("trial", "practice"),
        "resume": phase == "paused",
        "redo_trial": running,
        "skip_object": running,
        "reregister_headset": True,
        "end_session": phase != "done",
    }


def _session_view(status: SessionStatus | None, age_s: float | None) -> dict | None:
    if status is None:
        return None
    out = msgspec.to_builtins(status)
    out.pop("type", None)
    out["age_s"] = None if age_s is None else round(age_s, 1)
    return out


class Console:
    """The console's state and its presses (thread-safe: zenoh's threads bring the rig's news, the
    web server's loop brings the page's presses). ``token``: what the page must present."""

    def __init__(self, token: str, session: SessionFeed, expect: tuple[str, ...] = health_table.EXPECTED) -> None:
        self.token = token
        self.session = session
        self.expect = expect
        self.publish: Callable[[ExperimenterAction], Any] | None = None  # set by wire
        self.publisher: Publisher | None = None  # (its publisher: tests wait on it)
        self.request_registration: Callable[[], int] | None = None  # set by the web view (its loop)
        self.board: health_table.StatsBoard | None = None
        self.alive: AliveSet | None = None
        self.rejected_messages = 0
        #: The bridge node's counters once wired (refusals show in its stats, hence in ``rig health``).
        self.counters: Counter = Counter()
        self.rejected_faults = 0
        self.sent: Counter = Counter()
        self._faults: deque[dict] = deque(maxlen=FAULTS_KEPT)
        self._lock = threading.Lock()
        self._warn = Throttle()
        self._watchers: list[Callable[[], object]] = []
        session.listen(lambda _status: self.changed())

    # --- news (zenoh threads) ---
    def watch(self, wake: Callable[[], object]) -> Callable[[], None]:
        """Call ``wake()`` on every change (a page's push loop); returns the call that stops it."""
        self._watchers.append(wake)
        return lambda: self._watchers.remove(wake) if wake in self._watchers else None

    def changed(self) -> None:
        for wake in list(self._watchers):
            wake()

    def on_fault(self, fault: RigFault) -> None:
        with self._lock:
            self._faults.appendleft(msgspec.to_builtins(fault))
        self.changed()

    # --- the page ---
    def view(self) -> dict:
        """Everything the page draws, as JSON-able data."""
        status, age = self.session.current()
        latest = self.board.latest() if self.board is not None else {}
        alive = self.alive.snapshot() if self.alive is not None else frozenset()
        with self._lock:
            faults = list(self._faults)
        return {
            "type": "console",
            "connected": self.publish is not None,
            "session": _session_view(status, age),
            "enabled": enabled(status),
            "health": {"header": health_table.HEADER, "rows": health_table.rows(latest, alive, self.expect)},
            "faults": faults,
            "rejected_messages": self.rejected_messages,
        }

    def take(self, text: str | bytes) -> ExperimenterAction:
        """The ExperimenterAction a page message asks for; Refused (counted) when it is none."""
        try:
            try:
                press = msgspec.json.decode(text, type=_Press)
            except (msgspec.DecodeError, msgspec.ValidationError) as exc:
                raise Refused(f"not a console press ({exc})") from None
            reason = press.reason.strip()
            if press.action in NEEDS_REASON and not reason:
                raise Refused(f"{press.action}: give a reason (it is recorded with the action)")
            if self.publish is None:
                raise Refused("this bridge is on no rig: the action would go nowhere")
        except Refused as exc:
            self.rejected_messages += 1
            self.counters["rejected_console_press"] += 1
            if self._warn.ready():
                log.warning("console: refused a message (%s; %d so far)", exc, self.rejected_messages)
            raise
        return ExperimenterAction(action=press.action, action_id=uuid.uuid4().hex, reason=reason)

    def send(self, action: ExperimenterAction) -> None:
        """Publish ``action`` (may wait on a congested link: call it off the event loop)."""
        publish = self.publish
        if publish is None:
            raise Refused("this bridge is on no rig")
        publish(action)
        self.sent[action.action] += 1
        log.info("console: %s (%s)%s", action.action, action.action_id, f": {action.reason}" if action.reason else "")


def wire(node: Node, console: Console) -> None:
    """Connect ``console`` to the rig of ``node``: actions out; the stats keys, the liveliness
    tokens and the study's rig faults in. Call before ``node.announce()``."""
    pub = node.publisher(Topic.EXPERIMENTER)
    console.board = health_table.StatsBoard(node.session, node.rig)
    node._entities.append(console.board)  # undeclared with the node
    console.alive = node.watch_alive(lambda _service, _alive: console.changed())
    senders = node.senders
    warn = Throttle()

    def on_fault(sample: zenoh.Sample) -> None:
        if not senders.admits(STUDY, sample):
            node.counters["foreign_rig_fault"] += 1
            return
        try:
            fault = codec.decode(sample.payload.to_bytes(), RigFault)
        except codec.DecodeFailure as exc:
            console.rejected_faults += 1
            if warn.ready():
                log.warning("console: undecodable rig fault dropped (%s)", exc.reason)
            return
        console.on_fault(fault)

    node._entities.append(node.session.declare_subscriber(fault_key(node.rig), on_fault))
    console.counters = node.counters
    console.publisher, console.publish = pub, pub.put
