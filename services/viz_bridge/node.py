"""The viz bridge on the rig: IntentHolograms behind a zenoh Node, fanned out to viewers.

Subscribes AssistPlan, RobotState, GraspEvent, TrialEvent (following trials like the
instructed services, so a trial_start is acknowledged and never missed: common.trials) and,
with viewers, Belief (their status overlay).
Publishes on ``viz/holograms`` a HologramScene of changes whenever something changed, and a
keyframe (the whole set after a deleteall of each namespace) every 1 / ``keyframe_hz`` s so a
late joiner catches up; publishes the headset registration on ``viz/anchor`` with every
keyframe. Nothing queues: each input is applied on arrival (the core's work is a few dict
operations), zenoh drops rather than blocks for a slow subscriber, and viewers get the latest
robot state at most ``viewer_state_hz`` times a second.

Beliefs and plans that do not fit the scene (lists of different lengths, unknown goals or
grasps: common.validate) are counted in ``node.counters`` (``rejected_belief``,
``rejected_plan``, by reason) and dropped with a warning at most every 5 s.

Lockstep (``lockstep``): the changes of every plan are published, empty when nothing changed,
with the plan's ``state_seq`` (``HologramScene.state_seq``), so the simulated operator answers
the next state only once its headset shows everything up to that plan (services/input/node.py;
in condition none, where it waits for nothing, only changes are published);
and there is no wall-clock plan timeout (a lockstep rig waits for its arbiter, and one that died
is a rig fault: a pause of the machine must not clear the sphere).

An AssistPlan silent for ``plan_timeout_s`` (the arbiter died or stopped) clears the sphere
and ghosts; the registration (``AnchorTransform.pose``) is kept in ``anchor_file`` across
restarts and reloads. With a ``survey`` desk (the web viewer's), the study's survey requests
are shown on the web page and its answers published (services/viz_bridge/survey_page.py). With
a ``session`` feed and a ``console`` (the web viewer's), the study's SessionStatus reaches the web
pages and the experimenter's console publishes its actions (session_feed.py, console.py).
"""

from __future__ import annotations

import json
import logging
import threading
import time
from pathlib import Path

import msgspec

from common.context import recover
from common.keys import Topic
from common.messages import AnchorTransform, AssistPlan, Belief, GraspEvent, Hologram, Pose, RobotState, TrialEvent
from common.service import Node
from common.throttle import Throttle
from common.trials import TrialFollower
from common.validate import SceneCheck, rejected
from services.viz_bridge import console as console_desk, session_feed
from services.viz_bridge.holograms import IntentHolograms
from services.viz_bridge.survey_page import SurveyDesk, wire as wire_survey
from services.viz_bridge.viewer import Viewer

__all__ = ["VizNode", "load_anchor", "save_anchor"]

log = logging.getLogger("sc.viz_bridge")
#: The status overlay changes with every belief; viewers get it at most 10 times a second
#: (and at once when a hologram changes).
STATUS_PERIOD_S = 0.1


def load_anchor(path: Path | None) -> Pose | None:
    """The saved registration, or None (no file yet, or an unreadable one: logged)."""
    if path is None or not path.exists():
        return None
    try:
        data = json.loads(path.read_text())
        return Pose(tuple(data["position"]), tuple(data["orientation"]))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        log.warning("anchor file %s unreadable (%s): starting unregistered", path, exc)
        return None


def save_anchor(path: Path, pose: Pose) -> None:
    """Write the registration atomically (a crash mid-write leaves the old one)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps({"position": list(pose.position), "orientation": list(pose.orientation)}))
    tmp.replace(path)


class VizNode:
    """Wires an IntentHolograms core to ``node`` and to ``viewers``. ``run(stop)`` publishes
    keyframes and watches the plan's age until ``stop`` is set."""

    def __init__(
        self,
        node: Node,
        core: IntentHolograms,
        viewers: list[Viewer] | None = None,
        anchor_file: Path | None = None,
        viewer_state_hz: float = 30.0,
        survey: SurveyDesk | None = None,
        lockstep: bool = False,
        session: session_feed.SessionFeed | None = None,
        console: console_desk.Console | None = None,
    ) -> None:
        self.node, self.core = node, core
        self.lockstep = lockstep
        self.viewers: list[Viewer] = list(viewers or [])
        self.anchor_file = anchor_file
        self.anchor: Pose | None = load_anchor(anchor_file)
        self._lock = threading.Lock()  # the core and the order of what is published
        self._state_period = 1.0 / viewer_state_hz
        self._last_state_out = 0.0
        self._last_plan = 0.0  # time.monotonic() of the newest plan
        self._last_status_out = 0.0
        self.published = 0  # HologramScenes of changes published
        self.keyframes = 0
        self.check = SceneCheck(core.scene)
        self._reject_warn = Throttle()
        self._holograms = node.publisher(Topic.HOLOGRAMS)
        self._anchor_pub = node.publisher(Topic.ANCHOR)
        node.subscribe(Topic.ASSIST_PLAN, self._on_plan)
        if self.viewers:  # beliefs feed the viewers' status overlay only (the holograms follow the plan)
            node.subscribe(Topic.BELIEF, self._on_belief)
        node.subscribe(Topic.ROBOT_STATE, self._on_state)
        node.subscribe(Topic.GRASP_EVENT, self._on_grasp)
        self.trials = TrialFollower(node, self._on_trial, self._on_trial, objects=self.check.goal_ids)
        self.survey = survey
        if survey is not None:
            wire_survey(node, survey)
        if session is not None:  # the study's status for the web pages, and the experimenter's console
            session_feed.wire(node, session)
        if console is not None:
            console_desk.wire(node, console)
        for viewer in self.viewers:
            viewer.on_scene(core.scene)
            if self.anchor is not None:
                viewer.on_anchor(self.anchor)
        ctx = recover(node)  # restarted mid-study: the running trial's holograms at once (common/context.py)
        if ctx is not None and ctx.trial is not None:
            self._on_trial(ctx.trial)
        node.announce()

    # --- inputs (zenoh threads) ---
    def _rejected(self, what: str, reason: str | None) -> bool:
        return rejected(self.node.counters, log, self._reject_warn, what, reason)

    def _on_plan(self, plan: AssistPlan) -> None:
        if self._rejected("plan", self.check.plan(plan)):
            return
        with self._lock:
            self._last_plan = time.monotonic()
            # Lockstep: every plan's changes, empty ones too, marked with its state, for the simulated
            # operator to wait on; in condition none it waits on nothing (nothing of the assistant shows).
            frame = plan.state_seq if self.lockstep and self.core.condition != "none" else None
            self._emit(self.core.on_plan(plan), status=True, frame=frame)

    def _on_belief(self, belief: Belief) -> None:
        if self._rejected("belief", self.check.belief(belief)):
            return
        with self._lock:
            self._emit(self.core.on_belief(belief), status=True)

    def _on_state(self, state: RobotState) -> None:
        with self._lock:
            self._emit(self.core.on_state(state))
            now = time.monotonic()
            if now - self._last_state_out < self._state_period:
                return
            self._last_state_out = now
        for viewer in self.viewers:
            viewer.on_robot_state(state)

    def _on_grasp(self, event: GraspEvent) -> None:
        with self._lock:
            self._emit(self.core.on_grasp(event), status=True)

    def _on_trial(self, event: TrialEvent) -> None:
        with self._lock:
            self._emit(self.core.on_trial(event), status=True)

    # --- control ---
    def set_condition(self, condition: str) -> None:
        """A new participant's condition (ValueError if unknown)."""
        with self._lock:
            self._emit(self.core.set_condition(condition), status=True)

    def set_anchor(self, pose: Pose) -> None:
        """A new registration (from the headset): published, kept, shown."""
        with self._lock:
            self.anchor = pose
            if self.anchor_file is not None:
                save_anchor(self.anchor_file, pose)
            self._anchor_pub.put(AnchorTransform(pose=pose))
        for viewer in self.viewers:
            viewer.on_anchor(pose)

    def publish_keyframe(self) -> None:
        with self._lock:
            frame = self._holograms.put(self.core.keyframe())
            self.keyframes += 1
            if self.anchor is not None:
                self._anchor_pub.put(AnchorTransform(pose=self.anchor))
            status = self.core.status()
        for viewer in self.viewers:
            viewer.on_holograms(frame, keyframe=True)
            viewer.on_status(status)

    def _emit(self, items: list[Hologram], status: bool = False, frame: int | None = None) -> None:
        """Publish the changes of one input (called with the lock held, which keeps the order).
        ``frame``: the state_seq of the plan they come from (lockstep): published even when empty."""
        if items or frame is not None:
            changes = self.core.changes(items)
            if frame is not None:
                changes = msgspec.structs.replace(changes, state_seq=frame)
            sent = self._holograms.put(changes)
            self.published += 1
            for viewer in self.viewers if items else ():
                viewer.on_holograms(sent, keyframe=False)
        now = time.monotonic()
        if self.viewers and status and (items or now - self._last_status_out >= STATUS_PERIOD_S):
            self._last_status_out = now
            current = self.core.status()
            for viewer in self.viewers:
                viewer.on_status(current)

    # --- the loop ---
    def run(self, stop: threading.Event) -> None:
        period = 1.0 / self.core.config.keyframe_hz
        timeout = self.core.config.plan_timeout_s
        next_frame = time.monotonic()
        while not stop.is_set():
            now = time.monotonic()
            with self._lock:
                if not self.lockstep and self.core.plan is not None and now - self._last_plan > timeout:
                    log.info("no AssistPlan for %.1f s: the arbiter is gone, intent cleared", timeout)
                    self._emit(self.core.on_plan_timeout(), status=True)
            if now >= next_frame:
                self.publish_keyframe()
                next_frame = now + period
            stop.wait(min(0.05, max(0.0, next_frame - time.monotonic())))
        for viewer in self.viewers:
            viewer.close()
