"""``Node.subscribe_ordered`` hands a peer's messages of several topics over in the order they
were published, and skips the rig's other keys."""

from __future__ import annotations

from common.keys import Topic
from common.messages import Belief, GraspEvent, RobotState, UserCommand
from tests.conftest import wait_for


def test_messages_of_several_topics_arrive_in_publish_order(make_node):
    source, sink = make_node("robot_sim"), make_node("orchestrator")
    got: list[tuple[str, int]] = []
    sink.subscribe_ordered(
        {
            Topic.ROBOT_STATE: lambda m: got.append(("state", m.tick)),
            Topic.GRASP_EVENT: lambda m: got.append(("grasp", m.trial_id)),
            Topic.USER_COMMAND: lambda m: got.append(("user", m.state_seq)),
        }
    )
    pubs = {
        name: source.publisher(topic, block=True)
        for name, topic in (("state", Topic.ROBOT_STATE), ("grasp", Topic.GRASP_EVENT), ("user", Topic.USER_COMMAND))
    }
    noise = source.publisher(Topic.BELIEF, block=True)  # a key the sink did not ask for
    assert all(p.wait_matched() for p in pubs.values())
    sent: list[tuple[str, int]] = []
    for i in range(1, 3001):
        name = ("state", "user", "grasp")[i % 3] if i % 7 else "grasp"
        msg = {
            "state": RobotState(tick=i),
            "grasp": GraspEvent(trial_id=i, outcome="success", object="A"),
            "user": UserCommand(state_seq=i),
        }[name]
        pubs[name].put(msg)
        sent.append((name, i))
        if i % 5 == 0:
            noise.put(
                Belief(grasp_ids=[], grasp_probabilities=[], goal_ids=[], goal_probabilities=[], most_likely_goal="")
            )
    assert wait_for(lambda: len(got) >= len(sent), timeout=20.0)
    assert got == sent
