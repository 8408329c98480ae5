"""The arbiter node over real in-process zenoh sessions: it answers states and user commands
with RobotCommand and AssistPlan, takes alpha from its control queryable and from trial
events, falls back when inference's liveliness token goes, and in lockstep answers state k
once its user command and belief are in."""

from __future__ import annotations

import json
import threading
import time

import msgspec
import numpy as np
import pytest

from common.keys import Topic
from common.messages import (
    AssistPlan,
    Belief,
    ControlReply,
    ControlRequest,
    GraspEvent,
    RobotCommand,
    RobotState,
    TrialEvent,
    UserCommand,
)
from common.scene import load_scene
from common.service import Node
from services.arbiter.arbiter import Arbiter
from services.arbiter.config import ArbiterConfig
from services.arbiter.inbox import Inbox
from services.arbiter.node import ArbiterNode
from tests.conftest import wait_for
from tests.test_arbiter_assist import belief_for

SCENE = load_scene()
MS = 1_000_000
U_H = (0.04, 0.0, -0.03, 0.0, 0.0, 0.2)
TARGET_A = belief_for({"A/front": 0.6, "A/top": 0.2, "B/front": 0.2})


class Collector:
    """Every RobotCommand and AssistPlan the observer node receives."""

    def __init__(self, node: Node) -> None:
        self.commands: list[RobotCommand] = []
        self.plans: list[AssistPlan] = []
        node.subscribe(Topic.ROBOT_COMMAND, self.commands.append)
        node.subscribe(Topic.ASSIST_PLAN, self.plans.append)

    def command(self, pred, timeout: float = 3.0) -> RobotCommand | None:
        found: list[RobotCommand] = []
        wait_for(lambda: found.extend(c for c in list(self.commands) if pred(c)) or found, timeout)
        return found[0] if found else None

    def plan_for(self, stamp_ns: int, timeout: float = 3.0) -> AssistPlan | None:
        found: list[AssistPlan] = []
        wait_for(lambda: found.extend(p for p in list(self.plans) if p.stamp_ns == stamp_ns) or found, timeout)
        return found[-1] if found else None


class Rig:
    """Test nodes standing in for robot_sim, input and inference around the arbiter."""

    def __init__(self, make_node, config: ArbiterConfig) -> None:
        self.arbiter = ArbiterNode(make_node("arbiter"), Arbiter(SCENE, config))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self.arbiter.serve, args=(self._stop,), daemon=True)
        self._thread.start()
        self.sim, self.input, self.inference, self.observer = (
            make_node(n) for n in ("robot_sim", "input", "inference", "observer")
        )
        self.state_pub = self.sim.publisher(Topic.ROBOT_STATE)
        self.user_pub = self.input.publisher(Topic.USER_COMMAND)
        self.belief_pub = self.inference.publisher(Topic.BELIEF)
        self.out = Collector(self.observer)
        self.t_ms = 1000
        assert wait_for(self.arbiter.inference_alive)

    def state(self, **kw) -> RobotState:
        self.t_ms += 10
        return self.state_pub.put(RobotState(stamp_ns=self.t_ms * MS, gripper_pose=SCENE.start_pose, **kw))

    def user(self, state_seq: int = 0, **kw) -> UserCommand:
        kw.setdefault("twist", U_H)
        return self.user_pub.put(UserCommand(stamp_ns=self.t_ms * MS, active=True, state_seq=state_seq, **kw))

    def belief(self, b: Belief = TARGET_A, state_seq: int = 0) -> Belief:
        return self.belief_pub.put(msgspec.structs.replace(b, stamp_ns=self.t_ms * MS, state_seq=state_seq))

    def control(self, **kw) -> ControlReply:
        replies = self.observer.get(Topic.ARBITER_CONTROL, ControlReply, ControlRequest(**kw), timeout=2.0)
        assert len(replies) == 1
        return replies[0]

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        assert not self._thread.is_alive()


@pytest.fixture
def start_rig(make_node):
    rigs: list[Rig] = []

    def start(config: ArbiterConfig) -> Rig:
        rigs.append(Rig(make_node, config))
        return rigs[-1]

    yield start
    for r in rigs:  # before make_node closes the sessions
        r.stop()


def warm_up(rig: Rig) -> None:
    """Publish until every path (state, user, belief -> arbiter -> observer) has delivered."""

    def round_trip() -> bool:
        s = rig.state()
        rig.belief(state_seq=s.seq)
        u = rig.user(state_seq=s.seq)
        return (
            rig.out.command(lambda c: c.state_seq == s.seq and c.user_seq == u.seq, timeout=0.2) is not None
            and (rig.out.plan_for(s.stamp_ns, timeout=0.2) or AssistPlan()).target_goal == "A"
        )

    assert wait_for(round_trip, timeout=10.0, every=0.0)


def test_real_time_answers_blend_and_take_alpha_from_the_control_queryable(start_rig):
    rig = start_rig(ArbiterConfig(alpha=0.25))
    warm_up(rig)
    s = rig.state()
    cmd = rig.out.command(lambda c: c.state_seq == s.seq)
    plan = rig.out.plan_for(s.stamp_ns)
    assert cmd is not None and plan is not None
    assert plan.target_goal == "A" and not plan.fallback and plan.u_h == U_H
    expected = 0.25 * np.array(plan.u_r) + 0.75 * np.array(U_H)
    assert np.array(cmd.twist) == pytest.approx(expected, abs=1e-12) and cmd.alpha == 0.25
    assert cmd.stamp_ns == s.stamp_ns

    # A new user command alone is answered at once, against the same state.
    u = rig.user(twist=(0.0, 0.05, 0.0, 0.0, 0.0, 0.0))
    cmd = rig.out.command(lambda c: c.user_seq == u.seq)
    assert cmd is not None and cmd.state_seq == s.seq

    reply = rig.control(command="set_alpha", alpha=0.5)
    assert reply.ok and "0.5" in reply.detail
    status = json.loads(rig.control(command="get").detail)
    assert status["alpha"] == 0.5 and status["inference_alive"] and status["target_goal"] == "A"
    s = rig.state()
    cmd = rig.out.command(lambda c: c.state_seq == s.seq)
    plan = rig.out.plan_for(s.stamp_ns)
    assert cmd.alpha == plan.alpha == 0.5
    assert np.array(cmd.twist) == pytest.approx(0.5 * np.array(plan.u_r) + 0.5 * np.array(plan.u_h), abs=1e-12)

    assert not rig.control(command="set_alpha").ok
    assert not rig.control(command="fly").ok


def test_inference_gone_means_fallback_to_teleoperation(start_rig):
    rig = start_rig(ArbiterConfig(alpha=0.99))
    warm_up(rig)
    rig.inference.close()
    assert wait_for(lambda: not rig.arbiter.inference_alive())
    rig.user()
    s = rig.state()
    plan = rig.out.plan_for(s.stamp_ns)
    cmd = rig.out.command(lambda c: c.state_seq == s.seq)
    assert plan.fallback and plan.fallback_reason == "inference_gone" and plan.u_r is None
    assert cmd.twist == U_H


def test_trial_events_set_alpha_and_trial_and_a_grasp_success_ends_the_plan(start_rig, make_node):
    rig = start_rig(ArbiterConfig(alpha=0.0))
    warm_up(rig)
    study = make_node("study")
    trial_pub, grasp_pub = study.publisher(Topic.TRIAL_EVENT), study.publisher(Topic.GRASP_EVENT)

    def status() -> dict:
        return json.loads(rig.control(command="get").detail)

    assert wait_for(
        lambda: (
            trial_pub.put(TrialEvent(kind="trial_start", trial_id=7, object="A", alpha=0.99))
            and status()["trial_id"] == 7
        ),
        timeout=5.0,
    )
    assert status()["alpha"] == 0.99 and status()["target_goal"] is None  # the plan restarted
    rig.belief()
    rig.user()
    s = rig.state()
    plan = rig.out.plan_for(s.stamp_ns)
    assert plan.trial_id == 7 and plan.alpha == 0.99 and plan.target_goal == "A"
    grasp_pub.put(GraspEvent(outcome="failure", object="A"))
    time.sleep(0.1)
    assert status()["target_goal"] == "A"
    grasp_pub.put(GraspEvent(outcome="success", object="A", grasp="front", trial_id=7))
    assert wait_for(lambda: status()["target_goal"] is None)


def test_lockstep_answers_state_k_once_its_user_command_and_belief_are_in(start_rig):
    rig = start_rig(ArbiterConfig(alpha=0.5, lockstep=True, lockstep_timeout_s=1.0))
    warm_up(rig)
    s = rig.state()
    time.sleep(0.15)
    assert rig.out.command(lambda c: c.state_seq == s.seq, timeout=0.0) is None
    u = rig.user(state_seq=s.seq)
    time.sleep(0.15)
    assert rig.out.command(lambda c: c.state_seq == s.seq, timeout=0.0) is None  # still waits for the belief
    t0 = time.monotonic()
    rig.belief(state_seq=s.seq)
    cmd = rig.out.command(lambda c: c.state_seq == s.seq, timeout=0.8)
    assert cmd is not None and time.monotonic() - t0 < 0.5
    assert cmd.user_seq == u.seq and cmd.alpha == 0.5
    plan = rig.out.plan_for(s.stamp_ns)
    assert plan.target_goal == "A"
    time.sleep(0.1)
    assert sum(c.state_seq == s.seq for c in list(rig.out.commands)) == 1  # one answer per state

    # Without its answers, state k+1 is never answered (an answer with the old input would make the
    # run depend on the machine's load): each timeout is counted, and the answers, however late, are used.
    s = rig.state()
    assert rig.out.command(lambda c: c.state_seq == s.seq, timeout=2.5) is None
    assert rig.arbiter.lockstep_timeouts >= 2 and rig.arbiter.node.counters["lockstep_timeouts"] >= 2
    u = rig.user(state_seq=s.seq)
    rig.belief(state_seq=s.seq)
    cmd = rig.out.command(lambda c: c.state_seq == s.seq, timeout=0.8)
    assert cmd is not None and cmd.user_seq == u.seq

    # With inference gone, only the user command is waited for.
    rig.inference.close()
    assert wait_for(lambda: not rig.arbiter.inference_alive())
    s = rig.state()
    t0 = time.monotonic()
    rig.user(state_seq=s.seq)
    cmd = rig.out.command(lambda c: c.state_seq == s.seq, timeout=0.8)
    assert cmd is not None and time.monotonic() - t0 < 0.5 and cmd.twist == U_H
    assert rig.out.plan_for(s.stamp_ns).fallback_reason == "inference_gone"


def test_inbox_answers_the_latest_inputs_and_idles_before_the_first_state():
    inbox = Inbox()
    inbox.offer_user(UserCommand(seq=1))
    t0 = time.monotonic()
    assert inbox.take_fresh(0.05) is None  # a user command but no state: nothing to answer
    assert inbox.take_fresh(0.05) is None and time.monotonic() - t0 >= 0.05  # and it waited, not spun
    inbox.offer_state(RobotState(seq=5))
    inbox.offer_user(UserCommand(seq=2))
    state, user, belief = inbox.take_fresh(0.05)
    assert (state.seq, user.seq, belief) == (5, 2, None)
    assert inbox.take_fresh(0.01) is None  # consumed
    # A simulator restart (seq going back) drops answers held for the old run.
    inbox.offer_belief(
        Belief(
            grasp_ids=[], grasp_probabilities=[], goal_ids=[], goal_probabilities=[], most_likely_goal="", state_seq=5
        )
    )
    inbox.offer_state(RobotState(seq=1))
    assert inbox.take_fresh(0.01) == (RobotState(seq=1), None, None)


def test_a_belief_that_changes_the_target_is_answered_without_waiting_for_a_state(start_rig):
    """The headset's sphere follows the belief within a frame: a new target is published at
    once, not at the next RobotState; a belief that keeps the target publishes nothing new."""
    rig = start_rig(ArbiterConfig(alpha=0.5))
    warm_up(rig)  # target A
    s = rig.state()
    assert rig.out.plan_for(s.stamp_ns) is not None
    n = len(rig.out.plans)
    rig.belief(TARGET_A)  # same target: prepared, not published
    time.sleep(0.2)
    assert len(rig.out.plans) == n
    rig.belief(belief_for({"B/front": 0.9, "A/front": 0.1}))  # B crosses 0.5; no state follows
    assert wait_for(lambda: any(p.target_goal == "B" for p in rig.out.plans[n:]), timeout=2.0)
    plan = next(p for p in rig.out.plans[n:] if p.target_goal == "B")
    assert plan.stamp_ns == s.stamp_ns  # answered at the state it had
    rig.belief(belief_for({"B/front": 0.3, "A/front": 0.3, "C/front": 0.4}))  # no goal above 0.5
    assert wait_for(lambda: rig.out.plans[-1].target_goal is None, timeout=2.0)
