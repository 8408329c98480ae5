"""``python -m rig power``: power curves for the paper's tests from simulated studies."""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

__all__ = ["add_args", "cmd_power"]


def _ints(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of integers") from None


def _letters(text: str) -> tuple[str, ...]:
    return tuple(v.strip() for v in text.split(",") if v.strip())


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--population",
        default=None,
        help="population file (rig fit's output; default: the fitted population of services/input/population.py)",
    )
    p.add_argument(
        "--participants", type=_ints, default=(9, 18, 27, 36), help="study sizes N, multiples of 3 (default 9,18,27,36)"
    )
    p.add_argument("--studies", type=int, default=500, help="simulated studies per N (default 500)")
    p.add_argument("--alpha-level", type=float, default=0.05, help="significance level, at most 0.05 (default 0.05)")
    p.add_argument(
        "--pool",
        type=int,
        default=60,
        help="simulated participants per condition the studies are drawn from (default 60; each costs about 6 core-s)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the pool's participants and of the draws (default 0)")
    p.add_argument("--objects", type=_letters, default=("A", "B", "C", "D"), help="objects per round (default A,B,C,D)")
    p.add_argument(
        "--max-attempt",
        type=float,
        default=60.0,
        help="sim seconds one grasp attempt may take before it counts as failed (default 60)",
    )
    p.add_argument(
        "--out",
        default="power-results",
        help="output folder: results as they arrive (a rerun resumes), power.json, power.png (default ./power-results)",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        help="a running Dask scheduler (tcp://HOST:8786) instead of a local cluster; its workers need this "
        "project importable",
    )
    p.add_argument("--workers", type=int, default=None, help="local cluster's worker processes (default: one per core)")


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def cmd_power(args: argparse.Namespace) -> int:
    from common.extras import needs
    from rig.power.cache import CacheMismatch, ResultCache
    from rig.power.settings import PowerSettings

    with needs("power", "rig power"):
        import distributed  # noqa: F401
        import statsmodels  # noqa: F401

        from rig.power.engine import cluster_client, run_simulations, tqdm_progress
        from rig.power.report import summarize, table_text, write_report

    try:
        settings = PowerSettings(
            participants=args.participants,
            studies=args.studies,
            alpha_level=args.alpha_level,
            pool=args.pool,
            seed=args.seed,
            objects=args.objects,
            max_attempt_s=args.max_attempt,
            population=args.population,
        )
        out = Path(args.out)
        cache = ResultCache(out, settings.fingerprint())
    except (ValueError, CacheMismatch) as exc:
        print(f"python -m rig power: error: {exc}", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    # SIGTERM ends the run as Ctrl-C does: the cluster's worker processes are closed on the way
    # out (what is done is in --out already; the same command resumes).
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        with cluster_client(args.scheduler, args.workers) as client:
            sims = run_simulations(settings, cache, client, progress=tqdm_progress)
    except KeyboardInterrupt:
        print(f"stopped; what was done is kept in {out}: the same command resumes", file=sys.stderr)
        return 1
    summary = summarize(settings, sims)
    summary["wall_s"] = time.monotonic() - t0
    files = write_report(summary, out)
    print(table_text(summary))
    print(
        f"\n{summary['pool']['participants']} pool participants, "
        f"{len(settings.participants) * settings.studies} studies in {summary['wall_s']:.0f} s; "
        + ", ".join(str(p) for p in files.values())
    )
    return 0
