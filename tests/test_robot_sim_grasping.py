"""Grasp detection: closing at a grasp keypoint grasps, elsewhere fails; held objects ride along."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from common.messages import RobotCommand
from common.scene import load_scene
from services.robot_sim.grasping import se3_of
from services.robot_sim.ik import solve_pose
from services.robot_sim.model import to_angles
from services.robot_sim.sim import ArmSim

SCENE = load_scene()
OBJECTS = {obj.id: obj for obj in SCENE.objects}


class Driver:
    """Places the arm by IK and sends numbered commands stamped with the current state."""

    def __init__(self) -> None:
        self.sim = ArmSim(SCENE)
        self.seq = 0

    def place(self, target: pin.SE3) -> None:
        sol = solve_pose(self.sim.model, self.sim.data, self.sim.gripper_frame, target, self.sim.q)
        assert sol.converged
        self.sim.set_joint_positions(to_angles(self.sim.model, sol.q))

    def send(self, twist=(0.0,) * 6, gripper: str = "none"):
        self.seq += 1
        return self.sim.step(RobotCommand(twist=tuple(twist), gripper=gripper, stamp_ns=self.sim.time_ns, seq=self.seq))


def grasp_pose(object_id: str, grasp_id: str) -> pin.SE3:
    grasp = next(g for g in OBJECTS[object_id].grasps if g.id == grasp_id)
    return se3_of(grasp.keypoints[-1].pose)


@pytest.fixture
def driver() -> Driver:
    return Driver()


def test_closing_at_a_grasp_keypoint_grasps_that_object(driver):
    driver.place(grasp_pose("A", "front"))
    result = driver.send(gripper="close")
    [event] = result.events
    assert (event.outcome, event.object, event.grasp) == ("success", "A", "front")
    assert event.position_error < 1e-3 and event.angle_error < 1e-3
    assert event.stamp_ns == result.state.stamp_ns and event.trial_id == 0
    assert result.state.held_object == "A"
    assert result.state.gripper_aperture == pytest.approx(0.08, abs=1e-4)  # the mug is 8 cm across the fingers


@pytest.mark.parametrize(
    "offset,rotation,success",
    [
        ((0.0, 0.015, 0.0), 0.0, True),  # inside 2 cm
        ((0.0, 0.0, -0.025), 0.0, False),  # 2.5 cm off
        ((0.0, 0.0, 0.0), math.radians(12), True),  # inside 15 degrees
        ((0.0, 0.0, 0.0), math.radians(20), False),  # 20 degrees off
    ],
)
def test_the_grasp_tolerances_are_2cm_and_15_degrees(driver, offset, rotation, success):
    target = grasp_pose("D", "front")
    driver.place(
        pin.SE3(target.rotation @ pin.exp3(np.array([rotation, 0.0, 0.0])), target.translation + np.array(offset))
    )
    [event] = driver.send(gripper="close").events
    assert event.outcome == ("success" if success else "failure")
    assert event.object == "D"
    assert event.position_error == pytest.approx(np.linalg.norm(offset), abs=1e-3)
    assert event.angle_error == pytest.approx(rotation, abs=1e-3)


def test_closing_elsewhere_fails_against_the_nearest_object(driver):
    [event] = driver.send(gripper="close").events  # at the start pose, in front of B and C
    assert event.outcome == "failure" and event.grasp is None
    assert event.object in {"B", "C"}
    assert event.position_error > 0.05
    state = driver.sim.state
    assert state.held_object is None and state.gripper_aperture == 0.0
    driver.send(gripper="open")  # closed on nothing: open before trying again
    driver.place(grasp_pose("A", "front") * pin.SE3(np.eye(3), np.array([-0.06, 0.0, 0.0])))  # A's pre-grasp
    [event] = driver.send(gripper="close").events
    assert (event.outcome, event.object) == ("failure", "A")
    assert event.position_error == pytest.approx(0.06, abs=1e-3)


def test_the_held_object_moves_with_the_gripper_and_stays_where_released(driver):
    driver.place(grasp_pose("D", "front"))
    driver.send(gripper="close")
    start = driver.sim.state
    start_obj = np.array(start.object_poses["D"].position)
    start_grip = np.array(start.gripper_pose.position)
    for _ in range(50):  # lift 5 cm while turning about z
        state = driver.send(twist=(0.0, 0.0, 0.1, 0.0, 0.0, 0.2)).state
    grip = np.array(state.gripper_pose.position)
    obj = np.array(state.object_poses["D"].position)
    assert grip[2] - start_grip[2] == pytest.approx(0.05, abs=1e-3)
    np.testing.assert_allclose(obj - start_obj, grip - start_grip, atol=1e-4)
    # rigidly attached: the object's pose in gripper_link has not changed
    in_gripper = [se3_of(s.gripper_pose).actInv(se3_of(s.object_poses["D"])) for s in (start, state)]
    assert in_gripper[0].isApprox(in_gripper[1], 1e-9)
    q_obj = state.object_poses["D"].orientation
    assert 2 * math.atan2(q_obj[2], q_obj[3]) == pytest.approx(0.1, abs=1e-3)  # turned 0.2 rad/s for 0.5 s
    assert state.object_poses["A"] == OBJECTS["A"].pose  # the others stay put
    [event] = driver.send(gripper="open").events
    assert (event.outcome, event.object) == ("release", "D")
    released = driver.sim.state.object_poses["D"]
    for _ in range(20):
        state = driver.send(twist=(0.0, 0.0, -0.1, 0, 0, 0)).state
    assert state.object_poses["D"] == released and state.held_object is None
    assert state.gripper_aperture == pytest.approx(0.10)


def test_closing_while_holding_or_opening_empty_reports_nothing(driver):
    assert driver.send(gripper="open").events == []
    driver.place(grasp_pose("A", "top"))
    assert [e.outcome for e in driver.send(gripper="close").events] == ["success"]
    assert driver.send(gripper="close").events == []
    assert driver.sim.state.held_object == "A"


def test_reset_puts_a_moved_object_back(driver):
    driver.place(grasp_pose("B", "left"))
    driver.send(gripper="close")
    for _ in range(30):
        driver.send(twist=(0.0, 0.0, 0.1, 0, 0, 0))
    assert driver.sim.state.object_poses["B"] != OBJECTS["B"].pose
    state = driver.sim.reset(3)
    assert state.object_poses["B"] == OBJECTS["B"].pose and state.held_object is None
    assert state.gripper_aperture == pytest.approx(0.10)


def test_a_released_object_is_grasped_where_it_now_is(driver):
    driver.place(grasp_pose("A", "front"))
    driver.send(gripper="close")
    for _ in range(40):  # carry the mug 4 cm left
        driver.send(twist=(0.0, 0.1, 0.0, 0, 0, 0))
    driver.send(gripper="open")
    carried = driver.sim.gripper_placement()
    for _ in range(20):  # back off 2 cm
        driver.send(twist=(-0.1, 0.0, 0.0, 0, 0, 0))
    [event] = driver.send(gripper="close").events  # not at the mug any more: 2 cm behind it
    assert event.outcome == "failure" and event.position_error == pytest.approx(0.02, abs=2e-3)
    driver.send(gripper="open")
    driver.place(carried)
    [event] = driver.send(gripper="close").events
    assert (event.outcome, event.object, event.grasp) == ("success", "A", "front")
    driver.send(gripper="open")
    driver.place(grasp_pose("A", "front"))  # the mug's old place is empty now
    [event] = driver.send(gripper="close").events
    assert (event.outcome, event.object) == ("failure", "A")
    assert event.position_error == pytest.approx(0.04, abs=2e-3)


def test_a_close_while_closed_is_not_a_new_attempt_and_open_reopens(driver):
    driver.place(grasp_pose("C", "front") * pin.SE3(np.eye(3), np.array([-0.05, 0.0, 0.0])))  # 5 cm short
    [first] = driver.send(gripper="close").events
    assert first.outcome == "failure" and driver.sim.state.gripper_aperture == 0.0
    assert driver.send(gripper="close").events == []  # closed on nothing: not a second attempt
    assert driver.sim.refused_closes == 1
    assert driver.send(gripper="open").events == [] and driver.sim.state.gripper_aperture == pytest.approx(0.10)
    [second] = driver.send(gripper="close").events  # reopened: a new attempt
    assert second.outcome == "failure"
    driver.send(gripper="open")
    driver.place(grasp_pose("C", "front"))
    assert [e.outcome for e in driver.send(gripper="close").events] == ["success"]
    assert driver.send(gripper="close").events == [] and driver.sim.refused_closes == 2  # holding: refused too
    assert driver.sim.state.held_object == "C"


def test_close_spam_with_a_new_seq_every_tick_is_one_attempt(driver):
    # issue 9: zero-twist closes with a new seq every tick made 21 failed grasps in 0.5 s
    events = [e for _ in range(50) for e in driver.send(gripper="close").events]
    assert [e.outcome for e in events] == ["failure"]
    assert driver.sim.refused_closes == 49 and driver.sim.state.gripper_aperture == 0.0
    driver.sim.reset(1)  # a reset opens the gripper: the next close is an attempt again
    assert [e.outcome for e in driver.send(gripper="close").events] == ["failure"]
    assert driver.sim.refused_closes == 49  # counted over the simulator's life, not per trial
