"""``python -m rig session``: one real participant through the paper's whole session, in real time.

It starts the rig (robot_sim, inference, arbiter, the participant's input: a gamepad, the
terminal's keyboard or the pad a web page reads; with ``--join`` only the input and the viz
bridge, on a rig or robot already running), the viz bridge (headset client, the participant's
survey screen and the experimenter's console), the participant's recorder and the study runner;
prints the three URLs and the console's token; then walks the participant through the protocol
at the experimenter's pace (services/study/experimenter.py): the tutorial, the practice period
(teleoperation, recorded, never in the tables), each round on the experimenter's "start round",
the surveys on the survey screen. At the end it writes ``trials.csv``, ``surveys.csv`` and
``faults.csv`` of every participant recorded in ``--out`` so far.

The same command after a crash, Ctrl-C or "end session" resumes at the first trial not completed
(the progress file ``--out/progress/PNN.progress.jsonl``; the recording gets a new segment).
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from common.runtime import stop_on_signals
from common.scene import DEFAULT_SCENE, load_scene
from common.service import Node
from common.session import SessionOptions
from rig.launcher import RigProcesses, free_port, opened_urls
from rig.study_recorder import StudyError, run_recorded
from services.study.orchestrator import Orchestrator, RigNotReady

__all__ = ["add_args", "cmd_session", "SessionSettings", "console_line"]

log = logging.getLogger("sc.study")

SOURCES = ("gamepad", "keyboard", "browser")


@dataclass(frozen=True)
class SessionSettings:
    """A person's session (the flags of ``rig session``, checked)."""

    participant: int
    source: str = "gamepad"
    study_seed: int = 0
    out: Path = Path("study-sessions")
    practice_s: float = 120.0
    confirm_trials: bool = False
    objects: tuple[str, ...] = ("A", "B", "C", "D")
    max_attempt_s: float = 60.0

    def __post_init__(self) -> None:
        if not 1 <= self.participant <= 999:
            raise ValueError(f"participant: {self.participant} is outside 1..999")
        if self.source not in SOURCES:
            raise ValueError(f"source: {self.source!r} is not one of {', '.join(SOURCES)}")
        if not 0.0 <= self.practice_s <= 3600.0:
            raise ValueError(f"practice: {self.practice_s:g} s is outside 0..3600")
        if not 1.0 <= self.max_attempt_s <= 3600.0:
            raise ValueError(f"max-attempt: {self.max_attempt_s:g} s is outside 1..3600")


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--participant", type=int, required=True, help="participant number, from 1")
    p.add_argument(
        "--source",
        choices=SOURCES,
        default="gamepad",
        help="the participant's input: a gamepad on this machine (evdev), this terminal's keyboard, "
        "or the pad (or keyboard) of the headset or a web page (default gamepad)",
    )
    p.add_argument(
        "--device", metavar="NAME_OR_PATH", help="with --source gamepad: the evdev device (default: any known pad)"
    )
    p.add_argument(
        "--mapping", metavar="NAME", help="the pad's mapping, also what the tutorial draws (default dualshock4)"
    )
    p.add_argument(
        "--study-seed", type=int, default=0, help="the study's seed: condition, round and object orders (default 0)"
    )
    p.add_argument(
        "--out",
        default="study-sessions",
        help="folder of the recordings, progress files and tables (default ./study-sessions)",
    )
    p.add_argument(
        "--practice", type=float, default=120.0, help="seconds of practice after the tutorial (default 120; 0: none)"
    )
    p.add_argument(
        "--confirm-trials",
        action="store_true",
        help="wait for the experimenter's 'start trial' before each trial, not only before each round",
    )
    p.add_argument("--objects", default="A,B,C,D", help="objects of each round (default A,B,C,D)")
    p.add_argument(
        "--max-attempt",
        type=float,
        default=60.0,
        help="seconds one grasp attempt may take before it counts as failed (default 60)",
    )
    p.add_argument("--scene", default=str(DEFAULT_SCENE), help="scene file (default: the project's)")
    g = p.add_argument_group("where")
    g.add_argument("--rig", default="lab", help="rig namespace (default lab)")
    g.add_argument("--port", type=int, default=0, help="loopback port of the rig's hub (default: a free one)")
    g.add_argument(
        "--join",
        metavar="ENDPOINT",
        help="join a rig or robot already running (its router or robot_sim, e.g. tcp/10.0.0.2:7447): "
        "start only the input, the viz bridge, the recorder and the runner",
    )
    g.add_argument(
        "--viz-host",
        default="0.0.0.0",
        help="address the viz bridge's pages listen on (default 0.0.0.0: the headset is on the network)",
    )
    g.add_argument(
        "--https-port", type=int, default=8443, help="the viz bridge's HTTPS port (default 8443; 0: a free one)"
    )
    g.add_argument(
        "--viz-state-dir",
        metavar="DIR",
        help="the viz bridge's CA, certificate, registration and console token (default: the bridge's own)",
    )
    g.add_argument("--ready-timeout", type=float, default=60.0, help="seconds to wait for the rig (default 60)")


def console_line(text: str) -> str | None:
    """The console URL (with its token) in the viz bridge's output, if it has printed it."""
    for line in text.splitlines():
        if line.startswith("viz_bridge: experimenter console "):
            return line.split("experimenter console ", 1)[1].strip()
    return None


def _services(settings: SessionSettings, args: argparse.Namespace, condition: str) -> tuple[tuple[str, ...], dict]:
    pad = args.mapping or "dualshock4"
    source = ["--source", settings.source] + (["--device", args.device] if args.device else [])
    if settings.source != "keyboard":
        source += ["--mapping", pad]
    viz = [
        "--host",
        args.viz_host,
        "--https-port",
        str(args.https_port),
        "--foxglove-port",
        "-1",
        "--condition",
        condition,
    ] + (["--state-dir", args.viz_state_dir] if args.viz_state_dir else [])
    extra = {"input": source, "viz_bridge": viz}
    if args.scene != str(DEFAULT_SCENE):
        for s in ("robot_sim", "inference", "arbiter", "viz_bridge"):
            extra.setdefault(s, []).extend(["--scene", args.scene])
    rig = ("robot_sim", "inference", "arbiter") if not args.join else ()
    return rig + ("input", "viz_bridge"), extra


def _print_urls(procs: RigProcesses, timeout: float) -> None:
    """The viz bridge's pages, once it printed them (its log): headset, survey screen, console.
    It prints the console's line right after its "open" lines, so that line says they are all out."""
    log_file = procs.log_dir / "viz_bridge.log"
    end = time.monotonic() + timeout
    text, console = "", None
    while console is None and time.monotonic() < end and procs.procs["viz_bridge"].poll() is None:
        time.sleep(0.05)
        text = log_file.read_text() if log_file.exists() else ""
        console = console_line(text)
    urls = [u for u in opened_urls(text) if u.startswith("https://")]
    if console is None or not urls:
        print(f"the viz bridge printed no URL within {timeout:g} s: see {log_file}", file=sys.stderr, flush=True)
        return
    print(f"headset:              {urls[0]}", flush=True)
    print(f"survey screen:        {urls[0].rstrip('/')}/survey", flush=True)
    print(f"experimenter console: {console}", flush=True)
    print(f"console token:        {console.split('token=', 1)[-1]}", flush=True)


def _say_trial(row: dict) -> None:
    """One line per completed trial, for the experimenter's terminal."""
    outcome = (
        f"grasped in {row['time_to_grasp_s']:.1f} s"
        if row["success"]
        else f"skipped after {row['failures']} failed grasps"
    )
    print(
        f"{row['participant']} round {row['round']} object {row['object']} (alpha {row['alpha']:.2f}): {outcome}, "
        f"effort {row['completion_effort']}",
        flush=True,
    )


def cmd_session(args: argparse.Namespace) -> int:
    from rig.study import write_tables
    from services.study.experimenter import paced_by_console
    from services.study.protocol import plan_participant
    from services.study.session import StudySession
    from services.study.web_survey import WebSurvey

    try:
        settings = SessionSettings(
            participant=args.participant,
            source=args.source,
            study_seed=args.study_seed,
            out=Path(args.out),
            practice_s=args.practice,
            confirm_trials=args.confirm_trials,
            objects=tuple(o.strip() for o in args.objects.split(",") if o.strip()),
            max_attempt_s=args.max_attempt,
        )
        scene = load_scene(args.scene)
    except (ValueError, OSError) as exc:
        print(f"python -m rig session: error: {exc}", file=sys.stderr)
        return 2
    plan = plan_participant(settings.study_seed, settings.participant - 1, settings.objects)
    stop = threading.Event()
    stop_on_signals(stop)
    services, extra = _services(settings, args, plan.condition)
    out = settings.out
    out.mkdir(parents=True, exist_ok=True)
    print(f"{plan.participant}: condition {plan.condition}, rounds {plan.alphas}; data in {out}", flush=True)
    complete = False
    try:
        with RigProcesses(
            rig=args.rig,
            port=args.port or free_port(),
            services=services,
            extra=extra,
            join=args.join,
            stdin_of=("input",) if settings.source == "keyboard" else (),
        ) as procs:
            _print_urls(procs, 30.0)
            opts = SessionOptions(rig=procs.rig, connect=(procs.endpoint,), listen=("tcp/127.0.0.1:0",))
            with Node("study", opts) as node:
                orch = Orchestrator(node, scene, plan.condition, settings.max_attempt_s)
                pad = "" if settings.source == "keyboard" else (args.mapping or "dualshock4")
                # the console shows the session "starting" while the rig comes up
                experimenter, board = paced_by_console(node, orch, plan, stop, pad)
                try:
                    orch.wait_ready(args.ready_timeout)
                    session = StudySession(
                        node,
                        orch,
                        plan,
                        out / "progress",
                        survey=WebSurvey(node, plan),
                        on_trial=_say_trial,
                        experimenter=experimenter,
                        board=board,
                        practice_s=settings.practice_s,
                        confirm_trials=settings.confirm_trials,
                    )
                    complete = run_recorded(
                        node, orch, procs, session, out / "recordings", stop, settings.max_attempt_s
                    )
                finally:
                    experimenter.close()
                    board.close()
    except (RigNotReady, StudyError) as exc:
        print(
            f"rig session failed: {exc} (progress kept in {out / 'progress'}; run the same command to resume)",
            file=sys.stderr,
        )
        return 1
    if not complete:
        print(
            f"{plan.participant}: stopped; run the same command to resume at the first trial not completed", flush=True
        )
        return 0
    lines = write_tables(
        out / "recordings", out / "trials.csv", out / "surveys.csv", settings.max_attempt_s, faults=out / "faults.csv"
    )
    for line in lines:
        print(line, file=sys.stderr)
    print(f"{plan.participant}: complete; tables in {out}/trials.csv, surveys.csv, faults.csv", flush=True)
    return 0
