"""The benchmark suite: every bench/ figure docs/performance.md shows, in one table.

    .venv/bin/python -m bench            # about 4 minutes on a quiet 2-core machine
    .venv/bin/python -m bench --quick    # fewer samples, 1-2 rigs (CI: it runs, the numbers are not figures)

Parts, in this order, each in a fresh process of its own (one part's zenoh sessions, threads
and load never touch the next one's figures; a part that hangs is ended at its time limit):
inference (update cost by N), robot_sim (tick cost), latency (UserCommand -> RobotCommand beside
the raw zenoh round trip), viz_latency (belief -> hologram), browser_input (a page's axis change
-> UserCommand; skipped without chromium), flood (when bench/flood.py has ``run``), study
(lockstep throughput), rigs (real-time rigs sustained; it gets what is left of the time budget).
Each part's module exposes ``run(quick: bool) -> list[bench.table.Row]``, and may expose
``missing() -> str | None``: what the part needs and this machine lacks (then it is skipped).

The table goes to standard output in Markdown; progress and the parts' own output go to
standard error. Exit status 1 when a part failed (its row then says so), else 0.

(This module, not bench/__main__.py, holds the runner: multiprocessing's spawn cannot find the
functions of a package's __main__ in the child.)
"""

from __future__ import annotations

import argparse
import importlib
import math
import multiprocessing as mp
import os
import sys
import time
import traceback
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the services do; before numpy is imported anywhere
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.table import Row, format_table  # noqa: E402

#: Part -> (time limit s, time limit s with --quick). Expected on a quiet machine: inference 15 s,
#: robot_sim 5 s, latency 20 s, viz_latency 35 s, browser_input 70 s (45 s with --quick), study 130 s
#: (the in-process study of 27 participants is 85 of them); rigs takes what is left of the budget.
PARTS: dict[str, tuple[float, float]] = {
    "inference": (60.0, 60.0),
    "robot_sim": (30.0, 30.0),
    "latency": (60.0, 60.0),
    "viz_latency": (90.0, 60.0),
    "browser_input": (150.0, 90.0),
    "flood": (60.0, 60.0),
    "study": (200.0, 120.0),
    "rigs": (150.0, 90.0),
}
#: The whole suite's wall time (s): about 7 minutes (4 with --quick: CI checks that it runs; the rigs part gets less).
BUDGET_S, QUICK_BUDGET_S = 440.0, 240.0


def _part(name: str, quick: bool, budget_s: float, conn) -> None:
    """In the part's own process: run it and send back ("rows", rows), ("skip", why) or ("error", text)."""
    os.dup2(2, 1)  # whatever the part prints (and its children) goes to standard error: stdout is the table
    sys.stdout = sys.stderr
    try:
        module = importlib.import_module(f"bench.{name}")
        run = getattr(module, "run", None)
        if run is None:
            conn.send(("skip", f"bench/{name}.py has no run(quick)"))
            return
        lacking = getattr(module, "missing", lambda: None)()
        if lacking:
            conn.send(("skip", lacking))
            return
        rows = run(quick, budget_s=budget_s) if name == "rigs" else run(quick)
        conn.send(("rows", [r for r in rows if isinstance(r, Row)]))
    except ModuleNotFoundError as exc:
        if exc.name == f"bench.{name}":
            conn.send(("skip", f"no bench/{name}.py"))
        else:
            conn.send(("error", traceback.format_exc()))
    except BaseException:  # noqa: BLE001 - reported as the part's row
        conn.send(("error", traceback.format_exc()))
    finally:
        conn.close()


def run_part(name: str, quick: bool, limit_s: float, budget_s: float) -> tuple[list[Row], str | None]:
    """The part's rows, and an error (None when it worked or was skipped)."""
    ctx = mp.get_context("spawn")
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_part, args=(name, quick, budget_s, send), name=f"bench-{name}")
    proc.start()
    send.close()
    result = None
    if recv.poll(limit_s):
        try:
            result = recv.recv()
        except EOFError:  # it died without a word
            result = None
    proc.join(10.0 if result is not None else 0.0)  # after its rows, a moment to close its sessions
    if proc.is_alive():
        proc.terminate()  # its rig processes get SIGTERM as it dies (rig.launcher.spawn)
        proc.join(5.0)
        if proc.is_alive():
            proc.kill()
            proc.join()
    if result is None:
        why = f"no result within {limit_s:.0f} s" if proc.exitcode in (None, -15, -9) else f"exit code {proc.exitcode}"
        return [Row(f"{name}: FAILED", math.nan, "", note=why)], why
    kind, payload = result
    if kind == "skip":
        print(f"bench: {name} skipped: {payload}", file=sys.stderr)
        return [], None
    if kind == "error":
        last = payload.strip().splitlines()[-1]
        print(f"bench: {name} failed:\n{payload}", file=sys.stderr)
        return [Row(f"{name}: FAILED", math.nan, "", note=last[:200])], last
    if not payload:
        return [Row(f"{name}: FAILED", math.nan, "", note="no rows")], "no rows"
    return payload, None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench",
        description=__doc__.split("\n\n(This")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--quick", action="store_true", help="fewer samples and 1-2 rigs: checks that it runs (CI)")
    ap.add_argument("--only", default="", help=f"comma-separated parts to run (default all: {','.join(PARTS)})")
    ap.add_argument(
        "--budget",
        type=float,
        default=None,
        help=f"wall time of the whole suite, s (default {BUDGET_S:g}; {QUICK_BUDGET_S:g} with --quick)",
    )
    args = ap.parse_args(argv)
    names = [n for n in args.only.split(",") if n] or list(PARTS)
    unknown = [n for n in names if n not in PARTS]
    if unknown:
        ap.error(f"unknown part(s) {', '.join(unknown)} (known: {', '.join(PARTS)})")
    budget = args.budget or (QUICK_BUDGET_S if args.quick else BUDGET_S)
    t0 = time.monotonic()
    rows: list[Row] = []
    failed: list[str] = []
    for name in names:
        left = budget - (time.monotonic() - t0)
        limit = PARTS[name][1 if args.quick else 0]
        if name == "rigs":  # it plans its steps in budget_s; the limit leaves it time to stop its rigs
            limit = max(40.0, left + 10.0)
        print(f"bench: {name} ...", file=sys.stderr, flush=True)
        t = time.monotonic()
        part_rows, error = run_part(name, args.quick, limit, budget_s=max(20.0, left - 25.0))
        print(f"bench: {name} took {time.monotonic() - t:.0f} s", file=sys.stderr, flush=True)
        rows += part_rows
        if error:
            failed.append(name)
    print(format_table(rows))
    took = time.monotonic() - t0
    print(
        f"\n{len(names)} parts in {took:.0f} s{' (--quick)' if args.quick else ''}"
        + (f"; FAILED: {', '.join(failed)}" if failed else "")
    )
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
