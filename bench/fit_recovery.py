"""Parameter recovery of ``rig fit``: simulated participants drawn from a known population,
recorded by the real recorder on the multi-process rig (``rig study --population``), fitted;
prints per participant and parameter the truth, the estimate and its SE, then per parameter the
bias, the RMSE and the coverage of the 95 % interval (estimate +- 1.96 SE).

    .venv/bin/python bench/fit_recovery.py --participants 9 --objects A,B --out /tmp/fit-recovery

(tests/test_fit_recovery.py runs a small one in CI; docs/fit.md has this run's table.)

``--realtime N``: instead, N participants recorded one after another on the real-time rig, each a
Pilot of TRUTH's draw with the timing at its defaults (what a real-time fit assumes) through the
browser source (tests/realtime_recording.py; tests/test_fit_realtime.py is its CI run):

    .venv/bin/python bench/fit_recovery.py --realtime 6 --objects A,B,C --alpha 0.5 --condition goal+trajectory
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout, not an installed copy

from common.messages import Condition  # noqa: E402
from rig.launcher import ROOT  # noqa: E402
from services.input.operator_config import OperatorConfig  # noqa: E402
from services.input.population import Lognormal, Population  # noqa: E402
from services.input.population_file import write_population  # noqa: E402
from services.study.protocol import CONDITIONS  # noqa: E402

__all__ = ["TRUTH", "main", "record_study", "recovery_rows", "summary"]

#: The known population the participants are drawn from: wider in beta and the hand-over rate
#: than the fitted one, so that recovery is checked over a range; switch_cost and the rate vary too.
TRUTH = Population(
    beta=Lognormal(3.0, 0.4, 0.5, 50.0),
    decision_period_s=Lognormal(0.15, 0.2, 0.06, 0.5),
    reaction_delay_s=Lognormal(0.25, 0.2, 0.1, 0.8),
    more=(("switch_cost", Lognormal(0.3, 0.4, 0.01, 3.0)), ("evidence_rate", Lognormal(1.0, 0.3, 0.1, 10.0))),
)


def record_study(
    out: Path, participants: int, objects: str, study_seed: int, rigs: int, truth: Population = TRUTH
) -> Path:
    """Run ``rig study`` (multi-process, recorded) with participants of ``truth``; its recordings' folder."""
    out.mkdir(parents=True, exist_ok=True)
    truth_file = out / "truth.toml"
    write_population(truth_file, truth)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [
        sys.executable,
        "-m",
        "rig",
        "study",
        "--participants",
        str(participants),
        "--objects",
        objects,
        "--study-seed",
        str(study_seed),
        "--rigs",
        str(rigs),
        "--population",
        str(truth_file),
        "--out",
        str(out / "study"),
    ]
    # Its own session: if we are interrupted (a test's timeout), SIGTERM reaches the study, which
    # stops its rigs' processes itself; a kill of the study alone would leave them running.
    proc = subprocess.Popen(
        cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    try:
        _, stderr = proc.communicate()
    except BaseException:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        raise
    if proc.returncode != 0:
        raise RuntimeError(f"rig study failed ({proc.returncode}): {stderr[-3000:]}")
    return out / "study" / "recordings"


def realtime_truth(seed: int, truth: Population = TRUTH, drawn_timing: bool = False) -> OperatorConfig:
    """A real-time participant: ``truth``'s draw with the timing a real-time fit keeps (the
    defaults), or (``drawn_timing``) its own, to see what the fit's fixed timing costs."""
    c, default = truth.draw(seed), OperatorConfig()
    if drawn_timing:
        return c
    return replace(c, decision_period_s=default.decision_period_s, reaction_delay_s=default.reaction_delay_s)


def record_realtime_study(
    out: Path, participants: int, objects: str, alpha: float, condition: Condition, drawn_timing: bool = False
) -> list[str]:
    """``participants`` real-time recordings (module docstring), participant k of seed k."""
    from tests.realtime_recording import record_realtime

    return [
        str(
            record_realtime(
                out / f"P{k:02d}",
                realtime_truth(k, drawn_timing=drawn_timing),
                objects.split(","),
                alpha,
                condition,
                seed=k,
                participant=f"P{k:02d}",
            )
        )
        for k in range(1, participants + 1)
    ]


def recovery_rows(fits, truth: Population = TRUTH, realtime: bool = False, drawn_timing: bool = False) -> list[dict]:
    """(participant, condition, parameter, true, estimate, SE, identified) for every fitted parameter."""
    rows = []
    for f in fits:
        config = realtime_truth(f.seed, truth, drawn_timing) if realtime else truth.draw(f.seed)
        for name, est in f.estimates.items():
            rows.append(
                {
                    "participant": f.name,
                    "condition": f.condition,
                    "parameter": name,
                    "true": getattr(config, name),
                    "estimate": est,
                    "se": f.se[name],
                    "identified": name not in f.not_identified,
                }
            )
    return rows


def summary(rows: list[dict]) -> list[dict]:
    """Per parameter over its identified estimates: n, bias, RMSE, coverage of the 95 % interval."""
    out = []
    for name in dict.fromkeys(r["parameter"] for r in rows):
        got = [r for r in rows if r["parameter"] == name and r["identified"] and r["se"] >= 0]
        if not got:
            out.append({"parameter": name, "n": 0})
            continue
        err = [r["estimate"] - r["true"] for r in got]
        out.append(
            {
                "parameter": name,
                "n": len(got),
                "bias": sum(err) / len(err),
                "rmse": math.sqrt(sum(e * e for e in err) / len(err)),
                "coverage": sum(abs(e) <= 1.96 * r["se"] for e, r in zip(err, got)) / len(got),
                "not_identified": sum(1 for r in rows if r["parameter"] == name and not r["identified"]),
            }
        )
    return out


def format_tables(rows: list[dict], summ: list[dict]) -> str:
    lines = ["| participant | condition | parameter | true | estimate | SE |", "|---|---|---|---:|---:|---:|"]
    for r in rows:
        se = f"{r['se']:.4g}" if r["se"] >= 0 else "-"
        flag = "" if r["identified"] else " (not identified)"
        lines.append(
            f"| {r['participant']} | {r['condition']} | {r['parameter']}{flag} | {r['true']:.4g} | "
            f"{r['estimate']:.4g} | {se} |"
        )
    lines += ["", "| parameter | n | bias | RMSE | 95 % coverage | not identified |", "|---|---:|---:|---:|---:|---:|"]
    for s in summ:
        if s["n"]:
            lines.append(
                f"| {s['parameter']} | {s['n']} | {s['bias']:+.4g} | {s['rmse']:.4g} | "
                f"{s['coverage']:.0%} | {s['not_identified']} |"
            )
        else:
            lines.append(f"| {s['parameter']} | 0 | - | - | - | all |")
    return "\n".join(lines)


def _is_realtime(fit) -> bool:
    return "decision_period_s" in fit.not_identified and fit.se["decision_period_s"] < 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--participants", type=int, default=9)
    p.add_argument("--objects", default="A")
    p.add_argument("--study-seed", type=int, default=0)
    p.add_argument("--rigs", type=int, default=2)
    p.add_argument("--workers", type=int, default=2, help="participants fitted side by side")
    p.add_argument("--out", default="fit-recovery", help="folder for the truth, the study and the fitted population")
    p.add_argument(
        "--recordings",
        nargs="+",
        metavar="MCAP",
        help="fit these recordings of TRUTH's participants instead of running a study (e.g. an earlier run's)",
    )
    p.add_argument(
        "--realtime",
        type=int,
        default=0,
        metavar="N",
        help="N participants on the real-time rig instead (module docstring)",
    )
    p.add_argument("--alpha", type=float, default=0.5, help="with --realtime: the trials' alpha")
    p.add_argument("--condition", default="goal+trajectory", choices=CONDITIONS, help="with --realtime: the display")
    p.add_argument(
        "--drawn-timing",
        action="store_true",
        help="with --realtime: the participants keep their drawn timing (the fit assumes the defaults)",
    )
    args = p.parse_args(argv)
    from rig.fit import main_fit

    out = Path(args.out)
    t0 = time.monotonic()
    out.mkdir(parents=True, exist_ok=True)
    if args.recordings:
        recordings = args.recordings
    elif args.realtime:
        recordings = record_realtime_study(
            out, args.realtime, args.objects, args.alpha, args.condition, args.drawn_timing
        )
    else:
        recordings = [str(record_study(out, args.participants, args.objects, args.study_seed, args.rigs))]
    t1 = time.monotonic()
    fits = main_fit(recordings, str(out / "population.toml"), workers=args.workers)
    t2 = time.monotonic()
    rows = recovery_rows(
        fits, realtime=bool(args.realtime) or all(_is_realtime(f) for f in fits), drawn_timing=args.drawn_timing
    )
    print(format_tables(rows, summary(rows)))
    print()
    labels = [f"{f.name} ({f.condition}): " + ", ".join(f"{k} {v:.1f}" for k, v in f.labels.items()) for f in fits]
    print("Refitted log-likelihood under each label the recording can rebuild:\n  " + "\n  ".join(labels))
    ticks = sum(f.ticks for f in fits)
    print(
        f"\nlog-likelihood per tick {sum(f.log_likelihood for f in fits) / ticks:.4f}, null model (display ignored) "
        f"{sum(f.null_log_likelihood for f in fits) / ticks:.4f}; {ticks} ticks"
    )
    print(f"study {t1 - t0:.0f} s, fit {t2 - t1:.0f} s (wall); population: {out / 'population.toml'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
