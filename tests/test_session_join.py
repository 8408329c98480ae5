"""``python -m rig session --join ENDPOINT``: on a rig that is already running (robot_sim,
inference, arbiter: a robot's), the session starts only the input, the viz bridge, the recorder
and the runner, all joined to it; the console paces it as usual, and "end session" stops it,
resumably, leaving the rig running."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from common.keys import Topic
from common.messages import SessionStatus
from common.service import Node
from common.session import SessionOptions
from rig.launcher import RigProcesses
from tests.conftest import ROOT, free_port, wait_for
from tests.stand_in_console import StandInConsole


@pytest.mark.timeout(240)
def test_a_session_joins_a_running_rig_and_leaves_it_running(rig, tmp_path):
    (tmp_path / "logs").mkdir()
    with RigProcesses(rig=rig, services=("robot_sim", "inference", "arbiter"), log_dir=tmp_path / "logs") as procs:
        opts = SessionOptions(rig=rig, connect=(procs.endpoint,), listen=("tcp/127.0.0.1:0",))
        with Node("viz_bridge", opts) as console, Node("observer", opts) as observer:
            desk = StandInConsole(console)
            statuses: list[SessionStatus] = []
            observer.subscribe(Topic.SESSION, statuses.append)
            alive = observer.watch_alive()
            cmd = [
                sys.executable,
                "-m",
                "rig",
                "session",
                "--participant",
                "4",
                "--source",
                "browser",
                "--practice",
                "0",
                "--out",
                str(tmp_path / "out"),
                "--rig",
                rig,
                "--join",
                procs.endpoint,
                "--viz-host",
                "127.0.0.1",
                "--https-port",
                str(free_port()),
                "--viz-state-dir",
                str(tmp_path / "viz"),
            ]
            session = subprocess.Popen(
                cmd,
                cwd=ROOT,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                text=True,
                env={"PYTHONPATH": str(ROOT), "PATH": ""},
            )
            try:
                assert wait_for(
                    lambda: statuses and statuses[-1].waiting_for == "start_round" or session.poll() is not None,
                    timeout=90.0,
                )
                assert session.poll() is None
                assert all(s in alive for s in ("input", "recorder", "study"))  # the session's, on the joined rig
                desk.press("end_session")
                out, _ = session.communicate(timeout=60.0)
            finally:
                if session.poll() is None:
                    session.kill()
                    session.communicate()
            assert session.returncode == 0, out
            assert "P04: stopped; run the same command to resume" in out
            assert procs.dead() == []  # the rig it joined runs on
    plan = json.loads((tmp_path / "out" / "progress" / "P04.progress.jsonl").read_text().splitlines()[0])
    assert plan["participant"] == "P04"
    assert list((tmp_path / "out" / "recordings").glob("participant-P04*.mcap"))
