"""Real processes, real time: a trial is running (trial 7, object B, alpha 0.99) and each service is
SIGKILLed in turn; the launcher restarts it and it recovers the running trial from
``study/context`` (served here by a stand-in for the orchestrator, which would otherwise restart
the trial and hide what the service recovered by itself) before it acts:

- arbiter: the arm stops within robot_sim's command timeout of the last command (message time;
  plus the two ticks in which robot_sim finds it stale and shows it), and the restarted arbiter is at alpha 0.99 in
  trial 7, not at its --alpha 0 in trial 0;
- inference: every belief of the restarted process carries trial_id 7;
- robot_sim (the rig's hub): its peers reconnect within 1 s of it listening (its context query
  answered), and its states go on in trial 7 with seq and tick past the old ones;
- input: the restarted operator is instructed for trial 7 (B) before it answers a state.
"""

from __future__ import annotations

import json
import re
import signal
import threading
import time

import pytest

from common.context import RESTART_GAP, StudyContext, serve_context
from common.keys import Topic
from common.messages import ControlReply, ControlRequest, TrialEvent
from common.service import Node
from common.session import SessionOptions
from rig.launcher import RigProcesses
from services.robot_sim.config import SimConfig
from tests.conftest import wait_for

TRIAL = TrialEvent(kind="trial_start", trial_id=7, object="B", alpha=0.99, condition="goal", stamp_ns=123_456_789)
COMMAND_TIMEOUT_NS = SimConfig().command_timeout_ns
DT_NS = SimConfig().dt_ns


class _Watch:
    """What the test's node hears, with receive times (time.monotonic())."""

    def __init__(self, node: Node) -> None:
        self.lock = threading.Lock()
        self.states: list[tuple[float, object]] = []
        self.commands: list[tuple[float, object]] = []
        self.beliefs: list[tuple[float, object]] = []
        self.acks: set[str] = set()
        node.subscribe(Topic.ROBOT_STATE, lambda m: self._add(self.states, m))
        node.subscribe(Topic.ROBOT_COMMAND, lambda m: self._add(self.commands, m))
        node.subscribe(Topic.BELIEF, lambda m: self._add(self.beliefs, m))
        node.subscribe(Topic.TRIAL_ACK, lambda a: self.acks.add(a.service) if a.trial_id == TRIAL.trial_id else None)

    def _add(self, into: list, msg: object) -> None:
        with self.lock:
            into.append((time.monotonic(), msg))

    def since(self, into: list, t: float) -> list:
        with self.lock:
            return [m for at, m in into if at >= t]


def _restart_of(procs: RigProcesses, service: str, timeout: float = 30.0):
    assert wait_for(lambda: any(r.service == service for r in procs.restarts), timeout), procs.tail(service)
    return next(r for r in procs.restarts if r.service == service)


def _kill(procs: RigProcesses, service: str) -> float:
    """SIGKILL ``service``'s process; the time of the kill."""
    with procs._lock:  # not while the supervisor replaces it
        procs.procs[service].send_signal(signal.SIGKILL)
    return time.monotonic()


@pytest.mark.timeout(240)
def test_each_restarted_service_recovers_the_running_trial_before_it_acts(rig, tmp_path):
    with RigProcesses(rig=rig, services=("robot_sim", "inference", "arbiter", "input"), log_dir=tmp_path) as procs:
        opts = SessionOptions(rig=rig, connect=(procs.endpoint,), listen=("tcp/127.0.0.1:0",))
        with Node("study", opts) as node:
            watch = _Watch(node)
            alive = node.watch_alive()

            def context() -> StudyContext:
                with watch.lock:
                    state = watch.states[-1][1] if watch.states else None
                return StudyContext(
                    trial=TRIAL,
                    alpha=0.99,
                    condition="goal",
                    state_seq=state.seq if state else 0,
                    tick=state.tick if state else 0,
                    state_stamp_ns=state.stamp_ns if state else 0,
                )

            serve_context(node.session, rig, context)
            assert wait_for(lambda: {"robot_sim", "inference", "arbiter", "input"} <= alive.snapshot(), 60)
            assert wait_for(lambda: watch.states, 30)
            # The trial: announced until acknowledged, the arbiter at 0.99, the simulator reset into it.
            events = node.publisher(Topic.TRIAL_EVENT)
            assert wait_for(lambda: events.put(TRIAL) and {"input", "inference", "arbiter"} <= watch.acks, 20, 0.1)
            assert node.get(Topic.ARBITER_CONTROL, ControlReply, ControlRequest(command="set_alpha", alpha=0.99))[0].ok
            assert node.get(Topic.SIM_CONTROL, ControlReply, ControlRequest(command="reset", trial_id=7))[0].ok

            # --- arbiter: the arm stops within the command timeout; the new one is at 0.99 in trial 7
            t = time.monotonic()
            assert wait_for(lambda: any(any(s.applied_twist) for s in watch.since(watch.states, t)), 30), (
                "the arm never moved"
            )
            old_seq = max(c.seq for c in watch.since(watch.commands, 0))
            killed = _kill(procs, "arbiter")
            _restart_of(procs, "arbiter")
            with watch.lock:
                last_cmd = max(c.stamp_ns for at, c in watch.commands if at < killed + 0.05)  # the dead one's last

            def first_new() -> float | None:  # when the restarted arbiter's first command arrived
                with watch.lock:
                    return next((at for at, c in watch.commands if at > killed and c.seq < old_seq), None)

            assert wait_for(lambda: first_new() is not None, 30), procs.tail("arbiter")
            gap = [s for at, s in watch.states if killed <= at < first_new()]
            # robot_sim finds a command stale when it is older than the timeout at the tick it steps
            # from, and the state after that step is the first to show the arm held: two ticks.
            stale = [s for s in gap if s.stamp_ns >= last_cmd + COMMAND_TIMEOUT_NS + 2 * DT_NS]
            assert stale, "robot_sim published no state between the kill and the new arbiter's first command"
            assert all(not any(s.applied_twist) for s in stale), "the arm moved on a command older than the timeout"
            held = next(i for i in range(len(gap)) if not any(any(s.applied_twist) for s in gap[i:]))
            stopped_ms = (gap[held].stamp_ns - last_cmd) / 1e6
            assert stopped_ms <= (COMMAND_TIMEOUT_NS + 2 * DT_NS) / 1e6
            print(
                f"arbiter killed: the arm held still {stopped_ms:.0f} ms of message time after its last command "
                f"(command timeout {COMMAND_TIMEOUT_NS / 1e6:.0f} ms)"
            )
            assert wait_for(lambda: "arbiter" in alive, 30), procs.tail("arbiter")
            status = json.loads(node.get(Topic.ARBITER_CONTROL, ControlReply, ControlRequest(command="get"))[0].detail)
            assert (status["alpha"], status["trial_id"]) == (0.99, 7), status

            # --- inference: every belief of the new process is trial 7's
            old_seq = max(b.seq for b in watch.since(watch.beliefs, 0))
            killed = _kill(procs, "inference")
            _restart_of(procs, "inference")
            assert wait_for(lambda: any(b.seq < old_seq for b in watch.since(watch.beliefs, killed)), 30), procs.tail(
                "inference"
            )
            new = [b for b in watch.since(watch.beliefs, killed) if b.seq < old_seq]
            assert {b.trial_id for b in new} == {7}, sorted({b.trial_id for b in new})

            # --- robot_sim, the hub: reconnection within 1 s; clock, numbering and trial go on
            before_kill = watch.since(watch.states, 0)[-1]
            killed = _kill(procs, "robot_sim")
            _restart_of(procs, "robot_sim")

            def restarted() -> tuple | None:
                """(the old process's last state, the new one's first): the first break in the
                seq run after the kill. States the old process sent just before the SIGKILL can
                still arrive after it (they did: a first state 'after' the kill with seq old + 1),
                so the new process is told by its numbering, which must not go back and must
                jump past the context's newest state."""
                seen = [before_kill] + [
                    s for s in watch.since(watch.states, killed) if s.seq > before_kill.seq or s.seq < before_kill.seq
                ]
                return next(((a, b) for a, b in zip(seen, seen[1:]) if b.seq != a.seq + 1), None)

            assert wait_for(lambda: restarted() is not None, 30), procs.tail("robot_sim")
            old, first = restarted()
            assert first.seq > old.seq and first.tick > old.tick and first.trial_id == 7, (first, old)
            assert first.seq >= old.seq + RESTART_GAP - 5  # from the context (the watch may lag a few states)
            waited = [
                float(m)
                for m in re.findall(r"robot_sim INFO study context after ([0-9.]+) s", procs.tail("robot_sim", 200))
            ]
            assert waited and waited[-1] < 1.0, procs.tail("robot_sim")
            print(f"robot_sim restarted: its peers reconnected within {waited[-1]:.2f} s of it listening")

            # --- input: instructed for trial 7 before it answers
            assert wait_for(lambda: "robot_sim" in alive and "input" in alive, 30)
            _kill(procs, "input")
            _restart_of(procs, "input")
            assert wait_for(
                lambda: (
                    "--- rig: exited with -9" in procs.tail("input", 50)
                    and "trial 7: grasp B" in procs.tail("input", 50).split("--- rig: exited with -9")[-1]
                ),
                30,
            ), procs.tail("input")
            assert [r.service for r in procs.restarts] == ["arbiter", "inference", "robot_sim", "input"]


@pytest.mark.timeout(240)
def test_rig_trial_survives_inference_killed_mid_trial_and_reports_the_rig_fault(tmp_path, rig):
    """``rig trial`` (the demo's runner): inference SIGKILLed mid-grasp no longer aborts the run;
    the launcher restarts it, the grasp runs again as trial 2 and its measures are printed."""
    import os
    import subprocess
    import sys

    from rig.launcher import ROOT
    from tests.test_faults_study import _pid_of

    env = dict(os.environ, PYTHONPATH=str(ROOT), TMPDIR=str(tmp_path))
    with open(tmp_path / "out", "w") as out, open(tmp_path / "err", "w") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "rig", "trial", "--alpha", "0.99", "--object", "B", "--json", "--rig", rig],
            cwd=ROOT,
            env=env,
            stdout=out,
            stderr=err,
            stdin=subprocess.DEVNULL,
        )
    try:

        def announced() -> str:
            return "".join(p.read_text() for p in tmp_path.glob("sc-rig-*/input.log"))

        assert wait_for(lambda: "trial 1: grasp B" in announced() or proc.poll() is not None, 120)
        time.sleep(0.3)
        pid = _pid_of(proc.pid, "inference")
        assert pid is not None and proc.poll() is None
        os.kill(pid, signal.SIGKILL)
        assert proc.wait(180) == 0, (tmp_path / "err").read_text()[-3000:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    measures = json.loads((tmp_path / "out").read_text())
    assert measures["object"] == "B" and measures["success"] is True and measures["failures"] == 0
    stderr = (tmp_path / "err").read_text()
    assert "inference exited with -9; restarting it" in stderr
    assert "rig faults: 1 trials interrupted by a service that went away and run again" in stderr
    assert "trial 2: grasp B" in announced()  # run again from its start, under a new trial id
