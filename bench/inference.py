"""Cost of one full inference update (rewards + likelihood + forward step) at the paper's
scale and far beyond, beside a dense-matrix forward step measured in the same run.

    .venv/bin/python bench/inference.py [--repeats 300]

Scenes are synthetic: goals of 1-3 grasps (like real ones) with random grasp poses in the
arm's workspace, up to the state count N. Each update starts from a random gripper pose and
observed action. Printed (median over the repeats, microseconds):

- update: RewardModel.likelihood + GraspHMM.update, what GoalEstimator.observe runs per
  active command (observe adds the action matching and the Belief message on top, also shown
  for the default scene, unstamped and with stamped commands whose covered time weighs the
  likelihood and sets the transition's length);
- update k=0.5: the same for a command covering half a nominal period (a 100 Hz source):
  the likelihood to the power 0.5 and the transition over half a step;
- forward: the O(N) forward step alone (GraspHMM.update with a given likelihood);
- dense: the same step through the dense N x N matrix (likelihood * (b @ T), normalized);
- dense / forward and dense / update.

BLAS runs single-threaded, as in the service (its __main__ sets the same): threads only add
jitter to these thin products. The cost of a no-op numpy call is printed to place the
machine (on a quiet desktop it is ~0.3 us).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import msgspec  # noqa: E402
import numpy as np  # noqa: E402

from bench.table import Row, number  # noqa: E402
from common.geometry import ActionSet, to_pose  # noqa: E402
from common.messages import RobotState, UserCommand  # noqa: E402
from common.scene import load_scene  # noqa: E402
from services.inference.config import InferenceConfig  # noqa: E402
from services.inference.estimator import GoalEstimator  # noqa: E402
from services.inference.hmm import GraspHMM  # noqa: E402
from services.inference.reward_model import RewardModel  # noqa: E402

SIZES = (12, 1_000, 10_000)


def median_us(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        fn()
        times.append(time.perf_counter_ns() - t0)
    return float(np.median(times)) / 1e3


def synthetic(n: int, rng: np.random.Generator) -> tuple[list[int], np.ndarray, np.ndarray]:
    counts: list[int] = []
    while sum(counts) < n:
        counts.append(min(int(rng.integers(1, 4)), n - sum(counts)))
    p = rng.uniform([0.4, -0.5, 0.7], [1.0, 0.5, 1.1], (n, 3))
    q = rng.normal(size=(n, 4))
    return counts, p, q / np.linalg.norm(q, axis=1, keepdims=True)


def bench_size(n: int, repeats: int, cfg: InferenceConfig, rng: np.random.Generator) -> dict[str, float]:
    counts, grasp_p, grasp_q = synthetic(n, rng)
    model = RewardModel(grasp_p, grasp_q, cfg.actions.twists, cfg.dt, cfg.w_rot)
    hmm = GraspHMM(counts, cfg.t_grasp, cfg.t_goal, floor=cfg.belief_floor)
    poses = [(rng.uniform([0.4, -0.5, 0.7], [1.0, 0.5, 1.1]), q / np.linalg.norm(q)) for q in rng.normal(size=(64, 4))]
    actions = rng.integers(0, len(ActionSet()), 64)
    k = iter(range(10**9))

    def update() -> None:
        i = next(k) % 64
        hmm.update(model.likelihood(poses[i][0], poses[i][1], int(actions[i]), cfg.beta), validate=False)

    def update_half() -> None:
        i = next(k) % 64
        hmm.update(
            model.likelihood(poses[i][0], poses[i][1], int(actions[i]), cfg.beta, 0.5), validate=False, steps=0.5
        )

    lik = model.likelihood(poses[0][0], poses[0][1], 0, cfg.beta)
    dense_t = hmm.transition_matrix()

    def dense() -> None:
        b = lik * (hmm.belief @ dense_t)
        hmm._belief = b / b.sum()

    for fn in (update, update_half, dense):  # warm caches and the allocator
        for _ in range(5):
            fn()
    out = {
        "update": median_us(update, repeats),
        "update k=0.5": median_us(update_half, repeats),
        "forward": median_us(lambda: hmm.update(lik, validate=False), repeats),
        "dense": median_us(dense, max(10, repeats // 10) if n > 2000 else repeats),
    }
    hmm.reset()
    return out


@dataclass
class Figures:
    """What one run measured (microseconds, medians): a no-op numpy call, GoalEstimator.observe
    on the default scene (plain and with stamped commands), and bench_size's figures by N."""

    noop_us: float
    scene_n: int
    observe_us: float
    stamped_us: dict[str, float]
    sizes: dict[int, dict[str, float]]


def measure(repeats: int = 300, sizes: tuple[int, ...] = SIZES) -> Figures:
    cfg = InferenceConfig()
    rng = np.random.default_rng(0)
    a = np.ones(8)
    noop = median_us(lambda: np.add(a, a), 2000)
    scene = load_scene()
    est = GoalEstimator(scene, cfg)
    state = RobotState(gripper_pose=to_pose(np.array([0.7, 0.05, 0.85]), np.array([0.0, 0.1, 0.0, 1.0])))
    user = UserCommand(twist=(0.1, 0.0, 0.0, 0.0, 0.0, 0.0), active=True)
    observe = median_us(lambda: est.observe(user, state), repeats * 3)
    # Stamped commands: 10 ms apart (a simulated operator at 100 Hz: k = 0.5 every time, the
    # transition rates cached) and 20 ms +- 1 ms apart (wall-clock jitter: rebuilt every time).
    stamped = {}
    for label, periods in (
        ("stamped 100 Hz", np.full(4096, 10_000_000)),
        ("stamped 50 Hz, jittered", rng.integers(19_000_000, 21_000_001, 4096)),
    ):
        stamps = iter(np.cumsum(periods).tolist() * 1000)
        stamped[label] = median_us(
            lambda: est.observe(msgspec.structs.replace(user, stamp_ns=next(stamps)), state), repeats * 3
        )
    return Figures(noop, len(est.grasp_ids), observe, stamped, {n: bench_size(n, repeats, cfg, rng) for n in sizes})


#: Targets (us): one update at the paper's scale and at N = 10,000; the O(N) step's least speed-up.
TARGET_US = {12: 50.0, 10_000: 2000.0}
TARGET_SPEEDUP = 50.0


def run(quick: bool) -> list[Row]:
    """The suite's rows: observe on the default scene, and one update by N beside the dense step."""
    f = measure(repeats=40 if quick else 300)
    rows = [
        Row(
            f"inference: GoalEstimator.observe, default scene (N = {f.scene_n})",
            f.observe_us,
            "us",
            note=f"Belief message included; median; a no-op numpy call takes {number(f.noop_us)} us",
        )
    ]
    for n, r in f.sizes.items():
        speedup = r["dense"] / r["forward"]
        wanted = (
            f"; target x{TARGET_SPEEDUP:.0f} ({'met' if speedup >= TARGET_SPEEDUP else 'NOT met'})"
            if n == max(f.sizes)
            else ""
        )
        rows.append(
            Row(
                f"inference: one update, N = {n}",
                r["update"],
                "us",
                target=TARGET_US.get(n),
                baseline=f"dense N x N step {number(r['dense'])} us;"
                f" dense / O(N) forward step x{number(speedup)}{wanted}",
                note="rewards + likelihood + forward step; median",
            )
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=300, help="timed calls per figure (default 300)")
    args = parser.parse_args()
    f = measure(args.repeats)
    print(f"no-op numpy call (np.add of 8 floats): {f.noop_us:.2f} us")
    print(f"GoalEstimator.observe on the default scene (N = {f.scene_n}, Belief included): {f.observe_us:.1f} us")
    for label, us in f.stamped_us.items():
        print(f"  {label}: {us:.1f} us (msgspec.structs.replace included)")
    print(
        f"{'N':>7} {'update us':>10} {'k=0.5 us':>9} {'forward us':>11} {'dense us':>10} {'dense/forward':>14} "
        f"{'dense/update':>13}"
    )
    for n, r in f.sizes.items():
        print(
            f"{n:7d} {r['update']:10.1f} {r['update k=0.5']:9.1f} {r['forward']:11.1f} {r['dense']:10.1f} "
            f"{r['dense'] / r['forward']:14.1f} {r['dense'] / r['update']:13.1f}"
        )
    print("targets: update <= 50 us at N = 12, <= 2000 us at N = 10000; >= 50x faster than dense at N = 10000")


if __name__ == "__main__":
    main()
