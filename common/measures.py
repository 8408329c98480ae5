"""The paper's objective measures of one grasp trial, computed from the messages of the trial.

- completion effort: user actions per successful grasp. A *user action* is one discrete input:
  an active input tick whose nearest unit action in U differs from the previous tick's (a new
  press or a change of direction), a mode switch, or a gripper press. Holding a direction is one
  action, as a person pushing a stick once is. (The paper counts "user actions" without saying
  how; counting raw 50 Hz ticks would make the number depend on the input rate.)
- acceptance of assistance: percentage of the trial's input ticks with no active user input.
- time to grasp (s of message time), failed grasp attempts, and the time until inference first
  named the instructed object as the goal (None if it never did).

The log is fed in message order by either the in-process batch simulation or the zenoh
orchestrator, so both report identical numbers for identical streams. Over zenoh, where the
operator's commands and the robot's states come from two publishers and may arrive in either
order, a ``CommandGate`` decides which UserCommands are the trial's by what they answer, not by
when they arrive; the orchestrator (live) and the recorder's replay (from a recording) share it,
which is what makes their measures equal.

Only the rig's own input counts. Live, the orchestrator takes UserCommands from the input
service's session alone (``common.senders``: a stranger's flood is dropped before the gate).
From content alone, which is all a recording has, the gate adds two rules that the rig's own
operator never trips: a state is answered once (the first command answering it counts, a
second answer to the same state is another source's), and once a trial's commands answer
states (the simulated operator), a command that answers none (``state_seq`` 0, a script's or a
pad's) is not the trial's. Both are counted in ``CommandGate.foreign``.
"""

from __future__ import annotations

from collections import OrderedDict, deque
from dataclasses import asdict, dataclass, field

import numpy as np

from common.geometry import ActionSet, pose_arrays, pose_distance
from common.messages import Belief, GraspEvent, RobotState, Scene, UserCommand

__all__ = [
    "MAX_FAILURES",
    "TrialMeasures",
    "TrialLog",
    "CommandGate",
    "Pauses",
    "attempt_overdue",
    "distance_to_object",
]

#: The protocol's limit: four failed grasps on an object and it is skipped.
MAX_FAILURES = 4


@dataclass(frozen=True)
class TrialMeasures:
    object: str
    alpha: float
    seed: int
    success: bool
    failures: int
    time_to_grasp_s: float | None
    completion_effort: int
    acceptance_pct: float
    time_to_correct_goal_s: float | None
    input_ticks: int
    active_ticks: int
    mode_switches: int
    grasp: str | None = None

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class Pauses:
    """The experimenter's pauses of one trial: spans [pause, resume) of message time (the stamps
    of the TrialEvents ``pause`` and ``resume``; one still open is a pause in force). A trial's
    clock stops in them: attempt times, the attempt's time limit, and input (a command answering
    a state inside a pause, or arriving while one is in force, is not the participant's effort:
    the arm is held)."""

    spans: list[list] = field(default_factory=list)

    def pause(self, stamp_ns: int) -> None:
        if not self.spans or self.spans[-1][1] is not None:
            self.spans.append([stamp_ns, None])

    def resume(self, stamp_ns: int) -> None:
        if self.spans and self.spans[-1][1] is None:
            self.spans[-1][1] = max(stamp_ns, self.spans[-1][0])

    @property
    def paused(self) -> bool:
        return bool(self.spans) and self.spans[-1][1] is None

    def covers(self, t: int) -> bool:
        return any(a <= t and (b is None or t < b) for a, b in self.spans)

    def within(self, lo: int, hi: int) -> int:
        """Paused message time (ns) between stamps ``lo`` and ``hi``."""
        return sum(max(0, min(hi, hi if b is None else b) - max(lo, a)) for a, b in self.spans)


@dataclass
class TrialLog:
    """Accumulates one trial's messages and turns them into TrialMeasures.

    A trial is one or more attempts, each with its own trial_id (the states of the running
    attempt are fed to ``on_state``). An attempt ends at its first success or failure, or, with
    ``max_attempt_s``, at its first state more than that after the attempt's first state (a
    timeout: a failed grasp, the operator gave up); whatever comes of an ended attempt later (a
    second failure before the next attempt's reset, a grasp after the timeout) is not its. The
    orchestrator, the in-process simulation and the recording's replay all end attempts by
    these rules, so their failure counts agree whatever the timing.

    Times (to the grasp, to the correct goal) count the message time spent in the trial's
    attempts, from each attempt's first state to its end: the ticks a rig runs between an
    attempt's end and the reset into the next (as many as the machine's load makes them) are not
    the participant's. The correct goal is the first belief naming the object that answers a
    state inside an attempt, decided by the stamps when the measures are taken, not by the order
    beliefs and states arrive in (they come from different publishers)."""

    object: str
    alpha: float
    seed: int = 0
    max_attempt_s: float | None = None
    actions: ActionSet = field(default_factory=ActionSet)
    start_ns: int | None = None
    input_ticks: int = 0
    active_ticks: int = 0
    effort: int = 0
    failures: int = 0
    success_ns: int | None = None
    grasp: str | None = None
    _goal_ns: list[int] = field(default_factory=list)  # stamps of the beliefs naming the object
    _last_action: int | None = None
    _last_mode: str | None = None
    _first_switches: int | None = None
    _last_switches: int = 0
    attempt_id: int | None = None  # trial_id of the attempt whose states came last
    attempt_start_ns: int | None = None  # stamp of its first state
    _ended: set[int] = field(default_factory=set)  # trial_ids of the attempts that ended
    _spans: dict[int, list] = field(default_factory=dict)  # trial_id -> [first state's stamp, end's stamp]
    pauses: Pauses = field(default_factory=Pauses)  # the experimenter's (shared with the trial's CommandGate)

    def on_state(self, state: RobotState) -> None:
        """A state of the running attempt (the first of a new trial_id opens the attempt)."""
        if self.start_ns is None:
            self.start_ns = state.stamp_ns
        span = self._spans.setdefault(state.trial_id, [None, None])
        if span[0] is None:
            span[0] = state.stamp_ns
        if state.trial_id != self.attempt_id:
            self.attempt_id, self.attempt_start_ns = state.trial_id, state.stamp_ns
        elif (
            self.max_attempt_s is not None
            and state.trial_id not in self._ended
            and self.success_ns is None
            and self.attempt_start_ns is not None
            and attempt_overdue(self.attempt_start_ns, state.stamp_ns, self.max_attempt_s, self.pauses)
        ):
            self._end(state.trial_id, state.stamp_ns)
            self.failures += 1  # ran out of time: a failed grasp

    def _end(self, trial_id: int, stamp_ns: int) -> None:
        self._ended.add(trial_id)
        self._spans.setdefault(trial_id, [None, None])[1] = stamp_ns

    def attempt_over(self, trial_id: int) -> bool:
        """Whether attempt ``trial_id`` has ended (its grasp succeeded or failed, or it timed out)."""
        return trial_id in self._ended

    def on_user(self, cmd: UserCommand) -> None:
        """Count ``cmd`` if it arrives after the trial's first state and before its success."""
        if self.start_ns is None or self.success_ns is not None:
            return
        self.on_counted_user(cmd)

    def on_counted_user(self, cmd: UserCommand) -> None:
        """Count ``cmd``, which a ``CommandGate`` found to be the trial's (it answers a state
        before the success, even when it arrived after the success's grasp event)."""
        if self.pauses.spans and self.pauses.covers(cmd.stamp_ns):
            return  # the arm was held: not the participant's input
        self.input_ticks += 1
        if self._first_switches is None:
            self._first_switches = cmd.mode_switches
        self._last_switches = cmd.mode_switches
        action = self.actions.nearest(np.asarray(cmd.twist)) if cmd.active else None
        if cmd.active:
            self.active_ticks += 1
        if action is not None and action != self._last_action:
            self.effort += 1
        if self._last_mode is not None and cmd.mode != self._last_mode:
            self.effort += 1
        if cmd.gripper != "none":
            self.effort += 1
        self._last_action, self._last_mode = action, cmd.mode

    def on_belief(self, belief: Belief) -> None:
        """A belief of one of the trial's attempts (any order: see the class docstring)."""
        if belief.inferred_goal == self.object:
            self._goal_ns.append(belief.stamp_ns)

    def on_grasp(self, event: GraspEvent) -> None:
        if self.success_ns is not None or event.trial_id in self._ended or event.outcome not in ("success", "failure"):
            return
        self._end(event.trial_id, event.stamp_ns)
        if event.outcome == "success" and event.object == self.object:
            self.success_ns, self.grasp = event.stamp_ns, event.grasp
        else:
            self.failures += 1  # closing on the wrong object is a failed grasp of this one

    def _trial_time_ns(self, t: int) -> int:
        """Message time spent in the trial's attempts up to stamp ``t`` (an end counts as its attempt's)."""
        total = 0
        for first, end in sorted((span for span in self._spans.values() if span[0] is not None), key=lambda s: s[0]):
            if t < first:
                break
            if end is None or t < end:
                return total + t - first - self.pauses.within(first, t)
            total += end - first - self.pauses.within(first, end)
        return total

    def attempt_elapsed_s(self, stamp_ns: int) -> float:
        """The running attempt's time at ``stamp_ns``, pauses excluded (the live display's)."""
        start = self.attempt_start_ns if self.attempt_start_ns is not None else stamp_ns
        return max(0.0, (stamp_ns - start - self.pauses.within(start, stamp_ns)) * 1e-9)

    def _inside(self, t: int) -> bool:
        """Whether a state stamped ``t`` is one of the trial's attempts' (before that attempt's end)."""
        return any(first is not None and first <= t and (end is None or t < end) for first, end in self._spans.values())

    @property
    def correct_goal_ns(self) -> int | None:
        """The stamp of the first belief naming the object, among those answering a state inside an attempt."""
        inside = [t for t in self._goal_ns if self._inside(t)]
        return min(inside) if inside else None

    @property
    def done(self) -> bool:
        return self.success_ns is not None

    def measures(self) -> TrialMeasures:
        secs = lambda t: None if t is None else round(self._trial_time_ns(t) * 1e-9, 3)  # noqa: E731
        acceptance = 100.0 * (1.0 - self.active_ticks / self.input_ticks) if self.input_ticks else 0.0
        return TrialMeasures(
            object=self.object,
            alpha=self.alpha,
            seed=self.seed,
            success=self.done,
            failures=self.failures,
            time_to_grasp_s=secs(self.success_ns),
            completion_effort=self.effort,
            acceptance_pct=round(acceptance, 2),
            time_to_correct_goal_s=secs(self.correct_goal_ns),
            input_ticks=self.input_ticks,
            active_ticks=self.active_ticks,
            mode_switches=self._last_switches - (self._first_switches or 0),
            grasp=self.grasp,
        )


@dataclass
class _Attempt:
    first_ns: int | None = None  # stamp of the attempt's first state
    end_ns: int | None = None  # stamp of its first success or failure (the state it happened in)
    last_ns: int | None = None  # stamp of its newest state


class CommandGate:
    """Which UserCommands belong to one trial (one ``TrialLog``), decided by content.

    A trial is one or more attempts, each with its own trial_id (``start`` opens each, the
    first one included). A command that answers a state (``state_seq > 0``: the simulated
    operator) counts iff that state, by seq, is one of an attempt's (its trial_id) and lies
    inside the attempt: before the state of the attempt's first success or failure
    (GraspEvent stamp = the stamp of the state it happened in) and, with ``max_attempt_s``, no
    more than that after the attempt's first state (the orchestrator's timeout). It is
    released only once a later state has been seen, because robot_sim publishes a state's
    grasp events before its next state, so by then the event that may end the attempt is
    known; a command answering a state already followed by a later one is decided at once.
    So it does not matter whether a command reaches the listener before or after the state it
    answers, the grasp event, or the next attempt's first state. A command with no
    ``state_seq`` (a person's gamepad or keyboard) has nothing to go by: it counts by arrival,
    after the current attempt's first state and before its end.

    A second command answering the same state, and a command with no ``state_seq`` in a trial
    whose commands answer states, are another source's: not counted, counted in ``foreign``
    (module docstring).

    Each method returns the commands it releases that count, in arrival order, for
    ``TrialLog.on_counted_user``. Memory is bounded: the last ``memory`` states' seqs and at
    most ``memory`` held commands (a command whose state has fallen out of it does not count).
    Not thread-safe: the orchestrator calls it under its lock.
    """

    def __init__(self, max_attempt_s: float | None = None, memory: int = 4096, pauses: Pauses | None = None) -> None:
        self.max_attempt_s = max_attempt_s
        self.pauses = pauses if pauses is not None else Pauses()  # the trial's (its TrialLog's)
        self._memory = memory
        self._attempts: dict[int, _Attempt] = {}
        self._current: _Attempt | None = None
        self._states: OrderedDict[int, tuple[int, int]] = OrderedDict()  # seq -> (trial_id, stamp_ns)
        self._newest_seq = 0
        self._held: deque[UserCommand] = deque(maxlen=memory)
        self._answered: OrderedDict[int, None] = OrderedDict()  # seqs of states whose answer counted
        self._answering = False  # the trial's commands answer states (a simulated operator)
        self.foreign = 0  # commands that are not the rig's own operator's (see above)

    def start(self, trial_id: int) -> None:
        """Open the attempt ``trial_id`` (before the simulator is reset into it)."""
        self._current = self._attempts.setdefault(trial_id, _Attempt())

    @property
    def started(self) -> bool:
        """The current attempt's first state has been seen."""
        return self._current is not None and self._current.first_ns is not None

    def on_state(self, state: RobotState) -> list[UserCommand]:
        self._states[state.seq] = (state.trial_id, state.stamp_ns)
        self._answered.pop(state.seq, None)  # a seq seen again: robot_sim restarted, a new state
        while len(self._states) > self._memory:
            self._states.popitem(last=False)
        self._newest_seq = max(self._newest_seq, state.seq)
        attempt = self._attempts.get(state.trial_id)
        if attempt is not None:
            if attempt.first_ns is None:
                attempt.first_ns = state.stamp_ns
            attempt.last_ns = state.stamp_ns
        keep: deque[UserCommand] = deque(maxlen=self._memory)
        out = []
        for cmd in self._held:
            if cmd.state_seq < state.seq:
                if self._counts(cmd):
                    out.append(cmd)
            else:
                keep.append(cmd)
        self._held = keep
        return out

    def on_grasp(self, event: GraspEvent) -> None:
        attempt = self._attempts.get(event.trial_id)
        if attempt is not None and attempt.end_ns is None and event.outcome in ("success", "failure"):
            attempt.end_ns = event.stamp_ns

    def on_user(self, cmd: UserCommand) -> list[UserCommand]:
        if cmd.state_seq <= 0:
            if self._answering:
                self.foreign += 1  # the trial's operator answers states; this one answers none
                return []
            a = self._current
            live = (
                a is not None
                and a.first_ns is not None
                and a.last_ns is not None
                and a.end_ns is None
                and self._inside(a, a.last_ns)
                and not self.pauses.paused
            )
            return [cmd] if live else []
        self._answering = True
        if cmd.state_seq < self._newest_seq:
            return [cmd] if self._counts(cmd) else []
        self._held.append(cmd)
        return []

    def release_all(self) -> list[UserCommand]:
        """At the trial's end: decide every held command by what is known now."""
        out = [cmd for cmd in self._held if self._counts(cmd)]
        self._held.clear()
        return out

    def _counts(self, cmd: UserCommand) -> bool:
        known = self._states.get(cmd.state_seq)
        if known is None:
            return False
        attempt = self._attempts.get(known[0])
        if attempt is None or not self._inside(attempt, known[1]):
            return False
        if cmd.state_seq in self._answered:
            self.foreign += 1  # the state's answer already counted: a second source answers it too
            return False
        self._answered[cmd.state_seq] = None
        while len(self._answered) > self._memory:
            self._answered.popitem(last=False)
        return True

    def _inside(self, attempt: _Attempt, stamp_ns: int) -> bool:
        if attempt.first_ns is None or (attempt.end_ns is not None and stamp_ns >= attempt.end_ns):
            return False
        # The orchestrator's timeout, in the same arithmetic: overdue once more than max_attempt_s.
        return self.max_attempt_s is None or not attempt_overdue(
            attempt.first_ns, stamp_ns, self.max_attempt_s, self.pauses
        )


def attempt_overdue(first_ns: int, stamp_ns: int, max_attempt_s: float, pauses: Pauses | None = None) -> bool:
    """Whether a state stamped ``stamp_ns`` is past an attempt's time limit (its first state was
    stamped ``first_ns``): more than ``max_attempt_s`` after it, the experimenter's ``pauses``
    not counted. One arithmetic for every reader."""
    paused = pauses.within(first_ns, stamp_ns) if pauses is not None and pauses.spans else 0
    return (stamp_ns - first_ns - paused) * 1e-9 > max_attempt_s


def distance_to_object(scene: Scene, state: RobotState, object_id: str) -> float:
    """Distance (m, pose distance of the brief) from the gripper to the nearest grasp pose of
    ``object_id``: the progress figure of the live display."""
    p, q = pose_arrays(state.gripper_pose)
    obj = next(o for o in scene.objects if o.id == object_id)
    return min(float(pose_distance(p, q, *pose_arrays(g.keypoints[-1].pose))) for g in obj.grasps)
