"""robot_sim on the rig: the ArmSim core behind a zenoh Node, and the rig's clock.

Publishes RobotState every tick and GraspEvents when they happen, serves the scene, answers
``reset`` on the control queryable, and reads RobotCommands through a latest-only channel.

- Real time: a RateLoop at ``rate_hz`` steps the core with the newest command (the core
  stops the arm when that command grows stale in message time). ``node.counters["missed_ticks"]``
  counts the clock's slots that got no tick (``missed_ticks``), also given by ``get``.
- Lockstep: after publishing state k the node waits for a RobotCommand with
  ``state_seq == k`` (the seq the publisher gave state k), ignoring older ones. It never steps
  without one: each ``lockstep_timeout_s`` of wall time without it, it publishes the same state
  again (same tick, a new seq; counted in ``lockstep_timeouts``), which the orchestrator takes
  for a rig fault when it happens in a trial.

A reset (from zenoh's query thread) and a tick (from the loop thread) are serialized by one
lock, so every published state is one the core really had, in order.
"""

from __future__ import annotations

import threading
import time

from common.context import RESTART_GAP, continue_numbering, recover
from common.keys import Topic
from common.messages import ControlReply, ControlRequest, GraspEvent, RobotCommand, RobotState
from common.runtime import RateLoop
from common.scene import serve_scene
from common.service import Latest, Node
from common.throttle import Throttle
from common.trials import STUDY_SERVICE
from services.robot_sim.sim import ArmSim

__all__ = ["SimNode"]

#: The service whose RobotCommands move the arm, and the one whose control requests reset it.
ARBITER_SERVICE = "arbiter"

#: Lockstep: until any command has answered, the first state is published again this often (s).
FIRST_ASK_S = 0.2
#: Longest single wait (s) in lockstep, so a stop request is noticed promptly.
_POLL_S = 0.05

#: The core's counters of refused or cut input, each logged (at most every 5 s, with the running
#: count) when it grows: ArmSim attribute -> what it means (%d is the count).
_COUNTER_WARNINGS = {
    "clock_mismatch_ticks": "%d ticks had a RobotCommand stamped ahead of sim time (not a state's stamp?); "
    "those commands are ignored",
    "rejected_commands": "%d RobotCommands rejected (a non-finite twist or an unknown gripper request); "
    "the arm held still",
    "speed_clipped_commands": "%d RobotCommands asked for more than max_linear_speed {v} m/s or "
    "max_angular_speed {w} rad/s; scaled down into the limits",
    "speed_scaled_ticks": "%d ticks had the arm's motion scaled down after IK to stay within {v} m/s and {w} rad/s",
    "motion_clipped_ticks": "%d ticks had the motion cut or slid at the table (margin {m} m) or the workspace "
    "box {lo} .. {hi}",
    "refused_closes": "%d close requests refused: the gripper was already closed (open it to try again)",
}


def missed_ticks(elapsed_s: float, ticks: int, rate_hz: float) -> int:
    """Slots of a ``rate_hz`` clock that got no tick: those begun in the ``elapsed_s`` since its
    first tick, less the ``ticks`` made. RateLoop keeps absolute deadlines and restarts its
    schedule after an overrun instead of catching up, so time lost to a late tick is lost for
    good; a loop that keeps time, however it jitters within its deadlines, misses none. (After a
    restart the ticks sit late in their slots, and the current tick's wake-up latency can add one
    slot for a moment: the node keeps the largest count, which is then at most one too high.)"""
    return max(0, int(elapsed_s * rate_hz + 1e-6) + 1 - ticks)


class SimNode:
    """Wires an ArmSim to a Node. ``run(stop)`` blocks until ``stop`` is set."""

    def __init__(self, node: Node, sim: ArmSim) -> None:
        self.node, self.sim = node, sim
        self.config = sim.config
        self._lock = threading.Lock()
        self._states = node.publisher(Topic.ROBOT_STATE)
        self._events = node.publisher(Topic.GRASP_EVENT)
        # Only the rig's own arbiter moves the arm and only its study resets it (common.senders): a
        # stranger's commands are counted (foreign_robot_command) and dropped undecoded, its
        # control requests refused (foreign_sim_control); anyone may ask ``get``.
        self.commands: Latest = node.latest(Topic.ROBOT_COMMAND, only_from=ARBITER_SERVICE)
        serve_scene(node, sim.scene)
        node.queryable(Topic.SIM_CONTROL, self._on_control, only_from=STUDY_SERVICE, foreign=self._on_foreign_control)
        self.published_seq = 0  # seq the publisher gave the newest state: lockstep waits on it
        #: The experimenter paused the session (``hold``): every tick holds the arm and the
        #: gripper as they are, whatever the arbiter sends, until ``release``.
        self.held = False
        self.lockstep_timeouts = 0
        self._answered_any = False  # lockstep: some command answered a state (the rig is up)
        self.ignored_commands = 0  # lockstep: commands that answered some other state
        self._clock_start: float | None = None  # real time: time.monotonic() of the first tick
        self._clock_ticks = 0
        self._timeout_warn = Throttle()
        c = self.config
        values = dict(
            v=c.max_linear_speed,
            w=c.max_angular_speed,
            m=c.table_margin,
            lo=list(c.workspace_min),
            hi=list(c.workspace_max),
        )
        self._counter_messages = {name: text.format(**values) for name, text in _COUNTER_WARNINGS.items()}
        self._counter_logged = {name: 0 for name in _COUNTER_WARNINGS}
        self._counter_warn = {name: Throttle() for name in _COUNTER_WARNINGS}
        ctx = recover(node)  # restarted mid-study: the rig's clock, numbering and trial go on (common/context.py)
        if ctx is not None and ctx.state_seq:
            sim.tick = ctx.tick + RESTART_GAP - 1  # the reset takes the one tick left
            sim.reset(ctx.trial.trial_id if ctx.trial else 0)
            continue_numbering(self._states, ctx.state_seq + RESTART_GAP)
        if sim.start_depth > 0.0:
            node.log.warning(
                "the scene's start pose puts the arm %.3f m into the table or outside the workspace "
                "box; it may only move out",
                sim.start_depth,
            )
        node.announce()  # last: the rig sees robot_sim only once its scene and control answer

    # --- publishing ---
    def _publish(self, state: RobotState, events: list[GraspEvent]) -> None:
        self.published_seq = self._states.put(state).seq
        for event in events:
            self._events.put(event)

    def publish_current(self) -> None:
        """Publish the core's current state (the first state, before any tick)."""
        with self._lock:
            self._publish(self.sim.state, [])

    # --- ticks ---
    def step(self, command: RobotCommand | None) -> RobotState:
        """One tick with ``command`` (none while held), published. ``held`` is read under the lock
        that ``hold`` takes: a tick under way when the hold arrives either ends before the hold's
        stamp or holds."""
        with self._lock:
            result = self.sim.step(None if self.held else command)
            self._publish(result.state, result.events)
            return result.state

    def _step_realtime(self) -> None:
        now = time.monotonic()
        if self._clock_start is None:
            self._clock_start = now
        self._clock_ticks += 1
        missed = missed_ticks(now - self._clock_start, self._clock_ticks, self.config.rate_hz)
        self.node.counters["missed_ticks"] = max(self.node.counters["missed_ticks"], missed)
        self.step(self.commands.peek())
        self._warn_counters()

    def _warn_counters(self) -> None:
        """Say when the core refused, scaled or cut input (each counter at most every 5 s):
        e.g. a sender stamping with wall time never moves the arm, a sender asking for 1 m/s
        gets 0.18, and the operator should know why rather than be left puzzled."""
        sim = self.sim
        dict.update(self.node.counters, sim.counters())  # the core's counts (set, not added), also on the stats key
        for name, logged in self._counter_logged.items():
            count = getattr(sim, name)
            if count > logged and self._counter_warn[name].ready():
                self.node.log.warning(self._counter_messages[name], count)
                self._counter_logged[name] = count

    def _ask_after_s(self) -> float:
        """How long to wait for an answer before asking again: the lockstep timeout, or, until
        anything has answered at all, ``FIRST_ASK_S`` (the first state goes out before the rig's
        other services listen; asking again soon lets the rig start without waiting the timeout)."""
        return (
            self.config.lockstep_timeout_s if self._answered_any else min(FIRST_ASK_S, self.config.lockstep_timeout_s)
        )

    def _step_lockstep(self, stop: threading.Event) -> None:
        awaited = self.published_seq
        deadline = time.monotonic() + self._ask_after_s()
        while not stop.is_set():
            if self.published_seq != awaited:  # a reset published a new state: wait for its answer
                awaited = self.published_seq
                deadline = time.monotonic() + self._ask_after_s()
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                self._ask_again(awaited)
                return
            command = self.commands.wait(min(remaining, _POLL_S))
            if command is None:
                continue
            with self._lock:
                if command.state_seq == self.published_seq:
                    result = self.sim.step(None if self.held else command)
                    self._publish(result.state, result.events)
                    self._answered_any = True
                    self._warn_counters()
                    return
            self.ignored_commands += 1

    def _ask_again(self, awaited: int) -> None:
        """No command answered state ``awaited`` within ``lockstep_timeout_s``: publish the same
        state again (same tick and stamp, a new seq) instead of stepping without one. The tick
        never goes ahead with an input missing, which would make the run depend on the machine's
        load; a state lost on the way (or one published before anyone listened: the first) gets
        answered; and the orchestrator, seeing a tick repeated during a trial, makes it a rig
        fault and runs the trial again (services/study/orchestrator.py)."""
        if self._answered_any:  # (before anyone answered, asking again is how the rig starts)
            self.lockstep_timeouts += 1
            self.node.counters["lockstep_timeouts"] = self.lockstep_timeouts
        if self._answered_any and self._timeout_warn.ready():
            self.node.log.warning(
                "lockstep: no command for state %d within %.3f s; publishing tick %d again (%d timeouts so far)",
                awaited,
                self.config.lockstep_timeout_s,
                self.sim.tick,
                self.lockstep_timeouts,
            )
        with self._lock:
            if self.published_seq == awaited:
                self._publish(self.sim.state, [])

    def run(self, stop: threading.Event) -> None:
        """Publish the first state, then tick until ``stop`` is set."""
        self.publish_current()
        if self.config.lockstep:
            while not stop.is_set():
                self._step_lockstep(stop)
        else:
            RateLoop(self.config.rate_hz, stop, log=self.node.log).run(self._step_realtime)

    # --- control ---
    def _on_foreign_control(self, request: ControlRequest | None) -> ControlReply:
        """A control request from a session that is not the rig's study: ``get`` is answered,
        anything else refused and counted."""
        if request is not None and request.command == "get":
            return self._on_control(request)
        self.node._foreign(Topic.SIM_CONTROL, STUDY_SERVICE)
        return ControlReply(
            ok=False,
            detail="refused: only the rig's study may reset the simulator "
            "(this session is not registered as its study)",
        )

    def _on_control(self, request: ControlRequest | None) -> ControlReply:
        if request is None:
            return ControlReply(ok=False, detail="send a ControlRequest (command: reset | hold | release | get)")
        if request.command in ("hold", "release"):
            with self._lock:
                self.held = request.command == "hold"
                stamp = self.sim.time_ns
            self.node.log.info("%s by the study at %.3f s", "held" if self.held else "released", stamp * 1e-9)
            return ControlReply(
                ok=True, stamp_ns=stamp, detail=f"{'held' if self.held else 'released'} at tick {self.sim.tick}"
            )
        if request.command == "reset":
            with self._lock:
                state = self.sim.reset(request.trial_id)
                self._publish(state, [])
            return ControlReply(
                ok=True, stamp_ns=state.stamp_ns, detail=f"reset into trial {request.trial_id} at tick {state.tick}"
            )
        if request.command == "get":
            with self._lock:
                sim = self.sim
                counters = " ".join(f"{name} {count}" for name, count in sim.counters().items())
                detail = (
                    f"tick {sim.tick} trial {sim.trial_id} lockstep {self.config.lockstep} held {self.held} "
                    f"{counters} "
                    f"lockstep_timeouts {self.lockstep_timeouts} "
                    f"missed_ticks {self.node.counters['missed_ticks']}"
                )
                return ControlReply(ok=True, stamp_ns=sim.time_ns, detail=detail)
        return ControlReply(
            ok=False, detail=f"command {request.command!r} unknown (allowed: reset, hold, release, get)"
        )
