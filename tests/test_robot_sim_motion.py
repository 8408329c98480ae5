"""Differential IK in the simulator: tracking a twist, and the joint limits under any command."""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.messages import RobotCommand
from common.scene import load_scene
from services.robot_sim.config import SimConfig
from services.robot_sim.ik import damped_solve, limited_joint_velocity
from services.robot_sim.model import bounded_mask, lower_limits, upper_limits, velocity_limits
from services.robot_sim.sim import ArmSim

LOWER, UPPER, VMAX, BOUNDED = lower_limits(), upper_limits(), velocity_limits(), bounded_mask()


#: Speed limits well above the rig's (0.18 m/s, 0.9 rad/s), so that commands run the joints
#: into their velocity limits.
FAST = SimConfig(max_linear_speed=1.0, max_angular_speed=3.0)


@lru_cache(maxsize=1)
def shared_sim() -> ArmSim:
    """One simulator for the property tests (placed anew in every example)."""
    return ArmSim(load_scene(), FAST)


def command(sim: ArmSim, twist, seq: int = 1, gripper: str = "none") -> RobotCommand:
    return RobotCommand(twist=tuple(twist), gripper=gripper, stamp_ns=sim.time_ns, seq=seq)


def test_constant_x_twist_for_one_second_moves_the_gripper_5cm_with_no_drift():
    sim = ArmSim(load_scene())
    start = sim.gripper_placement()
    for k in range(round(1.0 / sim.dt)):
        sim.step(command(sim, (0.05, 0, 0, 0, 0, 0), seq=k + 1))
    end = sim.gripper_placement()
    moved = end.translation - start.translation
    assert moved[0] == pytest.approx(0.05, abs=0.005)
    assert np.linalg.norm(moved[1:]) < 0.005
    drift = np.linalg.norm(pin.log3(start.rotation.T @ end.rotation))
    assert math.degrees(drift) < 2.0
    # and it is far better than the tolerances: no damping in the open workspace
    assert abs(moved[0] - 0.05) < 1e-3 and np.linalg.norm(moved[1:]) < 1e-3


def test_applied_twist_is_what_the_arm_did():
    sim = ArmSim(load_scene())
    twist = (0.03, -0.02, 0.01, 0.1, 0.0, -0.2)
    before = sim.gripper_placement()
    state = sim.step(command(sim, twist)).state
    after = sim.gripper_placement()
    np.testing.assert_allclose(state.applied_twist, twist, atol=1e-9)
    np.testing.assert_allclose((after.translation - before.translation) / sim.dt, twist[:3], atol=2e-3)


def test_undamped_solve_is_exact_and_velocity_scaling_keeps_direction():
    sim = ArmSim(load_scene())
    J = pin.computeFrameJacobian(sim.model, sim.data, sim.q, sim.gripper_frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    v = np.array([0.05, 0.0, -0.02, 0.0, 0.1, 0.0])
    np.testing.assert_allclose(J @ damped_solve(J, v, 0.05, 0.05), v, atol=1e-12)
    angles = np.array(sim.state.q)
    slow = limited_joint_velocity(J, v, angles, sim.dt, 0.05, 0.05)
    fast = limited_joint_velocity(J, 40 * v, angles, sim.dt, 0.05, 0.05)
    assert np.max(np.abs(fast) / VMAX) == pytest.approx(1.0)  # saturated exactly at a limit
    cos = fast @ slow / (np.linalg.norm(fast) * np.linalg.norm(slow))
    assert cos == pytest.approx(1.0, abs=1e-9)  # same direction


def test_a_joint_at_its_limit_is_not_pushed_past_it_and_the_others_still_move():
    sim = ArmSim(load_scene())
    angles = np.array(sim.state.q)
    angles[3] = UPPER[3]  # elbow flex at its upper limit
    z0 = sim.set_joint_positions(angles).gripper_pose.position[2]
    J = pin.computeFrameJacobian(sim.model, sim.data, sim.q, sim.gripper_frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    for sign in (1.0, -1.0):
        for axis in range(6):
            twist = np.zeros(6)
            twist[axis] = sign * (0.1 if axis < 3 else 0.5)
            dq = limited_joint_velocity(J, twist, angles, sim.dt, 0.05, 0.05)
            assert angles[3] + dq[3] * sim.dt <= UPPER[3]
    moving = [sim.step(command(sim, (0.0, 0.0, -0.1, 0, 0, 0), seq=k + 1)).state for k in range(50)]
    assert all(s.q[3] <= UPPER[3] for s in moving)
    assert moving[-1].gripper_pose.position[2] < z0 - 0.02  # the other joints still got it there


finite = st.floats(min_value=-2.0, max_value=2.0, allow_nan=False)
wild = st.one_of(
    finite,
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -1e12, 5.0]),
)
twists = st.lists(st.one_of(st.tuples(*[finite] * 6), st.tuples(*[wild] * 6)), min_size=1, max_size=40)
fractions = st.lists(st.floats(min_value=0.0, max_value=1.0), min_size=7, max_size=7)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(start=fractions, commands=twists, hold=st.integers(min_value=1, max_value=8))
def test_no_command_ever_takes_a_joint_past_its_position_or_velocity_limit(start, commands, hold):
    sim = shared_sim()
    span = np.where(BOUNDED, UPPER - LOWER, 2 * math.pi)
    base = np.where(BOUNDED, LOWER, -math.pi)
    sim.set_joint_positions(base + np.array(start) * span)  # anywhere, limits included
    seq = 0
    for twist in commands:
        for _ in range(hold):  # hold each command a few ticks so joints run into their limits
            seq += 1
            q_before = sim.q
            state = sim.step(command(sim, twist, seq=seq)).state
            q = np.array(state.q)
            assert np.all(q[BOUNDED] >= LOWER[BOUNDED]) and np.all(q[BOUNDED] <= UPPER[BOUNDED])
            assert np.all(np.abs(state.dq) <= VMAX)
            actual = pin.difference(sim.model, q_before, sim.q) / sim.dt
            assert np.all(np.abs(actual) <= VMAX * (1 + 1e-9))
            assert np.all(np.isfinite(state.applied_twist))
            if not np.all(np.isfinite(twist)):
                assert state.dq == [0.0] * 7  # rejected: holds still (finite but too fast is scaled)


def test_huge_but_allowed_twists_are_scaled_into_the_velocity_limits():
    sim = ArmSim(load_scene(), FAST)
    state = sim.step(command(sim, (0.5, 0.5, 0.5, 1.5, 1.5, 1.5))).state  # |v| 0.87 m/s, |w| 2.6 rad/s
    assert np.max(np.abs(state.dq) / VMAX) == pytest.approx(1.0)
    assert sim.rejected_commands == 0


def _reference_joint_velocity(J, twist, angles, dt, damping, threshold, posture_gain):
    """limited_joint_velocity as numpy array code (its formulation before the per-joint loops
    moved to floats), the reference it must equal to the bit."""

    def damped(A, v):
        U, s, Vt = np.linalg.svd(A, full_matrices=False)
        s_min = s[-1]
        lam2 = 0.0 if s_min >= threshold else damping * damping * (1.0 - (s_min / threshold) ** 2)
        return Vt[: s.size].T @ ((s / (s * s + lam2)) * (U.T @ v))

    mid = np.where(BOUNDED, 0.5 * (np.where(BOUNDED, LOWER, -1.0) + np.where(BOUNDED, UPPER, 1.0)), 0.0)
    half = np.where(BOUNDED, 0.5 * (np.where(BOUNDED, UPPER, 1.0) - np.where(BOUNDED, LOWER, -1.0)), 1.0)
    free, fixed = np.ones(7, dtype=bool), np.zeros(7)
    for _ in range(int(BOUNDED.sum()) + 1):
        residual = twist - J[:, ~free] @ fixed[~free]
        dq = fixed.copy()
        if free.all():
            U, s, Vt = np.linalg.svd(J)
            lam2 = 0.0 if s[-1] >= threshold else damping * damping * (1.0 - (s[-1] / threshold) ** 2)
            dq = Vt[:6].T @ ((s / (s * s + lam2)) * (U.T @ residual))
            if posture_gain > 0.0:
                null = Vt[-1]
                dq += null * float(null @ np.where(BOUNDED, -posture_gain * (angles - mid) / half, 0.0))
        elif free.any():
            dq[free] = damped(J[:, free], residual)
        ratio = float(np.max(np.abs(dq) / VMAX))
        dq = dq / ratio if ratio > 1.0 else dq
        landing = angles + dq * dt
        over = free & BOUNDED & ((landing > UPPER) | (landing < LOWER))
        if not over.any():
            break
        fixed[over] = (np.clip(landing, LOWER, UPPER)[over] - angles[over]) / dt
        free &= ~over
    landing = np.where(BOUNDED, np.clip(angles + dq * dt, LOWER, UPPER), angles + dq * dt)
    return np.clip(np.where(BOUNDED, (landing - angles) / dt, dq), -VMAX, VMAX)


def test_limited_joint_velocity_equals_its_numpy_formulation_to_the_bit():
    """The per-joint bookkeeping in floats and LAPACK called directly change no bit of the IK:
    random Jacobians (some near singular), twists and postures, bounded joints on their limits."""
    rng = np.random.default_rng(4)
    for k in range(3000):
        J = rng.normal(size=(6, 7)) * rng.choice([1.0, 0.3])
        if k % 5 == 0:
            J[:, 3] = J[:, 2] * 0.999  # near a singularity: the damped branch
        twist = rng.normal(size=6) * rng.choice([0.01, 0.1, 1.0])
        angles = np.where(
            BOUNDED, rng.uniform(np.where(BOUNDED, LOWER, 0), np.where(BOUNDED, UPPER, 0)), rng.uniform(-3, 3, 7)
        )
        on_limit = BOUNDED & (rng.random(7) < 0.3)
        angles[on_limit] = np.where(rng.random(7) < 0.5, UPPER, LOWER)[on_limit]
        gain = float(rng.choice([0.0, 0.5]))
        got = limited_joint_velocity(J, twist, angles, 0.01, 0.05, 0.05, gain)
        want = _reference_joint_velocity(J, twist, angles, 0.01, 0.05, 0.05, gain)
        assert np.array_equal(got, want), (k, got - want)
