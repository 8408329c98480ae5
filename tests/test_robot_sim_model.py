"""The Fetch arm model: forward kinematics against hand computation from the kinematic table."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from services.robot_sim.model import ARM_JOINTS, ARM_LINKS, DEFAULT_TORSO_HEIGHT, fetch_model, from_angles, to_angles

GRIPPER = "gripper_link"


def fk(model: pin.Model, angles: list[float], frame: str = GRIPPER) -> pin.SE3:
    data = model.createData()
    pin.framesForwardKinematics(model, data, from_angles(model, np.array(angles, float)))
    return pin.SE3(data.oMf[model.getFrameId(frame)])


def test_model_has_the_seven_arm_joints_in_order_with_the_tables_limits():
    model = fetch_model()
    assert list(model.names)[1:] == [
        "shoulder_pan_joint",
        "shoulder_lift_joint",
        "upperarm_roll_joint",
        "elbow_flex_joint",
        "forearm_roll_joint",
        "wrist_flex_joint",
        "wrist_roll_joint",
    ]
    assert (model.nq, model.nv) == (10, 7)  # three continuous joints stored as (cos, sin)
    np.testing.assert_allclose(model.velocityLimit, [1.256, 1.454, 1.571, 1.521, 1.571, 2.268, 2.268])
    assert model.lowerPositionLimit[0] == -1.6056 and model.upperPositionLimit[1] == 1.518
    for name in ("base_link", *ARM_LINKS):
        assert model.existFrame(name), name


def test_forward_kinematics_at_zero_matches_the_table_by_hand():
    h = 0.2
    # At q = 0 every rotation is the identity, so gripper_link sits at the sum of the xyz offsets
    # of torso_lift (with the torso height added), shoulder_pan ... wrist_roll, and gripper_axis.
    x = -0.086875 + 0.119525 + 0.117 + 0.219 + 0.133 + 0.197 + 0.1245 + 0.1385 + 0.16645
    y = 0.0
    z = 0.37743 + h + 0.34858 + 0.06
    assert x == pytest.approx(1.1281) and z == pytest.approx(0.98601)
    pose = fk(fetch_model(h), [0.0] * 7)
    np.testing.assert_allclose(pose.translation, [x, y, z], atol=1e-12)
    np.testing.assert_allclose(pose.rotation, np.eye(3), atol=1e-12)


def test_forward_kinematics_of_links_at_zero_by_hand():
    model = fetch_model(0.0)
    elbow = fk(model, [0.0] * 7, "elbow_flex_link").translation
    # torso x + shoulder_pan x + shoulder_lift x + upperarm_roll x + elbow_flex x
    np.testing.assert_allclose(
        elbow, [-0.086875 + 0.119525 + 0.117 + 0.219 + 0.133, 0.0, 0.37743 + 0.34858 + 0.06], atol=1e-12
    )


def test_forward_kinematics_with_pan_and_elbow_bent_by_hand():
    h = DEFAULT_TORSO_HEIGHT
    # shoulder_pan +90 deg turns the arm to +y; elbow_flex +90 deg (about y) then points the
    # forearm straight down (a positive rotation about y takes x to -z).
    pose = fk(fetch_model(h), [math.pi / 2, 0.0, 0.0, math.pi / 2, 0.0, 0.0, 0.0])
    pan_axis_x = -0.086875 + 0.119525
    upper = 0.117 + 0.219 + 0.133  # shoulder_pan -> elbow_flex, along the turned arm
    forearm = 0.197 + 0.1245 + 0.1385 + 0.16645  # elbow_flex -> gripper_link, downwards
    z_elbow = 0.37743 + h + 0.34858 + 0.06
    np.testing.assert_allclose(pose.translation, [pan_axis_x, upper, z_elbow - forearm], atol=1e-12)
    # gripper +x points down, gripper +y points to -x of base_link (pan turned y to -x).
    np.testing.assert_allclose(pose.rotation[:, 0], [0.0, 0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(pose.rotation[:, 1], [-1.0, 0.0, 0.0], atol=1e-12)


def test_continuous_joints_round_trip_through_cos_sin():
    model = fetch_model()
    angles = np.array([0.3, -0.2, 3.0, 1.0, -2.5, 0.4, -3.1])
    q = from_angles(model, angles)
    np.testing.assert_allclose(to_angles(model, q), angles, atol=1e-12)
    np.testing.assert_allclose(q[2:4], [math.cos(3.0), math.sin(3.0)])
    # a roll of 2*pi + 0.1 comes back as 0.1: atan2(sin, cos)
    wrapped = to_angles(model, from_angles(model, [0, 0, 2 * math.pi + 0.1, 0, 0, 0, 0]))
    assert wrapped[2] == pytest.approx(0.1)


@pytest.mark.parametrize("height", [-0.01, 0.39, float("nan")])
def test_torso_height_outside_its_travel_is_refused(height):
    with pytest.raises(ValueError, match="torso_height"):
        fetch_model(height)


def test_joint_table_matches_model_order():
    assert [j.name for j in ARM_JOINTS] == list(fetch_model().names)[1:]
