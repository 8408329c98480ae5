"""python -m analysis TABLE.csv SURVEYS.csv [--json] [--out DIR]

Prints the paper-style results table (Markdown), or with --json every F, df and p as JSON; with
--out DIR also writes DIR/results.md, DIR/results.json, DIR/figure.png and DIR/figure.pdf.
Bad input exits with status 2 and one line naming what is wrong; a part of the analysis that the
data cannot support (e.g. no variance) is reported as a note, on standard error too.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from .errors import AnalysisError
from common.extras import MissingExtra, needs


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m analysis",
        description=(
            "The study's statistics after Brooks & Szafir: mixed-design ANOVAs (visualization between,"
            " controller within) of completion effort, acceptance, SUS and predictability with Dunnett's"
            " post hoc tests, a one-way ANOVA of grasp failures and Cronbach's alpha of the predictability"
            " scale."
        ),
    )
    p.add_argument("table", metavar="TABLE.csv", help="per-trial table (one row per object per round per participant)")
    p.add_argument("surveys", metavar="SURVEYS.csv", help="survey table (one row per item answered)")
    p.add_argument(
        "--json", action="store_true", help="print the results as JSON (every F, df and p) instead of the table"
    )
    p.add_argument(
        "--out", metavar="DIR", help="also write results.md, results.json, figure.png and figure.pdf into DIR"
    )
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        with needs("analysis", "python -m analysis"):
            from .pipeline import analyze
            from .report import markdown, to_json
            from .tables import load

        results = analyze(load(args.table, args.surveys))
        text_md, text_json = markdown(results), to_json(results)
        if args.out:
            out = Path(args.out)
            try:
                out.mkdir(parents=True, exist_ok=True)
                (out / "results.md").write_text(text_md)
                (out / "results.json").write_text(text_json + "\n")
                with needs("analysis", "python -m analysis --out"):
                    from .figure import save

                save(results, out)
            except OSError as e:
                raise AnalysisError(f"{out}: cannot write the results: {e.strerror or e}") from None
    except (AnalysisError, MissingExtra) as e:
        print(f"analysis: error: {e}", file=sys.stderr)
        return 2
    for note in results["notes"]:
        print(f"analysis: note: {note}", file=sys.stderr)
    try:
        print(text_json if args.json else text_md)
        sys.stdout.flush()
    except BrokenPipeError:  # e.g. piped into head: not an error of the analysis
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0


if __name__ == "__main__":
    sys.exit(main())
