"""python -m services.study: one participant of the study on a live rig, resumable.

Runs the paper's protocol for participant N of the study with --study-seed S (condition and
round order from the balanced assignment, alpha 0 first), with the surveys answered at this
terminal (a real participant), on the viz bridge's /survey page (a real participant at the
experimenter's screen: services/study/web_survey.py) or by the simulated participant's stated
model. Progress goes to
--out DIR/PNN.progress.jsonl; run the same command again after a crash to continue from the
first trial not completed. See services/study/protocol.py and session.py.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from pathlib import Path

from common.runtime import service_main
from common.scene import load_scene, DEFAULT_SCENE
from common.service import Node
from common.session import SessionOptions

NAME = "study"
log = logging.getLogger(f"sc.{NAME}")


def add_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("study")
    g.add_argument("--participant", type=int, required=True, help="participant number, from 1")
    g.add_argument("--study-seed", type=int, default=0, help="the study's seed: assignment, orders, seeds (default 0)")
    g.add_argument("--out", default="study", help="folder of the progress files (default ./study)")
    g.add_argument(
        "--survey",
        choices=("terminal", "web", "model"),
        default="terminal",
        help="who answers the surveys: the participant at this terminal, the participant on the "
        "viz bridge's https://HOST:8443/survey page (waits, with no timeout, for the answers), "
        "or the simulated participant's model (default terminal)",
    )
    g.add_argument("--objects", default="A,B,C,D", help="objects of each round (default A,B,C,D)")
    g.add_argument("--scene", default=str(DEFAULT_SCENE), help="scene file (default: the project's)")
    g.add_argument(
        "--max-attempt",
        type=float,
        default=60.0,
        help="seconds of message time one grasp attempt may take before it counts as failed (default 60)",
    )
    g.add_argument("--ready-timeout", type=float, default=60.0, help="seconds to wait for the rig (default 60)")
    g = p.add_argument_group("a person's session, paced from the experimenter's console (what rig session runs)")
    g.add_argument(
        "--console",
        action="store_true",
        help="the viz bridge's /experimenter console paces the session: the tutorial and the practice "
        "first, each round on its 'start round'; pause, redo, skip, end session (default: off, "
        "the rounds run one after another)",
    )
    g.add_argument(
        "--practice",
        type=float,
        default=120.0,
        help="with --console: seconds of practice after the tutorial (default 120; 0: none)",
    )
    g.add_argument(
        "--confirm-trials", action="store_true", help="with --console: wait for 'start trial' before each trial"
    )
    g.add_argument(
        "--pad",
        default="dualshock4",
        help="with --console: the participant's pad mapping the tutorial draws ('' for the keyboard; "
        "default dualshock4)",
    )


def run(args: argparse.Namespace, opts: SessionOptions, stop: threading.Event) -> None:
    from services.study.orchestrator import Orchestrator, RigNotReady
    from services.study.protocol import plan_participant
    from services.study.session import StudySession
    from services.study.surveys import ask_terminal
    from services.study.web_survey import WebSurvey

    if args.participant < 1:
        raise ValueError(f"participant: {args.participant} is outside 1..")
    if not 0.0 <= args.practice <= 3600.0:
        raise ValueError(f"practice: {args.practice:g} s is outside 0..3600")
    objects = tuple(o.strip() for o in args.objects.split(",") if o.strip())
    plan = plan_participant(args.study_seed, args.participant - 1, objects)

    def ask_here(alpha: float, _trials: list[dict]) -> dict[str, int] | None:
        """The terminal prompt; Ctrl-C (or end of input) there stops the session with nothing
        recorded for the round, which is asked again on resume. (The service's SIGINT handler only
        sets ``stop``, and ``input()`` would carry on waiting after it.)"""
        previous = signal.signal(signal.SIGINT, signal.default_int_handler)
        try:
            return ask_terminal(alpha)
        except (KeyboardInterrupt, EOFError):
            log.info("survey interrupted: nothing recorded for this round; run again to resume")
            stop.set()
            return None
        finally:
            signal.signal(signal.SIGINT, previous)

    answer = ask_here if args.survey == "terminal" else None
    with Node(NAME, opts) as node:
        orch = Orchestrator(node, load_scene(args.scene), plan.condition, args.max_attempt)
        survey = WebSurvey(node, plan) if args.survey == "web" else None
        experimenter = board = None
        if args.console:
            from services.study.experimenter import paced_by_console

            experimenter, board = paced_by_console(node, orch, plan, stop, args.pad)
        session = StudySession(
            node,
            orch,
            plan,
            Path(args.out),
            answer,
            survey=survey,
            experimenter=experimenter,
            board=board,
            practice_s=args.practice,
            confirm_trials=args.confirm_trials,
        )
        log.info("%s: condition %s, rounds %s, seed %d", plan.participant, plan.condition, plan.alphas, plan.seed)
        try:
            orch.wait_ready(args.ready_timeout)
            complete = session.run(stop)
        except RigNotReady as exc:
            log.error("rig failed: %s (progress kept in %s; run again to resume)", exc, session.progress.path)
            raise SystemExit(1)
        finally:
            if experimenter is not None:
                experimenter.close()
            if board is not None:
                board.close()
        log.info("%s: %s", plan.participant, "complete" if complete else "stopped; run again to resume")


if __name__ == "__main__":
    sys.exit(service_main(NAME, __doc__.split("\n\n")[0], add_args, run))
