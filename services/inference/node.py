"""The inference node: GoalEstimator on the rig.

Subscribes to UserCommand, RobotState, TrialEvent and GraspEvent; publishes one Belief on
``inference/belief`` for EVERY UserCommand, answered in the subscription callback itself, so a
command is answered as soon as it arrives (no timer, no queue; one update costs ~0.1-0.2 ms
at the scene's size, well within what a zenoh callback may take).

A command is answered at the gripper pose of the RobotState it names (``state_seq``, set by
the simulated operator in lockstep runs), so lockstep runs are deterministic: the last few
states are kept by seq, and when the named state has not arrived yet (it comes straight from
robot_sim while the command took a detour through input, so this is rare) the callback waits
for it up to ``STATE_WAIT_S`` before using the newest. Live sources (state_seq 0) are
answered at the newest state. An active command before any RobotState has no pose to score
against and applies the transition only (logged).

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
from collections import OrderedDict

import msgspec

from common.keys import Topic
from common.messages import GraspEvent, RobotState, Scene, TrialEvent, UserCommand
from common.scene import resolve_scene
from common.service import Node
from common.session import SessionOptions
from common.throttle import Throttle
from common.trials import TrialFollower
from services.inference.config import OBSERVATIONS, PRESETS, InferenceConfig, preset
from services.inference.estimator import GoalEstimator

__all__ = ["NAME", "STATE_WAIT_S", "SCENE_TIMEOUT_S", "InferenceNode", "add_args", "config_from_args",
           "resolve_scene", "serve", "run"]

NAME = "inference"
#: How long a command waits for the RobotState it answers (s of wall time).
STATE_WAIT_S = 0.005
#: States kept by seq for commands that answer an older one (0.16 s at 100 Hz).
KEEP_STATES = 16
#: Without --scene, how long to ask the rig for its scene before taking the default (s).
SCENE_TIMEOUT_S = 1.0


class InferenceNode:
    """The estimator wired to ``node``'s subscriptions; every answer goes out on BELIEF."""

    def __init__(self, node: Node, estimator: GoalEstimator) -> None:
        self.node, self.estimator, self.log = node, estimator, node.log
        self._lock = threading.Lock()                 # the estimator: commands vs resets
        self._states_changed = threading.Condition()
        self._states: OrderedDict[int, RobotState] = OrderedDict()
        self.latest: RobotState | None = None         # the newest RobotState
        self.answered = 0                              # Beliefs published
        self.without_state = 0                         # active commands before any state
        self._warn = Throttle()
        self._pub = node.publisher(Topic.BELIEF)
        node.subscribe(Topic.ROBOT_STATE, self._on_state)
        node.subscribe(Topic.GRASP_EVENT, self._on_grasp)
        node.subscribe(Topic.USER_COMMAND, self._on_user)
        self.trials = TrialFollower(node, self._on_trial)
        node.announce()  # last: the rig sees inference only once it is wired

    # --- inputs ---
    def _on_state(self, state: RobotState) -> None:
        with self._states_changed:
            if self.latest is not None and state.seq < self.latest.seq:
                self._states.clear()                   # robot_sim restarted: seq begins again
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
        state = self._state_for(user)
        if state is None:
            if user.active:
                self._warn_without_state()
            user, state = msgspec.structs.replace(user, active=False), RobotState()
        with self._lock:  # publishing inside keeps beliefs in the order of the updates
            self._pub.put(self.estimator.observe(user, state))
            self.answered += 1

    # --- helpers ---
    def _state_for(self, user: UserCommand) -> RobotState | None:
        """The state ``user`` answers, else the newest (waiting briefly for a late one)."""
        with self._states_changed:
            if user.state_seq:
                deadline = time.monotonic() + STATE_WAIT_S
                while user.state_seq not in self._states and \
                        (self.latest is None or self.latest.seq < user.state_seq):
                    left = deadline - time.monotonic()
                    if left <= 0.0 or not self._states_changed.wait(left):
                        break
                if user.state_seq in self._states:
                    return self._states[user.state_seq]
            return self.latest

    def _warn_without_state(self) -> None:
        self.without_state += 1
        if self._warn.ready():
            self.log.warning("active user command before any RobotState: transition only (%d so far)",
                             self.without_state)


# --- process ---
#: (flag, InferenceConfig field, type) of every setting with a flag; each defaults to the preset's.
_FLAGS = (("--t-grasp", "t_grasp", float), ("--t-goal", "t_goal", float), ("--beta", "beta", float),
          ("--w-rot", "w_rot", float), ("--belief-floor", "belief_floor", float),
          ("--observation", "observation", str), ("--keypoint-weight", "keypoint_weight", float),
          ("--keypoint-lag", "keypoint_lag_s", float), ("--hold-weight", "hold_weight", float),
          ("--lapse", "lapse", float), ("--relative-least", "relative_least_m", float),
          ("--keypoint-tol", "keypoint_position_tol", float), ("--keypoint-angle-tol", "keypoint_angle_tol", float),
          ("--keypoint-bypass", "keypoint_bypass_radius", float),
          ("--relative-rewards", "relative_rewards", argparse.BooleanOptionalAction))


def add_args(parser: argparse.ArgumentParser) -> None:
    """The inference flags: a preset (default: InferenceConfig's calibrated defaults), any
    setting of which a flag overrides."""
    d = InferenceConfig()
    g = parser.add_argument_group("inference")
    g.add_argument("--preset", choices=sorted(PRESETS), default="default",
                   help="named settings: default (calibrated), paper (the literal model, beta 1), "
                        "v1 (the defaults before issue 14); the flags below override it")
    helps = {
        "t_grasp": f"P(switch grasp on the same goal) per {d.dt:g} s step (default {d.t_grasp})",
        "t_goal": f"P(switch goal) per {d.dt:g} s step (default {d.t_goal})",
        "beta": f"Boltzmann rationality (default {d.beta:g}, calibrated; dimensionless with relative rewards, 1/m without)",
        "w_rot": f"metres per radian in dist (default {d.w_rot})",
        "belief_floor": f"smallest probability a state keeps after an observation (default {d.belief_floor:g})",
        "observation": f"observation model: {', '.join(OBSERVATIONS)} (default {d.observation}; grasp is the paper's)",
        "keypoint_weight": f"weight of the keypoint model in the mixture (default {d.keypoint_weight})",
        "keypoint_lag_s": f"keypoints advance at the pose this long ago, s (default {d.keypoint_lag_s})",
        "hold_weight": f"evidence weight of a repeated action relative to a new one (default {d.hold_weight})",
        "lapse": f"chance a command is a slip, any action alike (default {d.lapse})",
        "relative_least_m": f"least scale of relative rewards, m (default {d.relative_least_m})",
        "keypoint_position_tol": f"a keypoint is reached within this, m (default {d.keypoint_position_tol})",
        "keypoint_angle_tol": f"... and this, rad (default {d.keypoint_angle_tol:.4f})",
        "keypoint_bypass_radius": f"passed when beyond it within this of the next segment, m (default {d.keypoint_bypass_radius})",
        "relative_rewards": f"divide rewards by the best action's (default {d.relative_rewards}; the paper: absolute)",
    }
    for flag, name, kind in _FLAGS:
        if kind is argparse.BooleanOptionalAction:
            g.add_argument(flag, action=kind, default=None, dest=name, help=helps[name])
        else:
            g.add_argument(flag, type=kind, default=None, dest=name, help=helps[name])
    g.add_argument("--scene", metavar="FILE",
                   help="scene TOML (default: ask the rig, else the project's default scene)")


def config_from_args(args: argparse.Namespace) -> InferenceConfig:
    """The preset with every given flag on top (ValueError naming the field when out of range)."""
    given = {name: getattr(args, name) for _, name, _ in _FLAGS if getattr(args, name, None) is not None}
    return preset(getattr(args, "preset", "default"), **given)


def serve(node: Node, scene: Scene, config: InferenceConfig, stop: threading.Event) -> InferenceNode:
    """Run inference on ``node`` until ``stop`` is set; returns the node's state (for tests)."""
    inference = InferenceNode(node, GoalEstimator(scene, config))
    node.log.info("inference on %d grasps of %d goals: %s observation model, beta %g, T_grasp %g, T_goal %g, "
                  "hold weight %g", len(inference.estimator.grasp_ids), len(inference.estimator.goal_ids),
                  config.observation, config.beta, config.t_grasp, config.t_goal, config.hold_weight)
    stop.wait()
    node.log.info("answered %d user commands", inference.answered)
    return inference


def run(args: argparse.Namespace, opts: SessionOptions, stop: threading.Event) -> None:
    """The service body for ``service_main``: join the rig, serve until ``stop``."""
    config = config_from_args(args)  # bad flags raise ValueError before the session opens
    with Node(NAME, opts) as node:
        scene = resolve_scene(node, args.scene, SCENE_TIMEOUT_S, stop)
        serve(node, scene, config, stop)
    logging.getLogger(f"sc.{NAME}").info("closed")
