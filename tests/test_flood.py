"""A stranger floods input/user_command during a lockstep trial (issue 13: 10,000 UserCommands/s
for 5 s) on the real multi-process rig. Asserted here is what does not depend on the machine's
speed (bench/flood.py prints the latencies): the trial's measures equal those of the same trial
without the flood, every flood command that reached a service is counted as foreign, every own
command inference took in is answered or counted as coalesced, no process's memory grows with
the flood (no queue without bound), every service stops with status 0 and no log holds a
traceback."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time

import pytest

from common.scene import load_scene
from common.service import Node
from common.session import SessionOptions
from rig.launcher import ROOT, RigProcesses
from services.study.orchestrator import Orchestrator

FLOOD_RATE, FLOOD_S = 10_000, 5.0
#: More than any bounded buffer needs, far less than 50,000 queued commands would take.
MAX_RSS_GROWTH_MB = 40.0
#: Lockstep timeouts far above any wait the flood can cause, so the runs stay deterministic on a
#: loaded machine (a timeout that fires changes the run; that is load, not the flood's effect).
PATIENT = ["--lockstep-timeout", "5"]


def _rss_mb(pid: int) -> float:
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return 0.0


def _trial(rig: str, flood: bool) -> dict:
    extra = {"input": ["--seed", "4"], "robot_sim": PATIENT, "arbiter": PATIENT}
    with RigProcesses(rig=rig, lockstep=True, extra=extra) as procs:
        opts = SessionOptions(rig=rig, connect=(procs.endpoint,), listen=("tcp/127.0.0.1:0",))
        with Node("study", opts) as node:
            orch = Orchestrator(node, load_scene(), condition="goal+trajectory", max_attempt_s=60.0)
            orch.wait_ready(60.0)
            flooder = None
            rss0 = {s: _rss_mb(procs.procs[s].pid) for s in ("inference", "arbiter")}
            if flood:
                flooder = subprocess.Popen(
                    [
                        sys.executable,
                        str(ROOT / "bench" / "flood.py"),
                        "--flood-only",
                        "--rig",
                        rig,
                        "--connect",
                        procs.endpoint,
                        "--rate",
                        str(FLOOD_RATE),
                        "--seconds",
                        str(FLOOD_S),
                    ],
                    cwd=ROOT,
                    stdout=subprocess.PIPE,
                    text=True,
                    env=dict(os.environ, PYTHONPATH=str(ROOT)),
                )
                time.sleep(1.0)  # its session joins; the flood runs through the trial
            measures = orch.run_trial("B", 0.5, seed=4)
            rss1 = {s: _rss_mb(procs.procs[s].pid) for s in ("inference", "arbiter")}
            sent = 0
            if flooder is not None:
                out, _ = flooder.communicate(timeout=120)
                sent = json.loads(out.strip().splitlines()[-1])["sent"]
            foreign_orch = node.counters["foreign_user_command"]
        codes = procs.stop()
        logs = {s: (procs.log_dir / f"{s}.log").read_text() for s in procs.procs}
    return {
        "measures": measures,
        "sent": sent,
        "codes": codes,
        "logs": logs,
        "foreign_orch": foreign_orch,
        "rss_growth": {s: rss1[s] - rss0[s] for s in rss0},
    }


def _counts(log: str, pattern: str) -> dict[str, int]:
    m = re.search(pattern, log)
    assert m, log[-2000:]
    return {k: int(v) for k, v in m.groupdict().items()}


@pytest.mark.timeout(400)
def test_a_flood_of_foreign_user_commands_leaves_the_trial_and_its_measures_unaffected(rig):
    clean = _trial(rig + "c", flood=False)
    flooded = _trial(rig + "f", flood=True)
    assert flooded["sent"] >= FLOOD_RATE * FLOOD_S * 0.5  # the flood happened (paced, on a loaded box)
    m0, m1 = clean["measures"], flooded["measures"]
    assert m0.success and m1 == m0, (m0, m1)  # the trial's measures are unaffected
    inference = _counts(
        flooded["logs"]["inference"],
        r"answered (?P<answered>\d+) user commands "
        r"\((?P<coalesced>\d+) coalesced, (?P<foreign>\d+) foreign ignored\) of (?P<received>\d+)",
    )
    arbiter = _counts(
        flooded["logs"]["arbiter"],
        r"\((?P<timeouts>\d+) lockstep timeouts, (?P<coalesced>\d+) user "
        r"commands coalesced, (?P<foreign>\d+) foreign ignored\)",
    )
    # Every flood command that reached a consumer is counted as foreign (zenoh may drop some
    # before they arrive: the flooder's publisher drops on congestion); none was taken as the rig's.
    for counted in (inference["foreign"], arbiter["foreign"], flooded["foreign_orch"]):
        assert 0 < counted <= flooded["sent"]
    # Every own command inference took in is answered or counted as coalesced (one may still
    # wait in the ring when it stops); a reset's fresh state can supersede an answer, so a few
    # coalesced own commands are legitimate: what matters is that the measures did not move.
    assert inference["received"] - 1 <= inference["answered"] + inference["coalesced"] <= inference["received"]
    assert inference["received"] > 0 and arbiter["timeouts"] == 0
    for run in (clean, flooded):
        assert all(code == 0 for code in run["codes"].values()), run["codes"]
        for service, log in run["logs"].items():
            assert "Traceback" not in log, (service, log[-3000:])
    for service, growth in flooded["rss_growth"].items():
        assert growth < MAX_RSS_GROWTH_MB, (service, growth)


def test_closing_a_node_while_its_handlers_publish_logs_no_traceback(make_node, caplog):
    """A handler that publishes, caught by close() mid-flood (its publisher undeclared, then the
    session closed), is the normal end of a service, not a failure to report."""
    import threading

    from common.keys import Topic
    from common.messages import RobotState, UserCommand

    service, driver = make_node("viz_bridge", announce=False), make_node("robot_sim")
    out = service.publisher(Topic.USER_COMMAND)
    service.subscribe(Topic.ROBOT_STATE, lambda s: out.put(UserCommand(state_seq=s.seq)))
    states = driver.publisher(Topic.ROBOT_STATE)
    assert states.wait_matched()
    stop = threading.Event()

    def pump() -> None:
        while not stop.is_set():
            states.put(RobotState())

    thread = threading.Thread(target=pump)
    thread.start()
    try:
        time.sleep(0.3)
        service.close()
        time.sleep(0.2)
    finally:
        stop.set()
        thread.join(5.0)
    assert not [r for r in caplog.records if r.exc_info or "failed" in r.getMessage()]
