"""The arbiter's zenoh node: the Arbiter core wired to the rig.

Subscribes RobotState, UserCommand and Belief (latest only), TrialEvent (trial_start resets
the plan for the new trial and sets the round's alpha; acknowledged, see common.trials) and GraspEvent (a success
ends the
plan); watches inference's liveliness token; answers ControlRequests on
``Topic.ARBITER_CONTROL`` (set_alpha, get, reset); publishes RobotCommand and AssistPlan.

UserCommands are taken only from the rig's input service (common.senders; a stranger's are
counted in ``node.counters["foreign_user_command"]``), Beliefs only when they fit the scene
(common.validate; else counted in ``rejected_belief``), and the inbox keeps the latest of
each, counting a UserCommand replaced before it was answered in ``coalesced``.

Real time: a worker thread answers as soon as a new RobotState or UserCommand arrives, with
the latest of each (no timer tick). Lockstep: on state k it waits until it holds a
UserCommand and a Belief with state_seq >= k (the belief only while inference is alive), then
answers state k once; it never answers without them (each ``lockstep_timeout_s`` of waiting is
counted in ``lockstep_timeouts`` and warned about), so the run cannot depend on the machine's
load.
"""

from __future__ import annotations

import argparse
import json
import logging
import threading
import time
from pathlib import Path

from common.context import recover
from common.keys import Topic
from common.messages import Belief, ControlReply, ControlRequest, GraspEvent, Message, Scene, TrialEvent
from common.scene import DEFAULT_SCENE, load_scene
from common.service import Node
from common.session import SessionOptions
from common.throttle import Throttle
from common.trials import STUDY_SERVICE, TrialFollower
from common.validate import SceneCheck, rejected
from services.arbiter.arbiter import Arbiter
from services.arbiter.config import ArbiterConfig
from services.arbiter.inbox import Inbox, Snapshot

__all__ = ["INFERENCE_SERVICE", "ArbiterNode", "serve", "add_args", "config_from_args", "run"]

#: The liveliness token (sc/<rig>/alive/<name>) whose absence means fallback to teleoperation.
INFERENCE_SERVICE = "inference"
#: The service whose UserCommands are the rig's own.
INPUT_SERVICE = "input"
#: How often (s) a waiting worker checks the stop event.
POLL_S = 0.05


class ArbiterNode:
    """An Arbiter on a Node. ``serve(stop)`` runs the worker in the calling thread."""

    def __init__(self, node: Node, arbiter: Arbiter, scene: Scene | None = None) -> None:
        self.node = node
        self.arbiter = arbiter
        self.log = logging.getLogger("sc.arbiter")
        self.inbox = Inbox(node.counters)
        self.check = SceneCheck(scene)  # without a scene: the lists against each other only
        self._belief_warn = Throttle()
        self._lock = threading.Lock()  # the core is stepped by the worker, reset by callbacks
        self.answered = 0
        self.lockstep_timeouts = 0
        self._published_target: str | None = None  # target_goal of the last AssistPlan sent
        self._warn = Throttle()
        self._cmd_pub = node.publisher(Topic.ROBOT_COMMAND)
        self._plan_pub = node.publisher(Topic.ASSIST_PLAN)
        self.alive = node.watch_alive(self._on_alive)
        node.subscribe(Topic.ROBOT_STATE, self.inbox.offer_state)
        node.subscribe(Topic.USER_COMMAND, self.inbox.offer_user, only_from=INPUT_SERVICE)
        node.subscribe(Topic.BELIEF, self._on_belief)
        node.subscribe(Topic.GRASP_EVENT, self._on_grasp)
        # set_alpha and reset only from the rig's study (common.senders); anyone may ask get.
        node.queryable(
            Topic.ARBITER_CONTROL, self._on_control, only_from=STUDY_SERVICE, foreign=self._on_foreign_control
        )
        self.trials = TrialFollower(node, self._on_trial, self._on_trial, objects=self.check.goal_ids)
        ctx = recover(node)  # restarted mid-study: the round's alpha and the trial first (common/context.py)
        if ctx is not None:
            self._on_trial(ctx.trial or TrialEvent(kind="round_start", alpha=ctx.alpha))
        node.announce()  # last: the rig sees the arbiter only once it is wired

    def inference_alive(self) -> bool:
        return INFERENCE_SERVICE in self.alive

    # --- callbacks (zenoh threads: short) ---
    def _on_alive(self, service: str, alive: bool) -> None:
        if service == INFERENCE_SERVICE:
            self.log.info("inference %s", "joined" if alive else "left: falling back to teleoperation")
            self.inbox.wake()

    def _on_belief(self, belief: Belief) -> None:
        if not rejected(self.node.counters, self.log, self._belief_warn, "belief", self.check.belief(belief)):
            self.inbox.offer_belief(belief)

    def _on_trial(self, event: Message) -> None:
        assert isinstance(event, TrialEvent)
        if event.kind not in ("trial_start", "round_start"):
            return
        with self._lock:
            # The study orchestrator sends the round's alpha with every round_start and
            # trial_start, and it wins over --alpha; an event without alpha leaves it alone.
            if event.alpha is not None:
                if event.alpha != self.arbiter.alpha:
                    self.log.info("%s: alpha %.2f -> %.2f", event.kind, self.arbiter.alpha, event.alpha)
                self.arbiter.set_alpha(event.alpha)
            if event.kind == "trial_start":
                self.arbiter.reset(event.trial_id)

    def _on_grasp(self, event: Message) -> None:
        assert isinstance(event, GraspEvent)
        if event.outcome == "success":
            with self._lock:
                self.arbiter.reset_plan()

    def _on_foreign_control(self, request: Message | None) -> ControlReply:
        """A control request from a session that is not the rig's study: ``get`` is answered,
        anything else refused and counted (``foreign_arbiter_control``)."""
        if isinstance(request, ControlRequest) and request.command == "get":
            return self._on_control(request)
        self.node._foreign(Topic.ARBITER_CONTROL, STUDY_SERVICE)
        return ControlReply(
            ok=False,
            detail="refused: only the rig's study may set alpha or reset the arbiter "
            "(this session is not registered as its study)",
        )

    def _on_control(self, request: Message | None) -> ControlReply:
        if not isinstance(request, ControlRequest):
            return ControlReply(ok=False, detail="empty request; commands: set_alpha, get, reset")
        if request.command == "set_alpha":
            if request.alpha is None:
                return ControlReply(ok=False, detail="set_alpha: alpha is missing, allowed [0, 1]")
            with self._lock:
                self.arbiter.set_alpha(request.alpha)
            self.log.info("control: alpha = %.2f", request.alpha)
            return ControlReply(ok=True, detail=f"alpha={self.arbiter.alpha}")
        if request.command == "get":
            return ControlReply(ok=True, detail=json.dumps(self.status()))
        if request.command == "reset":
            with self._lock:
                self.arbiter.reset(request.trial_id)
            return ControlReply(ok=True, detail=f"trial_id={request.trial_id}")
        return ControlReply(ok=False, detail=f"command: {request.command!r} is not one of set_alpha, get, reset")

    def status(self) -> dict:
        """What ``get`` reports: the settings in force and the node's counters."""
        with self._lock:
            c = self.arbiter.config
            return {
                "alpha": self.arbiter.alpha,
                "threshold": c.threshold,
                "literal_blend": c.literal_blend,
                "lockstep": c.lockstep,
                "trial_id": self.arbiter.trial_id,
                "target_goal": self.arbiter.controller.target_goal,
                "inference_alive": self.inference_alive(),
                "answered": self.answered,
                "lockstep_timeouts": self.lockstep_timeouts,
                "counters": _snapshot(self.node.counters),
            }

    # --- worker ---
    def serve(self, stop: threading.Event) -> None:
        """Answer states and user commands until ``stop`` is set."""
        if self.arbiter.config.lockstep:
            self._serve_lockstep(stop)
        else:
            while not stop.is_set():
                work = self.inbox.take_work(POLL_S)
                if work is None:
                    continue
                answer, snapshot = work
                if answer:
                    self._answer(snapshot)
                else:
                    self._prepare(snapshot)

    def _serve_lockstep(self, stop: threading.Event) -> None:
        answered_seq = -1
        while not stop.is_set():
            state = self.inbox.take_state(POLL_S, answered_seq)
            if state is None:
                continue
            snapshot, complete = self._await_answers(state, stop)
            if not complete:
                return  # stopped
            self._answer(snapshot)
            answered_seq = snapshot[0].seq

    def _await_answers(self, state, stop: threading.Event) -> tuple[Snapshot, bool]:
        """Wait for the user command and belief answering ``state`` (or the newest state, when
        the simulator moved on), however long it takes: a state is never answered without its
        inputs, which would make the run depend on the machine's load. Each
        ``lockstep_timeout_s`` without them is counted and warned about (robot_sim asks again
        and the orchestrator makes it a rig fault); only ``stop`` ends the wait unanswered."""
        timeout = self.arbiter.config.lockstep_timeout_s
        while True:
            snapshot, complete = self.inbox.wait_answers(state, self.inference_alive, time.monotonic() + timeout, stop)
            if complete or stop.is_set():
                return snapshot, complete
            self.lockstep_timeouts += 1
            self.node.counters["lockstep_timeouts"] = self.lockstep_timeouts
            self._log_timeout(snapshot)
            state = snapshot[0]

    def _answer(self, snapshot: Snapshot) -> None:
        state, user, belief = snapshot
        alive = self.inference_alive()
        with self._lock:
            command, plan = self.arbiter.step(state, user, belief, alive)
            self.answered += 1
        self._cmd_pub.put(command)  # the command first: it is on the latency path
        self._plan_pub.put(plan)
        self._published_target = plan.target_goal

    def _prepare(self, snapshot: Snapshot) -> None:
        """A new belief: compute u_r for it now, off the user command's latency path."""
        state, _user, belief = snapshot
        alive = self.inference_alive()
        with self._lock:
            target = self.arbiter.prepare(state, belief, alive)
        if target != self._published_target:
            # A new target (a goal crossed the threshold, or none is left): say so now rather than
            # at the next state, so the headset's sphere moves within a frame of the belief.
            self._answer(snapshot)

    def _log_timeout(self, snapshot: Snapshot) -> None:
        if self._warn.ready():
            state, user, belief = snapshot
            self.log.warning(
                "lockstep: state %d still waits for %s after %.2f s (%d timeouts so far)",
                state.seq,
                "a user command" if user is None or user.state_seq < state.seq else "a belief",
                self.arbiter.config.lockstep_timeout_s,
                self.lockstep_timeouts,
            )


def _snapshot(counters: dict[str, int]) -> dict[str, int]:
    """A copy of counters that zenoh threads may be adding keys to (a copy can meet one; retry)."""
    for _ in range(5):
        try:
            return dict(counters)
        except RuntimeError:
            continue
    return {}


def serve(node: Node, arbiter: Arbiter, stop: threading.Event, scene: Scene | None = None) -> ArbiterNode:
    """Wire ``arbiter`` to ``node`` and answer until ``stop`` is set (blocks)."""
    wired = ArbiterNode(node, arbiter, scene)
    wired.serve(stop)
    return wired


# --- process entry ---
def add_args(parser: argparse.ArgumentParser) -> None:
    d = ArbiterConfig()
    g = parser.add_argument_group("arbiter")
    g.add_argument(
        "--alpha",
        type=float,
        default=d.alpha,
        help=f"arbitration factor in [0, 1] until a trial event or set_alpha changes it (default {d.alpha})",
    )
    g.add_argument(
        "--threshold",
        type=float,
        default=d.threshold,
        help=f"goal probability above which assistance engages (default {d.threshold})",
    )
    g.add_argument(
        "--literal-blend",
        action="store_true",
        help="with no inferred goal send (1 - alpha) u_h (the paper's literal blend) instead of passing u_h through",
    )
    g.add_argument(
        "--lockstep", action="store_true", help="answer state k only once a user command and a belief for k arrived"
    )
    g.add_argument(
        "--belief-timeout",
        type=float,
        default=d.belief_timeout_s,
        metavar="S",
        help=f"beliefs older than this (message time) fall back to teleoperation (default {d.belief_timeout_s})",
    )
    g.add_argument(
        "--user-timeout",
        type=float,
        default=d.user_timeout_s,
        metavar="S",
        help=f"user commands older than this (message time) count as no input (default {d.user_timeout_s})",
    )
    g.add_argument(
        "--lockstep-timeout",
        type=float,
        default=d.lockstep_timeout_s,
        metavar="S",
        help=f"wall-clock wait for a state's answers in lockstep (default {d.lockstep_timeout_s})",
    )
    g.add_argument(
        "--scene",
        type=Path,
        default=DEFAULT_SCENE,
        metavar="FILE",
        help="scene TOML with the grasps' keypoints (default: the project's default scene)",
    )


def config_from_args(args: argparse.Namespace) -> ArbiterConfig:
    """The ArbiterConfig of the parsed flags (ValueError naming the field if one is bad)."""
    return ArbiterConfig(
        alpha=args.alpha,
        threshold=args.threshold,
        literal_blend=args.literal_blend,
        lockstep=args.lockstep,
        belief_timeout_s=args.belief_timeout,
        user_timeout_s=args.user_timeout,
        lockstep_timeout_s=args.lockstep_timeout,
    )


def run(args: argparse.Namespace, opts: SessionOptions, stop: threading.Event) -> None:
    config = config_from_args(args)
    scene = load_scene(args.scene)
    with Node("arbiter", opts) as node:
        wired = serve(node, Arbiter(scene, config), stop, scene)
        wired.log.info(
            "stopped after %d commands (%d lockstep timeouts, %d user commands coalesced, %d foreign ignored)",
            wired.answered,
            wired.lockstep_timeouts,
            node.counters["coalesced"],
            node.counters["foreign_user_command"],
        )
