"""``python -m rig fit RECORDING... --out population.toml``: the command line of rig/fit.py."""

from __future__ import annotations

import argparse
import sys
import time

__all__ = ["add_args", "cmd_fit", "format_fits"]


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "recordings",
        nargs="+",
        metavar="RECORDING",
        help="participant recordings (participant-PNN.mcap, its segments, or a folder of them)",
    )
    p.add_argument("--out", required=True, metavar="FILE", help="population file to write (TOML)")
    p.add_argument("--scene", default=None, help="scene file of the recordings (default: the project's)")
    p.add_argument("--workers", type=int, default=1, help="participants fitted side by side (default 1)")


def format_fits(fits) -> str:
    lines = []
    for f in fits:
        lines.append(
            f"{f.name} ({f.condition}, {f.ticks} ticks): log-likelihood per tick {f.log_likelihood / f.ticks:.4f}, "
            f"null (display ignored) {f.null_log_likelihood / f.ticks:.4f}"
        )
        for name, value in f.estimates.items():
            se = f.se[name]
            flag = "  not identified (left out of the population)" if name in f.not_identified else ""
            lines.append(
                f"  {name:18s} {value:10.4g}  SE {se:.3g}{flag}"
                if se >= 0
                else f"  {name:18s} {value:10.4g}  SE -{flag}"
            )
    return "\n".join(lines)


def cmd_fit(args: argparse.Namespace) -> int:
    from rig.fit import main_fit
    from rig.fit_recording import FitDataError

    t0 = time.monotonic()
    try:
        fits = main_fit(args.recordings, args.out, args.scene, args.workers)
    except (FitDataError, ValueError) as exc:
        print(f"python -m rig fit: error: {exc}", file=sys.stderr)
        return 2
    print(format_fits(fits))
    print(f"{len(fits)} participants fitted in {time.monotonic() - t0:.0f} s; population: {args.out}")
    return 0
