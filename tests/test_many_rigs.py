"""Several rigs on one router, isolated by the rig namespace (issue 12): four rigs, each its own
``--rig`` name, share one embedded router process and run a trial each at the same time.

Every service of every rig is its real node class on its own zenoh session, a client of the
router (clients talk only through the router, so every sample crosses it); the cores run in this
process to keep four rigs affordable on two cores, in lockstep (so a loaded machine makes them
slower, never wrong). No cross-talk: each rig's orchestrator
measures its own object's grasp with its own trial ids, robot_sim of each rig is reset only into
its own rig's trials, each rig's alive set holds its own services only, and a subscriber on one
rig's wildcard ``sc/<rig>/**`` sees no key of another rig, while one on ``sc/**`` sees all four
at once."""

from __future__ import annotations

import threading
import time
from collections import defaultdict

import pytest

from common import keys
from common.keys import Topic
from common.messages import GraspEvent, TrialEvent
from common.scene import load_scene
from common.service import Node
from common.session import SessionOptions
from services.arbiter.arbiter import Arbiter
from services.arbiter.config import ArbiterConfig
from services.arbiter.node import ArbiterNode
from services.inference.estimator import GoalEstimator
from services.inference.node import InferenceNode
from services.input.node import OperatorNode
from services.input.simulated import SimulatedOperator
from services.robot_sim.config import SimConfig
from services.robot_sim.node import SimNode
from services.robot_sim.sim import ArmSim
from services.study.orchestrator import Orchestrator
from tests.conftest import free_port
from tests.test_router import router_process

SCENE = load_scene()
SERVICES = ("robot_sim", "inference", "arbiter", "input")


class Rig:
    """One rig's four services, each a client session of the router, and what they saw."""

    def __init__(self, name: str, router: str, seed: int) -> None:
        self.name, self.router, self.seed = name, router, seed
        self.stop = threading.Event()
        self.nodes: list[Node] = []
        self.threads: list[threading.Thread] = []
        self.sim_trial_ids: set[int] = set()
        self.grasps: list[GraspEvent] = []
        self.trial_events: list[TrialEvent] = []
        self.result: dict = {}

    def opts(self) -> SessionOptions:
        return SessionOptions(rig=self.name, mode="client", connect=(self.router,))

    def node(self, name: str) -> Node:
        node = Node(name, self.opts())
        self.nodes.append(node)
        return node

    def start(self) -> None:
        sim = self.node("robot_sim")
        sim_node = SimNode(sim, ArmSim(SCENE, SimConfig(lockstep=True)))
        self.threads.append(threading.Thread(target=sim_node.run, args=(self.stop,), daemon=True))
        InferenceNode(self.node("inference"), GoalEstimator(SCENE))
        arbiter = ArbiterNode(self.node("arbiter"), Arbiter(SCENE, ArbiterConfig(lockstep=True)))
        self.threads.append(threading.Thread(target=arbiter.serve, args=(self.stop,), daemon=True))
        OperatorNode(self.node("input"), SimulatedOperator(SCENE, seed=self.seed))
        # What robot_sim of this rig was told, seen from its own rig's topics.
        spy = self.node("spy")
        spy.subscribe(Topic.ROBOT_STATE, lambda s: self.sim_trial_ids.add(s.trial_id))
        spy.subscribe(Topic.GRASP_EVENT, self.grasps.append)
        spy.subscribe(Topic.TRIAL_EVENT, self.trial_events.append)
        for t in self.threads:
            t.start()

    def run_trial(self, obj: str, alpha: float, barrier: threading.Barrier) -> None:
        try:
            with Node("study", self.opts()) as node:
                orch = Orchestrator(node, SCENE, condition="none")
                orch.wait_ready(60.0)
                barrier.wait(60.0)  # every rig ready: the four trials start together
                self.result["t0"] = time.monotonic()
                self.result["measures"] = orch.run_trial(obj, alpha, seed=self.seed)
                self.result["t1"] = time.monotonic()
                self.result["trial_id"] = orch._trial_id
                self.result["alive"] = orch.alive.snapshot()
        except BaseException as exc:  # reported by the test
            self.result["error"] = exc

    def close(self) -> None:
        self.stop.set()
        for t in self.threads:
            t.join(5.0)
        for node in reversed(self.nodes):
            node.close()


@pytest.mark.timeout(300)
def test_four_rigs_on_one_router_run_a_trial_each_at_the_same_time_without_cross_talk(rig):
    router = f"tcp/127.0.0.1:{free_port()}"
    names = [f"{rig}r{i}" for i in range(4)]
    objects = ["A", "B", "C", "D"]
    with router_process("--listen", router):
        rigs = [Rig(name, router, seed=i) for i, name in enumerate(names)]
        keys_by_spy: dict[str, set[str]] = defaultdict(set)
        lock = threading.Lock()

        def recorder(label: str):
            def on_sample(sample) -> None:
                with lock:
                    keys_by_spy[label].add(str(sample.key_expr))

            return on_sample

        watcher = Node("watcher", SessionOptions(rig=names[0], mode="client", connect=(router,)))
        try:
            for r in rigs:  # one subscriber per rig's wildcard, and one on every rig's
                watcher.session.declare_subscriber(keys.rig_wildcard(r.name), recorder(r.name))
            watcher.session.declare_subscriber("sc/**", recorder("all"))
            for r in rigs:
                r.start()
            barrier = threading.Barrier(len(rigs))
            threads = [threading.Thread(target=r.run_trial, args=(obj, 0.99, barrier)) for r, obj in zip(rigs, objects)]
            for t in threads:
                t.start()
            for t in threads:
                t.join(240.0)
            for r in rigs:
                assert "error" not in r.result, (r.name, r.result.get("error"))
            # The four trials ran at the same time: every one started before any ended.
            assert max(r.result["t0"] for r in rigs) < min(r.result["t1"] for r in rigs)
            for r, obj in zip(rigs, objects):
                m = r.result["measures"]
                assert m.success and m.object == obj and m.grasp is not None, (r.name, m)
                # Its own services, and nobody else's (a shared router must not merge alive sets).
                assert r.result["alive"] == frozenset(SERVICES + ("study",)), (r.name, r.result["alive"])
                # Its grasp events are of its own object; its trial ids are its own orchestrator's.
                own_ids = {e.trial_id for e in r.trial_events}
                assert {g.object for g in r.grasps if g.outcome == "success"} == {obj}, (r.name, r.grasps)
                assert {g.trial_id for g in r.grasps} <= own_ids, (r.name, r.grasps)
                assert own_ids == set(range(1, r.result["trial_id"] + 1)), (r.name, own_ids)
                assert r.sim_trial_ids <= own_ids | {0}, (r.name, r.sim_trial_ids)
                assert {e.object for e in r.trial_events} == {obj}, (r.name, r.trial_events)
            with lock:
                for r in rigs:
                    seen = keys_by_spy[r.name]
                    assert seen and all(k.startswith(f"sc/{r.name}/") for k in seen), (r.name, seen)
                    assert keys.key(r.name, Topic.ROBOT_COMMAND) in seen
                assert {k.split("/")[1] for k in keys_by_spy["all"]} == set(names)
        finally:
            for r in rigs:
                r.close()
            watcher.close()
