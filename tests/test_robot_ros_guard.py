"""The ROS bridge's twist guard (services/robot_ros/guard.py) without ROS: the measured arm is
the project's pinocchio model moved, as the stand-in Fetch moves it, by the twists the guard lets
through. Whatever is asked, robot_sim's limits hold: speeds, the table's margin, the workspace
box, the joint-limit margins; non-finite twists are refused."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from common.scene import load_scene
from services.robot_ros.arm import MeasuredArm
from services.robot_ros.config import RosConfig
from services.robot_ros.guard import ZERO, TwistGuard
from services.robot_sim.config import SimConfig
from services.robot_sim.ik import clamp_configuration, limited_joint_velocity
from services.robot_sim.limits import BodyLimits
from services.robot_sim.model import to_angles, upper_limits
from services.robot_sim.start import start_configuration

DT = 0.01
SIM = SimConfig()
SCENE = load_scene()


def _arm() -> MeasuredArm:
    arm = MeasuredArm(SIM.torso_height)
    arm.update(to_angles(arm.model, np.array(start_configuration(SIM.torso_height, SCENE.start_pose))))
    return arm


def _guard() -> TwistGuard:
    ros = RosConfig()
    return TwistGuard(SCENE, SIM, ros.lookahead_s, ros.joint_limit_margin, ros.guard_clearance)


def _follow(arm: MeasuredArm, twist) -> None:  # type: ignore[no-untyped-def]
    """One 10 ms controller period of ``twist`` (the stand-in Fetch's motion)."""
    dq = limited_joint_velocity(
        arm.jacobian(), np.array(twist), arm.angles, DT, SIM.ik_damping, SIM.ik_singular_threshold
    )
    arm.update(to_angles(arm.model, clamp_configuration(arm.model, pin.integrate(arm.model, arm.q, dq * DT))))


@pytest.mark.parametrize(
    "twist",
    [
        (math.nan, 0, 0, 0, 0, 0),
        (0, 0, 0, 0, math.inf, 0),
        (0, 0, 0),
        ("fast", 0, 0, 0, 0, 0),
        None,
    ],
)
def test_non_finite_or_malformed_twists_are_refused(twist):
    verdict = _guard().check(_arm(), twist)
    assert verdict.rejected and verdict.twist == ZERO


@pytest.mark.parametrize("twist", [(1e308, -1e308, 0, 0, 0, 1e308), (3.0, 0, 0, 0, 0, 0), (0, 0, 0, 5.0, 5.0, 0)])
def test_huge_twists_are_scaled_into_the_speed_limits_direction_kept(twist):
    verdict = _guard().check(_arm(), twist)
    v = np.array(verdict.twist)
    assert verdict.speed_scaled and not verdict.rejected
    assert np.linalg.norm(v[:3]) <= SIM.max_linear_speed * (1 + 1e-12)
    assert np.linalg.norm(v[3:]) <= SIM.max_angular_speed * (1 + 1e-12)
    unit = np.array(twist, dtype=float) / max(map(abs, twist))
    assert np.allclose(v / np.abs(v).max(), unit / np.abs(unit).max())


@pytest.mark.parametrize(
    "twist",
    [
        (0.0, 0.0, -1.0, 0.0, 0.0, 0.0),  # straight down onto the table
        (0.3, 0.1, -1.0, 0.0, 0.0, 0.6),  # down, forward and turning
        (-0.2, 0.0, -1.0, 0.5, 0.0, 0.0),  # down in front of the table, rolling
        (0.0, 1.0, 0.0, 0.0, 0.0, 0.0),  # out of the workspace's side
        (0.0, 0.0, 1.0, 0.0, 0.0, 0.0),  # up, out of its top
    ],
)
def test_pressing_into_the_table_or_out_of_the_workspace_never_crosses(twist):
    """4 s of full speed into a boundary: no body point ever inside the table's margin or out of
    the workspace box (robot_sim's limits), and the guard cut the twist to hold it there."""
    arm, guard = _arm(), _guard()
    limits = BodyLimits(SCENE.table, SIM.table_margin, SIM.workspace_min, SIM.workspace_max)
    cut = 0
    for _ in range(400):
        verdict = guard.check(arm, twist)
        cut += verdict.cut
        _follow(arm, verdict.twist)
        assert limits.depths(arm.points()).max() == 0.0
    assert cut > 0


def test_a_joint_inside_its_margin_is_not_driven_further():
    arm, guard = _arm(), _guard()
    angles = arm.angles.copy()
    angles[0] = upper_limits()[0] - 0.03  # shoulder pan 0.03 rad from its limit, inside the 0.05 margin
    arm.update(angles)
    toward = arm.jacobian()[:, 0] * 0.5  # the gripper motion of turning the pan further
    for _ in range(50):
        verdict = guard.check(arm, tuple(toward.tolist()))
        before = arm.angles[0]
        _follow(arm, verdict.twist)
        assert arm.angles[0] <= before + 1e-9


def test_a_joint_path_through_the_table_is_refused_and_a_clear_one_taken():
    """The reset trajectory's check (guard.path_ok): the straight joint path from the start
    configuration to one with the elbow 0.9 rad less flexed (the forearm swung down through the
    table) crosses it; a turn of the wrist does not."""
    arm, guard = _arm(), _guard()
    start = arm.angles.copy()
    down = start.copy()
    down[3] -= 0.9
    assert not guard.path_ok(arm, [start + (down - start) * k / 50 for k in range(1, 51)])
    wrist = start.copy()
    wrist[6] += 0.3
    assert guard.path_ok(arm, [start + (wrist - start) * k / 50 for k in range(1, 51)])
    assert np.allclose(arm.angles, start)  # the arm's model back at the measured joints
