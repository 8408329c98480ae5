"""Beliefs and plans that do not fit the scene, and UserCommands from a stranger's session (issue
13): the arbiter, the viz bridge and inference count and drop them, never raise, and go on
working on the rig's own messages."""

from __future__ import annotations

import threading

import msgspec
import pytest

from common.keys import Topic
from common.messages import AssistPlan, Belief, Pose, RobotState, UserCommand
from common.scene import load_scene
from common.validate import SceneCheck
from services.arbiter.arbiter import Arbiter
from services.arbiter.node import ArbiterNode
from services.inference.estimator import GoalEstimator
from services.inference.node import InferenceNode
from services.viz_bridge.foxglove_view import FoxgloveView
from services.viz_bridge.holograms import IntentHolograms
from services.viz_bridge.node import VizNode
from tests.conftest import wait_for

SCENE = load_scene()
CHECK = SceneCheck(SCENE)
GOOD = GoalEstimator(SCENE).observe(UserCommand(), RobotState(gripper_pose=SCENE.start_pose))
ON_A = msgspec.structs.replace(
    GOOD, goal_probabilities=[0.97, 0.01, 0.01, 0.01], inferred_goal="A", most_likely_goal="A"
)
HOSTILE = {
    "goal_lists_differ": msgspec.structs.replace(GOOD, goal_probabilities=[0.5, 0.5]),
    "grasp_lists_differ": msgspec.structs.replace(GOOD, grasp_probabilities=[1.0]),
    "unknown_goal": msgspec.structs.replace(GOOD, goal_ids=["A", "B", "C", "X"]),
    "unknown_grasp": msgspec.structs.replace(GOOD, grasp_ids=["A/front"] * len(GOOD.grasp_ids)),
    "most_likely_goal_not_listed": msgspec.structs.replace(GOOD, most_likely_goal="Q"),
    "inferred_goal_not_listed": msgspec.structs.replace(GOOD, inferred_goal="Q"),
}


def test_scene_check_names_what_is_wrong_and_passes_the_rigs_own():
    assert CHECK.belief(GOOD) is None and CHECK.belief(ON_A) is None
    for reason, belief in HOSTILE.items():
        assert CHECK.belief(belief) == reason
    plan = Arbiter(SCENE).step(
        RobotState(gripper_pose=SCENE.start_pose, stamp_ns=1), None, msgspec.structs.replace(ON_A, stamp_ns=1)
    )[1]
    assert plan.target_goal == "A" and CHECK.plan(plan) is None and CHECK.plan(AssistPlan()) is None
    assert CHECK.plan(msgspec.structs.replace(plan, grasp_distribution=[1.0] * 9)) == "grasp_lists_differ"
    assert CHECK.plan(msgspec.structs.replace(plan, target_goal="X")) == "unknown_goal"
    assert CHECK.plan(msgspec.structs.replace(plan, grasp_ids=["B/front", "B/left"])) == "unknown_grasp"
    assert (
        CHECK.plan(msgspec.structs.replace(plan, remaining_keypoints=[Pose((0.0, 0.0, 0.0))] * 9))
        == "too_many_keypoints"
    )
    # Without a scene only the lists' agreement is checked.
    assert (
        SceneCheck(None).belief(GOOD) is None and SceneCheck(None).belief(HOSTILE["unknown_goal"]) == "grasp_of_no_goal"
    )
    assert SceneCheck(None).belief(HOSTILE["goal_lists_differ"]) == "goal_lists_differ"


@pytest.fixture
def arbiter_and_viz(make_node):
    stop = threading.Event()
    arbiter = ArbiterNode(make_node("arbiter", announce=False), Arbiter(SCENE), SCENE)
    # With a viewer: beliefs feed the viewers' status overlay, and a viz bridge without one does
    # not subscribe them at all (services/viz_bridge/node.py).
    view = FoxgloveView(port=0)
    viz = VizNode(make_node("viz_bridge", announce=False), IntentHolograms(SCENE), viewers=[view])
    make_node("inference")  # its liveliness: the arbiter assists
    worker = threading.Thread(target=arbiter.serve, args=(stop,))
    worker.start()
    try:
        yield arbiter, viz
    finally:
        stop.set()
        worker.join(5.0)
        view.close()


def test_foreign_beliefs_that_do_not_fit_the_scene_are_counted_and_the_rig_goes_on(make_node, arbiter_and_viz, caplog):
    arbiter, viz = arbiter_and_viz
    stranger, sim = make_node("stranger"), make_node("robot_sim")
    beliefs, states = stranger.publisher(Topic.BELIEF), sim.publisher(Topic.ROBOT_STATE)
    plans = stranger.publisher(Topic.ASSIST_PLAN)
    assert beliefs.wait_matched() and states.wait_matched() and plans.wait_matched()
    commands: list = []
    sim.subscribe(Topic.ROBOT_COMMAND, commands.append)
    n = 0
    for _ in range(25):
        for belief in HOSTILE.values():
            beliefs.put(msgspec.structs.replace(belief, stamp_ns=0))
            n += 1
    plans.put(AssistPlan(grasp_ids=["A/front"], grasp_distribution=[0.5, 0.5]))
    # Lists of unequal length do not even decode (the wire's check, counted as dropped); the rest
    # decode and are refused by the consumer's scene check. Every one is counted once.
    belief_key, plan_key = arbiter.node.key(Topic.BELIEF), viz.node.key(Topic.ASSIST_PLAN)
    unequal = 25 * sum(1 for reason in HOSTILE if reason.endswith("_lists_differ"))

    def counted(node) -> bool:
        return node.counters["rejected_belief"] + node.drops[belief_key] == n and node.drops[belief_key] == unequal

    assert wait_for(lambda: counted(arbiter.node) and counted(viz.node) and viz.node.drops[plan_key] == 1, 10.0), (
        arbiter.node.counters,
        arbiter.node.drops,
        viz.node.counters,
        viz.node.drops,
    )
    assert arbiter.node.counters["rejected_belief_unknown_goal"] == 25
    # The rig's own belief and state still make an assisted command and a sphere on A.
    states.put(RobotState(gripper_pose=SCENE.start_pose, stamp_ns=50_000_000))
    beliefs.put(msgspec.structs.replace(ON_A, stamp_ns=50_000_000))
    states.put(RobotState(gripper_pose=SCENE.start_pose, stamp_ns=60_000_000))
    assert wait_for(lambda: arbiter.arbiter.controller.target_goal == "A" and ("goal", 0) in viz.core.items, 10.0)
    assert not [r for r in caplog.records if r.exc_info]
    warnings = [r for r in caplog.records if "does not fit the scene" in r.getMessage()]
    assert 1 <= len(warnings) <= 4  # rate-limited: about one per consumer and kind, not one per message


def test_user_commands_from_a_stranger_are_ignored_once_the_rigs_input_is_registered(make_node):
    inference_node = make_node("inference", announce=False)
    wired = InferenceNode(inference_node, GoalEstimator(SCENE))
    try:
        own, stranger, sim = make_node("input"), make_node("stranger"), make_node("robot_sim")
        beliefs: list[Belief] = []
        sim.subscribe(Topic.BELIEF, beliefs.append)
        mine, theirs = own.publisher(Topic.USER_COMMAND), stranger.publisher(Topic.USER_COMMAND)
        states = sim.publisher(Topic.ROBOT_STATE)
        assert mine.wait_matched() and theirs.wait_matched() and states.wait_matched()
        assert wait_for(lambda: inference_node.senders.registered("input"))
        states.put(RobotState(gripper_pose=SCENE.start_pose))
        for _ in range(300):
            theirs.put(UserCommand(twist=(0.0, 0.1, 0.0, 0.0, 0.0, 0.0), active=True))
        mine.put(UserCommand(active=False, source="simulated"))
        # (zenoh may drop some of a burst before it arrives: DROP congestion; what arrives is counted)
        assert wait_for(lambda: inference_node.counters["foreign_user_command"] > 0 and wired.answered == 1)
        assert len(beliefs) == 1 and beliefs[0].observed_action is None and wired.received == 1
    finally:
        wired.close()
