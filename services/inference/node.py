"""The inference node: GoalEstimator on the rig.

Subscribes to UserCommand, RobotState, TrialEvent and GraspEvent; publishes one Belief on
``inference/belief`` for every UserCommand it processes, working on the latest input (the
BRIEF's rule) without ever blocking zenoh's thread on a backlog:

- a command that arrives while nothing else is waiting, and no sooner than ``BACKLOG_GAP_S``
  after the previous answer went out (sooner means zenoh holds a backlog for us: commands
  come faster than they are answered), and that answers a state already here (the lockstep
  stream: the operator's command for state k comes after state k, which reached inference
  straight from robot_sim) or no state at all (a live source: the newest state), is answered at
  once in the zenoh callback (~0.1-0.2 ms at the scene's size; no thread hop, and no Python
  thread to wake while a flood keeps zenoh's thread holding the GIL);
- any other command (one whose state is late, a backlog) goes to a ring of one that a worker
  thread answers. A command that replaces
  one still in the ring was coalesced: counted in ``node.counters["coalesced"]``. Nothing is
  lost from the evidence by that: each update weighs its command by the message time since the
  previous update's (the estimator's rule), so the newest command covers the time of those it
  replaced. The rig's own commands never seen at all (a gap in the input publisher's
  consecutive ``seq``: dropped on the way) are counted in ``missed_user_command``.

A lockstep rig never coalesces its own stream (the operator's next command answers the next
state, which waits for this belief), so lockstep runs stay deterministic.

Only the rig's own input is taken: UserCommands from a session that is not the input service's
(common.senders) are counted in ``node.counters["foreign_user_command"]`` and dropped before
they are decoded, so a flood from a stranger costs a check per sample and nothing else.

A command is answered at the gripper pose of the RobotState it names (``state_seq``), so
lockstep runs are deterministic: the last few states are kept by seq, and when the named state
has not arrived yet the worker waits for it (until it or a newer state comes, or a newer command
supersedes this one; never a wall-clock limit, which would make the answer depend on the
machine's load). Live sources (state_seq 0) are answered at the newest state. An active command before any RobotState
has no pose to score against and applies the transition only (logged).

Resets: TrialEvent(kind="trial_start") starts the trial it names (acknowledged with a TrialAck,
a repeated announcement is not a second reset: common.trials); GraspEvent(outcome="success")
returns to the prior (the grasp is done; the next goal is a new question). The scene is the
``--scene`` file, or else the rig's (``common.scene.fetch_scene``, asked for up to
``SCENE_TIMEOUT_S``), or else the project's default scene, with a warning.
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from typing import Any
from collections import OrderedDict

import msgspec
import zenoh

from common.context import recover
from common.keys import Topic
from common.messages import GraspEvent, RobotState, Scene, TrialEvent, UserCommand
from common.scene import resolve_scene
from common.service import Node
from common.session import SessionOptions
from common.throttle import Throttle
from common.trials import TrialFollower
from services.inference.config import OBSERVATIONS, PRESETS, InferenceConfig, preset
from services.inference.estimator import GoalEstimator

__all__ = ["NAME", "SCENE_TIMEOUT_S", "InferenceNode", "add_args", "config_from_args", "resolve_scene", "serve", "run"]

NAME = "inference"
#: The service whose UserCommands are the rig's own (common.senders).
INPUT_SERVICE = "input"
#: A larger gap in the input's seq is a jump of its numbering, not that many commands lost (10 s at 100 Hz).
MAX_SEQ_GAP = 1000
#: States kept by seq for commands that answer an older one (0.16 s at 100 Hz).
KEEP_STATES = 16
#: Without --scene, how long to ask the rig for its scene before taking the default (s).
SCENE_TIMEOUT_S = 1.0
#: A command that arrives sooner than this after the previous answer went out was queued behind
#: it (s): it goes through the ring, so a backlog coalesces to the latest instead of being
#: answered one by one. The lockstep cycle (four zenoh hops) and any live source are far slower.
BACKLOG_GAP_S = 0.0003
#: How often (s) an idle worker checks whether it is to stop.
POLL_S = 0.1


class InferenceNode:
    """The estimator wired to ``node``'s subscriptions; every answer goes out on BELIEF (from
    the zenoh callback or the worker thread started here; ``close`` stops it)."""

    def __init__(self, node: Node, estimator: GoalEstimator) -> None:
        self.node, self.estimator, self.log = node, estimator, node.log
        self._lock = threading.Lock()  # the estimator: commands vs resets
        self._states_changed = threading.Condition()
        self._states: OrderedDict[int, RobotState] = OrderedDict()
        self.latest: RobotState | None = None  # the newest RobotState
        self.answered = 0  # Beliefs published
        self.received = 0  # the rig's own UserCommands taken in
        self.without_state = 0  # active commands before any state
        self._ring = threading.Condition()  # guards the ring of one, _busy, the counts
        self._pending: UserCommand | None = None  # the ring of one
        self._busy = False  # a command is being answered
        self._free_at = 0.0  # time.monotonic() the last answer went out
        self._last_seq = 0  # the newest own command's seq (gap counting)
        self._stop = threading.Event()
        self._warn = Throttle()
        self._pub = node.publisher(Topic.BELIEF)
        ctx = recover(node)  # restarted mid-study: the running trial before the first belief (common/context.py)
        if ctx is not None and ctx.trial is not None:
            self.estimator.reset(ctx.trial.trial_id)
        node.subscribe(Topic.ROBOT_STATE, self._on_state)
        node.subscribe(Topic.GRASP_EVENT, self._on_grasp)
        node.subscribe(Topic.USER_COMMAND, self._on_user, only_from=INPUT_SERVICE)
        self.trials = TrialFollower(node, self._on_trial, objects=estimator.goal_ids)
        self._worker = threading.Thread(target=self._work, name="inference-worker", daemon=True)
        self._worker.start()
        node.announce()  # last: the rig sees inference only once it is wired

    @property
    def coalesced(self) -> int:
        return self.node.counters["coalesced"]

    # --- inputs (zenoh threads) ---
    def _on_state(self, state: RobotState) -> None:
        with self._states_changed:
            if self.latest is not None and state.seq < self.latest.seq:
                self._states.clear()  # robot_sim restarted: seq begins again
            self._states[state.seq] = state
            while len(self._states) > KEEP_STATES:
                self._states.popitem(last=False)
            self.latest = state
            self._states_changed.notify_all()

    def _on_trial(self, event: TrialEvent) -> None:
        """A trial_start (once per announcement, see common.trials): back to the prior."""
        with self._lock:
            self.estimator.reset(event.trial_id)
        self.log.info("trial %d: belief reset to the prior", event.trial_id)

    def _on_grasp(self, event: GraspEvent) -> None:
        if event.outcome == "success":
            with self._lock:
                self.estimator.reset(self.estimator.trial_id)

    def _on_user(self, user: UserCommand) -> None:
        counters = self.node.counters
        with self._ring:
            self.received += 1
            if self._last_seq and user.seq > self._last_seq + 1:
                gap = user.seq - self._last_seq - 1
                if gap <= MAX_SEQ_GAP:
                    counters["missed_user_command"] += gap
                else:  # not commands lost on the way: a jump (a foreign or broken numbering)
                    counters["user_command_seq_jump"] += 1
            self._last_seq = user.seq  # (lower: the input restarted, seq begins again)
            if (
                self._busy
                or self._pending is not None
                or time.monotonic() - self._free_at < BACKLOG_GAP_S
                or not self._state_here(user)
            ):
                if self._pending is not None:
                    counters["coalesced"] += 1  # replaced before it was answered
                self._pending = user
                self._ring.notify()
                return
            self._busy = True
        self._answer_then_free(user)  # the lockstep path: no thread hop

    # --- the worker ---
    def _work(self) -> None:
        while not self._stop.is_set():
            with self._ring:
                if self._pending is None or self._busy:
                    self._ring.wait(POLL_S)
                if self._pending is None or self._busy:
                    continue
                user, self._pending, self._busy = self._pending, None, True
            try:
                self._answer_then_free(user)
            except zenoh.ZError:
                if self.node.closing or self._stop.is_set():
                    return  # the node closed under us: stopping
                raise

    def _answer_then_free(self, user: UserCommand) -> None:
        try:
            self._answer(user)
        finally:
            with self._ring:
                self._busy, self._free_at = False, time.monotonic()
                if self._pending is not None:
                    self._ring.notify()  # one came meanwhile: the worker takes it

    def _answer(self, user: UserCommand) -> None:
        state = self._state_for(user)
        if state is None:
            if user.active:
                self._warn_without_state()
            user, state = msgspec.structs.replace(user, active=False), RobotState()
        with self._lock:  # publishing inside keeps beliefs in the order of the updates
            self._pub.put(self.estimator.observe(user, state))
            self.answered += 1

    def close(self, timeout: float = 2.0) -> None:
        """Stop the worker (before the node closes, so no put meets an undeclared publisher)."""
        self._stop.set()
        with self._ring:
            self._ring.notify()
        if self._worker is not threading.current_thread():
            self._worker.join(timeout)

    # --- helpers ---
    def _state_here(self, user: UserCommand) -> bool:
        """Whether ``user`` can be answered now without waiting: it names no state (a live
        source: the newest) or one that is here."""
        if not user.state_seq:
            return True
        with self._states_changed:
            return user.state_seq in self._states

    def _state_for(self, user: UserCommand) -> RobotState | None:
        """The state ``user`` answers, waiting for it as long as it may still come: until it or a
        newer state is here, a newer command is waiting (this one is then answered at the
        newest state: the answer nobody waits for), or the node stops. No wall-clock limit:
        answering a command at another state than the one it names would make a lockstep run
        depend on the machine's load (the arbiter waits for this belief, so nothing ticks
        meanwhile). Live sources (no ``state_seq``) get the newest state at once."""
        with self._states_changed:
            if user.state_seq:
                while user.state_seq not in self._states and (self.latest is None or self.latest.seq < user.state_seq):
                    if self._stop.is_set() or self._pending is not None:
                        break
                    self._states_changed.wait(POLL_S)
                if user.state_seq in self._states:
                    return self._states[user.state_seq]
            return self.latest

    def _warn_without_state(self) -> None:
        self.without_state += 1
        if self._warn.ready():
            self.log.warning(
                "active user command before any RobotState: transition only (%d so far)", self.without_state
            )


# --- process ---
#: (flag, InferenceConfig field, type) of every setting with a flag; each defaults to the preset's.
_FLAGS: tuple[tuple[str, str, Any], ...] = (
    ("--t-grasp", "t_grasp", float),
    ("--t-goal", "t_goal", float),
    ("--beta", "beta", float),
    ("--w-rot", "w_rot", float),
    ("--belief-floor", "belief_floor", float),
    ("--observation", "observation", str),
    ("--keypoint-weight", "keypoint_weight", float),
    ("--keypoint-lag", "keypoint_lag_s", float),
    ("--hold-weight", "hold_weight", float),
    ("--evidence-ramp", "evidence_ramp_s", float),
    ("--lapse", "lapse", float),
    ("--relative-least", "relative_least_m", float),
    ("--keypoint-tol", "keypoint_position_tol", float),
    ("--keypoint-angle-tol", "keypoint_angle_tol", float),
    ("--keypoint-bypass", "keypoint_bypass_radius", float),
    ("--relative-rewards", "relative_rewards", argparse.BooleanOptionalAction),
)


def add_args(parser: argparse.ArgumentParser) -> None:
    """The inference flags: a preset (default: InferenceConfig's calibrated defaults), any
    setting of which a flag overrides."""
    d = InferenceConfig()
    g = parser.add_argument_group("inference")
    g.add_argument(
        "--preset",
        choices=sorted(PRESETS),
        default="default",
        help="named settings: default (calibrated), paper (the literal model, beta 1), "
        "v1 (the defaults before issue 14); the flags below override it",
    )
    helps = {
        "t_grasp": f"P(switch grasp on the same goal) per {d.dt:g} s step (default {d.t_grasp})",
        "t_goal": f"P(switch goal) per {d.dt:g} s step (default {d.t_goal})",
        "beta": f"Boltzmann rationality (default {d.beta:g}, calibrated; dimensionless with relative rewards,"
        " 1/m without)",
        "w_rot": f"metres per radian in dist (default {d.w_rot})",
        "belief_floor": f"smallest probability a state keeps after an observation (default {d.belief_floor:g})",
        "observation": f"observation model: {', '.join(OBSERVATIONS)} (default {d.observation}; grasp is the paper's)",
        "keypoint_weight": f"weight of the keypoint model in the mixture (default {d.keypoint_weight})",
        "keypoint_lag_s": f"keypoints advance at the pose this long ago, s (default {d.keypoint_lag_s})",
        "hold_weight": f"evidence weight of a repeated action relative to a new one (default {d.hold_weight})",
        "evidence_ramp_s": f"a new action counts in full over its first this many s (default {d.evidence_ramp_s:g}: "
        "its first command)",
        "lapse": f"chance a command is a slip, any action alike (default {d.lapse})",
        "relative_least_m": f"least scale of relative rewards, m (default {d.relative_least_m})",
        "keypoint_position_tol": f"a keypoint is reached within this, m (default {d.keypoint_position_tol})",
        "keypoint_angle_tol": f"... and this, rad (default {d.keypoint_angle_tol:.4f})",
        "keypoint_bypass_radius": f"passed when beyond it within this of the next segment, m"
        f" (default {d.keypoint_bypass_radius})",
        "relative_rewards": f"divide rewards by the best action's (default {d.relative_rewards}; the paper: absolute)",
    }
    for flag, name, kind in _FLAGS:
        if kind is argparse.BooleanOptionalAction:
            g.add_argument(flag, action=kind, default=None, dest=name, help=helps[name])
        else:
            g.add_argument(flag, type=kind, default=None, dest=name, help=helps[name])
    g.add_argument(
        "--scene", metavar="FILE", help="scene TOML (default: ask the rig, else the project's default scene)"
    )


def config_from_args(args: argparse.Namespace) -> InferenceConfig:
    """The preset with every given flag on top (ValueError naming the field when out of range)."""
    given = {name: getattr(args, name) for _, name, _ in _FLAGS if getattr(args, name, None) is not None}
    return preset(getattr(args, "preset", "default"), **given)


def serve(node: Node, scene: Scene, config: InferenceConfig, stop: threading.Event) -> InferenceNode:
    """Run inference on ``node`` until ``stop`` is set; returns the node's state (for tests)."""
    inference = InferenceNode(node, GoalEstimator(scene, config))
    node.log.info(
        "inference on %d grasps of %d goals: %s observation model, beta %g, T_grasp %g, T_goal %g, hold weight %g",
        len(inference.estimator.grasp_ids),
        len(inference.estimator.goal_ids),
        config.observation,
        config.beta,
        config.t_grasp,
        config.t_goal,
        config.hold_weight,
    )
    stop.wait()
    inference.close()
    node.log.info(
        "answered %d user commands (%d coalesced, %d foreign ignored) of %d received",
        inference.answered,
        inference.coalesced,
        node.counters["foreign_user_command"],
        inference.received,
    )
    return inference


def run(args: argparse.Namespace, opts: SessionOptions, stop: threading.Event) -> None:
    """The service body for ``service_main``: join the rig, serve until ``stop``."""
    config = config_from_args(args)  # bad flags raise ValueError before the session opens
    with Node(NAME, opts) as node:
        scene = resolve_scene(node, args.scene, SCENE_TIMEOUT_S, stop)
        serve(node, scene, config, stop)
    logging.getLogger(f"sc.{NAME}").info("closed")
