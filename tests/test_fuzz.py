"""The fuzz test of issue 13: hostile traffic on every key the rig's services subscribe to,
against the real services as processes (robot_sim, inference, arbiter, the simulated input, the
viz bridge), in real time.

Invalid payloads (random bytes, non-messages, wrong types, missing fields, NaN/inf/huge numbers,
huge lists and strings, missing or wrong tags and schema versions), at least 10,000 on every key:
no service dies, each service's stats key counts every one of them by the reason the decoder
gives, no log line is longer than ``common.runtime.MAX_LOG_LINE``, there is no traceback, and
robot_sim's published states never leave a joint, speed, table or workspace limit.

Valid messages with hostile content (unknown objects, mismatched ids and list lengths, stale or
future stamps, stray trial events, extreme finite numbers): the same, less the decoder's counts.
"""

from __future__ import annotations

import contextlib
import random
import threading
import time
import zlib
from collections import Counter
from contextlib import contextmanager
from typing import Iterator

import numpy as np
import pytest
import zenoh

from common import codec, keys, messages as m
from common.keys import Topic
from common.runtime import MAX_LOG_LINE
from common.service import Node
from common.session import SessionOptions
from rig.launcher import RigProcesses
from services.robot_sim.body import state_body_points
from services.robot_sim.config import SimConfig
from tests import fuzz_payloads as fz
from tests.conftest import wait_for
from tests.test_robot_sim_limits import BOUNDED, LOWER, UPPER, VMAX, table_violations, workspace_violations

#: The keys each service subscribes to (checked against its stats key below).
SUBSCRIBED: dict[str, tuple[Topic, ...]] = {
    "robot_sim": (Topic.ROBOT_COMMAND,),
    "inference": (Topic.ROBOT_STATE, Topic.GRASP_EVENT, Topic.USER_COMMAND, Topic.TRIAL_EVENT),
    "arbiter": (Topic.ROBOT_STATE, Topic.USER_COMMAND, Topic.BELIEF, Topic.GRASP_EVENT, Topic.TRIAL_EVENT),
    "input": (Topic.ROBOT_STATE, Topic.HOLOGRAMS, Topic.TRIAL_EVENT),
    "viz_bridge": (
        Topic.ASSIST_PLAN,
        Topic.BELIEF,
        Topic.ROBOT_STATE,
        Topic.GRASP_EVENT,
        Topic.TRIAL_EVENT,
        Topic.SURVEY_REQUEST,
        Topic.SURVEY_ANSWER,
    ),
}
#: Queryables, fuzzed with requests (each one a round trip, so fewer).
QUERIED: dict[str, tuple[Topic, ...]] = {
    "robot_sim": (Topic.SIM_CONTROL, Topic.SCENE),
    "arbiter": (Topic.ARBITER_CONTROL,),
}
SERVICES = tuple(SUBSCRIBED)
KEYS = tuple(sorted({t for ts in SUBSCRIBED.values() for t in ts}, key=lambda t: t.value))
PER_KEY = 10_000
PER_QUERYABLE = 300
HOSTILE_PER_KEY = 1_000
FUZZ_TICK = fz.FUZZ_TICK
CONFIG = SimConfig()


class Observer:
    """The fuzzer's session: robot_sim's states (for the limits) and every service's stats."""

    def __init__(self, rig: str, endpoint: str, owners: tuple[str, ...] = ("input", "study")) -> None:
        self.node = Node(
            "fuzzer", SessionOptions(rig=rig, connect=(endpoint,), listen=("tcp/127.0.0.1:0",)), stats_period_s=None
        )
        self.rig = rig
        self.states: list[m.RobotState] = []
        self.stats: dict[str, m.ServiceStats] = {}
        self._lock = threading.Lock()
        self.node.subscribe(Topic.ROBOT_STATE, self._on_state)
        self.node._entities.append(self.node.session.declare_subscriber(keys.stats_prefix(rig), self._on_stats))
        # Registered as the rig's input and study (common.senders): the services take user commands and
        # trial events only from those, and this test is about what their decoders and checks make of
        # what gets in (a stranger's samples are dropped undecoded: tests/test_flood.py).
        zid = str(self.node.session.zid())
        for owner in owners:
            self.node._entities.append(self.node.session.liveliness().declare_token(keys.sender_key(rig, owner, zid)))
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._pending: list = []

    def _on_state(self, state: m.RobotState) -> None:
        if state.tick < FUZZ_TICK:
            with self._lock:
                self.states.append(state)

    def _on_stats(self, sample: zenoh.Sample) -> None:
        stats = codec.decode(sample.payload.to_bytes(), m.ServiceStats)
        with self._lock:
            self.stats[stats.service] = stats

    def key_stats(self, service: str, topic: Topic) -> m.TopicStats | None:
        with self._lock:
            stats = self.stats.get(service)
        return next((t for t in stats.topics if t.key == topic.value), None) if stats else None

    def put(self, topic: Topic, payload: bytes) -> None:
        """Publish raw bytes on ``topic``, waiting on congestion (no sample lost on the way: each
        one must show up in a count)."""
        key = self.node.key(topic)
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._pubs[key] = self.node.session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK
            )
            self.node._entities.append(pub)
        pub.put(payload, source_info=zenoh.SourceInfo(pub.id, 0))  # its sender: this (registered) session

    def query(self, topic: Topic, payload: bytes) -> None:
        """Query ``topic`` with ``payload``; the replies are kept unread (a reply handler dropped at
        once may cancel its query before the queryable saw it)."""
        self._pending.append(
            self.node.session.get(
                self.node.key(topic), payload=payload, timeout=20.0, congestion_control=zenoh.CongestionControl.BLOCK
            )
        )

    def close(self) -> None:
        self.node.close()


@contextmanager
def fuzz_rig(
    rig: str, tmp_path, owners: tuple[str, ...] = ("input", "study")
) -> Iterator[tuple[RigProcesses, Observer]]:
    extra = {"viz_bridge": ["--foxglove-port", "0", "--https-port", "0", "--state-dir", str(tmp_path / "viz")]}
    with RigProcesses(rig=rig, services=SERVICES, extra=extra) as procs:
        observer = Observer(rig, procs.endpoint, owners)
        try:
            # every service wired and reporting, and robot_sim ticking, before the first payload
            assert wait_for(lambda: set(observer.stats) >= set(SERVICES) and len(observer.states) > 10, timeout=30), (
                sorted(observer.stats),
                procs.dead(),
            )
            yield procs, observer
        finally:
            observer.close()


def _baseline(observer: Observer) -> dict[tuple[str, Topic], Counter]:
    out = {}
    for service, topics in {**SUBSCRIBED, **QUERIED}.items():
        for topic in topics:
            t = observer.key_stats(service, topic)
            out[(service, topic)] = Counter(t.rejected if t else {})
    return out


def _wait_counted(
    observer: Observer, procs: RigProcesses, expected: dict[tuple[str, Topic], Counter], timeout: float = 90.0
) -> dict[tuple[str, Topic], Counter]:
    """Wait until every service's stats show the rejections expected; return what they show."""

    def shown() -> dict[tuple[str, Topic], Counter]:
        out = {}
        for service, topic in expected:
            t = observer.key_stats(service, topic)
            out[(service, topic)] = Counter(t.rejected if t else {})
        return out

    wait_for(lambda: shown() == expected or procs.dead(), timeout=timeout, every=0.25)
    return shown()


def check_limits(states: list[m.RobotState]) -> None:
    """robot_sim's states: within every joint, speed, table and workspace limit."""
    assert len(states) > 50
    for before, after in zip(states, states[1:]):
        applied = np.array(after.applied_twist)
        assert np.linalg.norm(applied[:3]) <= CONFIG.max_linear_speed * (1 + 1e-9)
        assert np.linalg.norm(applied[3:]) <= CONFIG.max_angular_speed * (1 + 1e-9)
        points = state_body_points(after)
        assert len(table_violations(points, CONFIG)) == 0
        assert len(workspace_violations(points, CONFIG)) == 0
        q = np.array(after.q)
        assert np.all(q[BOUNDED] >= LOWER[BOUNDED] - 1e-12) and np.all(q[BOUNDED] <= UPPER[BOUNDED] + 1e-12)
        assert np.all(np.abs(after.dq) <= VMAX * (1 + 1e-9))
        if after.tick == before.tick + 1 and after.trial_id == before.trial_id:
            moved = np.linalg.norm(np.subtract(after.gripper_pose.position, before.gripper_pose.position))
            assert moved <= CONFIG.max_linear_speed * 0.01 * (1 + 1e-6)


def check_logs(procs: RigProcesses) -> dict[str, str]:
    """No log line over the bound; returns each service's first traceback (from the line before)."""
    tracebacks = {}
    for service in SERVICES:
        raw = (procs.log_dir / f"{service}.log").read_bytes()
        long = [line[:120] for line in raw.split(b"\n") if len(line) > MAX_LOG_LINE]
        assert not long, (service, len(long), long[:3])
        at = raw.find(b"Traceback")
        if at >= 0:
            tracebacks[service] = raw[raw.rfind(b"\n", 0, max(0, at - 1)) + 1 : at + 1500].decode("utf-8", "replace")
    return tracebacks


def _rejections(plan: list[tuple[Topic, bytes]]) -> tuple[dict[tuple[str, Topic], Counter], int]:
    """The rejections each service must count, by reason, and how many of ``plan`` are valid."""
    per_topic: dict[Topic, Counter] = {}
    valid = 0
    for topic, payload in plan:
        reason = fz.expected_reason(payload, topic)
        if reason is None:
            valid += 1
        else:
            per_topic.setdefault(topic, Counter())[reason] += 1
    return {(s, t): per_topic.get(t, Counter()) for s, ts in {**SUBSCRIBED, **QUERIED}.items() for t in ts}, valid


def _invalid_plan(rng: random.Random) -> tuple[list[tuple[Topic, bytes]], list[tuple[Topic, bytes]]]:
    kinds = list(fz.INVALID.values())
    puts = [(topic, kinds[i % len(kinds)](rng, topic)) for topic in KEYS for i in range(PER_KEY)]
    queries = [
        (topic, kinds[i % len(kinds)](rng, topic))
        for ts in QUERIED.values()
        for topic in ts
        for i in range(PER_QUERYABLE)
    ]
    rng.shuffle(puts)
    return puts, queries


@pytest.mark.timeout(240)
def test_invalid_payloads_on_every_key_are_counted_and_dropped(rig, tmp_path):
    rng = random.Random(13)
    puts, queries = _invalid_plan(rng)
    rejections, valid = _rejections(puts + queries)
    assert valid < 0.03 * (len(puts) + len(queries))  # (a mutation can land on a value that is still valid)
    with fuzz_rig(rig, tmp_path) as (procs, observer):
        before = _baseline(observer)
        t0 = time.monotonic()
        for topic, payload in puts:
            observer.put(topic, payload)
        for topic, payload in queries:
            observer.query(topic, payload)
        sent_s = time.monotonic() - t0
        expected = {k: before[k] + v for k, v in rejections.items()}
        shown = _wait_counted(observer, procs, expected)
        counted_s = time.monotonic() - t0
        assert not procs.dead(), {s: procs.tail(s) for s in procs.dead()}
        for (service, topic), counts in expected.items():
            assert shown[(service, topic)] == counts, (service, topic.value, shown[(service, topic)], counts)
            sent = PER_KEY if topic in KEYS else PER_QUERYABLE
            assert sum(counts.values()) >= 0.9 * sent  # the rest: mutations that happened to stay valid
            assert observer.key_stats(service, topic).received >= sent  # every one arrived (and the rig's own)
        time.sleep(0.3)
        with observer._lock:
            states = list(observer.states)
        codes = procs.stop(timeout=15.0)  # (generous: a loaded machine); the logs are read before they are removed
        tracebacks = check_logs(procs)
    print(f"\n{len(puts)} puts and {len(queries)} queries sent in {sent_s:.1f} s, all counted after {counted_s:.1f} s")
    check_limits(states)
    assert not tracebacks, tracebacks
    assert all(code == 0 for code in codes.values()), codes


HOSTILE_CASES = [
    # a trial_start naming an object not in the scene: refused and counted (common.trials), no traceback
    "unknown_objects",
    "mismatched_ids",  # (lists of different lengths are rejected on the wire: reason mismatched_lengths)
    "odd_stamps",
    "stray_trial_events",
    "extreme_values",
]


@pytest.mark.timeout(180)
@pytest.mark.parametrize("case", HOSTILE_CASES)
def test_valid_messages_with_hostile_content(rig, tmp_path, case):
    rng = random.Random(zlib.crc32(case.encode()))
    make = fz.HOSTILE_VALID[case]
    topics = (Topic.TRIAL_EVENT,) if case == "stray_trial_events" else KEYS
    per_key = PER_KEY if case == "stray_trial_events" else HOSTILE_PER_KEY
    plan = [(t, fz._encode(make(rng, t))) for t in topics for i in range(per_key)]
    rng.shuffle(plan)
    strays = sum(1 for t, p in plan if t == Topic.TRIAL_EVENT and fz.expected_reason(p, t) is None)
    # Stray trial events come from a session that is not the rig's study, while one is registered
    # (what the study's own events may do is tests/test_hostile_trial_events.py's).
    owners = ("input",) if case == "stray_trial_events" else ("input", "study")
    with fuzz_rig(rig, tmp_path, owners) as (procs, observer), contextlib.ExitStack() as extra:
        if case == "stray_trial_events":
            study = extra.enter_context(
                Node("study", SessionOptions(rig=rig, connect=(procs.endpoint,)), stats_period_s=None)
            )
            study.announce()
            time.sleep(0.5)  # its registration reaches the services
        before = _baseline(observer)
        for topic, payload in plan:
            observer.put(topic, payload)
        expected = {k: before[k] + v for k, v in _rejections(plan)[0].items()}
        shown = _wait_counted(observer, procs, expected, timeout=60)
        assert not procs.dead(), {s: procs.tail(s) for s in procs.dead()}
        assert shown == expected
        if case == "stray_trial_events":  # each one counted and ignored by every service that follows trials
            followers = ("inference", "arbiter", "input", "viz_bridge")

            def foreign(service: str) -> int:
                with observer._lock:
                    return observer.stats[service].counters.get("foreign_trial_event", 0)

            assert wait_for(lambda: all(foreign(s) == strays for s in followers), timeout=60), {
                s: foreign(s) for s in followers
            }
        time.sleep(0.5)
        with observer._lock:
            states = list(observer.states)
            stats = dict(observer.stats)
        codes = procs.stop(timeout=15.0)
        tracebacks = check_logs(procs)
    assert all(code == 0 for code in codes.values()), codes
    check_limits(states)
    for service, text in tracebacks.items():
        print(f"--- {service}'s first traceback:\n{text}")
    assert not tracebacks, sorted(tracebacks)  # bad content is warned about, never a traceback
    assert stats  # (every service reported)
