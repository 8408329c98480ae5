"""Congestion control per topic (common.keys.BLOCKING, common.service.Node.publisher) and the
rig-wide key expression (common.keys.rig_wildcard)."""

from __future__ import annotations

import threading
import time

import pytest
import zenoh

from common import keys, messages as m
from common.keys import BLOCKING, Topic
from tests.conftest import wait_for

STUDY_TOPICS = {Topic.TRIAL_EVENT, Topic.TRIAL_ACK, Topic.GRASP_EVENT, Topic.PARTICIPANT, Topic.SURVEY}
STREAMS = {Topic.ROBOT_STATE, Topic.USER_COMMAND, Topic.ROBOT_COMMAND, Topic.BELIEF, Topic.ASSIST_PLAN, Topic.HOLOGRAMS}


def test_the_study_and_event_topics_block_the_streams_drop():
    assert STUDY_TOPICS <= BLOCKING
    assert not STREAMS & BLOCKING


@pytest.mark.parametrize("topic", list(Topic), ids=lambda t: t.name)
def test_a_publisher_is_declared_with_its_topics_congestion_control(make_node, topic):
    node = make_node("sender")
    pub = node.publisher(topic)
    expected = zenoh.CongestionControl.BLOCK if topic in BLOCKING else zenoh.CongestionControl.DROP
    assert pub._pub.congestion_control == expected and pub.blocking == (topic in BLOCKING)
    assert pub._pub.reliability == zenoh.Reliability.RELIABLE


def test_a_publisher_can_be_told_otherwise(make_node):
    node = make_node("sender")
    assert node.publisher(Topic.ROBOT_STATE, block=True)._pub.congestion_control == zenoh.CongestionControl.BLOCK
    assert node.publisher(Topic.GRASP_EVENT, block=False)._pub.congestion_control == zenoh.CongestionControl.DROP


@pytest.mark.timeout(60)
def test_a_burst_of_grasp_events_to_a_stalled_subscriber_loses_none(make_node):
    """20,000 GraspEvents as fast as one thread can put them, while the subscriber's first
    callback holds zenoh's receive thread for 0.5 s. (On the 2-core development machine the same
    burst with CongestionControl.DROP delivered 3,733 and 18,467 of 20,000 in two runs; 2,000 fit in the
    buffers either way.)"""
    n = 20_000
    sender, receiver = make_node("sender"), make_node("receiver")
    got: list[int] = []
    release = threading.Event()

    def slow(event: m.GraspEvent) -> None:
        got.append(event.seq)
        if len(got) == 1:
            release.wait(10.0)

    receiver.subscribe(Topic.GRASP_EVENT, slow)
    pub = sender.publisher(Topic.GRASP_EVENT)
    assert pub.blocking and pub.wait_matched(5.0)
    time.sleep(0.2)  # the subscription reaches the sender's routing, not only its matching status
    timer = threading.Timer(0.5, release.set)
    timer.start()
    try:
        event = m.GraspEvent(outcome="failure", object="A", trial_id=1)
        for _ in range(n):
            pub.put(event)
        assert wait_for(lambda: len(got) >= n, 30.0, every=0.05), f"{len(got)} of {n} received"
    finally:
        release.set()
        timer.cancel()
    time.sleep(0.1)
    assert got == list(range(1, n + 1))  # none lost, none repeated, in order


def test_rig_wildcard_matches_every_key_of_the_rig_and_no_other_rigs():
    expr = zenoh.KeyExpr(keys.rig_wildcard("lab1"))
    assert str(expr) == "sc/lab1/**"
    for topic in Topic:
        assert expr.includes(zenoh.KeyExpr(keys.key("lab1", topic)))
        assert not expr.intersects(zenoh.KeyExpr(keys.key("lab2", topic)))
    assert expr.includes(zenoh.KeyExpr(keys.alive_key("lab1", "robot_sim")))
    assert expr.includes(zenoh.KeyExpr(keys.alive_prefix("lab1")))
    with pytest.raises(ValueError, match="rig"):
        keys.rig_wildcard("a/b")
