"""The arm's start configuration: IK for the scene's start pose, chosen for comfort, cached.

A redundant arm reaches a pose in many ways; the one chosen should leave the operator room to
move. IK runs from a few deterministic seeds (two hand-picked "elbow out" postures of the Fetch,
mirror images of each other, then seeded random postures) and the solution kept is the one whose
bounded joints are farthest from their limits and whose Jacobian is farthest from singular.
The result depends only on the torso height and the pose, so it is computed once per pair.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pinocchio as pin

from common.messages import Pose
from services.robot_sim.grasping import se3_of
from services.robot_sim.ik import solve_pose
from services.robot_sim.model import bounded_mask, fetch_model, from_angles, lower_limits, to_angles, upper_limits

__all__ = ["start_configuration", "comfort"]

#: Elbow out to the robot's right, forearm turned back toward the table, wrist flexed.
_ELBOW_OUT = np.array([-0.8, 0.6, -1.7, -1.9, -0.5, 1.2, 1.5])
_MIRROR = np.array([-1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0])  # y -> -y: z and x rotations flip
_RANDOM_SEEDS = 16


def _seeds() -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    bounded, lo, hi = bounded_mask(), lower_limits(), upper_limits()
    seeds = [_ELBOW_OUT, _ELBOW_OUT * _MIRROR]
    for _ in range(_RANDOM_SEEDS):
        inside = rng.uniform(np.where(bounded, lo, 0.0), np.where(bounded, hi, 0.0)) * 0.8
        seeds.append(np.where(bounded, inside, rng.uniform(-np.pi, np.pi, 7)))
    return seeds


def comfort(model: pin.Model, data: pin.Data, frame_id: int, q: np.ndarray) -> float:
    """min(distance of the bounded joints to their limits (rad), 3 * smallest singular value of
    the gripper Jacobian): both in the 0.1-0.6 range for usable postures."""
    angles = to_angles(model, q)
    bounded = bounded_mask()
    margin = float(np.min(np.minimum(angles - lower_limits(), upper_limits() - angles)[bounded]))
    J = pin.computeFrameJacobian(model, data, q, frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    return min(margin, 3.0 * float(np.linalg.svd(J, compute_uv=False)[-1]))


@lru_cache(maxsize=16)
def _cached(torso_height: float, xyzquat: tuple[float, ...]) -> np.ndarray:
    model = fetch_model(torso_height)
    data = model.createData()
    frame_id = model.getFrameId("gripper_link")
    target = se3_of(Pose(xyzquat[:3], xyzquat[3:]))  # type: ignore[arg-type]
    best: tuple[float, np.ndarray] | None = None
    for seed in _seeds():
        sol = solve_pose(
            model,
            data,
            frame_id,
            target,
            from_angles(model, seed),
            max_iterations=300,
            position_tol=1e-6,
            angle_tol=1e-5,
        )
        if sol.converged:
            score = comfort(model, data, frame_id, sol.q)
            if best is None or score > best[0]:
                best = (score, sol.q)
    if best is None:
        raise ValueError(f"start_pose: {xyzquat} is not reachable with the torso at {torso_height} m")
    best[1].setflags(write=False)
    return best[1]


def start_configuration(torso_height: float, pose: Pose) -> np.ndarray:
    """The pinocchio configuration (nq) placing gripper_link at ``pose`` (read-only array)."""
    return _cached(float(torso_height), (*pose.position, *pose.orientation))
