"""A whole participant's session through the browser, as a lab runs it: ``python -m rig session
--source browser`` (separate processes: the rig, the viz bridge, the recorder, the runner), the
participant's pad read by the headset page (a scripted ``navigator.getGamepads``, moved by a
``Pilot``: the simulated operator's decisions through a pad), the surveys answered on the survey
page, the experimenter's presses on the console. The tutorial, a practice period (in the
recording, not in the tables), four rounds of two objects (A and B: a round still has a middle);
the session command SIGKILLed in the middle of a round and started again resumes it, each trial
once."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from common.keys import Topic
from common.messages import ExperimenterAction, RobotState, SessionStatus, TrialEvent
from common.scene import load_scene
from common.service import Node
from common.session import SessionOptions
from tests.conftest import ROOT, free_port, wait_for
from tests.pilot import Pilot
from tests.test_viz_web import SCRIPTED_PAD, chromium_trusting

pytestmark = pytest.mark.timeout(900)


class SessionCommand:
    """``python -m rig session`` in its own process group (so a SIGKILL takes it alone, as a crash
    would: its children die with it by the launcher's own arrangement), its output read by a thread."""

    def __init__(self, args: list[str]) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "rig", "session", *args],
            cwd=ROOT,
            env=dict(os.environ, PYTHONPATH=str(ROOT)),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            text=True,
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:  # type: ignore[union-attr]
            self.lines.append(line.rstrip("\n"))

    def value(self, label: str) -> str | None:
        return next((line.split(":", 1)[1].strip() for line in self.lines if line.startswith(label + ":")), None)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()
        self._reader.join(timeout=5.0)
        self.proc.stdout.close()  # type: ignore[union-attr]


def _answer_survey(page) -> int:
    """Answer every statement of the survey on the page (3 = neutral, 4 for the odd ones); the count."""
    page.wait_for_function("() => document.body.dataset.state === 'pending'", timeout=30_000)
    ids = page.eval_on_selector_all("li.item", "els => els.map(e => e.dataset.item)")
    for n, item in enumerate(ids):
        page.click(f"li[data-item={item}] label:has(input[value='{3 + n % 2}'])")
    page.click("#submit")
    page.wait_for_function("() => document.body.dataset.state !== 'pending'", timeout=15_000)
    return len(ids)


def test_a_whole_session_through_the_browser_with_a_crash_in_the_middle(rig, tmp_path):
    port, https = free_port(), free_port()
    out, state_dir = tmp_path / "out", tmp_path / "viz"
    args = [
        "--participant",
        "2",
        "--source",
        "browser",
        "--study-seed",
        "3",
        "--out",
        str(out),
        "--practice",
        "60",
        "--objects",
        "A,B",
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
    scene = load_scene()
    pilot = Pilot(scene, seed=11)
    statuses: list[SessionStatus] = []
    events: list[TrialEvent] = []
    opts = SessionOptions(rig=rig, connect=(f"tcp/127.0.0.1:{port}",), listen=("tcp/127.0.0.1:0",))
    command = SessionCommand(args)
    commands = [command]
    try:
        assert wait_for(
            lambda: command.value("experimenter console") or command.proc.poll() is not None, timeout=60.0
        ), command.lines
        console_url = command.value("experimenter console")
        headset = command.value("headset")
        survey_url = command.value("survey screen")
        assert headset and survey_url and headset.startswith("https://127.0.0.1:")
        states: list[RobotState] = []
        with Node("observer", opts) as observer, chromium_trusting(state_dir / "tls" / "server.crt") as browser:
            observer.subscribe(Topic.ROBOT_STATE, lambda st: (states.append(st), pilot.on_state(st)))
            observer.subscribe(Topic.TRIAL_EVENT, lambda e: (events.append(e), pilot.on_event(e)))
            observer.subscribe(Topic.SESSION, statuses.append)
            desk = browser.new_context(viewport={"width": 1200, "height": 900})
            console_page = desk.new_page()

            def open_console(url: str) -> None:
                console_page.goto(url)
                console_page.wait_for_function(
                    "() => document.getElementById('phase').textContent !== '\u2013'", timeout=30_000
                )

            def press(action: str, reason: str = "") -> None:
                """The experimenter clicks the console's button (once the console enables it)."""
                if reason:
                    console_page.fill("#reason", reason)
                console_page.click(f"button[data-action={action}]:not([disabled])", timeout=15_000)

            open_console(console_url)
            context = browser.new_context(viewport={"width": 800, "height": 600})
            context.add_init_script(SCRIPTED_PAD)
            pad_page = context.new_page()
            pad_page.goto(headset)
            pad_page.wait_for_function("() => window.__rig && window.__rig.connected()", timeout=30_000)
            survey_page = context.new_page()
            survey_page.goto(survey_url)

            killed = ended_practice = False
            done_actions: dict[str, float] = {}  # pause, resume, redo, skip: when pressed (wall clock)
            sheets: dict[int, int] = {}
            pressed: dict[tuple, float] = {}
            deadline = time.monotonic() + 800.0
            while time.monotonic() < deadline:
                axes, buttons = pilot.pad()
                pad_page.evaluate("([a, b]) => { window.__pad.axes = a; window.__pad.buttons = b; }", [axes, buttons])
                now = statuses[-1] if statuses else None
                if now is None:
                    pad_page.wait_for_timeout(30)
                    continue
                if now.phase == "done":
                    break
                key = (now.waiting_for, now.round)
                if now.waiting_for and time.monotonic() - pressed.get(key, 0.0) > 2.0:
                    pressed[key] = time.monotonic()
                    press(now.waiting_for)
                elif now.phase == "practice" and not ended_practice:
                    # the press ends it, never the clock (60 s): pressed while the practice's last
                    # seconds ran, the button could be disabled under the click by the practice's own end
                    press("end_practice")
                    ended_practice = True
                elif now.phase == "survey" and now.round not in sheets:
                    sheets[now.round] = _answer_survey(survey_page)
                acted = lambda a: a in done_actions  # noqa: E731
                if now.phase == "trial" and now.trials_done == 2 and now.elapsed_s > 1.0 and not acted("pause"):
                    press("pause")
                    done_actions["pause"] = time.monotonic()
                elif acted("pause") and not acted("resume") and time.monotonic() - done_actions["pause"] > 2.0:
                    press("resume")
                    done_actions["resume"] = time.monotonic()
                elif now.phase == "trial" and now.trials_done == 3 and now.elapsed_s > 1.0 and not acted("redo"):
                    press("redo_trial", "the participant let go of the pad")
                    done_actions["redo"] = time.monotonic()
                elif now.phase == "trial" and now.trials_done == 7 and now.elapsed_s > 1.0 and not acted("skip"):
                    press("skip_object", "the participant asked to skip")
                    done_actions["skip"] = time.monotonic()
                if not killed and now.round == 2 and now.phase == "trial" and now.trials_done >= 5:
                    # a crash of the session command in the middle of round 2: then the same command again
                    os.kill(command.proc.pid, signal.SIGKILL)
                    command.proc.wait()
                    killed = True
                    statuses.clear()
                    command = SessionCommand(args)
                    commands.append(command)
                    assert wait_for(
                        lambda: command.value("experimenter console") or command.proc.poll() is not None, timeout=60.0
                    ), command.lines
                    assert command.value("experimenter console") == console_url  # the token is kept
                    pad_page.wait_for_function("() => window.__rig.connected()", timeout=30_000)
                    open_console(console_url)
                pad_page.wait_for_timeout(30)
            assert statuses and statuses[-1].phase == "done", (statuses[-1:], command.lines[-20:])
            assert wait_for(lambda: command.proc.poll() is not None, timeout=120.0), command.lines[-20:]
            assert command.proc.returncode == 0, command.lines[-20:]
            context.close()
            desk.close()
    finally:
        for c in commands:
            c.close()

    assert killed and set(done_actions) == {"pause", "resume", "redo", "skip"}
    # Pause held the arm: every state between the pause's stamp and the resume's has the same joints.
    pause = next(e for e in events if e.kind == "pause")
    resume = next(e for e in events if e.kind == "resume")
    held = [st for st in states if pause.stamp_ns < st.stamp_ns < resume.stamp_ns]
    assert resume.stamp_ns - pause.stamp_ns > 1.5e9 and len(held) > 50
    assert all(st.q == held[0].q for st in held)
    trials = list(csv.DictReader(open(out / "trials.csv")))
    surveys = list(csv.DictReader(open(out / "surveys.csv")))
    assert len(trials) == 8 and len({(t["round"], t["object"]) for t in trials}) == 8
    assert {t["participant"] for t in trials} == {"P02"}
    # four SUS sheets (ten items each, one per round) and three of predictability (assisted rounds)
    assert sorted(s["alpha"] for s in surveys if s["item"] == "sus1") == sorted(t["alpha"] for t in trials[::2])
    assert sum(s["item"].startswith("sus") for s in surveys) == 40
    assert sum(s["item"].startswith("pred") for s in surveys) == 3 * 2
    assert len({(s["alpha"], s["item"]) for s in surveys}) == len(surveys)  # each answer once
    assert sum(t["success"] in ("1", "true", "True") for t in trials) >= 6  # the pilot grasps most
    skipped = [t for t in trials if t["success"] in ("0", "false", "False") and int(t["failures"]) < 4]
    assert len(skipped) == 1  # the experimenter's skip: not four failures
    faults = list(csv.DictReader(open(out / "faults.csv")))
    reasons = [f["reason"] for f in faults if f["service"] == "experimenter"]
    assert any("redo by the experimenter: the participant let go of the pad" in r for r in reasons), faults
    assert any(r == "skip object by the experimenter: the participant asked to skip" for r in reasons), faults
    # The practice and the experimenter's presses are in the recording; the practice is in no table.
    from services.recorder.read import messages
    from services.recorder.recording import channel_of
    from services.recorder.segments import segments_of

    segments = segments_of(out / "recordings", "P02")
    assert len(segments) == 2  # one before the crash, one after
    recorded = [m for _, m in messages(segments, [channel_of(Topic.TRIAL_EVENT), channel_of(Topic.EXPERIMENTER)])]
    kinds = [m.kind for m in recorded if isinstance(m, TrialEvent)]
    assert kinds.count("practice_start") == 1 and kinds.count("practice_end") == 1
    assert {m.action for m in recorded if isinstance(m, ExperimenterAction)} >= {
        "start_practice",
        "end_practice",
        "start_round",
    }
