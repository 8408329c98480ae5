"""The observation model (paper, "Determining Observation Probabilities").

Reward (Eq. 3): R_x(s, u) = dist(s, x) - dist(tau(s, u), x), how much closer one control period
of action u brings the gripper to grasp x, with dist and tau of ``common.geometry``.
Likelihood (Eq. 4 with a rationality beta): p(u | x) = exp(beta R_x(s, u)) / sum_u' exp(beta R_x(s, u')).
Adding a constant to all rewards of a state leaves its likelihood unchanged.

``rewards`` is the reference: a direct, vectorized transcription with ``pose_distance`` and
``tau``. ``services.inference.reward_model.RewardModel`` computes the same numbers (to
rounding; the tests compare them) for one fixed scene and action set, with everything that
does not depend on the gripper pose precomputed: that is what runs on every user command.
"""

from __future__ import annotations

import numpy as np

from common.geometry import DEFAULT_W_ROT, pose_distance, tau

__all__ = ["rewards", "boltzmann_log_likelihood", "boltzmann_likelihood", "evidence_weight"]


def rewards(
    p: np.ndarray,
    q: np.ndarray,
    grasp_p: np.ndarray,
    grasp_q: np.ndarray,
    twists: np.ndarray,
    dt: float,
    w_rot: float = DEFAULT_W_ROT,
) -> np.ndarray:
    """R_x(s, u) for the gripper pose s = (p, q), every grasp x (``grasp_p`` (N, 3), ``grasp_q``
    (N, 4)) and every action u (``twists`` (U, 6)): shape (N, U), metres."""
    here = pose_distance(p, q, grasp_p, grasp_q, w_rot)  # (N,)
    p_next, q_next = tau(p, q, twists, dt)  # (U, 3), (U, 4)
    there = pose_distance(p_next[None], q_next[None], grasp_p[:, None], grasp_q[:, None], w_rot)
    return here[:, None] - there


def _check(rewards_: np.ndarray, chosen: int, beta: float) -> np.ndarray:
    r = np.asarray(rewards_, dtype=float)
    if r.ndim != 2 or r.shape[1] == 0:
        raise ValueError(f"rewards: shape {r.shape}, expected (N, |U|)")
    if not np.all(np.isfinite(r)):
        raise ValueError("rewards: must be finite (got NaN or inf)")
    if not (isinstance(chosen, (int, np.integer)) and 0 <= chosen < r.shape[1]):
        raise ValueError(f"chosen: {chosen!r} is not an action index in [0, {r.shape[1]})")
    if not (np.isfinite(beta) and beta >= 0.0):
        raise ValueError(f"beta: {beta} must be finite and >= 0")
    return r


def boltzmann_log_likelihood(rewards: np.ndarray, chosen: int, beta: float) -> np.ndarray:
    """log p(u = chosen | x) for every state x, from ``rewards`` (N, |U|): shape (N,).
    Computed as beta R - logsumexp(beta R) with the row maximum taken out, so it never
    overflows whatever beta is."""
    z = _check(rewards, chosen, beta) * beta
    top = z.max(axis=1)
    lse = top + np.log(np.exp(z - top[:, None]).sum(axis=1))
    return z[:, chosen] - lse


def boltzmann_likelihood(rewards: np.ndarray, chosen: int, beta: float) -> np.ndarray:
    """p(u = chosen | x) for every state x (Eq. 4 with beta), from ``rewards`` (N, |U|): (N,)."""
    return np.exp(boltzmann_log_likelihood(rewards, chosen, beta))


def evidence_weight(steps: float, held: float, ramp: float, hold: float, new: bool) -> float:
    """The exponent of one command's likelihood: ``steps`` nominal steps of an action held for
    ``held`` steps before it (``new``: it differs from the previous command's). With ``ramp``
    (steps) > 0 the action's first ``ramp`` steps share one choice's weight, 1, and every step
    after them weighs ``hold``; with ramp 0 a new action's command weighs ``steps`` and a
    repeat ``hold * steps`` (InferenceConfig.hold_weight, evidence_ramp_s)."""
    if ramp <= 0.0:
        return steps if new else steps * hold
    full = min(steps, max(0.0, ramp - held))
    return full / ramp + (steps - full) * hold
