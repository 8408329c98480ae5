"""python -m rig: run the whole rig.

demo    the main job: every service as its own process over zenoh on loopback, the simulated
        operator grasping each object once per round (alpha 0 first, then the other levels in
        a seeded random order, as in the paper), live progress, a per-grasp summary.
attach  the same trials on a rig that is already running (docker compose, several machines).
trial   one grasp, headless; prints its measures (JSON with --json).
check   the paper's manipulation check in simulation: many seeded trials per alpha with the
        cores wired in-process (deterministic, faster than real time); prints a table.
study   the simulated study: participants through the whole protocol on the multi-process
        rig, each recorded to MCAP; then the tables, the statistics and the figure.
session one real participant through the paper's whole session in real time: the rig, the viz
        bridge (headset, survey screen, experimenter's console), the recorder and the study
        runner at the experimenter's pace; resumable.
power   the power of the paper's tests for several study sizes: simulated participants (a pool
        per condition) on a Dask cluster, studies drawn from them, each analysed as a real one.
health  listen to a running rig's stats keys for a few seconds and print one table per service
        (alive, in/out rates, rejections, coalesced, overruns, latency); exit 1 if one is missing.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
from pathlib import Path

from common.extras import MissingExtra
from common.scene import DEFAULT_SCENE, load_scene
from common.runtime import one_zenoh_thread, setup_logging, stop_on_signals
from common.service import Node
from common.session import SessionOptions, add_session_args, options_from_args
from rig.display import LiveDisplay, format_table
from rig.launcher import RigProcesses
from services.study.orchestrator import Orchestrator, RigNotReady

STUDY_ALPHAS = (0.0, 0.25, 0.5, 0.99)
CONDITIONS = ("none", "goal", "goal+trajectory")


def _floats(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers")
    if not values or any(not 0.0 <= v <= 1.0 for v in values):
        raise argparse.ArgumentTypeError(f"alphas: {text!r} must be numbers in [0, 1]")
    return values


def _letters(text: str) -> list[str]:
    return [v.strip() for v in text.split(",") if v.strip()]


def round_order(alphas: list[float], seed: int) -> list[float]:
    """alpha 0 first (the baseline), the other levels in a seeded random order (paper)."""
    import random

    rest = [a for a in alphas if a != 0.0]
    random.Random(seed).shuffle(rest)
    return ([0.0] if 0.0 in alphas else []) + rest


def run_plan(
    opts: SessionOptions,
    args: argparse.Namespace,
    plan: list[tuple[int, float, str]],
    live: bool,
    procs: RigProcesses | None = None,
) -> list[dict]:
    """Run ``plan`` (round, alpha, object) on the rig reachable with ``opts``."""
    scene = load_scene(args.scene)
    stop = threading.Event()
    stop_on_signals(stop)
    display = LiveDisplay(enabled=live)
    results: list[dict] = []
    with Node("study", opts) as node:
        orch = Orchestrator(node, scene, args.condition, args.max_attempt, on_progress=display.update)
        try:
            orch.wait_ready(args.ready_timeout)
            if procs is not None:
                for url in procs.viz_urls():  # each on a line of its own: what to open
                    print(f"open {url}", file=sys.stderr, flush=True)
            for round_, alpha, obj in plan:
                if stop.is_set():
                    break
                measures = orch.run_trial(obj, alpha, args.seed, round_, stop)
                if stop.is_set():
                    break  # interrupted mid-grasp: not a trial to report
                display.done(measures)
                results.append(measures.as_dict())
            if orch.faults:
                display.clear()
                print(
                    f"rig faults: {len(orch.faults)} trials interrupted by a service that went away and run "
                    f"again: {'; '.join(f.reason for f in orch.faults)}",
                    file=sys.stderr,
                )
        except RigNotReady as exc:
            display.clear()
            print(f"rig failed: {exc}", file=sys.stderr)
            if procs is not None:  # the launcher keeps the logs of a failed run and names the folder
                for name in procs.dead():
                    print(f"--- {name} exited:\n{procs.tail(name)}", file=sys.stderr)
            raise SystemExit(1)
    display.clear()
    return results


def run_on_rig(
    args: argparse.Namespace, plan: list[tuple[int, float, str]], live: bool, viz: bool = False
) -> list[dict]:
    """Start the rig's processes (with the viz bridge when ``viz``), run ``plan`` on it, stop everything."""
    services = ("robot_sim", "inference", "arbiter", "input") + (("viz_bridge",) if viz else ())
    extra = {"input": ["--seed", str(args.seed)]}
    if Path(args.scene) != DEFAULT_SCENE:
        extra.update({s: ["--scene", str(args.scene)] for s in services})
    if viz:
        extra.setdefault("viz_bridge", []).extend(
            [
                "--condition",
                args.condition,
                "--host",
                args.viz_host,
                "--foxglove-port",
                str(args.foxglove_port),
                "--https-port",
                str(args.https_port),
            ]
            + (["--state-dir", args.viz_state_dir] if args.viz_state_dir else [])
        )
    ports = {"port": args.port} if args.port else {}
    with RigProcesses(
        rig=args.rig,
        lockstep=args.lockstep,
        services=services,
        extra=extra,
        keep_logs=args.keep_logs,
        router=args.router,
        **ports,
    ) as procs:
        opts = SessionOptions(rig=args.rig, connect=(procs.endpoint,), listen=("tcp/127.0.0.1:0",))
        return run_plan(opts, args, plan, live, procs)


def study_plan(args: argparse.Namespace) -> list[tuple[int, float, str]]:
    return [(r, a, obj) for r, a in enumerate(round_order(args.alphas, args.seed)) for obj in args.objects]


def cmd_attach(args: argparse.Namespace) -> int:
    """Run the demo's trials on a rig that is already running (compose, other machines)."""
    try:
        opts = options_from_args(args)
    except ValueError as exc:
        raise SystemExit(f"error: {exc}")
    results = run_plan(opts, args, study_plan(args), live=True)
    print(format_table(results))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    plan = study_plan(args)
    mode = "lockstep" if args.lockstep else "real time"
    # On stderr: standard output is the per-grasp lines and the table, for a file or a pipe.
    print(
        f"rig {args.rig}: {len(plan)} grasps, condition {args.condition}, {mode}; Ctrl-C stops",
        file=sys.stderr,
        flush=True,
    )
    results = run_on_rig(args, plan, live=True, viz=not args.no_viz)
    print(format_table(results))
    return 0


def cmd_trial(args: argparse.Namespace) -> int:
    if args.inprocess:
        from rig.inprocess import TrialSettings, run_trial

        measures = run_trial(
            load_scene(args.scene), TrialSettings(args.object, args.alpha, args.seed, args.condition, args.max_attempt)
        ).as_dict()
    else:
        measures = run_on_rig(args, [(0, args.alpha, args.object)], live=not args.json)[0]
    print(json.dumps(measures) if args.json else format_table([measures]))
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    from rig.check import manipulation_check

    table = manipulation_check(
        load_scene(args.scene), args.alphas, args.trials, args.condition, args.seed, population=args.population
    )
    print(json.dumps(table, indent=2) if args.json else table["text"])
    return 0


def cmd_study(args: argparse.Namespace) -> int:
    """The simulated study: participants through the whole protocol, recorded, analysed."""
    from tqdm import tqdm

    from rig.study import StudyError, StudySettings, completed, run_study
    from services.study.protocol import plan_study

    try:
        rigs = {} if args.rigs is None else {"rigs": args.rigs}  # unset: StudySettings' default, a rig per core
        settings = StudySettings(
            participants=args.participants,
            study_seed=args.study_seed,
            objects=tuple(args.objects),
            max_attempt_s=args.max_attempt,
            population=args.population,
            scene=None if Path(args.scene) == DEFAULT_SCENE else str(args.scene),
            **rigs,
        )
    except ValueError as exc:
        print(f"python -m rig study: error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    if args.inprocess:
        return _study_inprocess(settings, out, args.workers)
    total = args.participants * 4 * len(args.objects)
    stop = threading.Event()
    stop_on_signals(stop)
    try:
        done = completed(plan_study(settings.study_seed, settings.participants, settings.objects), out / "progress")
        with tqdm(
            total=total,
            initial=sum(n for n, _ in done.values()),
            unit="trial",
            desc=f"{args.participants} participants",
            file=sys.stderr,
            disable=None,
        ) as bar:  # disable=None: no bar when stderr is not a terminal
            run = run_study(settings, out, progress=lambda row: bar.update(1), stop=stop, on_trials_done=bar.close)
    except StudyError as exc:
        print(f"rig study failed: {exc}", file=sys.stderr)
        return 1
    if stop.is_set():
        print(f"stopped after {run.trials} trials; run the same command again to resume", file=sys.stderr)
        return 1
    if run.trials:
        resumed = f"; {run.earlier_trials} more were done before" if run.earlier_trials else ""
        print(
            f"{len(run.participants_done)} participants, {run.trials} trials in {run.wall_s:.0f} s "
            f"({run.trials_per_minute:.1f} trials/min, {run.sim_per_wall:.2f} simulated s per wall s, "
            f"{settings.rigs} rigs{resumed})"
        )
    else:
        print(f"{len(run.participants_done)} participants, all {run.earlier_trials} trials done before")
    if run.faults or run.restarts:
        print(
            f"rig faults: {run.faults} trials interrupted and run again, {run.restarts} service processes "
            "restarted (see faults.csv)"
        )
    for name, path in run.files.items():
        print(f"  {name}: {path}")
    if run.note:
        print(f"rig study: {run.note}", file=sys.stderr)
    return 0


def _study_inprocess(settings, out: Path, workers: int | None) -> int:
    """``rig study --inprocess``: the same protocol, trials and tables with the cores in process."""
    from rig.inprocess_study import run_inprocess_study
    from rig.study import StudyError

    try:
        run = run_inprocess_study(settings, out, workers)
    except StudyError as exc:
        print(f"rig study failed: {exc}", file=sys.stderr)
        return 1
    print(
        f"{len(run.participants_done)} participants, {run.trials} trials in {run.wall_s:.0f} s in process "
        f"({run.trials_per_minute:.1f} trials/min, {run.sim_per_wall:.2f} simulated s per wall s)"
    )
    for name, path in run.files.items():
        print(f"  {name}: {path}")
    if run.note:
        print(f"rig study: {run.note}", file=sys.stderr)
    return 0


def cmd_health(args: argparse.Namespace) -> int:
    from rig.health import main as health

    try:
        opts = options_from_args(args)
    except ValueError as exc:
        raise SystemExit(f"error: {exc}")
    return health(args, opts)


def build_parser() -> argparse.ArgumentParser:
    """Every command's flags (also what the manual's flags page is generated from)."""
    prog = "sc-rig" if Path(sys.argv[0]).name == "sc-rig" else "python -m rig"  # the console command or -m
    parser = argparse.ArgumentParser(
        prog=prog, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)
    helps = {
        "demo": "the main job: the full rig as processes, live progress, per-grasp summary",
        "attach": "run the demo's trials on a rig that is already running (session flags say where)",
        "trial": "one grasp, headless; prints its measures",
        "check": "the manipulation check: seeded in-process trials per alpha",
    }
    for name, fn in (("demo", cmd_demo), ("attach", cmd_attach), ("trial", cmd_trial), ("check", cmd_check)):
        p = sub.add_parser(name, help=helps[name], description=helps[name])
        p.set_defaults(fn=fn)
        p.add_argument("--scene", default=DEFAULT_SCENE, help="scene file (default: the project's default scene)")
        p.add_argument("--seed", type=int, default=0, help="seed of the simulated operator (default 0)")
        p.add_argument(
            "--condition",
            choices=CONDITIONS,
            default="goal+trajectory",
            help="visualization condition the simulated operator sees (default goal+trajectory)",
        )
        p.add_argument(
            "--max-attempt",
            type=float,
            default=60.0,
            help="sim seconds one grasp attempt may take before it counts as failed (default 60)",
        )
        if name in ("demo", "trial", "attach"):
            p.add_argument(
                "--ready-timeout",
                type=float,
                default=60.0,
                help="seconds to wait for every service to come up (default 60)",
            )
        if name in ("demo", "trial"):
            p.add_argument("--rig", default="demo", help="rig namespace (default demo)")
            p.add_argument(
                "--port",
                type=int,
                default=0,
                help="loopback port robot_sim listens on, for peers to join (default: a free one)",
            )
            p.add_argument(
                "--keep-logs",
                action="store_true",
                help="keep the services' log folder after a run that succeeded (a failed run always keeps it)",
            )
            p.add_argument(
                "--router",
                action="store_true",
                help="the embedded router (python -m services.router) is the rig's hub on --port, "
                "so any service, robot_sim included, can be replaced (default: robot_sim is the hub)",
            )
            p.add_argument(
                "--lockstep",
                action="store_true",
                default=name == "trial",
                help="lockstep time: deterministic, as fast as the pipeline allows"
                + (" (default for trial)" if name == "trial" else " (default: real time)"),
            )
    demo, attach, trial, check = (sub.choices[n] for n in ("demo", "attach", "trial", "check"))
    g = demo.add_argument_group("viz bridge (the demo starts it; see python -m services.viz_bridge --help)")
    g.add_argument("--no-viz", action="store_true", help="do not start the viz bridge")
    g.add_argument(
        "--viz-host",
        default="127.0.0.1",
        help="address its viewers listen on; 0.0.0.0 for a headset on the network (default 127.0.0.1)",
    )
    g.add_argument(
        "--foxglove-port", type=int, default=8765, help="Foxglove WebSocket port, 0 = a free one (default 8765)"
    )
    g.add_argument(
        "--https-port", type=int, default=8443, help="headset/browser client port, 0 = a free one (default 8443)"
    )
    g.add_argument(
        "--viz-state-dir",
        metavar="DIR",
        help="its CA, certificate and registration (default: the bridge's, ~/.local/state/sc-rig/viz_bridge)",
    )
    for p in (demo, attach):
        p.add_argument(
            "--alphas", type=_floats, default=list(STUDY_ALPHAS), help="rounds' alphas (default 0,0.25,0.5,0.99)"
        )
        p.add_argument(
            "--objects", type=_letters, default=["A", "B", "C", "D"], help="objects per round (default A,B,C,D)"
        )
    add_session_args(attach)
    trial.add_argument(
        "--alpha", type=lambda t: _floats(t)[0], default=0.5, help="arbitration factor in [0, 1] (default 0.5)"
    )
    trial.add_argument("--object", default="A", help="object to grasp (default A)")
    trial.add_argument("--json", action="store_true", help="print the measures as JSON")
    trial.add_argument("--inprocess", action="store_true", help="wire the cores in this process instead of services")
    check.add_argument("--alphas", type=_floats, default=list(STUDY_ALPHAS), help="alphas (default 0,0.25,0.5,0.99)")
    check.add_argument("--trials", type=int, default=20, help="seeded trials per alpha (default 20)")
    check.add_argument("--json", action="store_true", help="print the table as JSON")
    check.add_argument(
        "--population",
        action="store_true",
        help="trial i's operator is participant seed+i of the fitted population "
        "(services/input/population.py) instead of the default operator",
    )
    study = sub.add_parser(
        "study",
        help="the simulated study: participants through the whole protocol on the "
        "multi-process rig, recorded, then tables, statistics and figure",
        description="The simulated study (rig/study.py). A rerun with the same --out resumes.",
    )
    study.set_defaults(fn=cmd_study)
    study.add_argument(
        "--participants", type=int, default=27, help="simulated participants (default 27: 9 per condition)"
    )
    study.add_argument(
        "--study-seed", type=int, default=0, help="seed of the assignment, orders and operators (default 0)"
    )
    study.add_argument(
        "--rigs",
        type=int,
        default=None,
        help="rigs side by side, each its own processes (default: one per core, at most 8; "
        "the trials do not depend on it)",
    )
    study.add_argument("--out", default="study-results", help="output folder (default ./study-results)")
    study.add_argument(
        "--objects", type=_letters, default=["A", "B", "C", "D"], help="objects per round (default A,B,C,D)"
    )
    study.add_argument(
        "--max-attempt",
        type=float,
        default=60.0,
        help="sim seconds one grasp attempt may take before it counts as failed (default 60)",
    )
    study.add_argument("--scene", default=DEFAULT_SCENE, help="scene file (default: the project's default scene)")
    study.add_argument(
        "--population",
        metavar="FILE",
        default=None,
        help="draw the simulated participants from this population file (rig fit writes one; "
        "default: the fitted population, services/input/population.py)",
    )
    study.add_argument(
        "--inprocess",
        action="store_true",
        help="wire the cores in process (no zenoh, no recordings): the same trials and tables, "
        "the reference the multi-process study is compared with (rig/inprocess_study.py)",
    )
    study.add_argument(
        "--workers",
        type=int,
        default=None,
        help="with --inprocess: participants run side by side in this many processes (default: cores)",
    )
    from rig.fit_cli import add_args as fit_args, cmd_fit

    fit = sub.add_parser(
        "fit",
        help="fit the simulated operator's parameters to recorded participants "
        "(maximum likelihood); write their population file",
        description="Maximum-likelihood fit of the simulated operator (rig/fit.py, docs/fit.md).",
    )
    fit.set_defaults(fn=cmd_fit)
    fit_args(fit)
    from rig.session import add_args as session_args, cmd_session

    session = sub.add_parser(
        "session",
        help="one real participant through the whole session (tutorial, practice, "
        "rounds, surveys), paced from the experimenter's console",
        description="A person's session (rig/session.py). The same command again resumes.",
    )
    session.set_defaults(fn=cmd_session)
    session_args(session)
    from rig.power.cli import add_args as power_args, cmd_power

    power = sub.add_parser(
        "power",
        help="power of the paper's tests for study sizes N, from simulated studies on Dask",
        description="Power analysis (rig/power/). A rerun with the same --out resumes.",
    )
    power.set_defaults(fn=cmd_power)
    power_args(power)
    from rig.health import add_args as health_args

    health = sub.add_parser(
        "health",
        help="a running rig's stats table (exit 1 when a service is missing)",
        description="Listen to the rig's stats keys and print one table (rig/health.py).",
    )
    health.set_defaults(fn=cmd_health)
    health_args(health)
    add_session_args(health)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    setup_logging("rig", "WARNING")  # bounded lines (runtime.BoundedFormatter), warnings and errors only
    one_zenoh_thread()  # before the orchestrator's session, as every service process does
    try:
        return args.fn(args)
    except MissingExtra as exc:  # a command that needs an extra that is not installed
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
