"""Single services against live peers (issue 12): on a running rig of separate processes, a
service is stopped and the same service, started alone with ``--connect`` to the rig's endpoint
(the README's commands), takes its place and serves the rig: the next trial completes with it,
its messages flow, and the rig's alive set shows it. A viz bridge started alone joins a running
rig the same way and draws its holograms."""

from __future__ import annotations

import signal
import subprocess
import threading
from contextlib import ExitStack

import pytest

from common.keys import Topic
from common.messages import TrialAck
from common.scene import load_scene
from common.service import Node
from common.session import SessionOptions
from rig.launcher import RigProcesses
from services.study.orchestrator import Orchestrator
from tests.conftest import spawned, wait_for

SCENE = load_scene()


class Watch:
    """What the rig says on the topics a replaced service answers, counted from ``mark()``."""

    def __init__(self, node: Node) -> None:
        self.lock = threading.Lock()
        self.counts: dict[Topic, int] = {}
        self.acks: list[TrialAck] = []
        for topic in (Topic.BELIEF, Topic.ROBOT_COMMAND, Topic.USER_COMMAND, Topic.HOLOGRAMS):
            node.subscribe(topic, lambda _msg, topic=topic: self._count(topic))
        node.subscribe(Topic.TRIAL_ACK, self._ack)

    def _count(self, topic: Topic) -> None:
        with self.lock:
            self.counts[topic] = self.counts.get(topic, 0) + 1

    def _ack(self, ack: TrialAck) -> None:
        with self.lock:
            self.acks.append(ack)

    def mark(self) -> None:
        with self.lock:
            self.counts.clear()
            self.acks.clear()

    def count(self, topic: Topic) -> int:
        with self.lock:
            return self.counts.get(topic, 0)

    def acked_by(self) -> set[str]:
        with self.lock:
            return {a.service for a in self.acks}


def live_peer_command(service: str, rig: str, endpoint: str, tmp: str) -> list[str]:
    """The README's command for running ``service`` alone against a rig (plus what this
    lockstep, headless test rig needs: lockstep for the arbiter, the simulated operator,
    the viz bridge's viewers on free ports and its state in the test's folder)."""
    argv = ["--rig", rig, "--connect", endpoint]
    if service in ("arbiter", "input", "viz_bridge"):
        argv += ["--lockstep"]
    if service == "input":
        argv += ["--source", "simulated", "--seed", "5"]
    if service == "viz_bridge":
        argv += ["--foxglove-port", "0", "--https-port", "0", "--state-dir", tmp]
    return argv


TOPIC_OF = {
    "inference": Topic.BELIEF,
    "arbiter": Topic.ROBOT_COMMAND,
    "input": Topic.USER_COMMAND,
    "viz_bridge": Topic.HOLOGRAMS,
}


@pytest.mark.timeout(300)
def test_each_service_started_alone_with_connect_takes_its_place_on_a_running_rig(rig, tmp_path):
    with RigProcesses(rig=rig, lockstep=True, extra={"input": ["--seed", "2"]}) as procs, ExitStack() as started:
        opts = SessionOptions(rig=rig, connect=(procs.endpoint,), listen=("tcp/127.0.0.1:0",))
        node = started.enter_context(Node("study", opts))
        watch = Watch(node)
        orch = Orchestrator(node, SCENE, condition="goal+trajectory")
        orch.wait_ready(60.0)
        assert orch.run_trial("A", 0.99, seed=2).success
        alone: dict[str, subprocess.Popen] = {}
        for service, obj in (("inference", "B"), ("arbiter", "C"), ("input", "D"), ("viz_bridge", "A")):
            if service in procs.procs:  # stop the rig's own process first
                old = procs.procs[service]
                old.send_signal(signal.SIGTERM)
                assert old.wait(timeout=5.0) == 0, procs.tail(service)
                assert wait_for(lambda: service not in orch.alive, timeout=5.0), service
            argv = live_peer_command(service, rig, procs.endpoint, str(tmp_path))
            proc = alone[service] = started.enter_context(spawned(f"services.{service}", *argv))
            assert wait_for(lambda: service in orch.alive or proc.poll() is not None, timeout=30.0), service
            assert proc.poll() is None, proc.stderr.read().decode()
            watch.mark()
            measures = orch.run_trial(obj, 0.99, seed=2)
            # The rig's own process is gone: what answered is the one started alone.
            assert measures.success, (service, measures)
            assert watch.count(TOPIC_OF[service]) > 0, (service, watch.counts)
            assert {"input", "inference", "arbiter"} <= watch.acked_by(), (service, watch.acked_by())
        assert "viz_bridge" in watch.acked_by()  # a bridge on the rig is instructed too
        assert {"robot_sim", "inference", "arbiter", "input", "viz_bridge"} <= orch.alive.snapshot()
        for service, proc in alone.items():
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(timeout=5.0) == 0, (service, proc.stderr.read().decode()[-2000:])
        codes = procs.stop()
    assert codes.pop("robot_sim") == 0, procs.tail("robot_sim")
    assert all(code == 0 for code in codes.values()), codes
