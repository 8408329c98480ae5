"""python -m services.robot_sim as a process: joins the rig, ticks, exits 0 soon after SIGTERM."""

from __future__ import annotations

import signal
import time

import pytest

from common.keys import Topic
from common.messages import RobotState
from tests.conftest import spawned, wait_for


def _sigterm(proc) -> tuple[int, float]:
    """SIGTERM ``proc``; its exit code and the seconds it took to exit (at most 20 s waited)."""
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    rc = proc.wait(timeout=20)
    return rc, time.monotonic() - t0


@pytest.mark.parametrize("mode", [[], ["--lockstep"]], ids=["real-time", "lockstep"])
def test_the_service_publishes_states_and_exits_0_within_2s_of_sigterm(make_node, rig, endpoint, mode):
    observer = make_node("observer")  # listens on the test's endpoint; the service connects to it
    states: list[RobotState] = []
    observer.subscribe(Topic.ROBOT_STATE, states.append)
    alive = observer.watch_alive()
    with spawned(
        "services.robot_sim",
        "--rig",
        rig,
        "--connect",
        endpoint,
        "--listen",
        "tcp/127.0.0.1:0",
        "--log-level",
        "WARNING",
        *mode,
    ) as proc:
        up = wait_for(lambda: "robot_sim" in alive and len(states) >= 3, timeout=15)
        assert up, f"no states from the service (exit code {proc.poll()})"
        assert [s.tick for s in states[:2]] == sorted(s.tick for s in states[:2])
        rc, elapsed = _sigterm(proc)
    assert rc == 0
    assert elapsed < 2.0
    assert wait_for(lambda: "robot_sim" not in alive, timeout=5)  # its liveliness token went with it


@pytest.mark.parametrize(
    "service", [["services.robot_sim"], ["services.input", "--source", "simulated"]], ids=["robot_sim", "input"]
)
def test_a_restarted_service_waiting_for_the_study_context_exits_0_soon_after_sigterm(
    rig, endpoint, monkeypatch, service
):
    """Restarted by the launcher (SC_RECOVER_S set), a service asks for the running study's
    context before it acts; with no study on the rig it would wait the whole 20 s. A SIGTERM
    during that wait ends it within 2 s, cleanly (common.runtime.SHUTDOWN)."""
    monkeypatch.setenv("SC_RECOVER_S", "20")
    with spawned(
        *service, "--rig", rig, "--connect", endpoint, "--listen", "tcp/127.0.0.1:0", "--log-level", "WARNING"
    ) as proc:
        time.sleep(4.0)  # started, signal handlers installed, waiting for the context
        assert proc.poll() is None
        rc, elapsed = _sigterm(proc)
    assert rc == 0
    assert elapsed < 2.0
