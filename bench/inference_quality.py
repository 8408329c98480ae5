"""How well goal inference infers: several estimators replayed over the same approaches.

    .venv/bin/python bench/inference_quality.py [--small] [--json FILE] [--ucmd FILE:OBJECT ...] [--mcap FILE ...]

Families of approaches (each generated once, then every estimator replays the same ones):

- operator: the simulated operator (services/input/simulated.py, which heads for each grasp's
  approach keypoint first) at alpha 0, condition none, through the in-process rig
  (rig/inprocess.py), every object, seeds 0-9 per object (--small: 0-1); each attempt of a
  trial is one approach (the estimator resets at each attempt, as the rig does).
- straight: noisy closed-loop straight-line approaches from the start pose to every grasp
  pose (services/inference/approach.py: careful, typical and sloppy operators, rotating first
  or last, 50 Hz), seeds 0-1 (--small: 0).
- recorded (only when given): input replay files (``--ucmd FILE:OBJECT``, the commands driven
  through robot_sim's ArmSim at alpha 0 with their recorded timing) and study recordings
  (``--mcap FILE``, read with services/recorder/read.py: each trial from trial_start to the
  grasp's success, every UserCommand answered at the RobotState it names, its object the true
  goal).

Calibration (the baselines' parameters here, each family's on its own calibration approaches;
the HMM defaults in bench/calibrate_beta.py) uses other seeds: operator seeds 1000+, straight
seeds 100+, never an evaluation seed.

Estimators: the HMM as GoalEstimator (exactly the service's code) with the paper-literal preset
(beta 1), the pre-issue-14 defaults ("v1", beta 400), and today's defaults; nearest object and
max-ent with a hard min over grasps (services/inference/baselines.py, epsilon and beta fitted on
the calibration approaches). On the generated families, a reference row: the generator's own
model scoring every grasp (the simulated operator's decision rule, bench/operator_oracle.py; the
noisy straight-line operator's, bench/straight_oracle.py), the exact posterior: the best any
estimator can do there, and a measure of how ambiguous the approaches are.

Columns, per family (times in the approach's message time, each command weighted by the time
to the next):
- stable: mean time (s) from the approach's first command until the true goal is above 0.5 and
  stays there to the end (an approach that ends otherwise counts its whole length; "never"
  counts those);
- wrong: share of all approach time during which some other goal is above 0.5;
- log p: time-weighted mean of log p(true goal) (probabilities floored at 1e-12);
- 25/50/75 %: share of approaches whose most likely goal is the true one at 25, 50, 75 % of
  their duration.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from typing import Any, Callable
from dataclasses import dataclass, field

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import numpy as np  # noqa: E402

from common.geometry import ActionSet, pose_arrays, to_pose  # noqa: E402
from common.messages import RobotCommand, RobotState, Scene, UserCommand  # noqa: E402
from common.scene import load_scene  # noqa: E402
from services.inference.approach import ModalOperator, noisy_approach  # noqa: E402
from services.inference.baselines import goal_distances, maxent_probabilities, nearest_probabilities  # noqa: E402
from services.inference.config import InferenceConfig, preset  # noqa: E402
from services.inference.estimator import GoalEstimator  # noqa: E402
from bench.operator_oracle import LoggedOperator, oracle_probabilities  # noqa: E402
from bench.straight_oracle import straight_oracle_probabilities  # noqa: E402

#: (name, stick direction noise, chance of a wrong press per step), as bench/calibrate_beta.py had.
KINDS = (("careful", 0.15, 0.02), ("typical", 0.3, 0.05), ("sloppy", 0.5, 0.1))
STRAIGHT_RATE = 50.0
EVAL_OPERATOR_SEEDS, CAL_OPERATOR_SEED0 = 10, 1000
EVAL_STRAIGHT_SEEDS, CAL_STRAIGHT_SEED0 = 4, 100
LOG_FLOOR = 1e-12
#: A candidate default, not yet the study's: the evidence ramp (InferenceConfig.evidence_ramp_s)
#: with the beta that goes with it on the calibration approaches (docs/performance.md, "Inference quality").
RAMPED = InferenceConfig(evidence_ramp_s=0.1, beta=5.0)
RAMPED_NAME = "HMM, new defaults + evidence ramp 0.1 s, beta 5 (candidate)"
ORACLE = "reference: the generator's own model (exact posterior; not an estimator the rig can run)"


@dataclass
class Approach:
    """One approach: per command its stamp (ns), twist, active flag and the gripper pose it is
    answered at; ``goal`` the true goal's index in the scene."""

    family: str
    label: str
    goal: int
    stamps: np.ndarray  # (T,) int64
    twists: np.ndarray  # (T, 6)
    active: np.ndarray  # (T,) bool
    p: np.ndarray  # (T, 3)
    q: np.ndarray  # (T, 4)
    #: operator family only: the states answered and the operator's decisions (for the oracle)
    states: list = field(default_factory=list)
    decisions: list = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.stamps)

    def weights(self) -> np.ndarray:
        """Seconds each command stands for: to the next stamp (the last: the median period)."""
        gaps = np.diff(self.stamps) / 1e9
        last = float(np.median(gaps)) if len(gaps) else 0.01
        return np.maximum(np.append(gaps, last), 0.0)


def _approach(family: str, label: str, goal: int, rows: list[tuple[UserCommand, RobotState]]) -> Approach:
    poses = [pose_arrays(s.gripper_pose) for _, s in rows]
    return Approach(
        family,
        label,
        goal,
        np.array([u.stamp_ns for u, _ in rows], np.int64),
        np.array([u.twist for u, _ in rows], float),
        np.array([u.active for u, _ in rows], bool),
        np.array([p for p, _ in poses], float),
        np.array([q for _, q in poses], float),
    )


# --- families ---
def operator_family(scene: Scene, seeds: range) -> list[Approach]:
    """The simulated operator at alpha 0 through the in-process rig, every object x seed."""
    import rig.inprocess as inprocess

    captured: list[list] = []
    operators: list[Logged] = []

    class Capture(GoalEstimator):
        """The rig's estimator, keeping what it was asked: one list per reset (attempt)."""

        def reset(self, trial_id: int = 0) -> None:
            super().reset(trial_id)
            captured.append([])

        def observe(self, user, state):
            captured[-1].append((user, state))
            return super().observe(user, state)

    class Logged(LoggedOperator):
        """The rig's operator, keeping each attempt's decisions (an attempt begins at its trial's first state)."""

        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            operators.append(self)
            self.attempt_decisions: list[tuple] = []

        def _begin(self, instruction) -> None:
            super()._begin(instruction)
            self.attempt_decisions.append((self.grasp, self.decisions))

    out = []
    originals = inprocess.GoalEstimator, inprocess.SimulatedOperator
    # Patched for the capture (restored below): a module's classes swapped, which mypy does not allow.
    inprocess.GoalEstimator, inprocess.SimulatedOperator = Capture, Logged  # type: ignore[misc]
    try:
        for seed in seeds:
            for goal, obj in enumerate(scene.objects):
                captured.clear()
                operators.clear()
                inprocess.run_trial(scene, inprocess.TrialSettings(object=obj.id, alpha=0.0, seed=seed))
                # one reset per attempt (the rig resets the estimator, then instructs the operator)
                attempts = [(rows, d) for rows, d in zip(captured, operators[0].attempt_decisions) if rows]
                for k, (rows, (grasp, decisions)) in enumerate(attempts):
                    a = _approach("operator", f"{grasp} seed {seed} attempt {k}", goal, rows)
                    a.states, a.decisions = [s for _, s in rows], decisions
                    out.append(a)
    finally:
        inprocess.GoalEstimator, inprocess.SimulatedOperator = originals  # type: ignore[misc]
    return out


def straight_family(scene: Scene, seeds: range) -> list[Approach]:
    """Noisy straight-line approaches (module docstring): per seed, object, operator kind and
    rotation order, one grasp of the object drawn at random, as the simulated operator draws
    its grasp (so the goals are equally likely, as the HMM's prior says)."""
    actions, period = ActionSet(), 1.0 / STRAIGHT_RATE
    first = np.cumsum([0] + [len(obj.grasps) for obj in scene.objects])
    out = []
    for seed in seeds:
        for goal, obj in enumerate(scene.objects):
            for kind, (name, noise, lapse) in enumerate(KINDS):
                for orient_first in (True, False):
                    op = ModalOperator(orient_first=orient_first, direction_noise=noise, lapse=lapse)
                    rng = np.random.default_rng([goal, kind, int(orient_first), seed])
                    g = int(rng.integers(len(obj.grasps)))
                    steps = noisy_approach(
                        scene, int(first[goal]) + g, op, actions, period, rng, max_steps=round(40 * STRAIGHT_RATE)
                    )
                    if not steps:
                        continue
                    t = (np.arange(len(steps)) + 1) * round(period * 1e9)
                    out.append(
                        Approach(
                            "straight",
                            f"{obj.id}/{obj.grasps[g].id} {name} seed {seed}",
                            goal,
                            t,
                            np.array([s.twist for s in steps]),
                            np.ones(len(steps), bool),
                            np.array([s.p for s in steps]),
                            np.array([s.q for s in steps]),
                        )
                    )
    return out


def ucmd_family(scene: Scene, specs: list[str]) -> list[Approach]:
    """Input replay files (FILE:OBJECT) driven through ArmSim at alpha 0 with their timing:
    every sim tick applies the newest command due by then; each command is answered at the
    state it was applied from."""
    from services.input.replay import read_recording
    from services.robot_sim.sim import ArmSim

    goals = [obj.id for obj in scene.objects]
    out = []
    for spec in specs:
        path, _, obj = spec.rpartition(":")
        if obj not in goals:
            raise SystemExit(f"--ucmd {spec}: OBJECT must be one of {', '.join(goals)}")
        commands = list(read_recording(path))
        if not commands:
            continue
        sim = ArmSim(scene)
        state = sim.reset(1)
        t0, rows, k = commands[0].stamp_ns, [], 0
        start_ns = state.stamp_ns
        while k < len(commands):
            due = state.stamp_ns - start_ns
            applied = None
            while k < len(commands) and commands[k].stamp_ns - t0 <= due:
                applied = commands[k]
                rows.append((UserCommand(twist=applied.twist, active=applied.active, stamp_ns=state.stamp_ns), state))
                k += 1
            twist = applied.twist if applied is not None and applied.active else (0.0,) * 6
            state = sim.step(RobotCommand(twist=twist, seq=k, stamp_ns=state.stamp_ns, state_seq=state.seq)).state
        out.append(_approach("recorded", f"{os.path.basename(path)} ({obj})", goals.index(obj), rows))
    return out


def mcap_family(scene: Scene, paths: list[str]) -> list[Approach]:
    """Study recordings, one participant at a time (its segments in order,
    services/recorder/segments.py): each trial whose object is in the scene, from trial_start
    to the grasp's success (where the rig's inference returns to the prior) or, failing that,
    to trial_end/skip. The commands after the success belong to no approach: counting them as
    one (as this did before) added a one-command "approach" per trial that never settles."""
    from services.recorder.read import messages
    from services.recorder.segments import expand_recordings

    goals = [obj.id for obj in scene.objects]
    out: list[Approach] = []
    for name, segments in expand_recordings(paths).items():
        rows: list[tuple] = []
        states: dict[int, Any] = {}
        trial, latest = None, None

        def close() -> None:
            if trial is not None and rows:
                out.append(_approach("recorded", f"{name} trial {trial[0]}", goals.index(trial[1]), rows))

        msg: Any  # a message of the recording, taken by its type's name
        for _, msg in messages(segments):
            kind = type(msg).__name__
            if kind == "TrialEvent":
                if msg.kind == "trial_start":
                    close()
                    trial = (msg.trial_id, msg.object) if msg.object in goals else None
                    rows, states, latest = [], {}, None
                elif msg.kind in ("trial_end", "skip"):
                    close()
                    trial, rows = None, []
            elif trial is None:
                continue
            elif kind == "RobotState":
                states[msg.seq] = latest = msg
            elif kind == "UserCommand" and latest is not None:
                rows.append((msg, states.get(msg.state_seq, latest)))
            elif kind == "GraspEvent" and msg.outcome == "success":
                close()
                trial, rows = None, []
        close()
    return out


# --- estimators ---
def hmm_probabilities(scene: Scene, config: InferenceConfig, a: Approach) -> np.ndarray:
    """(T, G) goal probabilities of GoalEstimator (the service's code) over approach ``a``."""
    est = GoalEstimator(scene, config)
    out = np.empty((len(a), len(est.goal_ids)))
    twists, stamps, active = a.twists.tolist(), a.stamps.tolist(), a.active.tolist()
    for t in range(len(a)):
        user = UserCommand(twist=tuple(twists[t]), active=active[t], stamp_ns=stamps[t])
        belief = est.observe(user, RobotState(gripper_pose=to_pose(a.p[t], a.q[t])))
        out[t] = belief.goal_probabilities
    return out


def log_score(probs: list[np.ndarray], approaches: list[Approach]) -> float:
    """Time-weighted mean log p(true goal) over ``approaches``."""
    num = sum(
        float(w @ np.log(np.maximum(pr[:, a.goal], LOG_FLOOR)))
        for pr, a, w in ((pr, a, a.weights()) for pr, a in zip(probs, approaches))
    )
    return num / sum(float(a.weights().sum()) for a in approaches)


def fit_baselines(scene: Scene, calibration: list[Approach]) -> dict[str, float]:
    """epsilon of nearest (its calibration error share) and beta of max-ent (best log p)."""
    vs = [goal_distances(scene, a.p, a.q) for a in calibration]
    wrong = sum(float(a.weights() @ (np.argmin(v, axis=1) != a.goal)) for a, v in zip(calibration, vs))
    epsilon = float(np.clip(wrong / sum(float(a.weights().sum()) for a in calibration), 1e-3, 0.5))
    grid = [1.0, 2.0, 5.0, 10.0, 20.0, 30.0, 50.0, 70.0, 100.0, 150.0, 200.0, 300.0, 500.0]
    beta = max(grid, key=lambda b: log_score([maxent_probabilities(v, b) for v in vs], calibration))
    return {"epsilon": epsilon, "beta": beta}


def estimators(
    scene: Scene, fitted: dict[str, float], family: str = ""
) -> list[tuple[str, Callable[[Approach], np.ndarray]]]:
    """(name, approach -> (T, G) probabilities) for every estimator compared; on the generated
    families also the generator's own model (bench/operator_oracle.py, bench/straight_oracle.py),
    the best possible."""
    default = InferenceConfig()
    name = (
        f"HMM, new defaults ({default.observation} model, {'relative' if default.relative_rewards else 'absolute'} "
        f"rewards, beta {default.beta:g}, hold {default.hold_weight:g})"
    )
    return [
        ("HMM, paper-literal (beta 1)", lambda a: hmm_probabilities(scene, preset("paper"), a)),
        ("HMM, v1 defaults (beta 400, T_goal 0)", lambda a: hmm_probabilities(scene, preset("v1"), a)),
        (
            f"nearest object (epsilon {fitted['epsilon']:.2f})",
            lambda a: nearest_probabilities(goal_distances(scene, a.p, a.q), fitted["epsilon"]),
        ),
        (
            f"max-ent, hard min over grasps (beta {fitted['beta']:g})",
            lambda a: maxent_probabilities(goal_distances(scene, a.p, a.q), fitted["beta"]),
        ),
        (name, lambda a: hmm_probabilities(scene, default, a)),
        (RAMPED_NAME, lambda a: hmm_probabilities(scene, RAMPED, a)),
    ] + {
        "operator": [(ORACLE, lambda a: oracle_probabilities(scene, a.states, a.decisions))],
        "straight": [
            (ORACLE, lambda a: straight_oracle_probabilities(scene, a.p, a.q, a.twists, KINDS, dt=1.0 / STRAIGHT_RATE))
        ],
    }.get(family, [])


# --- measures ---
def measures(probs: list[np.ndarray], approaches: list[Approach]) -> dict[str, float]:
    stable, never, wrong_s, total_s, log_num = [], 0, 0.0, 0.0, 0.0
    right_at: dict[float, list[float]] = {f: [] for f in (0.25, 0.5, 0.75)}
    for pr, a in zip(probs, approaches):
        w = a.weights()
        t = np.concatenate([[0.0], np.cumsum(w)])[:-1]  # time of each command
        true = pr[:, a.goal]
        below = np.flatnonzero(true <= 0.5)
        if len(below) and below[-1] == len(true) - 1:
            stable.append(float(w.sum()))
            never += 1
        else:
            stable.append(float(t[below[-1] + 1]) if len(below) else 0.0)
        others = np.delete(pr, a.goal, axis=1)
        wrong_s += float(w @ (others.max(axis=1) > 0.5)) if others.shape[1] else 0.0
        total_s += float(w.sum())
        log_num += float(w @ np.log(np.maximum(true, LOG_FLOOR)))
        for f in right_at:
            k = min(int(np.searchsorted(t, f * w.sum())), len(t) - 1)
            right_at[f].append(int(np.argmax(pr[k])) == a.goal)
    return {
        "stable_s": float(np.mean(stable)),
        "never": never,
        "wrong": wrong_s / total_s,
        "log_p": log_num / total_s,
        **{f"right_{round(f * 100)}": float(np.mean(v)) for f, v in right_at.items()},
        "approaches": len(approaches),
    }


def table(family: str, rows: list[tuple[str, dict]]) -> str:
    n = rows[0][1]["approaches"]
    lines = [
        f"{family} ({n} approaches)",
        "",
        "| method | time until the true goal is above 0.5 and stays | share of the trial a wrong goal is above 0.5 "
        "| mean log p(true goal) | argmax right at 25 / 50 / 75 % of the approach |",
        "|---|---|---|---|---|",
    ]
    for name, m in rows:
        never = f" ({m['never']} never)" if m["never"] else ""
        lines.append(
            f"| {name} | {m['stable_s']:.2f} s{never} | {100 * m['wrong']:.1f} % | {m['log_p']:.2f} | "
            f"{m['right_25']:.2f} / {m['right_50']:.2f} / {m['right_75']:.2f} |"
        )
    return "\n".join(lines)


def families(scene: Scene, small: bool, calibration: bool) -> dict[str, list[Approach]]:
    """The generated families, evaluation seeds or (``calibration``) the disjoint ones."""
    n_op, n_st = (2, 1) if small else (EVAL_OPERATOR_SEEDS, EVAL_STRAIGHT_SEEDS)
    if calibration:
        n_op = 1 if small else EVAL_OPERATOR_SEEDS
        return {
            "operator": operator_family(scene, range(CAL_OPERATOR_SEED0, CAL_OPERATOR_SEED0 + n_op)),
            "straight": straight_family(scene, range(CAL_STRAIGHT_SEED0, CAL_STRAIGHT_SEED0 + n_st)),
        }
    return {"operator": operator_family(scene, range(n_op)), "straight": straight_family(scene, range(n_st))}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--small", action="store_true", help="a few seeds per family (CI: well under a minute)")
    parser.add_argument("--json", metavar="FILE", help="also write the measures as JSON")
    parser.add_argument("--ucmd", nargs="*", default=[], metavar="FILE:OBJECT", help="input replay files")
    parser.add_argument("--mcap", nargs="*", default=[], metavar="FILE", help="study recordings (MCAP segments)")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    scene = load_scene()
    evaluation = families(scene, args.small, calibration=False)
    recorded = ucmd_family(scene, args.ucmd) + (mcap_family(scene, args.mcap) if args.mcap else [])
    if recorded:
        evaluation["recorded"] = recorded
    calibration = families(scene, args.small, calibration=True)
    # Each family's baselines are fitted on its own calibration approaches (recorded: on both).
    fits = {
        family: fit_baselines(scene, calibration.get(family, calibration["operator"] + calibration["straight"]))
        for family in evaluation
    }
    generated = time.perf_counter() - t0
    report: dict[str, Any] = {"fitted": fits, "families": {}}
    for family, approaches in evaluation.items():
        rows = [
            (name, measures([fn(a) for a in approaches], approaches))
            for name, fn in estimators(scene, fits[family], family)
        ]
        report["families"][family] = rows
        print(table(family, rows), end="\n\n", flush=True)
    print(
        f"calibration approaches: {len(calibration['operator'])} operator, {len(calibration['straight'])} straight; "
        f"generated in {generated:.1f} s, total {time.perf_counter() - t0:.1f} s"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=1)
    return 0


if __name__ == "__main__":
    with contextlib.suppress(BrokenPipeError):
        sys.exit(main())
