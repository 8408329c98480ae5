"""The simulated operator on the real robot_sim core (ArmSim): pure teleoperation success,
reproducibility, the modal constraint, reaction delay, gripper behaviour, and hand-over from
what the headset shows (the viz bridge's own IntentHolograms core makes the display)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import msgspec
import numpy as np
import pytest

from common.geometry import ActionSet, pose_arrays, quat_conj, quat_mul
from scipy import stats

from common.messages import AssistPlan, Hologram, RobotCommand, RobotState, TrialEvent, UserCommand
from common.scene import load_scene
from services.input.simulated import OperatorConfig, SimulatedOperator
from services.robot_sim.sim import ArmSim
from services.viz_bridge.config import VizConfig
from services.viz_bridge.holograms import IntentHolograms

SCENE = load_scene()
GRASPS = {f"{o.id}/{g.id}": g for o in SCENE.objects for g in o.grasps}
#: Documented bound: a simulated operator grasps the instructed object within 40 s of sim time.
TIME_BOUND_S = 40.0
RUNS = 40


@dataclass
class Trial:
    success_s: float | None
    commands: list[UserCommand] = field(default_factory=list)

    @property
    def user_actions(self) -> int:
        """Completion effort: each new unit action held, each mode switch, each gripper press."""
        u, count, prev = ActionSet(), 0, None
        for c in self.commands:
            a = u.nearest(np.array(c.twist)) if c.active else None
            count += (a is not None and a != prev) + (c.gripper != "none")
            prev = a
        return count + (self.commands[-1].mode_switches - self.commands[0].mode_switches if self.commands else 0)


def straight_line(state: RobotState, target) -> np.ndarray:
    """A test assistant's u_r: straight to ``target`` at up to the rig's speeds."""
    p, q = pose_arrays(state.gripper_pose)
    dp = target[0] - p
    r = quat_mul(target[1], quat_conj(q))
    r = -r if r[3] < 0 else r
    s = np.linalg.norm(r[:3])
    rot = np.zeros(3) if s < 1e-9 else r[:3] / s * 2 * math.atan2(s, r[3])
    v = dp / max(np.linalg.norm(dp), 1e-9) * min(0.10, np.linalg.norm(dp) / 0.3)
    w = rot / max(np.linalg.norm(rot), 1e-9) * min(0.5, np.linalg.norm(rot) / 0.3)
    return np.concatenate([v, w])


def plan_along(operator: SimulatedOperator, goal: str, u_r=None, alpha: float = 0.5, trial_id: int = 1) -> AssistPlan:
    """An AssistPlan heading for ``goal`` along the operator's own grasp from its current keypoint
    (or ``goal``'s first grasp when the operator is after another object)."""
    grasp = (
        operator.grasp
        if operator.grasp and operator.grasp.startswith(f"{goal}/")
        else next(g for g in GRASPS if g.startswith(f"{goal}/"))
    )
    index = operator.keypoint_index if grasp == operator.grasp else 0
    return AssistPlan(
        target_goal=goal,
        most_likely_grasp=grasp,
        alpha=alpha,
        trial_id=trial_id,
        remaining_keypoints=[k.pose for k in GRASPS[grasp].keypoints][index:],
        u_r=None if u_r is None else tuple(u_r),
    )


def teleoperate(
    sim: ArmSim,
    operator: SimulatedOperator,
    object_id: str,
    trial_id: int,
    condition: str = "none",
    alpha: float = 0.0,
    limit_s: float = TIME_BOUND_S,
) -> Trial:
    """One trial in lockstep, in process: every state answered by the operator, its command
    (blended with a straight-line assistant when alpha > 0) applied by the simulator. The
    headset shows ``condition``'s holograms of that assistant (the viz bridge's core), a tick late."""
    state = sim.reset(trial_id)
    operator.instruct(object_id, condition)
    viz = IntentHolograms(SCENE, VizConfig(condition=condition))
    operator.see(
        viz.changes(
            viz.on_trial(TrialEvent(kind="trial_start", trial_id=trial_id, object=object_id, condition=condition))
        )
    )  # type: ignore[arg-type]
    t0, tick, trial = state.stamp_ns, 0, Trial(None)
    while state.stamp_ns - t0 <= limit_s * 1e9:
        tick += 1  # robot_sim's states carry seq 0 in process (the Publisher fills it): count ticks
        cmd = operator.command(state)
        assert cmd.stamp_ns == state.stamp_ns and cmd.state_seq == state.seq
        trial.commands.append(cmd)
        twist = np.array(cmd.twist)
        if alpha > 0 and operator.target is not None:
            u_r = straight_line(state, operator.target)
            twist = alpha * u_r + (1 - alpha) * twist
            operator.see(
                viz.changes(viz.on_plan(plan_along(operator, object_id, u_r, alpha, trial_id)))
            )  # seen next tick
        step = sim.step(
            RobotCommand(twist=tuple(twist), gripper=cmd.gripper, seq=tick, state_seq=tick, stamp_ns=state.stamp_ns)
        )
        state = step.state
        if any(e.outcome == "success" and e.object == object_id for e in step.events):
            trial.success_s = (state.stamp_ns - t0) / 1e9
            limit_s = min(limit_s, trial.success_s + 1.0)  # long enough for it to see the object held
        if operator.done:
            break
    return trial


@pytest.fixture(scope="module")
def sim() -> ArmSim:
    return ArmSim(SCENE)


@pytest.fixture(scope="module")
def teleop_runs(sim) -> list[tuple[str, SimulatedOperator, Trial]]:
    """40 seeded runs of pure teleoperation, each grasping every object of the scene once."""
    runs = []
    for seed in range(RUNS):
        for k, obj in enumerate(o.id for o in SCENE.objects):
            op = SimulatedOperator(SCENE, seed=seed)
            runs.append((obj, op, teleoperate(sim, op, obj, trial_id=seed * 10 + k)))
    return runs


def test_pure_teleoperation_grasps_every_object_in_95_percent_of_40_seeded_runs(teleop_runs):
    ok = [t for _, _, t in teleop_runs if t.success_s is not None]
    times = [t.success_s for t in ok]
    print(
        f"\nteleop: {len(ok)}/{len(teleop_runs)} grasped within {TIME_BOUND_S:.0f} s; time mean {np.mean(times):.2f} s "
        f"max {max(times):.2f} s; user actions mean {np.mean([t.user_actions for t in ok]):.1f}; "
        f"mode switches mean {np.mean([op.modal.mode_switches for _, op, _ in teleop_runs]):.1f}"
    )
    for obj in SCENE.objects:  # every object, in at least 95 % of the 40 runs
        mine = [t for o, _, t in teleop_runs if o == obj.id]
        assert len(mine) == RUNS
        assert sum(t.success_s is not None for t in mine) >= 0.95 * RUNS, obj.id
    assert all(op.done for _, op, t in teleop_runs if t.success_s is not None)


def test_teleoperation_never_looks_like_assistance_so_nobody_hands_over(teleop_runs):
    assert sum(op.handovers for _, op, _ in teleop_runs) == 0


def test_commands_obey_the_modal_scheme_and_rotation_needs_mode_switches(teleop_runs):
    for _, op, trial in teleop_runs:
        for c in trial.commands:
            moving = [i for i, v in enumerate(c.twist) if v]
            assert len(moving) <= 1  # one unit action at a time
            assert all((i < 3) == (c.mode == "position") for i in moving)
        switches = sum(a.mode != b.mode for a, b in zip(trial.commands, trial.commands[1:]))
        assert switches == trial.commands[-1].mode_switches - trial.commands[0].mode_switches
        rotates = any(c.twist[3:] != (0.0, 0.0, 0.0) for c in trial.commands)
        assert rotates == (switches > 0)
    top = [(op, t) for _, op, t in teleop_runs if op.grasp.endswith("/top") and t.success_s]
    assert top and all(any(c.twist[4] > 0 for c in t.commands) for _, t in top)  # pitch down to the top grasp


def test_same_seed_gives_the_same_command_stream(sim):
    a = teleoperate(sim, SimulatedOperator(SCENE, seed=11), "D", 1).commands
    b = teleoperate(sim, SimulatedOperator(SCENE, seed=11), "D", 2).commands
    c = teleoperate(sim, SimulatedOperator(SCENE, seed=12), "D", 3).commands
    assert len(a) > 100 and [x.twist for x in a] == [x.twist for x in b]
    assert [(x.mode, x.gripper, x.active) for x in a] == [(x.mode, x.gripper, x.active) for x in b]
    assert [x.twist for x in a] != [x.twist for x in c]


def _still_states(n: int, pose=None, held: str | None = None, applied=(0.0,) * 6, t0_ms: int = 1000):
    pose = pose or SCENE.start_pose
    return [
        RobotState(
            seq=k + 1, stamp_ns=(t0_ms + 10 * k) * 1_000_000, gripper_pose=pose, held_object=held, applied_twist=applied
        )
        for k in range(n)
    ]


def test_inactive_without_instruction_and_answers_each_state_by_its_seq_and_stamp():
    op = SimulatedOperator(SCENE)
    for s in _still_states(50):
        cmd = op.command(s)
        assert not cmd.active and cmd.state_seq == s.seq and cmd.stamp_ns == s.stamp_ns and cmd.source == "simulated"


def test_reacts_after_the_delay_and_changes_its_mind_only_at_its_decision_rate():
    cfg = OperatorConfig(reaction_delay_s=0.25, decision_period_s=0.2)
    op = SimulatedOperator(SCENE, cfg, seed=5)
    op.instruct("B")
    states = _still_states(300)
    cmds = [op.command(s) for s in states]
    first = next(i for i, c in enumerate(cmds) if c.active)
    assert first == 25
    changes = [i for i in range(1, len(cmds)) if (cmds[i].twist, cmds[i].mode) != (cmds[i - 1].twist, cmds[i - 1].mode)]
    assert changes and all((i - first) % 20 in (0, 10) for i in changes)  # decisions, or a switch's 0.1 s pause


def test_closes_at_the_grasp_pose_and_reopens_to_retry_after_a_miss():
    op = SimulatedOperator(SCENE, seed=0)
    op.instruct("C")
    grasp = next(o for o in SCENE.objects if o.id == "C").grasps[0].keypoints[-1].pose
    cmds = [op.command(s) for s in _still_states(200, pose=grasp)]  # held_object stays None: a miss
    grippers = [(i, c.gripper) for i, c in enumerate(cmds) if c.gripper != "none"]
    assert [g for _, g in grippers[:3]] == ["close", "open", "close"]
    assert grippers[1][0] - grippers[0][0] == 50  # waited confirm_s = 0.5 s to see it held
    assert op.attempts >= 2 and not op.done
    op2 = SimulatedOperator(SCENE, seed=0)
    op2.instruct("C")
    for s in _still_states(100, pose=grasp, held="C"):
        op2.command(s)
    assert op2.done and not op2.command(_still_states(1, t0_ms=3000)[0]).active


def pushed(
    op: SimulatedOperator,
    display: AssistPlan | None,
    condition: str,
    n: int = 600,
    away: bool = False,
    extra: list[Hologram] = (),
) -> tuple[float | None, int]:
    """The same trajectory for every display: the arm stands at the start pose and is pushed at
    0.05 m/s toward the operator's first keypoint (``away``: the opposite way) on top of what the
    operator asks, as under blending. ``display``: the plan the headset shows (through the viz
    bridge's core, ``condition``'s holograms; ``extra``: items added to it). Returns (s until it first let go, decisions
    hands-off)."""
    op.instruct("C", condition)
    viz = IntentHolograms(SCENE, VizConfig(condition=condition))
    op.see(viz.changes(viz.on_trial(TrialEvent(kind="trial_start", trial_id=1, object="C", condition=condition))))  # type: ignore[arg-type]
    if display is not None:
        op.see(viz.changes(viz.on_plan(display)))
    if extra:
        op.see(viz.changes(list(extra)))
    start = np.array(SCENE.start_pose.position)
    heading = (op.target[0] - start) / np.linalg.norm(op.target[0] - start) * (-1.0 if away else 1.0)
    assist = np.concatenate([0.05 * heading, np.zeros(3)])
    own, first = np.zeros(6), None
    for s in _still_states(n):
        s = msgspec.structs.replace(s, applied_twist=tuple(own + assist))
        own = np.array(op.command(s).twist)
        if first is None and op.releases:
            first = (s.stamp_ns - 1_000_000_000) / 1e9
    return first, op.handovers


SEEDS = 40


@pytest.fixture(scope="module")
def displays() -> dict[str, list[tuple[float | None, int]]]:
    """40 seeded operators under each display, on the same pushed trajectory."""
    out: dict[str, list] = {}
    # Ghosts ending at A's grasp beside a sphere on C: the display contradicts itself.
    to_a = [Hologram(ns="ghosts", id=i, kind="gripper", pose=k.pose) for i, k in enumerate(GRASPS["A/front"].keypoints)]
    for name, condition, goal, extra in [
        ("nothing", "none", "C", []),
        ("sphere", "goal", "C", []),
        ("sphere+ghosts", "goal+trajectory", "C", []),
        ("wrong sphere", "goal", "A", []),
        ("wrong ghosts", "goal", "C", to_a),
    ]:
        runs = []
        for seed in range(SEEDS):
            probe = SimulatedOperator(SCENE, seed=seed)
            probe.instruct("C")  # to know its grasp: the ghosts show the grasp it will pick again
            runs.append(pushed(SimulatedOperator(SCENE, seed=seed), plan_along(probe, goal), condition, extra=extra))
        out[name] = runs
    return out


def test_hand_over_comes_sooner_and_lasts_longer_the_more_the_display_shows(displays):
    window = 6.0
    first = {k: np.array([f if f is not None else window for f, _ in v]) for k, v in displays.items()}
    off = {k: np.array([h for _, h in v]) for k, v in displays.items()}
    print(
        "\n"
        + "\n".join(
            f"{k:14s}: first let go {first[k].mean():.2f} s (median {np.median(first[k]):.2f}), "
            f"hands-off decisions {off[k].mean():.1f}"
            for k in displays
        )
    )
    assert all(f is not None for f, _ in displays["nothing"])  # motion alone suffices, eventually
    for more, less in [("sphere+ghosts", "sphere"), ("sphere", "nothing")]:
        assert first[more].mean() < first[less].mean() and off[more].mean() > off[less].mean()
        # Paired over the 40 seeds (same operator, same trajectory): a sign test, not one lucky seed.
        earlier = int(np.sum(first[more] < first[less]))
        later = int(np.sum(first[more] > first[less]))
        assert stats.binomtest(earlier, earlier + later, alternative="greater").pvalue < 0.01, (more, less)


def test_a_display_pointing_elsewhere_suppresses_hand_over(displays):
    assert sum(h for _, h in displays["wrong sphere"]) == 0
    assert sum(h for _, h in displays["wrong ghosts"]) == 0


def test_no_hand_over_when_the_arm_moves_away_from_the_ghosts_or_nothing_assists():
    for seed in range(5):
        probe = SimulatedOperator(SCENE, seed=seed)
        probe.instruct("C")
        assert pushed(SimulatedOperator(SCENE, seed=seed), plan_along(probe, "C"), "goal+trajectory", away=True)[1] == 0
    op = SimulatedOperator(SCENE, seed=1)
    op.instruct("C", "goal+trajectory")
    viz = IntentHolograms(SCENE)
    op.see(viz.changes(viz.on_plan(plan_along(op, "C"))))  # the display says all is well, but nothing moves
    for s in _still_states(600):
        op.command(s)
    assert op.handovers == 0 and op.evidence == 0.0


def test_accepting_the_ghosts_grasp_means_following_it():
    """Let go along ghosts of another grasp of its object: the operator carries on along that grasp."""
    op = SimulatedOperator(SCENE, seed=2)
    op.instruct("D")
    other = next(g for g in GRASPS if g.startswith("D/") and g != op.grasp)
    shown = AssistPlan(
        target_goal="D",
        most_likely_grasp=other,
        alpha=0.5,
        trial_id=1,
        remaining_keypoints=[k.pose for k in GRASPS[other].keypoints],
    )
    viz = IntentHolograms(SCENE)
    viz.on_trial(TrialEvent(kind="trial_start", trial_id=1, object="D", condition="goal+trajectory"))
    op.see(viz.keyframe())
    op.see(viz.changes(viz.on_plan(shown)))
    first = np.array(GRASPS[other].keypoints[0].pose.position)
    heading = (first - np.array(SCENE.start_pose.position)) / np.linalg.norm(
        first - np.array(SCENE.start_pose.position)
    )
    own = np.zeros(6)
    for s in _still_states(300):
        s = msgspec.structs.replace(s, applied_twist=tuple(own + np.concatenate([0.05 * heading, np.zeros(3)])))
        own = np.array(op.command(s).twist)
    assert op.releases > 0 and op.grasp == other and op.keypoint_index == 0


def test_acceptance_of_assistance_grows_with_what_the_display_shows(sim):
    def idle_fraction(condition: str) -> float:
        fractions = []
        for seed in range(6):
            trial = teleoperate(sim, SimulatedOperator(SCENE, seed=seed), "B", seed, condition, alpha=0.5)
            assert trial.success_s is not None
            # The paper's acceptance: share of the trajectory up to the grasp without user input.
            until_close = next(i for i, c in enumerate(trial.commands) if c.gripper == "close")
            fractions.append(np.mean([not c.active for c in trial.commands[:until_close]]))
        return float(np.mean(fractions))

    f0, f1, f2 = idle_fraction("none"), idle_fraction("goal"), idle_fraction("goal+trajectory")
    print(f"\nno-input fraction at alpha 0.5: none {f0:.2f}, goal {f1:.2f}, goal+trajectory {f2:.2f}")
    assert f0 < f1 < f2


@pytest.mark.parametrize(
    "field,value",
    [
        ("decision_period_s", 0.0),
        ("reaction_delay_s", -0.1),
        ("beta", -1.0),
        ("fine_min_fraction", 0.01),
        ("grasp_tolerance_m", 0.0),
        ("grasp_tolerance_rad", 4.0),
        ("linear_speed", float("nan")),
    ],
)
def test_bad_operator_config_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        OperatorConfig(**{field: value})


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"handover_threshold": 0.2}, "handover_threshold"),
        ({"handover_threshold": 3.0}, "handover_threshold"),
        ({"evidence_leak_s": 0.0}, "evidence_leak_s"),
        ({"goal_gain": -1.0}, "goal_gain"),
    ],
)
def test_bad_hand_over_parameters_name_the_field(kw, match):
    with pytest.raises(ValueError, match=match):
        OperatorConfig(**kw)


def test_unknown_object_is_refused():
    with pytest.raises(ValueError, match="object_id"):
        SimulatedOperator(SCENE).instruct("Z")


def test_a_simulator_reset_voids_what_was_seen_and_restarts_the_reaction():
    op = SimulatedOperator(SCENE, seed=1)
    op.instruct("A")
    for s in _still_states(100):
        op.command(s)
    after = [op.command(msgspec.structs.replace(s, trial_id=7)) for s in _still_states(40, t0_ms=2000)]
    assert not any(c.active for c in after[:20]) and any(c.active for c in after[20:])
    assert all(seen.stamp_ns >= 2000 * 1_000_000 for seen in op._seen)


def test_the_action_draw_is_generator_choice_and_keeps_its_stream():
    """SimulatedOperator._draw makes Generator.choice(12, p=prob)'s draw without its checks: the
    same action for the same seed and probabilities, and the stream goes on alike after it."""
    rng = np.random.default_rng(3)
    op = SimulatedOperator(SCENE)
    for seed in range(500):
        prob = np.exp(rng.normal(size=12) * rng.choice([0.1, 3.0, 30.0]))
        prob /= prob.sum()
        reference = np.random.default_rng(seed)
        op.rng = np.random.default_rng(seed)
        assert op._draw(prob.tolist()) == int(reference.choice(12, p=prob))
        assert op.rng.random() == reference.random()


def test_action_probabilities_are_the_numpy_rule():
    """The decision rule in floats equals its numpy formulation (tau, pose_distance, numpy's sum;
    to the bit on x86-64 without AVX-512, where numpy's exp is the C library's: 1e-15 asked)."""
    from common.geometry import pose_distance, tau

    rng = np.random.default_rng(5)
    op = SimulatedOperator(SCENE)
    c = op.config
    for _ in range(300):
        p, tp = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3) * rng.choice([1e-3, 0.05, 1.0])
        q, tq = (v / np.linalg.norm(v) for v in rng.normal(size=(2, 4)))
        prob, fractions = op.action_probabilities(p, q, (tp, tq))
        twists = op.actions.twists * fractions[:, None]
        d0 = pose_distance(p, q, tp, tq, c.w_rot)
        p1, q1 = tau(p, q, twists, c.decision_period_s)
        reward = d0 - pose_distance(p1, q1, tp, tq, c.w_rot)
        best = float(np.max(reward))
        utility = reward / (best if best > 1e-12 else float(np.max(np.abs(reward))) or 1.0)
        utility[6 if op.modal.mode == "position" else 0 :][:6] -= c.switch_cost
        want = np.exp(c.beta * (utility - np.max(utility)))
        assert np.allclose(prob, want / want.sum(), rtol=1e-15, atol=0)
