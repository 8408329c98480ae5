"""Runs grasp trials on a live rig over zenoh, as the study's experimenter would.

For each trial it sets the round's alpha on the arbiter (control queryable), announces the
trial (TrialEvent trial_start: the instructed object, alpha, condition) until every service
it instructs has acknowledged it (TrialAck, see common.trials), resets the simulator into it
(control queryable), then watches the rig's messages until the instructed object is
grasped. A trial no service could be told of is a fault of the rig (RigNotReady), never a
failed grasp: announcements are repeated every ``REANNOUNCE_S`` and control requests retried
until ``ack_timeout_s``, so services may start, in any order, right before the trial. A failed grasp, or an attempt
that runs past ``max_attempt_s`` of message time, counts
as a failure and restarts the attempt; four failures skip the object (the paper's protocol).
The measures are computed by the same ``TrialLog`` as the in-process simulation, and which
UserCommands are a trial's is decided by content, by the same ``CommandGate`` as the recorder's
replay (services/recorder/measures.py), so measures recomputed from a recording equal these.

Rig faults: a service the trial needs (``needed``: robot_sim, inference, arbiter, input, the
viz bridge when it is on the rig, and whatever the caller adds, e.g. the study's recorder) that
goes away during a trial (its liveliness token gone: a crash, a SIGKILL), or a control request
or announcement nobody answers, interrupts the trial: the orchestrator stops counting it, waits
up to ``recover_timeout_s`` for every needed service to be back (the launcher restarts them;
``repair``, called first and again once they are, restarts what the caller runs itself and
waits until it works: the study's recorder, whose token alone does not say it records) and the
simulator to tick, publishes a ``common.context.RigFault`` naming the interrupted trial
(recorded; ``faults``, ``on_fault``) and the participant's ParticipantInfo again (a restarted
recorder's segment names whom it holds), and runs the trial again from its start, with new
trial ids. So a fault is never a participant's failed grasp, and the trial's measures are those
of one uninterrupted run. At most ``max_faults`` per trial; past that, or when the rig does not
come back, RigNotReady. While it runs, the orchestrator answers ``study/context``
(common/context.py), from which a restarted service recovers the running trial before it acts.

Beliefs are checked before the progress display (or the measures) use them: list lengths that
match and goal ids of the scene, else counted in ``node.counters["rejected_belief"]`` and
ignored (a rate-limited warning says so).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Callable

import msgspec

from common.context import RigFault, StudyContext, fault_key, serve_context
from common.keys import Topic
from common.messages import (
    Belief,
    Condition,
    ControlReply,
    ControlRequest,
    GraspEvent,
    ParticipantInfo,
    RobotState,
    Scene,
    TrialAck,
    TrialEvent,
    UserCommand,
)
from common.measures import MAX_FAILURES, CommandGate, TrialLog, TrialMeasures, distance_to_object
from common.service import Node, Publisher
from common.throttle import Throttle
from common.validate import SceneCheck, rejected

__all__ = ["Progress", "Orchestrator", "RigNotReady", "ServiceLost"]

REQUIRED = ("robot_sim", "inference", "arbiter", "input")
#: The services a trial_start instructs; each must acknowledge it before the attempt starts.
INSTRUCTED = ("input", "inference", "arbiter")
#: Services that follow trials when they are on the rig (the headset's letter comes from the
#: viz bridge): while alive at the announcement, their acknowledgement is awaited too.
FOLLOWING_IF_ALIVE = ("viz_bridge",)
#: The ``service`` of a RigFault the experimenter caused (redo trial, skip object): nobody to wait for.
EXPERIMENTER = "experimenter"
#: How the RigFault of an object the experimenter skipped begins its reason (the trial is not run again).
SKIPPED_BY_EXPERIMENTER = "skip object by the experimenter: "
#: Wall-clock period (s) of repeating an announcement that is not yet acknowledged by all.
REANNOUNCE_S = 0.1
#: The orchestrator hears every key of its rig (one ordered subscription) and needs none of it at
#: once: it takes what has gathered every 10 ms, one wake-up for ~5-10 samples of a lockstep rig.
BATCH_S = 0.01


class RigNotReady(RuntimeError):
    """A service of the rig did not come up (or went away) in time."""


class Redo(RigNotReady):
    """The experimenter asked to run the trial again (a RigFault with their reason)."""

    service = EXPERIMENTER


class ServiceLost(RigNotReady):
    """A service the running trial needs went away (its liveliness token is gone)."""

    def __init__(self, service: str, doing: str) -> None:
        super().__init__(f"{service} went away during {doing}")
        self.service = service


@dataclass(frozen=True)
class Progress:
    """What the live display shows about the running trial."""

    object: str
    alpha: float
    attempt: int
    sim_time_s: float
    inferred_goal: str | None
    goal_probability: float
    distance_m: float


class Orchestrator:
    """Drives trials on the rig that ``node`` belongs to."""

    def __init__(
        self,
        node: Node,
        scene: Scene,
        condition: Condition = "none",
        max_attempt_s: float = 60.0,
        on_progress: Callable[[Progress], object] | None = None,
        ack_timeout_s: float = 10.0,
        recover_timeout_s: float = 60.0,
        max_faults: int = 5,
    ) -> None:
        self.node, self.scene, self.condition = node, scene, condition
        self.max_attempt_s = max_attempt_s
        self.ack_timeout_s = ack_timeout_s
        self.recover_timeout_s, self.max_faults = recover_timeout_s, max_faults
        #: The services a trial cannot go on without (the viz bridge is added while it is on the rig).
        self.needed: set[str] = set(REQUIRED)
        self.faults: list[RigFault] = []  # every rig fault of this orchestrator, in order
        self.on_fault: Callable[[RigFault], None] | None = None
        #: Called first when the rig is to recover from a fault, and again once every needed
        #: service is back: the caller restarts what it runs itself (the study: its recorder, and
        #: waits until it records again; one that died and came back meanwhile has a token too).
        self.repair: Callable[[], None] | None = None
        #: The participant of the running session (the study's ParticipantInfo), for the context.
        self.participant: ParticipantInfo | None = None
        self._check = SceneCheck(scene)
        self._belief_warn = Throttle()
        self._announced: TrialEvent | None = None  # the trial_start in force (the context's trial)
        self._alpha: float | None = None  # the running trial's alpha (the context's)
        self._states_seen = 0
        self._ids: list[int] = []  # the running trial's attempts' trial ids
        self.reannounced = 0  # announcements repeated because some service had not acknowledged
        self._awaiting: tuple[int, int] | None = None  # (trial_id, stamp_ns) being announced
        self._acked: set[str] = set()
        self.on_progress = on_progress
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._log: TrialLog | None = None
        self._gate: CommandGate | None = None  # which UserCommands are the running trial's
        self._trial_id = 0
        self._stalled: str | None = None  # why the running attempt cannot go on (lockstep stall)
        #: The experimenter's request for the running trial: ("redo" | "skip", reason), taken by its wait.
        self._request: tuple[str, str] | None = None
        self.paused = False  # the experimenter holds the rig (pause .. resume)
        self._belief: Belief | None = None
        self._state: RobotState | None = None
        self._events = node.publisher(Topic.TRIAL_EVENT)
        self._faults_pub = Publisher(node.session, fault_key(node.rig), block=True)
        self._participant_pub = node.publisher(Topic.PARTICIPANT)
        self._context = serve_context(node.session, node.rig, self.context)
        self._lost: set[str] = set()  # services whose token went away since the trial started
        self.alive = node.watch_alive(self._on_alive)
        # In arrival order across topics, as the recorder takes them: the measures live and from
        # a recording see the same sequence (a grasp event before robot_sim's next state).
        node.subscribe_ordered(
            {
                Topic.ROBOT_STATE: self._on_state,
                Topic.USER_COMMAND: self._on_user,
                Topic.BELIEF: self._on_belief,
                Topic.GRASP_EVENT: self._on_grasp,
                Topic.TRIAL_ACK: self._on_ack,
            },
            only_from={Topic.USER_COMMAND: "input"},  # the rig's own input only (common.senders)
            batch_s=BATCH_S,
        )
        node.announce()

    # --- message handlers (zenoh threads) ---
    def _on_state(self, state: RobotState) -> None:
        with self._lock:
            before, self._state = self._state, state
            self._states_seen += 1
            log, gate = self._log, self._gate
            if log is None or gate is None:
                return
            released = gate.on_state(state)  # every state: the answers to older ones are now decided
            current = state.trial_id == self._trial_id
            if current:
                if (
                    before is not None
                    and before.trial_id == state.trial_id
                    and before.tick == state.tick
                    and state.seq > before.seq
                    and self._stalled is None
                ):
                    # robot_sim asked again: nothing answered tick `tick` within its lockstep timeout
                    self._stalled = (
                        f"lockstep stalled at tick {state.tick}: no command answered robot_sim's state "
                        f"within its lockstep timeout (an input of the loop is missing)"
                    )
                    self._changed.notify_all()
                over = log.attempt_over(state.trial_id)
                log.on_state(state)
                if log.attempt_over(state.trial_id) and not over:  # timed out: the only news a state can bring
                    self._changed.notify_all()
            for cmd in released:
                log.on_counted_user(cmd)
            if not current:
                return
        if self.on_progress:
            self.on_progress(self._progress(state, log))

    def _on_user(self, cmd: UserCommand) -> None:
        with self._lock:
            if self._log is not None and self._gate is not None:
                for counted in self._gate.on_user(cmd):
                    self._log.on_counted_user(counted)

    def _on_belief(self, belief: Belief) -> None:
        if rejected(self.node.counters, self.node.log, self._belief_warn, "belief", self._check.belief(belief)):
            return  # a foreign or broken Belief: counted, never used
        with self._lock:
            if belief.trial_id == self._trial_id:
                self._belief = belief
            if self._log is not None and belief.trial_id in self._ids:  # any attempt's: TrialLog decides by stamps
                self._log.on_belief(belief)

    def _on_grasp(self, event: GraspEvent) -> None:
        with self._lock:
            if self._gate is not None:
                self._gate.on_grasp(event)  # an attempt's end, for the commands (of any of its attempts)
            if self._log is not None and event.trial_id == self._trial_id:
                self._log.on_grasp(event)
                self._changed.notify_all()

    def _on_alive(self, service: str, alive: bool) -> None:
        if not alive:  # kept until the trial looks: a restart quicker than its next look is still a fault
            with self._lock:
                self._lost.add(service)
                self._changed.notify_all()

    def _on_ack(self, ack: TrialAck) -> None:
        with self._lock:
            if (ack.trial_id, ack.trial_stamp_ns) == self._awaiting:
                self._acked.add(ack.service)
                self._changed.notify_all()

    def _progress(self, state: RobotState, log: TrialLog) -> Progress:
        belief = self._belief
        p = 0.0
        if belief is not None:
            goal = belief.inferred_goal or belief.most_likely_goal
            p = belief.goal_probabilities[belief.goal_ids.index(goal)]
        return Progress(
            log.object,
            log.alpha,
            log.failures + 1,
            log.attempt_elapsed_s(state.stamp_ns),
            belief.inferred_goal if belief else None,
            p,
            distance_to_object(self.scene, state, log.object),
        )

    def context(self) -> StudyContext:
        """What ``study/context`` answers: the trial in force, the round's alpha, the rig's clock."""
        with self._lock:
            state = self._state
            return StudyContext(
                trial=self._announced,
                alpha=self._alpha,
                condition=self.condition,
                participant=self.participant,
                state_seq=state.seq if state else 0,
                tick=state.tick if state else 0,
                state_stamp_ns=state.stamp_ns if state else 0,
            )

    # --- control ---
    def wait_ready(self, timeout: float = 30.0) -> None:
        """Wait until every required service is alive and the simulator publishes states."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if all(s in self.alive for s in REQUIRED) and self._state is not None:
                with self._lock:  # continue the simulator's numbering: trial ids never repeat on it
                    self._trial_id = max(self._trial_id, self._state.trial_id)
                return
            time.sleep(0.05)
        missing = [s for s in REQUIRED if s not in self.alive]
        raise RigNotReady(f"not ready after {timeout:.0f} s: missing {missing or 'robot states'}")

    def _control(self, topic: Topic, request: ControlRequest) -> int:
        """Send a control request; no reply (a queryable not yet reachable) is retried until
        ``ack_timeout_s``, a refusal is not. Returns the reply's stamp."""
        end = time.monotonic() + self.ack_timeout_s
        while True:
            replies = self.node.get(topic, ControlReply, request, timeout=min(2.0, self.ack_timeout_s))
            if replies and replies[0].ok:
                return replies[0].stamp_ns
            if replies or time.monotonic() >= end:
                detail = replies[0].detail if replies else f"no reply within {self.ack_timeout_s:g} s"
                raise RigNotReady(f"{topic.value} refused {request.command}: {detail}")
            time.sleep(REANNOUNCE_S)

    def announce(self, event: TrialEvent) -> None:
        """Publish ``event`` (a trial_start) until every INSTRUCTED service (and every one of
        FOLLOWING_IF_ALIVE that is on the rig) acknowledged it.
        The message is stamped once and repeated unchanged, which is how services tell a
        repeat from a new trial. Raises RigNotReady naming the silent services."""
        event = msgspec.structs.replace(event, stamp_ns=event.stamp_ns or time.time_ns())
        end = time.monotonic() + self.ack_timeout_s
        needed = set(INSTRUCTED) | {s for s in FOLLOWING_IF_ALIVE if s in self.alive}
        with self._lock:
            self._awaiting, self._acked = (event.trial_id, event.stamp_ns), set()
            if event.kind == "trial_start":
                self._announced = event
        first = True
        while True:
            if not first:
                self.reannounced += 1
            self._events.put(event)
            first = False
            with self._lock:
                self._changed.wait_for(lambda: needed <= self._acked, timeout=REANNOUNCE_S)
                missing = sorted(needed - self._acked)
            if not missing:
                return
            if time.monotonic() >= end:
                raise RigNotReady(
                    f"trial {event.trial_id}: {', '.join(missing)} never acknowledged its trial_start "
                    f"within {self.ack_timeout_s:g} s (a fault of the rig, not a failed grasp)"
                )

    def _check_alive(self, doing: str, needed: set[str] | None = None) -> None:
        """ServiceLost if a needed service is gone, or went away since the trial started."""
        for service in sorted(self.needed if needed is None else needed):
            if service not in self.alive or service in self._lost:
                raise ServiceLost(service, doing)

    def run_trial(
        self, object_id: str, alpha: float, seed: int = 0, round_: int = 0, stop: threading.Event | None = None
    ) -> TrialMeasures:
        """Run one grasp of ``object_id`` at ``alpha`` to success or to the failure limit; a rig
        fault runs it again from its start (see the module docstring)."""
        stop = stop or threading.Event()
        faults = 0
        while True:
            log = TrialLog(object_id, alpha, seed, max_attempt_s=self.max_attempt_s)
            try:
                return self._run_once(log, object_id, alpha, round_, stop)
            except RigNotReady as exc:
                fault = self._interrupted(log, object_id, alpha, round_, exc)
                faults += 1
                if faults > self.max_faults:
                    raise RigNotReady(f"{exc}; {self.max_faults} rig faults in this trial already, giving up") from exc
                if not self._recover(fault, stop):
                    return log.measures()  # stopped while waiting: the caller drops it
                self._record(fault)

    def _run_once(
        self, log: TrialLog, object_id: str, alpha: float, round_: int, stop: threading.Event
    ) -> TrialMeasures:
        self._ids = []
        with self._lock:
            self._alpha, self._lost = alpha, set()
        needed = self.needed | {s for s in FOLLOWING_IF_ALIVE if s in self.alive}
        self._check_alive("the start of the trial", needed)  # gone between trials: recover first
        self._control(Topic.ARBITER_CONTROL, ControlRequest(command="set_alpha", alpha=alpha))
        skipped = ""
        while log.failures < MAX_FAILURES and not log.done and not stop.is_set() and not skipped:
            trial_id = self.start_attempt(log, object_id, alpha, round_)
            with self._lock:
                while not (log.done or log.attempt_over(trial_id) or stop.is_set()):
                    self._changed.wait(0.2)
                    self._check_alive(f"trial {self._trial_id}", needed)
                    if self._stalled is not None:
                        raise RigNotReady(f"trial {self._trial_id}: {self._stalled}")
                    if self._request is not None:
                        (kind, reason), self._request = self._request, None
                        if kind == "redo":
                            raise Redo(
                                f"trial {self._trial_id}: redo by the experimenter: {reason or 'no reason given'}"
                            )
                        skipped = reason or "no reason given"
                        break
        with self._lock:  # the trial is over: decide the commands still held by what is known now
            if self._gate is not None and self._log is log:
                for cmd in self._gate.release_all():
                    log.on_counted_user(cmd)
            self._log, self._gate, self._announced = None, None, None
        self._events.put(
            TrialEvent(
                kind="trial_end" if log.done else "skip",
                trial_id=self._trial_id,
                round=round_,
                object=object_id,
                alpha=alpha,
                condition=self.condition,
                attempt=log.failures,
                success=log.done,
            )
        )
        if skipped:  # after the skip, so a recording's replay has closed the trial's row before it sees the fault
            fault = RigFault(
                trial_ids=list(self._ids),
                round=round_,
                object=object_id,
                alpha=alpha,
                condition=self.condition,
                attempt=log.failures,
                service=EXPERIMENTER,
                reason=f"{SKIPPED_BY_EXPERIMENTER}{skipped}"[:500],
                fault_ns=time.time_ns(),
            )
            self._record(fault)
        return log.measures()

    def ensure_whole(self, stop: threading.Event, doing: str = "between trials") -> bool:
        """Between trials (before a survey is published, say): if a needed service is gone,
        recover as from a fault in a trial (a RigFault with no trial ids is recorded). False
        when ``stop`` came first."""
        try:
            self._check_alive(doing)
        except ServiceLost as exc:
            self.node.log.warning("rig fault %s: %s; waiting for the rig to be back", doing, exc)
            fault = RigFault(
                trial_ids=[],
                alpha=self._alpha,
                condition=self.condition,
                service=exc.service,
                reason=str(exc)[:500],
                fault_ns=time.time_ns(),
            )
            if not self._recover(fault, stop):
                return False
            self._record(fault)
        return True

    def _record(self, fault: RigFault) -> None:
        """A rig fault, published (the recorder's), kept (``faults``) and told (``on_fault``)."""
        self._faults_pub.put(fault)
        self.faults.append(fault)
        if self.on_fault:
            self.on_fault(fault)

    def _interrupted(self, log: TrialLog, object_id: str, alpha: float, round_: int, exc: RigNotReady) -> RigFault:
        """Stop counting the trial ``exc`` interrupted; the RigFault that says so."""
        with self._lock:  # the interrupted trial stays the one in force (the context's) until the next
            self._log, self._gate, self._awaiting = None, None, None
        service = getattr(exc, "service", "")
        self.node.log.warning(
            "rig fault in trial %d (%s, round %d): %s; the trial runs again once the rig is back",
            self._trial_id,
            object_id,
            round_,
            exc,
        )
        return RigFault(
            trial_ids=list(self._ids),
            round=round_,
            object=object_id,
            alpha=alpha,
            condition=self.condition,
            attempt=log.failures,
            service=service,
            reason=str(exc)[:500],
            fault_ns=time.time_ns(),
        )

    def _recover(self, fault: RigFault, stop: threading.Event) -> bool:
        """Wait for every needed service and a new robot state; False when ``stop`` came first."""
        end = time.monotonic() + self.recover_timeout_s
        seen = self._states_seen
        if self.repair is not None:
            self.repair()
        while not stop.is_set():
            back = all(s in self.alive for s in self.needed) and (
                fault.service in ("", EXPERIMENTER) or fault.service in self.alive
            )
            if back and self._states_seen > seen + 1:
                break
            if time.monotonic() >= end:
                missing = sorted(s for s in self.needed | {fault.service} - {"", EXPERIMENTER} if s not in self.alive)
                raise RigNotReady(
                    f"the rig did not come back within {self.recover_timeout_s:g} s after "
                    f"{fault.reason} (missing: {', '.join(missing) or 'robot states'})"
                )
            time.sleep(0.05)
        else:
            return False
        if self.repair is not None:  # and last: what the caller runs may have died and come back meanwhile
            self.repair()
        if self.paused:  # a restarted robot_sim does not know the experimenter holds the arm
            self._control(Topic.SIM_CONTROL, ControlRequest(command="hold"))
        with self._lock:  # the simulator may have restarted: continue its numbering of trials
            if self._state is not None:
                self._trial_id = max(self._trial_id, self._state.trial_id)
        if self.participant is not None:  # a new recording segment (a restarted recorder) names its participant too
            self._participant_pub.put(self.participant)
        self.node.log.info("rig back after the fault in trial %s: running it again", fault.trial_ids[-1:] or "?")
        return True

    def state_stamp_ns(self) -> int:
        """The message time of the newest RobotState (0 before any): the rig's clock."""
        with self._lock:
            return self._state.stamp_ns if self._state is not None else 0

    def number_trials_from(self, first: int) -> None:
        """Number the coming trials from ``first`` on (never below what the rig used already): the
        study numbers each participant's from its own base, so a participant's trial ids do not
        depend on which rig ran it or who ran before on it."""
        with self._lock:
            self._trial_id = max(self._trial_id, first - 1)

    def start_attempt(self, log: TrialLog, object_id: str, alpha: float, round_: int) -> int:
        """Open a new trial for ``log``'s attempt: announce it until every INSTRUCTED service
        acknowledged, then reset the simulator into it. Returns the trial id."""
        with self._lock:
            self._trial_id += 1
            if self._gate is None or self._log is not log:  # the trial's first attempt
                self._gate = CommandGate(self.max_attempt_s, pauses=log.pauses)
            self._gate.start(self._trial_id)
            self._log, self._belief, self._stalled = log, None, None
            self._ids.append(self._trial_id)
        self.announce(
            TrialEvent(
                kind="trial_start",
                trial_id=self._trial_id,
                round=round_,
                object=object_id,
                alpha=alpha,
                condition=self.condition,
                attempt=log.failures,
                seed=log.seed,
            )
        )
        self._control(Topic.SIM_CONTROL, ControlRequest(command="reset", trial_id=self._trial_id))
        return self._trial_id

    # --- the experimenter (services/study/experimenter.py) ---
    def request(self, kind: str, reason: str = "") -> bool:
        """Ask the running trial to be run again (``redo``: a RigFault with ``reason``) or its object
        skipped (``skip``: the trial ends as skipped, not failed, and a RigFault says why). False
        when no trial is running."""
        if kind not in ("redo", "skip"):
            raise ValueError(f"kind: {kind!r} is not redo or skip")
        with self._lock:
            if self._log is None:
                return False
            self._request = (kind, reason)
            self._changed.notify_all()
            return True

    def hold(self, paused: bool) -> int:
        """Pause (the arm held by robot_sim, assistance off: alpha 0 on the arbiter) or resume (the
        round's alpha back, the arm released). A TrialEvent ``pause``/``resume`` is stamped with the
        rig's clock at which robot_sim held or released; the running trial's clock stops in
        between (``common.measures.Pauses``). Returns that stamp."""
        if paused:
            self._control(Topic.ARBITER_CONTROL, ControlRequest(command="set_alpha", alpha=0.0))
        stamp = self._control(Topic.SIM_CONTROL, ControlRequest(command="hold" if paused else "release"))
        with self._lock:
            self.paused = paused
            alpha, log, trial = self._alpha, self._log, self._announced
            if log is not None:
                (log.pauses.pause if paused else log.pauses.resume)(stamp)
        if not paused and alpha is not None:
            self._control(Topic.ARBITER_CONTROL, ControlRequest(command="set_alpha", alpha=alpha))
        self._events.put(
            TrialEvent(
                kind="pause" if paused else "resume",
                trial_id=trial.trial_id if trial else 0,
                round=trial.round if trial else 0,
                object=trial.object if trial else None,
                alpha=alpha,
                condition=self.condition,
                stamp_ns=stamp,
            )
        )
        return stamp

    def run_practice(
        self,
        duration_s: float,
        stop: threading.Event,
        ended: threading.Event,
        on_tick: Callable[[float], object] | None = None,
    ) -> float:
        """The practice period: teleoperation (alpha 0), the objects in place (robot_sim reset into
        a trial id of its own), no instruction letter (no trial_start), between TrialEvents
        ``practice_start`` and ``practice_end``; never a trial of the tables. Runs ``duration_s`` of
        wall time, pauses excluded, or until ``ended`` (the experimenter) or ``stop``; ``on_tick``
        gets the time left about every 0.1 s. Returns the practice's length (s)."""
        self._control(Topic.ARBITER_CONTROL, ControlRequest(command="set_alpha", alpha=0.0))
        with self._lock:
            self._trial_id += 1
            trial_id, self._alpha = self._trial_id, 0.0
        self._events.put(TrialEvent(kind="practice_start", trial_id=trial_id, alpha=0.0, condition=self.condition))
        self._control(Topic.SIM_CONTROL, ControlRequest(command="reset", trial_id=trial_id))
        practised, last = 0.0, time.monotonic()
        while practised < duration_s and not (ended.is_set() or stop.is_set()):
            ended.wait(0.1)
            now = time.monotonic()
            if not self.paused:
                practised += now - last
            last = now
            if on_tick:
                on_tick(max(0.0, duration_s - practised))
        self._events.put(TrialEvent(kind="practice_end", trial_id=trial_id, alpha=0.0, condition=self.condition))
        return practised
