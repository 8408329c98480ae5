"""Two goal predictors other shared-control systems use, for comparison with the HMM
(bench/inference_quality.py). Both see only the gripper poses of a trajectory; both work on
V_g(s) = min over goal g's grasps x of dist(s, x) (pose distance to the goal's nearest grasp,
``goal_distances``), vectorized over the trajectory.

- Nearest object: the goal whose nearest grasp is closest. As a belief, probability
  1 - epsilon on it and epsilon split over the others (a constant confidence; the bench
  fits epsilon as the share of calibration time the nearest goal was wrong, its maximum
  likelihood value).
- Max-ent over goals with a hard min over grasps (Dragan & Srinivasa 2013, "A policy-blending
  formalism for shared control"; ada_assistance_policy's goal predictor): with the cost of a
  path its length, P(g | xi_0..t) ~ P(g) exp(-beta (C(xi) + V_g(s_t))) / exp(-beta V_g(s_0)).
  C(xi) is the same for every goal, so P(g | xi) ~ P(g) exp(-beta (V_g(s_t) - V_g(s_0))):
  a goal gains as the gripper gets closer to it than it started. Uniform prior; beta (1/m)
  fitted on calibration trajectories.
"""

from __future__ import annotations

import numpy as np

from common.geometry import DEFAULT_W_ROT, pose_distance
from common.messages import Scene

__all__ = ["goal_distances", "nearest_probabilities", "maxent_probabilities"]


def goal_distances(scene: Scene, p: np.ndarray, q: np.ndarray, w_rot: float = DEFAULT_W_ROT) -> np.ndarray:
    """V_g(s_t) for poses ``p`` (T, 3), ``q`` (T, 4) and every goal g of ``scene``: (T, G)."""
    columns = []
    for obj in scene.objects:
        gp = np.array([g.keypoints[-1].pose.position for g in obj.grasps], float)
        gq = np.array([g.keypoints[-1].pose.orientation for g in obj.grasps], float)
        d = pose_distance(p[:, None], q[:, None], gp[None], gq[None], w_rot)  # (T, grasps)
        columns.append(d.min(axis=1))
    return np.stack(columns, axis=1)


def nearest_probabilities(v: np.ndarray, epsilon: float) -> np.ndarray:
    """(T, G) beliefs of the nearest-object rule from V (T, G), see the module docstring."""
    if not 0.0 < epsilon < 1.0:
        raise ValueError(f"epsilon: {epsilon} is outside (0, 1)")
    n_goals = v.shape[1]
    probs = np.full(v.shape, epsilon / max(n_goals - 1, 1))
    probs[np.arange(len(v)), np.argmin(v, axis=1)] = 1.0 - epsilon if n_goals > 1 else 1.0
    return probs


def maxent_probabilities(v: np.ndarray, beta: float) -> np.ndarray:
    """(T, G) max-ent goal posteriors from V (T, G) with V[0] the start, uniform prior."""
    if not (np.isfinite(beta) and beta >= 0.0):
        raise ValueError(f"beta: {beta} must be finite and >= 0")
    z = -beta * (v - v[:1])
    z -= z.max(axis=1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=1, keepdims=True)
