"""How many real-time rigs this machine sustains at 100 Hz with under 1 % missed ticks.

Rigs start one after another, each its four services as processes (robot_sim ticking in real
time, inference, arbiter, the simulated operator) on its own ``--rig`` namespace and port, and a
study node in this process running trials on it back to back, so the operator really drives
the arm. Once the newest rig runs trials and ``settle_s`` passed (starting four processes loads
the cores for a few seconds: not what a running rig sees), every robot_sim's missed ticks
(``missed_ticks`` in services/robot_sim/node.py, read from its control queryable) are counted
over ``window_s``: the slots of its 100 Hz clock that got no tick, over the slots in the window.
It stops at the first count where some rig missed 1 % or more, at ``max_rigs``, or when one more
step would not fit the time budget.

    .venv/bin/python bench/rigs.py [--window 10] [--max-rigs 6]
"""

from __future__ import annotations

import argparse
import re
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: this checkout first

from bench.table import Row  # noqa: E402
from common.keys import Topic  # noqa: E402
from common.messages import ControlReply, ControlRequest  # noqa: E402
from common.scene import load_scene  # noqa: E402
from common.service import Node  # noqa: E402
from common.session import SessionOptions  # noqa: E402
from rig.launcher import RigProcesses  # noqa: E402
from services.robot_sim.config import SimConfig  # noqa: E402
from services.study.orchestrator import Orchestrator  # noqa: E402

_MISSED = re.compile(r"\bmissed_ticks (\d+)\b")


@dataclass(frozen=True)
class RigsSettings:
    """``window_s``: counting window per step; ``settle_s``: wait after the newest rig runs
    trials; ``max_rigs``: most rigs tried; ``budget_s``: wall time the whole measure may take
    (a step that would not fit is not started); ``limit``: the missed fraction that fails."""

    window_s: float = 10.0
    settle_s: float = 3.0
    max_rigs: int = 6
    budget_s: float = 120.0
    limit: float = 0.01
    alpha: float = 0.5


class LiveRig:
    """One real-time rig's processes and a study node here running its trials back to back."""

    def __init__(self, index: int, alpha: float) -> None:
        self.procs = RigProcesses(
            rig=f"rigs{index}x{int(time.time() * 1000) % 10**7}", extra={"input": ["--seed", str(index)]}
        ).start()
        opts = SessionOptions(rig=self.procs.rig, connect=(self.procs.endpoint,), listen=("tcp/127.0.0.1:0",))
        self.node = Node("study", opts)
        self.orch = Orchestrator(self.node, load_scene())
        self.stop, self.ready = threading.Event(), threading.Event()
        self.error: BaseException | None = None
        self.trials = 0
        self._thread = threading.Thread(target=self._trials, args=(index, alpha), daemon=True)
        self._thread.start()

    def _trials(self, seed: int, alpha: float) -> None:
        try:
            self.orch.wait_ready(60.0)
            self.ready.set()
            objects = [o.id for o in self.orch.scene.objects]
            while not self.stop.is_set():
                self.orch.run_trial(objects[self.trials % len(objects)], alpha, seed, 0, self.stop)
                self.trials += 1
        except BaseException as exc:  # reported by the measure
            self.error = exc
            self.ready.set()

    def missed(self) -> int:
        """robot_sim's missed_ticks so far (its control queryable's ``get``)."""
        for reply in self.node.get(Topic.SIM_CONTROL, ControlReply, ControlRequest(command="get"), timeout=2.0):
            found = _MISSED.search(reply.detail)
            if reply.ok and found:
                return int(found.group(1))
        raise RuntimeError(f"rig {self.procs.rig}: robot_sim gave no missed_ticks (dead: {self.procs.dead()})")

    def close(self) -> None:
        self.stop.set()
        self._thread.join(5.0)
        self.node.close()
        self.procs.stop()
        self.procs.finish(failed=self.error is not None)


@dataclass
class Step:
    """One count: ``rigs`` running, each rig's missed fraction over the window."""

    rigs: int
    missed: list[float] = field(default_factory=list)

    @property
    def worst(self) -> float:
        return max(self.missed)


def measure(settings: RigsSettings = RigsSettings()) -> tuple[list[Step], str]:
    """The steps counted, and why it stopped ("missed", "max_rigs" or "budget")."""
    rate_hz = SimConfig().rate_hz
    t_start = time.monotonic()
    rigs: list[LiveRig] = []
    steps: list[Step] = []
    why = "max_rigs"
    try:
        while len(rigs) < settings.max_rigs:
            t_step = time.monotonic()
            rigs.append(LiveRig(len(rigs), settings.alpha))
            if not rigs[-1].ready.wait(90.0) or rigs[-1].error is not None:
                raise RuntimeError(f"rig {len(rigs)} did not run trials: {rigs[-1].error or 'not ready in 90 s'}")
            time.sleep(settings.settle_s)
            before = [(r.missed(), time.monotonic()) for r in rigs]
            time.sleep(settings.window_s)
            after = [(r.missed(), time.monotonic()) for r in rigs]
            for r in rigs:
                if r.error is not None:
                    raise RuntimeError(f"rig {r.procs.rig} failed during the window: {r.error}")
            step = Step(len(rigs), [(m1 - m0) / ((t1 - t0) * rate_hz) for (m0, t0), (m1, t1) in zip(before, after)])
            steps.append(step)
            if step.worst >= settings.limit:
                why = "missed"
                break
            took = time.monotonic() - t_step
            if time.monotonic() - t_start + took * 1.2 > settings.budget_s:  # the next step starts one more rig
                why = "budget" if len(rigs) < settings.max_rigs else "max_rigs"
                break
    finally:
        for r in rigs:
            r.stop.set()  # every study thread first: the rigs stop together, not one after another
        for r in rigs:
            r.close()
    return steps, why


def sustained(steps: list[Step], limit: float) -> int:
    """Rigs of the last step under ``limit`` before the first that was not (0 if the first was not)."""
    n = 0
    for step in steps:
        if step.worst >= limit:
            break
        n = step.rigs
    return n


def run(quick: bool, budget_s: float | None = None) -> list[Row]:
    """The suite's rows: rigs sustained, and the missed ticks with one rig."""
    settings = (
        RigsSettings(window_s=3.0, settle_s=1.0, max_rigs=2, budget_s=budget_s or 40.0)
        if quick
        else RigsSettings(budget_s=budget_s or 120.0)
    )
    steps, why = measure(settings)
    n = sustained(steps, settings.limit)
    counts = ", ".join(f"{s.rigs}: {100 * s.worst:.2f} %" for s in steps)
    reason = {
        "missed": f"stopped at the first count with a rig at >= {100 * settings.limit:g} %",
        "max_rigs": f"stopped at {settings.max_rigs} rigs, the most tried: at least {n}",
        "budget": f"stopped by the time budget: at least {n}",
    }[why]
    return [
        Row(
            "real-time rigs sustained at 100 Hz with < 1 % missed ticks",
            n,
            "rigs",
            baseline=f"worst rig's missed ticks by rigs running: {counts}",
            note=f"each rig 4 processes + trials back to back; {settings.window_s:g} s window; {reason}",
        ),
        Row(
            "robot_sim missed ticks, one real-time rig",
            100 * steps[0].worst,
            "%",
            target=100 * settings.limit,
            note=f"slots of the 100 Hz clock with no tick, over {settings.window_s:g} s of trials",
        ),
    ]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--window", type=float, default=RigsSettings.window_s, help="counting window per step, s (10)")
    ap.add_argument("--settle", type=float, default=RigsSettings.settle_s, help="settling before a window, s (3)")
    ap.add_argument("--max-rigs", type=int, default=RigsSettings.max_rigs, help="most rigs tried (6)")
    ap.add_argument("--budget", type=float, default=600.0, help="wall time the measure may take, s (600)")
    args = ap.parse_args()
    settings = RigsSettings(window_s=args.window, settle_s=args.settle, max_rigs=args.max_rigs, budget_s=args.budget)
    steps, why = measure(settings)
    for step in steps:
        print(f"{step.rigs} rig(s): missed ticks per rig " + ", ".join(f"{100 * m:.2f} %" for m in step.missed))
    print(
        f"sustained at 100 Hz with < {100 * settings.limit:g} % missed ticks: {sustained(steps, settings.limit)} "
        f"rig(s) (stopped: {why})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
