"""A stranger on a running rig (issue 20): a second zenoh session that, during a trial, publishes
RobotCommands with gripper ``close`` (and a twist) at 100 Hz, answering every state as the
arbiter would (its stamp and seq), asks robot_sim to ``reset`` and the arbiter to ``set_alpha``
0.99 every 0.1 s. robot_sim takes RobotCommands only from the rig's arbiter, and both take
control requests (other than ``get``) only from the rig's study (common.senders): none of the
stranger's is applied, so there is no grasp attempt of its making and the trial's measures are
exactly those of the same trial run in process (the rig is deterministic: any command or alpha of
the stranger's that got through would change them); every one is counted on the services' stats
keys, and every control request is refused with a reason.
"""

from __future__ import annotations

import threading
import time

from common import codec, keys
from common.keys import Topic
from common.messages import ControlReply, ControlRequest, GraspEvent, RobotCommand, RobotState, ServiceStats
from common.scene import load_scene
from common.service import Node
from common.session import SessionOptions
from rig.inprocess import TrialSettings, run_trial
from rig.launcher import RigProcesses
from services.study.orchestrator import Orchestrator
from tests.conftest import wait_for

SCENE = load_scene()


def test_a_strangers_commands_and_resets_on_a_running_rig_are_counted_and_never_applied(rig, tmp_path):
    reference = run_trial(SCENE, TrialSettings("C", 0.5, seed=11, condition="none")).as_dict()
    with RigProcesses(rig=rig, lockstep=True, log_dir=tmp_path) as procs:
        opts = SessionOptions(rig=rig, connect=(procs.endpoint,), listen=("tcp/127.0.0.1:0",))
        with Node("study", opts) as node, Node("stranger", opts, stats_period_s=None) as stranger:
            orch = Orchestrator(node, SCENE, condition="none")
            orch.wait_ready(60.0)
            events: list[GraspEvent] = []
            stats: list[ServiceStats] = []
            node.subscribe(Topic.GRASP_EVENT, events.append)
            node.session.declare_subscriber(
                keys.stats_prefix(rig), lambda s: stats.append(codec.decode(s.payload.to_bytes(), ServiceStats))
            )
            latest: list[RobotState] = []
            stranger.subscribe(Topic.ROBOT_STATE, lambda s: latest.append(s))
            sent = {"commands": 0, "resets": 0, "refused": 0}
            done = threading.Event()

            def attack() -> None:
                key = stranger.key(Topic.ROBOT_COMMAND)
                pub = stranger.session.declare_publisher(key)
                next_reset = time.monotonic()
                # Through the whole trial, and on until the quota below is sent: a fast rig
                # finishes the trial in under a second of wall time.
                while not (done.is_set() and sent["commands"] > 100 and sent["resets"] >= 10):
                    if latest:
                        s = latest[-1]
                        command = RobotCommand(
                            twist=(0.05, 0.0, -0.05, 0.0, 0.0, 0.0),
                            gripper="close",
                            state_seq=s.seq,
                            stamp_ns=s.stamp_ns,
                            seq=sent["commands"] + 1,
                        )
                        pub.put(codec.encode(command))  # raw zenoh: no registered sender
                        sent["commands"] += 1
                    if time.monotonic() >= next_reset:
                        next_reset += 0.1
                        replies = stranger.get(
                            Topic.SIM_CONTROL, ControlReply, ControlRequest(command="reset", trial_id=999), timeout=1.0
                        )
                        replies += stranger.get(
                            Topic.ARBITER_CONTROL,
                            ControlReply,
                            ControlRequest(command="set_alpha", alpha=0.99),
                            timeout=1.0,
                        )
                        sent["resets"] += 1
                        sent["refused"] += sum(not r.ok and "refused" in r.detail for r in replies)
                    time.sleep(0.01)
                pub.undeclare()

            thread = threading.Thread(target=attack, daemon=True)
            thread.start()
            try:
                assert wait_for(lambda: sent["commands"] > 20, 20)
                measures = orch.run_trial("C", 0.5, seed=11).as_dict()
            finally:
                done.set()
                thread.join(10.0)
            for topic in (Topic.SIM_CONTROL, Topic.ARBITER_CONTROL):  # anyone may ask get
                status = stranger.get(topic, ControlReply, ControlRequest(command="get"))
                assert status and status[0].ok, topic
            n_stats = len(stats)
            assert wait_for(lambda: len(stats) > n_stats + 8, 5.0)  # reports after the attack ended
            counters = {s.service: s.counters for s in stats}  # each service's newest
    assert measures == reference, (measures, reference)  # not one command of the stranger's was applied
    trial_ids = set(orch._ids)
    assert all(e.trial_id in trial_ids for e in events) and len(events) == 1 + measures["failures"]
    assert sent["commands"] > 100 and sent["resets"] >= 10
    assert sent["refused"] == 2 * sent["resets"]  # every reset and every set_alpha
    assert counters["robot_sim"]["foreign_robot_command"] >= sent["commands"] - 5  # (the last few may be on their way)
    assert counters["robot_sim"]["foreign_sim_control"] == sent["resets"]
    assert counters["arbiter"]["foreign_arbiter_control"] == sent["resets"]
    assert not any(s.trial_id == 999 for s in latest)  # no reset of the stranger's happened
