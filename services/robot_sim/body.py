"""The points that stand for the arm and the gripper, for the simulator's table and workspace
limits and for anything that needs the Fetch gripper's shape (e.g. ghost grippers in AR).

Two parts, both in ``base_link``:

- **Arm**: points along the centre line of each moving segment between consecutive link
  origins, from ``shoulder_lift_link`` to ``gripper_link`` (``CHAIN_LINKS``), at most
  ``SEGMENT_SPACING`` apart, both ends included. The torso and shoulder-pan origins do not
  move (the pan turns about its own origin), so the arm's points start at the shoulder lift.
- **Gripper**: the corners of ``GRIPPER_SHAPE``, a simple Fetch gripper made of boxes in
  ``gripper_link``'s frame (``gripper_link`` is the tool point between the fingertips, +x out
  of the palm, the fingers closing along y; ``wrist_roll_link`` is 0.16645 m behind it along
  -x): a palm box and two fingers. A box is inside a convex region (the workspace box, the
  half-space above the table) exactly when its eight corners are, which is why corners stand
  for the gripper. The limits use the open gripper: the corners of the open fingers enclose the
  closed ones (their convex hull contains them), so the check holds at any aperture.

The links' own thickness (Fetch's links are ~6-7 cm across) is not modelled: the table margin
is the allowance for it. A held object is not part of the body.

``body_points`` works from the simulator's link origins; ``state_body_points`` from a
RobotState's ``link_poses``, so a viewer or a test computes the very same points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from common.messages import RobotState
from services.robot_sim.model import ARM_JOINTS, GRIPPER_OPEN_APERTURE, GRIPPER_XYZ

__all__ = [
    "Box",
    "CHAIN_LINKS",
    "SEGMENT_SPACING",
    "PALM",
    "FINGER_LENGTH_X",
    "FINGER_HALF_HEIGHT",
    "FINGER_THICKNESS",
    "gripper_boxes",
    "GRIPPER_SHAPE",
    "GRIPPER_CORNERS",
    "ARM_WEIGHTS",
    "ARM_POINT_COUNT",
    "BODY_POINT_COUNT",
    "arm_points",
    "gripper_points",
    "body_points",
    "state_body_points",
    "quat_to_matrix",
]


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in ``gripper_link``'s frame: ``center`` and full ``size`` (m), as a
    Marker-like cube is drawn (pose = gripper pose * center, scale = size)."""

    name: str
    center: tuple[float, float, float]
    size: tuple[float, float, float]

    @property
    def lo(self) -> np.ndarray:
        return np.array(self.center) - 0.5 * np.array(self.size)

    @property
    def hi(self) -> np.ndarray:
        return np.array(self.center) + 0.5 * np.array(self.size)

    def corners(self) -> np.ndarray:
        """(8, 3) corners in gripper_link's frame."""
        lo, hi = self.lo, self.hi
        return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def _box(name: str, lo: Sequence[float], hi: Sequence[float]) -> Box:
    c = tuple(0.5 * (a + b) for a, b in zip(lo, hi))
    s = tuple(b - a for a, b in zip(lo, hi))
    return Box(name, c, s)  # type: ignore[arg-type]


#: The palm (the gripper's body between the wrist flange and the finger roots), in
#: gripper_link: x -0.13 .. -0.05 m (it starts 3.6 cm in front of wrist_roll_link at -0.16645),
#: y +-0.06 m, z +-0.03 m.
PALM = _box("palm", (-0.13, -0.06, -0.03), (-0.05, 0.06, 0.03))
#: Each finger runs from the palm's front face to 2 cm past the tool point: x -0.05 .. +0.02 m.
FINGER_LENGTH_X = (-0.05, 0.02)
#: ...is 2.4 cm tall (z +-0.012 m)...
FINGER_HALF_HEIGHT = 0.012
#: ...and 1 cm thick: its inner face is at y = +-aperture / 2 (+-0.05 m open), its outer face
#: 1 cm further out (+-0.06 m open, flush with the palm's sides).
FINGER_THICKNESS = 0.01


def gripper_boxes(aperture: float = GRIPPER_OPEN_APERTURE) -> tuple[Box, Box, Box]:
    """Palm, left finger (+y) and right finger (-y) for an opening of ``aperture`` (m, clipped
    to 0 .. GRIPPER_OPEN_APERTURE)."""
    half = 0.5 * min(max(float(aperture), 0.0), GRIPPER_OPEN_APERTURE)
    x0, x1 = FINGER_LENGTH_X
    h = FINGER_HALF_HEIGHT
    left = _box("finger_left", (x0, half, -h), (x1, half + FINGER_THICKNESS, h))
    right = _box("finger_right", (x0, -half - FINGER_THICKNESS, -h), (x1, -half, h))
    return (PALM, left, right)


#: The open Fetch gripper as boxes in gripper_link's frame: palm, left finger, right finger.
GRIPPER_SHAPE: tuple[Box, ...] = gripper_boxes()
#: (24, 3) corners of GRIPPER_SHAPE in gripper_link's frame: the gripper's points.
GRIPPER_CORNERS: np.ndarray = np.concatenate([b.corners() for b in GRIPPER_SHAPE])
GRIPPER_CORNERS.setflags(write=False)

#: Link origins bounding the arm's moving segments, shoulder to tool.
CHAIN_LINKS: tuple[str, ...] = tuple(j.link for j in ARM_JOINTS[1:]) + ("gripper_link",)
#: Largest gap (m) between two neighbouring points on a segment.
SEGMENT_SPACING = 0.05


def _arm_weights() -> np.ndarray:
    """(P, len(CHAIN_LINKS)) interpolation weights: points = weights @ origins."""
    lengths = [math.dist((0, 0, 0), j.xyz) for j in ARM_JOINTS[2:]] + [math.dist((0, 0, 0), GRIPPER_XYZ)]
    rows = []
    for i, length in enumerate(lengths):
        n = max(1, math.ceil(length / SEGMENT_SPACING - 1e-9))
        for k in range(n):
            t = k / n
            row = np.zeros(len(CHAIN_LINKS))
            row[i], row[i + 1] = 1.0 - t, t
            rows.append(row)
    last = np.zeros(len(CHAIN_LINKS))
    last[-1] = 1.0
    rows.append(last)
    return np.array(rows)


#: Fixed by the model's segment lengths: the arm's points as weights of the chain origins.
ARM_WEIGHTS: np.ndarray = _arm_weights()
ARM_WEIGHTS.setflags(write=False)
ARM_POINT_COUNT = ARM_WEIGHTS.shape[0]


def arm_points(origins: np.ndarray) -> np.ndarray:
    """(ARM_POINT_COUNT, 3) points on the arm from the (7, 3) origins of CHAIN_LINKS."""
    return ARM_WEIGHTS @ origins


def gripper_points(rotation: np.ndarray, translation: np.ndarray, corners: np.ndarray = GRIPPER_CORNERS) -> np.ndarray:
    """(24, 3) gripper corners in base_link for gripper_link at (``rotation``, ``translation``)."""
    return corners @ rotation.T + translation


def _body_matrix() -> np.ndarray:
    """(P, 7 + 3): body points = this @ [origins; rotation.T], arm rows then gripper rows."""
    n = len(CHAIN_LINKS)
    gripper = np.zeros((len(GRIPPER_CORNERS), n + 3))
    gripper[:, n - 1] = 1.0  # + gripper_link's origin
    gripper[:, n:] = GRIPPER_CORNERS  # + R @ corner, as rows: corner @ R.T
    arm = np.concatenate([ARM_WEIGHTS, np.zeros((ARM_POINT_COUNT, 3))], axis=1)
    return np.concatenate([arm, gripper])


_BODY_MATRIX = _body_matrix()
#: Number of body points: ARM_POINT_COUNT arm points, then the 24 gripper corners.
BODY_POINT_COUNT = _BODY_MATRIX.shape[0]


def body_points(origins: np.ndarray, gripper_rotation: np.ndarray) -> np.ndarray:
    """Arm points then gripper corners, (BODY_POINT_COUNT, 3), from the (7, 3) origins of
    CHAIN_LINKS (the last is gripper_link's) and gripper_link's rotation in base_link. One
    matrix product (the simulator computes it every tick)."""
    return _BODY_MATRIX @ np.concatenate((origins, gripper_rotation.T))


def quat_to_matrix(q: Sequence[float]) -> np.ndarray:
    """Rotation matrix of a quaternion (x, y, z, w); normalised first."""
    x, y, z, w = (float(v) for v in q)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def state_body_points(state: RobotState) -> np.ndarray:
    """body_points of a RobotState, from its ``link_poses`` (which must name CHAIN_LINKS) and
    its ``gripper_pose``."""
    by_name = {lp.name: lp.pose for lp in state.link_poses}
    origins = np.array([by_name[name].position for name in CHAIN_LINKS], dtype=float)
    origins[-1] = state.gripper_pose.position
    return body_points(origins, quat_to_matrix(state.gripper_pose.orientation))
