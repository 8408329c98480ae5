"""Cost of one robot_sim tick: differential IK + integration + grasp bookkeeping + encoding
the RobotState message, against the 10 ms budget of the default 100 Hz clock; and, with
``--extents``, where the arm's body goes in the rig's normal trials.

    .venv/bin/python bench/robot_sim.py [--ticks N]
    .venv/bin/python bench/robot_sim.py --extents [--seeds N] [--alphas 0,0.5,0.99] [--condition C]

Tick cost: the arm is driven by a twist that changes every tick (a slow circle in position and
a wobble in orientation), so the IK is solved for real on every tick; the encode is what the
node does before handing the bytes to zenoh. Also timed: a tick whose step runs into the table
(the slow path: sliding and bisection at the boundary).

Extents: in-process trials (rig/inprocess.py run_trial) of every object, ``--seeds`` operator
seeds and each alpha, with the table margin at 0 and the workspace box opened to the config's
widest range; prints the bounding box of every body point (services/robot_sim/body.py) over
every tick, and the smallest height above the table top of a point over its footprint. This is
how SimConfig's default workspace box was chosen. Prints figures; it does not pass or fail.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: this checkout first

from bench.table import Row  # noqa: E402
from common.codec import encode  # noqa: E402
from common.messages import RobotCommand, Scene  # noqa: E402
from common.scene import load_scene  # noqa: E402
from services.robot_sim.config import WORKSPACE_RANGE, SimConfig  # noqa: E402
from services.robot_sim.sim import ArmSim  # noqa: E402


def twist_at(k: int) -> tuple[float, float, float, float, float, float]:
    a = 2.0 * math.pi * k / 400.0  # one circle every 4 s of sim time
    return (0.05 * math.cos(a), 0.05 * math.sin(a), 0.02 * math.sin(2 * a), 0.1 * math.sin(a), 0.1 * math.cos(a), 0.0)


@dataclass
class TickFigures:
    """Per-tick times (us) of one run, the budget (us) of a tick at the sim's rate, and the
    RobotState payload's size."""

    budget_us: float
    rate_hz: float
    times_us: dict[str, list[float]]
    payload_bytes: int
    rejected: int
    final_position: list[float]

    def percentiles(self, name: str) -> tuple[float, float]:
        med, p99 = np.percentile(self.times_us[name], [50, 99])
        return float(med), float(p99)


def measure_ticks(ticks: int) -> TickFigures:
    sim = ArmSim(load_scene())
    for k in range(200):  # warm up caches and allocators
        sim.step(RobotCommand(twist=twist_at(k), stamp_ns=sim.time_ns, seq=k + 1))
    step_us, encode_us, total_us = [], [], []
    size = 0
    for k in range(ticks):
        command = RobotCommand(twist=twist_at(k), stamp_ns=sim.time_ns, seq=k + 201)
        t0 = time.perf_counter()
        result = sim.step(command)
        t1 = time.perf_counter()
        payload = encode(result.state)
        t2 = time.perf_counter()
        size = len(payload)
        step_us.append((t1 - t0) * 1e6)
        encode_us.append((t2 - t1) * 1e6)
        total_us.append((t2 - t0) * 1e6)
    times = {
        "step (IK + integrate + state)": step_us,
        "encode RobotState": encode_us,
        "tick total": total_us,
        "step against the table": boundary_cost(max(100, ticks // 10)),
    }
    return TickFigures(
        sim.dt * 1e6,
        sim.config.rate_hz,
        times,
        size,
        sim.rejected_commands,
        np.round(result.state.gripper_pose.position, 3).tolist(),
    )


def tick_cost(ticks: int) -> None:
    f = measure_ticks(ticks)
    print(f"robot_sim tick cost over {ticks} ticks (budget {f.budget_us:.0f} us at {f.rate_hz:.0f} Hz)")
    for name in f.times_us:
        med, p99 = f.percentiles(name)
        print(
            f"  {name:30s} median {med:7.1f} us  p99 {p99:7.1f} us  "
            f"({100 * med / f.budget_us:.1f} % / {100 * p99 / f.budget_us:.1f} % of budget)"
        )
    print(f"  RobotState payload {f.payload_bytes} bytes; rejected {f.rejected}; gripper moved to {f.final_position}")


def run(quick: bool) -> list[Row]:
    """The suite's rows: a tick's median and p99 (free motion) and a tick cut at the table,
    against the tick's budget."""
    f = measure_ticks(300 if quick else 3000)
    rows = []
    for name, label in (
        ("tick total", "robot_sim: one tick"),
        ("step against the table", "robot_sim: a tick cut at the table"),
    ):
        med, p99 = f.percentiles(name)
        for stat, value in (("median", med), ("p99", p99)):
            rows.append(
                Row(
                    f"{label}, {stat}",
                    value,
                    "us",
                    target=f.budget_us,
                    baseline=f"{100 * value / f.budget_us:.1f} % of the {f.budget_us:.0f} us tick at "
                    f"{f.rate_hz:.0f} Hz",
                    note=f"IK + limits + integration{' + encode' if name == 'tick total' else ''}, "
                    f"{len(f.times_us[name])} ticks",
                )
            )
    return rows


def boundary_cost(ticks: int) -> list[float]:
    """Step times (us) of a gripper pressed down and forward onto the table, every tick cut."""
    sim = ArmSim(load_scene())
    seq = 0
    while sim.motion_clipped_ticks == 0:  # down onto the table first
        seq += 1
        sim.step(RobotCommand(twist=(0.0, 0.0, -0.18, 0.0, 0.0, 0.0), stamp_ns=sim.time_ns, seq=seq))
    times = []
    for k in range(ticks):
        seq += 1
        twist = (0.05 * math.cos(k / 20), 0.05 * math.sin(k / 20), -0.15, 0.0, 0.0, 0.2)
        command = RobotCommand(twist=twist, stamp_ns=sim.time_ns, seq=seq)
        t0 = time.perf_counter()
        sim.step(command)
        times.append((time.perf_counter() - t0) * 1e6)
    return times


class _Extents:
    """Running bounding box of the body points, and the lowest point over the table."""

    def __init__(self, scene: Scene) -> None:
        self.lo = np.full(3, np.inf)
        self.hi = np.full(3, -np.inf)
        self.clearance = np.inf
        t = scene.table
        self._c, self._half = np.array(t.pose.position), 0.5 * np.array(t.size[:2])
        self.ticks = 0

    def add(self, points: np.ndarray) -> None:
        self.ticks += 1
        self.lo = np.minimum(self.lo, points.min(axis=0))
        self.hi = np.maximum(self.hi, points.max(axis=0))
        over = np.all(np.abs(points[:, :2] - self._c[:2]) <= self._half, axis=1)
        if over.any():
            self.clearance = min(self.clearance, float(points[over, 2].min() - self._c[2]))


def _extents_job(job: tuple[str, float, int, str]) -> tuple[np.ndarray, np.ndarray, float, int, bool]:
    import rig.inprocess as inprocess

    object_id, alpha, seed, condition = job
    scene = load_scene()
    extents = _Extents(scene)

    class Recording(ArmSim):
        def step(self, command):
            result = super().step(command)
            extents.add(self.body_points)
            return result

    inprocess.ArmSim = Recording  # type: ignore[misc]
    lo, hi = WORKSPACE_RANGE
    sim = SimConfig(table_margin=0.0, workspace_min=(lo,) * 3, workspace_max=(hi,) * 3)
    measures = inprocess.run_trial(scene, inprocess.TrialSettings(object_id, alpha, seed, condition, sim=sim))
    return extents.lo, extents.hi, extents.clearance, extents.ticks, measures.success


def extents(seeds: int, alphas: list[float], condition: str) -> None:
    objects = [o.id for o in load_scene().objects]
    jobs = [(o, a, s, condition) for o in objects for a in alphas for s in range(seeds)]
    with ProcessPoolExecutor(min(2, os.cpu_count() or 1)) as pool:
        results = list(pool.map(_extents_job, jobs))
    lo = np.min([r[0] for r in results], axis=0)
    hi = np.max([r[1] for r in results], axis=0)
    clearance = min(r[2] for r in results)
    ticks = sum(r[3] for r in results)
    ok = sum(r[4] for r in results)
    print(
        f"body extents over {len(jobs)} in-process trials ({len(objects)} objects x alphas {alphas} x "
        f"{seeds} seeds, condition {condition}; {ticks} ticks; {ok} succeeded)"
    )
    print(f"  min {np.round(lo, 3).tolist()}  max {np.round(hi, 3).tolist()} (m, base_link)")
    print(f"  lowest point over the table's footprint: {clearance:.3f} m above its top")
    config = SimConfig()
    print(
        f"  default workspace box {list(config.workspace_min)} .. {list(config.workspace_max)}: "
        f"margin below {np.round(lo - config.workspace_min, 3).tolist()}, "
        f"above {np.round(np.array(config.workspace_max) - hi, 3).tolist()}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ticks", type=int, default=3000, help="ticks to time (default 3000)")
    parser.add_argument("--extents", action="store_true", help="measure the body's extents over in-process trials")
    parser.add_argument("--seeds", type=int, default=10, help="--extents: operator seeds per object and alpha (10)")
    parser.add_argument("--alphas", default="0,0.5,0.99", help="--extents: alphas (default 0,0.5,0.99)")
    parser.add_argument("--condition", default="goal+trajectory", help="--extents: condition (goal+trajectory)")
    args = parser.parse_args()
    if args.extents:
        extents(args.seeds, [float(a) for a in args.alphas.split(",")], args.condition)
    else:
        tick_cost(args.ticks)


if __name__ == "__main__":
    main()
