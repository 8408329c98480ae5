"""A participant at this terminal's keyboard: ``python -m rig session --source keyboard`` in a
pseudo-terminal (pexpect), keys typed into it as a person holding them would (autorepeat at
~30 Hz: the keyboard source's hold rules), the session's lines read from the screen. The Pilot
(tests/pilot.py) decides the keys; the experimenter's presses come from a stand-in console (a
zenoh session registered as the viz bridge) and the survey is answered over the survey page's
HTTPS API. One round of four objects is completed."""

from __future__ import annotations

import json
import os
import re
import ssl
import time
import urllib.request
import uuid

import pexpect
import pytest

from common.keys import Topic
from common.messages import ExperimenterAction, SessionStatus
from common.scene import load_scene
from common.service import Node
from common.session import SessionOptions
from tests.conftest import ROOT, free_port, wait_for
from tests.pilot import Pilot

pytestmark = pytest.mark.timeout(600)


def _answer_survey(base: str, ctx: ssl.SSLContext) -> int:
    """Answer the survey the page asks (4 = agree to every statement); how many statements."""

    def current() -> dict:
        with urllib.request.urlopen(base + "survey/current", context=ctx, timeout=5) as r:
            return json.loads(r.read())

    assert wait_for(lambda: current()["state"] == "pending", timeout=20.0)
    req = current()["request"]
    answers = {item["id"]: 4 for item in req["items"]}
    body = json.dumps({"request_id": req["request_id"], "answers": answers}).encode()
    post = urllib.request.Request(
        base + "survey/answer", data=body, method="POST", headers={"Content-Type": "application/json"}
    )
    with urllib.request.urlopen(post, context=ctx, timeout=5) as r:
        assert r.status == 200
    return len(answers)


def test_a_keyboard_session_in_a_terminal_completes_a_round(rig, tmp_path):
    import sys

    port, https = free_port(), free_port()
    out, state_dir = tmp_path / "out", tmp_path / "viz"
    args = [
        "-m",
        "rig",
        "session",
        "--participant",
        "1",
        "--source",
        "keyboard",
        "--practice",
        "0",
        "--out",
        str(out),
        "--rig",
        rig,
        "--port",
        str(port),
        "--viz-host",
        "127.0.0.1",
        "--https-port",
        str(https),
        "--viz-state-dir",
        str(state_dir),
    ]
    term = pexpect.spawn(
        sys.executable,
        args,
        cwd=str(ROOT),
        env=dict(os.environ, PYTHONPATH=str(ROOT), TERM="xterm"),
        encoding="utf-8",
        timeout=60,
        dimensions=(40, 160),
    )
    pilot = Pilot(load_scene(), seed=5)
    statuses: list[SessionStatus] = []
    try:
        term.expect(r"survey screen:\s+(\S+)")
        base = term.match.group(1).rsplit("survey", 1)[0]
        ctx = ssl.create_default_context(cafile=str(state_dir / "tls" / "ca.crt"))
        opts = SessionOptions(rig=rig, connect=(f"tcp/127.0.0.1:{port}",), listen=("tcp/127.0.0.1:0",))
        with Node("observer", opts) as observer, Node("viz_bridge", opts) as console:
            observer.subscribe(Topic.ROBOT_STATE, pilot.on_state)
            observer.subscribe(Topic.TRIAL_EVENT, pilot.on_event)
            observer.subscribe(Topic.SESSION, statuses.append)
            console.announce()
            press = console.publisher(Topic.EXPERIMENTER)
            screen: list[str] = []
            answered = started = False
            deadline = time.monotonic() + 480.0
            while time.monotonic() < deadline and len(screen) < 4:
                keys = pilot.keys()
                if keys:
                    term.send(keys)
                now = statuses[-1] if statuses else None
                if now is not None and now.waiting_for == "start_round" and now.round == 0 and not started:
                    press.put(ExperimenterAction(action="start_round", action_id=uuid.uuid4().hex))
                    started = True
                if now is not None and now.phase == "survey" and not answered:
                    answered = _answer_survey(base, ctx) == 10  # SUS only after the teleoperation round
                try:  # the screen: one line per completed trial
                    term.expect(r"P01 round 0 object ([A-D]) \(alpha 0\.00\): ([^\r\n]+)", timeout=0.03)
                    screen.append(term.match.group(1))
                except pexpect.TIMEOUT:
                    pass
            assert sorted(screen) == ["A", "B", "C", "D"], (screen, term.before[-2000:])
            while time.monotonic() < deadline and not answered:  # the round's survey, on the page
                now = statuses[-1] if statuses else None
                if now is not None and now.phase == "survey":
                    answered = _answer_survey(base, ctx) == 10
                time.sleep(0.05)
            assert answered
            assert pilot.presses > 0  # the mode switch and the gripper were pressed on the keyboard
        term.sendintr()  # Ctrl-C at the terminal: the session stops, resumable
        term.expect(r"stopped; run the same command to resume", timeout=60)
        term.expect(pexpect.EOF, timeout=60)
    finally:
        term.close(force=True)
    progress = [json.loads(line) for line in (out / "progress" / "P01.progress.jsonl").read_text().splitlines()]
    assert [r["object"] for r in progress if r["kind"] == "trial"] == screen
    assert [r["round"] for r in progress if r["kind"] == "survey"] == [0]
    assert re.match(r"^P\d\d$", progress[0]["participant"])
