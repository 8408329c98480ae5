"""robot_sim's last line of defence, whatever the sender: speed, table and workspace limits.

Property tests drive ArmSim with arbitrary finite twists (huge and extreme components mixed
with small ones) and gripper requests from arbitrary reachable start configurations, and check
after every tick, from the published RobotState alone (body points from its link_poses):

- the applied twist and the real motion of gripper_link between ticks are within the speed
  limits;
- no body point is inside the table's solid (grown by the margin) or outside the workspace box;
- the joint position and velocity limits hold.

The table and workspace checks here are written out independently of limits.py.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

from common.messages import RobotCommand, RobotState
from common.scene import load_scene
from services.robot_sim.body import (
    ARM_POINT_COUNT,
    BODY_POINT_COUNT,
    CHAIN_LINKS,
    GRIPPER_SHAPE,
    gripper_boxes,
    quat_to_matrix,
    state_body_points,
)
from services.robot_sim.config import SimConfig
from services.robot_sim.ik import solve_pose
from services.robot_sim.model import bounded_mask, lower_limits, to_angles, upper_limits, velocity_limits
from services.robot_sim.sim import ArmSim

SCENE = load_scene()
CONFIG = SimConfig()
LOWER, UPPER, VMAX, BOUNDED = lower_limits(), upper_limits(), velocity_limits(), bounded_mask()
TOL = 1e-9  # m: the state's poses went through quaternions


def table_violations(points: np.ndarray, config: SimConfig = CONFIG) -> np.ndarray:
    """Points inside the table's solid: its footprint grown by the margin, below top + margin."""
    table = SCENE.table
    cx, cy, top = table.pose.position
    hx, hy = 0.5 * table.size[0] + config.table_margin, 0.5 * table.size[1] + config.table_margin
    inside = (
        (np.abs(points[:, 0] - cx) < hx - TOL)
        & (np.abs(points[:, 1] - cy) < hy - TOL)
        & (points[:, 2] < top + config.table_margin - TOL)
    )
    return points[inside]


def workspace_violations(points: np.ndarray, config: SimConfig = CONFIG) -> np.ndarray:
    lo, hi = np.array(config.workspace_min), np.array(config.workspace_max)
    return points[np.any((points < lo - TOL) | (points > hi + TOL), axis=1)]


def rotation_angle(a: RobotState, b: RobotState) -> float:
    ra, rb = quat_to_matrix(a.gripper_pose.orientation), quat_to_matrix(b.gripper_pose.orientation)
    return float(np.linalg.norm(pin.log3(ra.T @ rb)))


def check_tick(
    before: RobotState, after: RobotState, q_before: np.ndarray, sim: ArmSim, config: SimConfig = CONFIG
) -> None:
    """Every limit, from the two states (and the configurations, for joint speeds)."""
    dt = sim.dt
    applied = np.array(after.applied_twist)
    assert np.linalg.norm(applied[:3]) <= config.max_linear_speed * (1 + 1e-9)
    assert np.linalg.norm(applied[3:]) <= config.max_angular_speed * (1 + 1e-9)
    moved = np.linalg.norm(np.subtract(after.gripper_pose.position, before.gripper_pose.position))
    assert moved <= config.max_linear_speed * dt * (1 + 1e-6)
    assert rotation_angle(before, after) <= config.max_angular_speed * dt * (1 + 1e-6)
    points = state_body_points(after)
    assert len(table_violations(points, config)) == 0, table_violations(points, config)
    assert len(workspace_violations(points, config)) == 0, workspace_violations(points, config)
    q = np.array(after.q)
    assert np.all(q[BOUNDED] >= LOWER[BOUNDED]) and np.all(q[BOUNDED] <= UPPER[BOUNDED])
    assert np.all(np.abs(after.dq) <= VMAX)
    actual = pin.difference(sim.model, q_before, sim.q) / dt
    assert np.all(np.abs(actual) <= VMAX * (1 + 1e-9))


@lru_cache(maxsize=1)
def shared_sim() -> ArmSim:
    """One simulator for the property tests (reset and placed anew in every example)."""
    return ArmSim(SCENE, CONFIG)


# --- strategies ---
small = st.floats(min_value=-0.3, max_value=0.3, allow_nan=False)
huge = st.floats(min_value=-1e300, max_value=1e300, allow_nan=False)
extreme = st.sampled_from([0.0, 1e300, -1e300, 1.7e308, -1.7e308, 1e12, -1e12, 5e-324, 1.0, -1.0, 10.0])
component = st.one_of(small, small, huge, extreme)
twist = st.tuples(*[component] * 6)
# Attacks of issue 9: straight down, down and sideways, down while turning.
pushes = st.sampled_from(
    [
        (0, 0, -1e12, 0, 0, 0),
        (0, 1e12, -1e12, 0, 0, 0),
        (1e9, -1e9, -1e9, 0, 0, 0),
        (0, 0, -1.0, 5.0, 0, 0),
        (0, 0, -0.2, 0, -1e6, 1e6),
        (-1e12, 0, 0, 0, 0, 0),
    ]
)
gripper = st.sampled_from(["none", "none", "close", "open"])
# Arbitrary twists held a few ticks; pushes held long enough to reach a boundary (0.2-0.8 s).
steps = st.lists(
    st.one_of(
        st.tuples(twist, gripper, st.integers(min_value=1, max_value=6)),
        st.tuples(pushes, gripper, st.integers(min_value=20, max_value=80)),
    ),
    min_size=1,
    max_size=20,
)
fractions = st.lists(st.floats(min_value=0.0, max_value=1.0), min_size=7, max_size=7)


def angles_of(fracs: list[float]) -> np.ndarray:
    span = np.where(BOUNDED, UPPER - LOWER, 2 * math.pi)
    base = np.where(BOUNDED, LOWER, -math.pi)
    return np.where(BOUNDED, base, 0.0) + np.array(fracs) * span


def drive(sim: ArmSim, plan, config: SimConfig = CONFIG, record: bool = False) -> int:
    """Step ``plan`` (twist, gripper, ticks held) through ``sim``, checking every tick; the
    number of ticks the arm moved."""
    counts = sim.counters()
    seq, moved = 0, 0
    before = sim.state
    for tw, grip, hold in plan:
        seq += 1
        for _ in range(hold):  # re-stamped every tick, like a sender answering each state
            q_before = sim.q
            after = sim.step(
                RobotCommand(twist=tuple(float(v) for v in tw), gripper=grip, stamp_ns=sim.time_ns, seq=seq)
            ).state
            check_tick(before, after, q_before, sim, config)
            moved += any(after.dq)
            before = after
    for name, count in sim.counters().items():  # what the example ran into (--hypothesis-show-statistics)
        if record and count > counts[name]:
            event(name)
    return moved


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(start=st.one_of(st.none(), fractions), plan=steps)
def test_no_command_breaks_the_speed_table_or_workspace_limits(start, plan):
    sim = shared_sim()
    sim.reset(1)
    if start is not None:  # anywhere in the joint limits whose body is allowed
        sim.set_joint_positions(angles_of(start))
        points = sim.body_points
        assume(len(table_violations(points)) == 0 and len(workspace_violations(points)) == 0)
    drive(sim, plan, record=True)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    walk=st.lists(st.tuples(*[st.floats(-0.18, 0.18)] * 3, *[st.floats(-0.9, 0.9)] * 3), min_size=5, max_size=40),
    plan=steps,
)
def test_the_limits_hold_from_poses_reached_by_a_random_walk(walk, plan):
    sim = shared_sim()
    sim.reset(1)
    drive(sim, [(tw, "none", 10) for tw in walk])  # a reachable pose, far from the start one
    drive(sim, plan, record=True)


def test_the_limits_hold_with_a_tighter_custom_box_and_margin():
    config = SimConfig(
        table_margin=0.05,
        workspace_min=(0.0, -0.3, 0.78),
        workspace_max=(1.0, 0.3, 1.3),
        max_linear_speed=0.5,
        max_angular_speed=2.0,
    )
    sim = ArmSim(SCENE, config)
    rng = np.random.default_rng(7)
    plan = [
        (tuple(rng.normal(size=6) * 10.0 ** rng.uniform(-2, 6)), "close", int(rng.integers(1, 10))) for _ in range(60)
    ]
    assert drive(sim, plan, config) > 50
    assert sim.motion_clipped_ticks > 0 and sim.speed_clipped_commands > 0


# --- the behaviour at a boundary ---
def press(sim: ArmSim, twist, ticks: int) -> RobotState:
    before = sim.state
    for _ in range(ticks):
        q_before = sim.q
        after = sim.step(RobotCommand(twist=twist, stamp_ns=sim.time_ns, seq=sim.tick)).state
        check_tick(before, after, q_before, sim)
        before = after
    return before


def lowest(state: RobotState) -> float:
    """Height of the lowest body point over the table's footprint (grown by the margin)."""
    points = state_body_points(state)
    table = SCENE.table
    half = 0.5 * np.array(table.size[:2]) + CONFIG.table_margin
    over = np.all(np.abs(points[:, :2] - table.pose.position[:2]) <= half, axis=1)
    return float(points[over, 2].min())


def test_pressing_down_stops_at_the_table_top_plus_margin_and_the_attack_is_stopped():
    sim = ArmSim(SCENE)
    top = SCENE.table.pose.position[2] + CONFIG.table_margin
    state = press(sim, (0.0, 0.0, -1e12, 0.0, 0.0, 0.0), 150)  # issue 9: a foreign sender, straight down
    assert top <= lowest(state) < top + 0.001  # came down to the table, not through it
    assert sim.motion_clipped_ticks > 0 and sim.speed_clipped_commands == 150  # a new command every tick
    # issue 9's 0.88 m/s sideways and down: held to 0.18 m/s and stopped by the workspace box
    state = press(sim, (0.0, -1e12, -1e12, 0.0, 0.0, 0.0), 400)
    points = state_body_points(state)
    assert points[:, 1].min() >= CONFIG.workspace_min[1] - TOL and points[:, 2].min() >= CONFIG.workspace_min[2] - TOL
    assert points[:, 2].min() > 0.24


def test_a_step_into_the_table_slides_along_it():
    sim = ArmSim(SCENE)
    top = SCENE.table.pose.position[2] + CONFIG.table_margin
    press(sim, (0.0, 0.0, -0.18, 0.0, 0.0, 0.0), 100)  # down onto the table
    x0 = sim.state.gripper_pose.position[0]
    clipped = sim.motion_clipped_ticks
    state = press(sim, (0.1, 0.0, -0.1, 0.0, 0.0, 0.0), 50)  # forward and down: slides forward
    assert state.gripper_pose.position[0] - x0 == pytest.approx(0.05, abs=0.005)
    assert top <= lowest(state) < top + 0.003
    assert state.applied_twist[0] == pytest.approx(0.1, abs=1e-3) and abs(state.applied_twist[2]) < 1e-3
    assert sim.motion_clipped_ticks - clipped >= 45


def test_from_inside_the_table_only_steps_that_take_no_point_deeper():
    sim = ArmSim(SCENE)
    target = pin.SE3(np.eye(3), np.array([0.8, 0.0, 0.70]))  # gripper 2 cm into the table top
    sol = solve_pose(sim.model, sim.data, sim.gripper_frame, target, sim.q)
    assert sol.converged
    sim.set_joint_positions(to_angles(sim.model, sol.q))
    depth = sim.limits.depths(sim.body_points)
    assert depth.max() > 0.02
    down = sim.step(RobotCommand(twist=(0.0, 0.0, -0.1, 0.0, 0.0, 0.0), stamp_ns=sim.time_ns, seq=1)).state
    assert np.all(sim.limits.depths(sim.body_points) <= depth)  # deeper: refused (or no deeper at all)
    assert down.gripper_pose.position[2] >= 0.70 - 1e-9
    z = sim.state.gripper_pose.position[2]
    for k in range(60):
        up = sim.step(RobotCommand(twist=(0.0, 0.0, 0.1, 0.0, 0.0, 0.0), stamp_ns=sim.time_ns, seq=k + 2)).state
    assert up.gripper_pose.position[2] == pytest.approx(z + 0.06, abs=1e-3)  # out is always allowed
    assert sim.limits.depths(sim.body_points).max() == 0.0


def test_the_rigs_own_speeds_are_followed_unscaled():
    sim = ArmSim(SCENE)
    gamepad = (0.1, 0.1, 0.1, 0.0, 0.0, 0.0)  # three axes at once: 0.173 m/s
    state = sim.step(RobotCommand(twist=gamepad, stamp_ns=sim.time_ns, seq=1)).state
    np.testing.assert_allclose(state.applied_twist, gamepad, atol=1e-9)
    turn = (0.0, 0.0, 0.0, 0.5, 0.5, 0.5)  # 0.866 rad/s
    state = sim.step(RobotCommand(twist=turn, stamp_ns=sim.time_ns, seq=2)).state
    np.testing.assert_allclose(state.applied_twist, turn, atol=1e-9)
    assert sim.counters() == dict.fromkeys(sim.counters(), 0)


# --- the body points ---
def test_body_points_from_a_state_are_the_simulators():
    sim = ArmSim(SCENE)
    state = sim.step(RobotCommand(twist=(0.05, -0.03, 0.02, 0.2, -0.1, 0.3), stamp_ns=sim.time_ns, seq=1)).state
    np.testing.assert_allclose(state_body_points(state), sim.body_points, atol=1e-12)
    assert sim.body_points.shape == (BODY_POINT_COUNT, 3) and BODY_POINT_COUNT == ARM_POINT_COUNT + 24
    by_name = {lp.name: np.array(lp.pose.position) for lp in state.link_poses}
    for name in CHAIN_LINKS:  # every link origin of the moving chain is a point
        assert np.min(np.linalg.norm(sim.body_points[:ARM_POINT_COUNT] - by_name[name], axis=1)) < 1e-12
    gaps = np.linalg.norm(np.diff(sim.body_points[:ARM_POINT_COUNT], axis=0), axis=1)
    assert gaps.max() <= 0.05 + 1e-12


def test_the_gripper_shape():
    palm, left, right = GRIPPER_SHAPE
    np.testing.assert_allclose([palm.lo, palm.hi], [[-0.13, -0.06, -0.03], [-0.05, 0.06, 0.03]])
    np.testing.assert_allclose([left.lo, left.hi], [[-0.05, 0.05, -0.012], [0.02, 0.06, 0.012]])
    np.testing.assert_allclose([right.lo, right.hi], [[-0.05, -0.06, -0.012], [0.02, -0.05, 0.012]])
    closed = gripper_boxes(0.0)
    assert closed[1].lo[1] == 0.0 and closed[2].hi[1] == 0.0
    # the open fingers' corners enclose the closed ones: checking the open gripper suffices
    opened = np.concatenate([b.corners() for b in GRIPPER_SHAPE])
    for box in closed:
        assert np.all(box.corners() >= opened.min(axis=0)) and np.all(box.corners() <= opened.max(axis=0))
