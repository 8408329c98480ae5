"""The simulated operator on the real robot_sim core (ArmSim): pure teleoperation success,
reproducibility, the modal constraint, reaction delay, gripper behaviour and hand-over."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import msgspec
import numpy as np
import pytest

from common.geometry import ActionSet, pose_arrays, quat_conj, quat_mul
from common.messages import AssistPlan, RobotCommand, RobotState, UserCommand
from common.scene import load_scene
from services.input.simulated import OperatorConfig, SimulatedOperator
from services.robot_sim.sim import ArmSim

SCENE = load_scene()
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


def teleoperate(sim: ArmSim, operator: SimulatedOperator, object_id: str, trial_id: int,
                condition: str = "none", alpha: float = 0.0, limit_s: float = TIME_BOUND_S) -> Trial:
    """One trial in lockstep, in process: every state answered by the operator, its command
    (blended with a straight-line assistant when alpha > 0) applied by the simulator."""
    state = sim.reset(trial_id)
    operator.instruct(object_id, condition)
    t0, tick, trial = state.stamp_ns, 0, Trial(None)
    plan = None
    while state.stamp_ns - t0 <= limit_s * 1e9:
        tick += 1  # robot_sim's states carry seq 0 in process (the Publisher fills it): count ticks
        cmd = operator.command(state, plan)
        assert cmd.stamp_ns == state.stamp_ns and cmd.state_seq == state.seq
        trial.commands.append(cmd)
        twist = np.array(cmd.twist)
        if alpha > 0 and operator.target is not None:
            u_r = straight_line(state, operator.target)
            twist = alpha * u_r + (1 - alpha) * twist
            plan = AssistPlan(target_goal=object_id, u_r=tuple(u_r), alpha=alpha)  # seen next tick
        step = sim.step(RobotCommand(twist=tuple(twist), gripper=cmd.gripper, seq=tick, state_seq=tick,
                                     stamp_ns=state.stamp_ns))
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
    print(f"\nteleop: {len(ok)}/{len(teleop_runs)} grasped within {TIME_BOUND_S:.0f} s; time mean {np.mean(times):.2f} s "
          f"max {max(times):.2f} s; user actions mean {np.mean([t.user_actions for t in ok]):.1f}; "
          f"mode switches mean {np.mean([op.modal.mode_switches for _, op, _ in teleop_runs]):.1f}")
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
    return [RobotState(seq=k + 1, stamp_ns=(t0_ms + 10 * k) * 1_000_000, gripper_pose=pose, held_object=held,
                       applied_twist=applied) for k in range(n)]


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


def test_hands_over_only_to_assistance_it_may_trust():
    def handovers(condition: str, plan: AssistPlan | None) -> int:
        total = 0
        for seed in range(3):
            op = SimulatedOperator(SCENE, seed=seed)
            op.instruct("C", condition)
            start = np.array(SCENE.start_pose.position)
            heading = (op.target[0] - start) / np.linalg.norm(op.target[0] - start)
            assist = np.concatenate([0.05 * heading, np.zeros(3)])  # a push toward the first keypoint
            own = np.zeros(6)
            for s in _still_states(1000):
                # The arm does what the operator asked plus the assistant's push, as under blending.
                s = msgspec.structs.replace(s, applied_twist=tuple(own + assist))
                own = np.array(op.command(s, plan).twist)
            total += op.handovers
        return total
    def assisting(goal: str) -> AssistPlan:
        return AssistPlan(target_goal=goal, u_r=(0.05, 0.0, 0.0, 0.0, 0.0, 0.0), alpha=0.5)
    assert handovers("none", assisting("A")) > 0  # it cannot see the goal: motion is all it has
    assert handovers("goal", assisting("A")) == 0  # it sees the assistant going elsewhere
    assert handovers("goal", AssistPlan(target_goal="C")) == 0  # no u_r: nothing is assisting
    n_goal = handovers("goal", assisting("C"))
    n_traj = handovers("goal+trajectory", assisting("C"))
    print(f"\nhand-overs in 3 x 10 s: goal {n_goal}, goal+trajectory {n_traj}")
    assert n_traj > 1.3 * n_goal > 0


def test_acceptance_of_assistance_grows_with_the_condition_hand_over_probability(sim):
    def idle_fraction(probability: float) -> float:
        cfg = OperatorConfig(handover_probability={"goal+trajectory": probability})
        fractions = []
        for seed in range(2):
            trial = teleoperate(sim, SimulatedOperator(SCENE, cfg, seed=seed), "B", seed, "goal+trajectory", alpha=0.5)
            assert trial.success_s is not None
            # The paper's acceptance: share of the trajectory up to the grasp without user input.
            until_close = next(i for i, c in enumerate(trial.commands) if c.gripper == "close")
            fractions.append(np.mean([not c.active for c in trial.commands[:until_close]]))
        return float(np.mean(fractions))
    f0, f3, f6 = idle_fraction(0.0), idle_fraction(0.3), idle_fraction(0.6)
    print(f"\nno-input fraction at alpha 0.5: p=0 {f0:.2f}, p=0.3 {f3:.2f}, p=0.6 {f6:.2f}")
    assert f0 < 0.1 and f3 > f0 + 0.05 and f6 > f3 + 0.05


@pytest.mark.parametrize("field,value", [
    ("decision_period_s", 0.0), ("reaction_delay_s", -0.1), ("beta", -1.0), ("fine_min_fraction", 0.01),
    ("grasp_tolerance_m", 0.0), ("grasp_tolerance_rad", 4.0), ("linear_speed", float("nan")),
])
def test_bad_operator_config_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        OperatorConfig(**{field: value})


@pytest.mark.parametrize("table,match", [({"sometimes": 0.5}, "sometimes"), ({"goal": 1.0}, "goal")])
def test_bad_handover_table_names_the_condition(table, match):
    with pytest.raises(ValueError, match=match):
        OperatorConfig(handover_probability=table)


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
