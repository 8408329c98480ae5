"""Every keypoint of every grasp of the default scene is reachable, by IK and by driving there."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from common.messages import RobotCommand
from common.scene import grasp_ids, load_scene
from services.robot_sim.config import SimConfig
from services.robot_sim.grasping import se3_of
from services.robot_sim.ik import solve_pose
from services.robot_sim.model import bounded_mask, lower_limits, to_angles, upper_limits
from services.robot_sim.sim import ArmSim

SCENE = load_scene()
CONFIG = SimConfig()
GRASPS = [(obj, grasp) for obj in SCENE.objects for grasp in obj.grasps]


def test_the_start_pose_is_the_scenes_and_points_forward():
    sim = ArmSim(SCENE)
    np.testing.assert_allclose(sim.state.gripper_pose.position, SCENE.start_pose.position, atol=1e-5)
    placement = sim.gripper_placement()
    np.testing.assert_allclose(placement.rotation[:, 0], [1.0, 0.0, 0.0], atol=1e-5)  # +x forward
    table = SCENE.table
    front_edge = table.pose.position[0] - table.size[0] / 2
    assert placement.translation[0] > front_edge and placement.translation[2] > table.pose.position[2] + 0.1


@pytest.mark.parametrize("obj,grasp", GRASPS, ids=grasp_ids(SCENE))
def test_every_keypoint_is_reachable_by_ik_within_the_grasp_tolerance(obj, grasp):
    sim = ArmSim(SCENE)
    q = sim.q
    for keypoint in grasp.keypoints:  # chained from the start configuration, as an operator would go
        sol = solve_pose(sim.model, sim.data, sim.gripper_frame, se3_of(keypoint.pose), q)
        assert sol.converged, (keypoint.label, sol.position_error, sol.angle_error)
        assert sol.position_error <= CONFIG.grasp_position_tol and sol.angle_error <= CONFIG.grasp_angle_tol
        angles = to_angles(sim.model, sol.q)
        bounded = bounded_mask()
        assert np.all(angles[bounded] >= lower_limits()[bounded]) and np.all(angles[bounded] <= upper_limits()[bounded])
        q = sol.q


def drive_to(sim: ArmSim, target: pin.SE3, seq: list[int], max_ticks: int = 1500) -> bool:
    """Servo with saturated straight-line twists (0.1 m/s, 0.5 rad/s), like the assistant."""
    for _ in range(max_ticks):
        here = sim.gripper_placement()
        ep = target.translation - here.translation
        ew = pin.log3(target.rotation @ here.rotation.T)
        if np.linalg.norm(ep) < 0.005 and np.linalg.norm(ew) < np.radians(3):
            return True
        v, w = 2.0 * ep, 2.0 * ew
        v *= min(1.0, 0.1 / max(np.linalg.norm(v), 1e-12))
        w *= min(1.0, 0.5 / max(np.linalg.norm(w), 1e-12))
        seq[0] += 1
        sim.step(RobotCommand(twist=tuple(np.concatenate([v, w])), stamp_ns=sim.time_ns, seq=seq[0]))
    return False


def test_driving_through_each_grasps_keypoints_from_the_start_pose_and_closing_grasps_it():
    sim = ArmSim(SCENE)
    seq = [0]
    for obj, grasp in GRASPS:
        sim.reset()
        for keypoint in grasp.keypoints:
            assert drive_to(sim, se3_of(keypoint.pose), seq), f"{obj.id}/{grasp.id} {keypoint.label}"
        seq[0] += 1
        events = sim.step(RobotCommand(gripper="close", stamp_ns=sim.time_ns, seq=seq[0])).events
        assert [(e.outcome, e.object, e.grasp) for e in events] == [("success", obj.id, grasp.id)]
        assert events[0].position_error < 0.006 and events[0].angle_error < np.radians(3.5)
        assert sim.state.held_object == obj.id
