"""No service misses a trial: announcements are acknowledged, repeated until they are, acted on
once; services and the orchestrator may start in any order (issue 9, item 2)."""

from __future__ import annotations

import random
import threading
import time
from typing import Callable

import pytest

from common.keys import Topic
from common.measures import TrialLog
from common.messages import TrialAck, TrialEvent, UserCommand
from common.scene import load_scene
from common.service import Node
from common.session import SessionOptions
from common.trials import TrialFollower
from rig.launcher import RigProcesses
from services.arbiter.arbiter import Arbiter
from services.arbiter.node import ArbiterNode
from services.inference.estimator import GoalEstimator
from services.inference.node import InferenceNode
from services.input.node import OperatorNode
from services.input.simulated import SimulatedOperator
from services.robot_sim.node import SimNode
from services.robot_sim.sim import ArmSim
from services.study.orchestrator import Orchestrator, RigNotReady
from tests.conftest import free_port, wait_for

SCENE = load_scene()


def test_follower_acts_once_per_announcement_and_acknowledges_every_copy(make_node):
    service, study = make_node("input"), make_node("study")
    started: list[int] = []
    others: list[str] = []
    follower = TrialFollower(service, lambda e: started.append(e.trial_id), lambda e: others.append(e.kind))
    acks: list[TrialAck] = []
    study.subscribe(Topic.TRIAL_ACK, acks.append)
    events = study.publisher(Topic.TRIAL_EVENT)
    assert events.wait_matched()
    first = TrialEvent(kind="trial_start", trial_id=3, object="B", stamp_ns=111)
    for _ in range(3):
        events.put(first)
    assert wait_for(lambda: len(acks) == 3)
    assert started == [3] and follower.repeats == 2 and follower.trial_id == 3
    assert {(a.service, a.trial_id, a.trial_stamp_ns) for a in acks} == {("input", 3, 111)}
    # A restarted orchestrator numbers from 3 again, with a new stamp: that is a new trial.
    events.put(TrialEvent(kind="trial_start", trial_id=3, object="C", stamp_ns=222))
    events.put(TrialEvent(kind="trial_end", trial_id=3))
    assert wait_for(lambda: started == [3, 3] and others == ["trial_end"])


def test_a_service_that_never_acknowledges_is_a_rig_fault_not_a_failed_grasp(make_node):
    study = make_node("study")
    for name in ("input", "arbiter"):  # these two acknowledge; inference is missing
        TrialFollower(make_node(name), lambda e: None)
    orch = Orchestrator(study, SCENE, ack_timeout_s=0.6)
    with pytest.raises(RigNotReady, match=r"trial 7: inference never acknowledged .*not a failed grasp"):
        orch.announce(TrialEvent(kind="trial_start", trial_id=7, object="A"))
    assert orch.reannounced >= 3  # it kept announcing (every 0.1 s) until the deadline


class _Services:
    """The four services of a rig, each on its own in-process zenoh session, started by
    ``start(name)`` in whatever order the test chooses."""

    def __init__(self, rig: str, hub: str, seed: int) -> None:
        self.rig, self.hub, self.seed = rig, hub, seed
        self.stop = threading.Event()
        self.nodes: list[Node] = []
        self.threads: list[threading.Thread] = []
        self.operator: SimulatedOperator | None = None
        self.errors: list[BaseException] = []

    def _node(self, name: str) -> Node:
        node = Node(name, SessionOptions(rig=self.rig, connect=(self.hub,)))
        self.nodes.append(node)
        return node

    def _thread(self, target: Callable[[threading.Event], None]) -> None:
        thread = threading.Thread(target=target, args=(self.stop,), daemon=True)
        self.threads.append(thread)
        thread.start()

    def start(self, name: str) -> None:
        if name == "robot_sim":
            self._thread(SimNode(self._node(name), ArmSim(SCENE)).run)
        elif name == "inference":
            InferenceNode(self._node(name), GoalEstimator(SCENE))
        elif name == "arbiter":
            self._thread(ArbiterNode(self._node(name), Arbiter(SCENE)).serve)
        elif name == "input":
            self.operator = SimulatedOperator(SCENE, seed=self.seed)
            OperatorNode(self._node(name), self.operator)

    def close(self) -> None:
        self.stop.set()
        for thread in self.threads:
            thread.join(5.0)
        for node in reversed(self.nodes):
            node.close()


def _first_trial(rig: str, hub: str, obj: str, seed: int, out: dict) -> None:
    """The orchestrator's part: come up, wait for the rig, open the first trial."""
    with Node("study", SessionOptions(rig=rig, connect=(hub,))) as node:
        active: list[UserCommand] = []
        node.subscribe(Topic.USER_COMMAND, lambda c: active.append(c) if c.active else None)
        orch = Orchestrator(node, SCENE, condition="goal")
        orch.wait_ready(20.0)
        out["trial_id"] = orch.start_attempt(TrialLog(obj, 0.5, seed), obj, 0.5, 0)
        out["reannounced"] = orch.reannounced
        # Instructed means acting on it: the simulated operator moves the stick within 1 s.
        out["active"] = wait_for(lambda: any(c.active for c in active), timeout=5.0)


@pytest.mark.timeout(300)
def test_services_and_orchestrator_in_random_order_instruct_every_first_trial(rig):
    """30 rigs, each started in a random order with random delays (0-150 ms), orchestrator
    included: in every one the operator is instructed for the first trial and acts on it."""
    rng = random.Random(9)
    hub_endpoint = f"tcp/127.0.0.1:{free_port()}"
    reannounced = 0
    with Node("hub", SessionOptions(rig=rig, mode="router", listen=(hub_endpoint,))):
        for start in range(30):
            rig_name = f"{rig}s{start}"
            obj = rng.choice("ABCD")
            order = ["robot_sim", "inference", "arbiter", "input", "study"]
            rng.shuffle(order)
            delays = {name: rng.uniform(0.0, 0.15) for name in order}
            services = _Services(rig_name, hub_endpoint, seed=start)
            out: dict = {}

            def launch(name: str) -> None:
                time.sleep(delays[name])
                try:
                    if name == "study":
                        _first_trial(rig_name, hub_endpoint, obj, start, out)
                    else:
                        services.start(name)
                except BaseException as exc:  # reported by the assertion below
                    services.errors.append(exc)

            threads = [threading.Thread(target=launch, args=(name,)) for name in order]
            try:
                for t in threads:
                    t.start()
                for t in threads:
                    t.join(60.0)
                assert not services.errors, (start, order, services.errors)
                assert services.operator is not None and services.operator.object == obj, (start, order)
                assert out.get("active") is True, (start, order, out)
                reannounced += out["reannounced"]
            finally:
                services.close()
    # Random starts do race the subscriptions sometimes; the repeats are what absorbed it.
    print(f"re-announcements over 30 starts: {reannounced}")


@pytest.mark.timeout(300)
def test_rig_processes_in_random_order_instruct_the_first_trial_in_real_time(rig):
    """The same for the demo's processes (real time, each service its own process, started in
    a random order with random delays; the orchestrator joins at a random moment)."""
    rng = random.Random(4)
    for start in range(5):
        order = ["robot_sim", "inference", "arbiter", "input"]
        rng.shuffle(order)
        delays = {name: rng.uniform(0.0, 0.6) for name in order}
        procs = RigProcesses(
            rig=f"{rig}p{start}", services=tuple(order), delays=delays, extra={"input": ["--seed", str(start)]}
        )
        starter = threading.Thread(target=procs.start)
        obj = rng.choice("ABCD")
        out: dict = {}
        try:
            starter.start()
            time.sleep(rng.uniform(0.0, 1.5))
            _first_trial(procs.rig, procs.endpoint, obj, start, out)
            starter.join()
            assert out.get("active") is True, (start, order, out)
            log = procs.log_dir / "input.log"
            assert f"trial {out['trial_id']}: grasp {obj}" in log.read_text(), (start, order)
        finally:
            starter.join()
            codes = procs.stop()
            procs.finish(failed=out.get("active") is not True)
        assert all(code == 0 for code in codes.values()), codes
