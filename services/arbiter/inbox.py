"""The arbiter node's inbox: the latest RobotState, UserCommand and Belief, and one condition
that wakes the worker when a message it answers to arrives.

``common.service.Latest`` is a ring of one per topic, but the arbiter must wake on *either* a
state or a user command (the brief: answer as soon as one arrives, no timer tick), and in
lockstep also on a belief; so the three rings share one condition here. Offers run on zenoh's
threads and only store and notify.

A UserCommand replaced by a newer one before any answer used it was coalesced: counted in
``counters["coalesced"]`` (the node's), so a flood shows as a number, not as silence.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from typing import Callable

from common.messages import Belief, RobotState, UserCommand

__all__ = ["Inbox", "Snapshot"]

Snapshot = tuple[RobotState, "UserCommand | None", "Belief | None"]


class Inbox:
    """Latest-only holder of the three inputs of the arbiter."""

    def __init__(self, counters: Counter[str] | None = None) -> None:
        self.counters: Counter[str] = counters if counters is not None else Counter()
        self._cond = threading.Condition()
        self._state: RobotState | None = None
        self._user: UserCommand | None = None
        self._belief: Belief | None = None
        self._fresh = False  # a state or user command arrived since the last take
        self._user_used = True  # the held user command went into an answer (or there is none)
        self._belief_fresh = False  # a belief arrived since the last take (real time: prepare u_r)
        # Lockstep: the state seq ``wait_answers`` waits on, and whether it needs a belief; an
        # offer wakes it only once its answers are complete (one wake-up a state, not three).
        self._awaited: int | None = None
        self._need_belief: Callable[[], bool] = lambda: True

    # --- zenoh side ---
    def offer_state(self, msg: RobotState) -> None:
        with self._cond:
            if self._state is not None and msg.seq < self._state.seq:
                # The simulator restarted (its seq starts over): answers held for the old run
                # would satisfy the lockstep wait for states they never saw.
                self._user = self._belief = None
            self._state, self._fresh = msg, True
            self._cond.notify_all()

    def offer_user(self, msg: UserCommand) -> None:
        with self._cond:
            if not self._user_used:
                self.counters["coalesced"] += 1
            self._user, self._fresh, self._user_used = msg, True, False
            self._notify()

    def offer_belief(self, msg: Belief) -> None:
        with self._cond:
            self._belief, self._belief_fresh = msg, True
            self._notify()  # lockstep waits on it; real time prepares u_r off the input path

    def _notify(self) -> None:
        """Wake the worker (with the lock held): at once, unless it waits in lockstep for answers
        that are still incomplete."""
        if self._awaited is None or self._complete(self._awaited, self._need_belief):
            self._cond.notify_all()

    def _complete(self, k: int, need_belief: Callable[[], bool]) -> bool:
        return (
            self._user is not None
            and self._user.state_seq >= k
            and (not need_belief() or (self._belief is not None and self._belief.state_seq >= k))
        )

    def wake(self) -> None:
        with self._cond:
            self._cond.notify_all()

    # --- worker side ---
    def take_fresh(self, timeout: float) -> Snapshot | None:
        """Real time: wait up to ``timeout`` s for a new state or user command; return the
        latest inputs (None when nothing new arrived or no state is held yet)."""
        with self._cond:
            if not self._fresh:
                self._cond.wait(timeout)
            fresh, self._fresh = self._fresh, False
            if not fresh or self._state is None:  # nothing to answer before the first state
                return None
            self._user_used = True
            return self._state, self._user, self._belief

    def take_work(self, timeout: float) -> tuple[bool, Snapshot] | None:
        """Real time: wait up to ``timeout`` s for a new state, user command or belief. Returns
        (answer, inputs): answer is True when a state or user command arrived (publish a
        command), False when only a belief did (compute u_r now, so that the next user command
        is answered with a blend alone). None when nothing new arrived or no state is held."""
        with self._cond:
            if not (self._fresh or self._belief_fresh):
                self._cond.wait(timeout)
            fresh, belief_fresh = self._fresh, self._belief_fresh
            self._fresh = self._belief_fresh = False
            if not (fresh or belief_fresh) or self._state is None:
                return None
            if fresh:
                self._user_used = True
            return fresh, (self._state, self._user, self._belief)

    def take_state(self, timeout: float, after_seq: int) -> RobotState | None:
        """Lockstep: wait up to ``timeout`` s for a state other than ``after_seq``."""
        with self._cond:
            if self._state is None or self._state.seq == after_seq:
                self._cond.wait(timeout)
            if self._state is None or self._state.seq == after_seq:
                return None
            return self._state

    def wait_answers(
        self,
        state: RobotState,
        need_belief: Callable[[], bool],
        deadline: float,
        stop: threading.Event,
        poll_s: float = 0.05,
    ) -> tuple[Snapshot, bool]:
        """Lockstep: wait until a UserCommand and (when ``need_belief()``) a Belief answering
        ``state`` are held, a newer state arrives, ``deadline`` (time.monotonic) passes or
        ``stop`` is set. Returns the inputs to answer with (the newest state) and whether the
        answers were complete."""
        k = state.seq
        with self._cond:
            self._need_belief = need_belief
            try:
                while True:
                    current = self._state if self._state is not None else state
                    if current.seq != k:  # the simulator moved on (it asked again, or reset): answer the newest
                        k = current.seq
                    complete = self._complete(k, need_belief)
                    now = time.monotonic()
                    if complete or now >= deadline or stop.is_set():
                        self._fresh, self._user_used = False, True
                        return (current, self._user, self._belief), complete
                    self._awaited = k
                    self._cond.wait(min(poll_s, deadline - now))
            finally:
                self._awaited = None
