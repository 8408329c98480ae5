"""Progress along a demonstrated grasp trajectory: reached, bypassed, never backwards."""

from __future__ import annotations

import numpy as np
import pytest

from common.keypoints import advance, bypassed

# approach, pre-grasp, grasp along +x; identity orientation.
KP = np.array([[0.60, 0.0, 0.8], [0.69, 0.0, 0.8], [0.75, 0.0, 0.8]])
KQ = np.tile([0.0, 0.0, 0.0, 1.0], (3, 1))
Q = np.array([0.0, 0.0, 0.0, 1.0])


def at(x, y=0.0, z=0.8):
    return np.array([x, y, z])


@pytest.mark.parametrize(
    "p,index",
    [
        (at(0.40), 0),  # before the approach keypoint: head for it
        (at(0.61), 1),  # within tolerance of the approach keypoint
        (at(0.65), 1),  # on the line past the approach keypoint: bypassed
        (at(0.65, y=0.02), 1),  # past it, 2 cm off the line: still bypassed
        (at(0.65, y=0.05), 0),  # past it along x but 5 cm off the line: go back to it
        (at(0.73), 2),  # past the pre-grasp too: the grasp is next
        (at(0.80), 2),  # beyond the grasp: the grasp stays the target
    ],
)
def test_next_keypoint(p, index):
    assert advance(p, Q, KP, KQ, 0, 0.02, np.radians(10)) == index


def test_progress_never_goes_back():
    assert advance(at(0.40), Q, KP, KQ, 2, 0.02, np.radians(10)) == 2


def test_within_position_but_wrong_orientation_is_not_reached():
    turned = np.array([0.0, 0.0, np.sin(0.3), np.cos(0.3)])  # 34 degrees of yaw
    p = at(0.595, y=0.035)  # 0.6 cm short and 3.5 cm off the line: neither within nor bypassed
    assert advance(p, turned, KP, KQ, 0, 0.02, np.radians(10)) == 0
    assert advance(at(0.605), turned, KP, KQ, 0, 0.02, np.radians(10)) == 1  # bypassed by position


def test_coincident_keypoints_count_as_bypassed():
    same = np.array([KP[0], KP[0], KP[2]])
    assert bypassed(at(0.2), same, 0, 0.03)
