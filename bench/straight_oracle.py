"""The straight-line operator's own model as a goal estimator: the reference row of the straight
family (bench/inference_quality.py), as bench/operator_oracle.py is the operator family's.

``services.inference.approach.noisy_approach`` aims every command at its grasp: the unit error
direction e (position in the translate phase, rotation vector in the rotate phase) plus
isotropic Gaussian noise of std sigma, normalized (a projected normal direction), or with
chance ``lapse`` a uniformly drawn unit action instead; the rotate phase comes first or last,
and a phase ends once its error is below the operator's threshold. The oracle knows every part
but the grasp, the operator kind (careful, typical, sloppy: sigma and lapse) and the phase
order, and sums over all three, each uniform as the family draws them (the grasp uniformly
within its object). A command a hypothesis cannot produce (a rotation in its translate phase,
any command after it would have stopped) gets ``IMPOSSIBLE``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from common.geometry import ActionSet, quat_conj, quat_log, quat_mul
from common.messages import Scene
from services.inference.approach import ModalOperator, grasp_poses

__all__ = ["projected_normal_log_density", "straight_oracle_probabilities"]

IMPOSSIBLE = 1e-6


def projected_normal_log_density(c: float, sigma: float) -> float:
    """log density (per steradian) of the direction of e + sigma n (n standard normal in 3-D,
    |e| = 1) at a unit direction u with u . e = c:
    (2 pi)^(-3/2) exp(-(1 - c^2) / (2 sigma^2)) [sqrt(2 pi) Phi(a) (1 + a^2) + a exp(-a^2 / 2)],
    a = c / sigma (the radial integral of the Gaussian along u, done in closed form)."""
    a = c / sigma
    phi_cdf = 0.5 * math.erfc(-a / math.sqrt(2.0))
    bracket = math.sqrt(2.0 * math.pi) * phi_cdf * (1.0 + a * a) + a * math.exp(-0.5 * a * a)
    return -1.5 * math.log(2.0 * math.pi) - (1.0 - c * c) / (2.0 * sigma * sigma) + math.log(max(bracket, 1e-300))


def _is_unit_action(twist: np.ndarray, units: np.ndarray) -> bool:
    return bool(np.any(np.all(np.abs(units - twist) < 1e-12, axis=1)))


def straight_oracle_probabilities(
    scene: Scene,
    p: np.ndarray,
    q: np.ndarray,
    twists: np.ndarray,
    kinds: tuple[tuple[str, float, float], ...],
    actions: ActionSet | None = None,
    dt: float = 0.02,
) -> np.ndarray:
    """(T, G) object probabilities after each command of one noisy straight approach: poses
    ``p`` (T, 3), ``q`` (T, 4) at which ``twists`` (T, 6) were sent every ``dt``; ``kinds``
    the (name, sigma, lapse) the family draws from."""
    actions = actions or ActionSet()
    units = actions.twists
    gp, gq = grasp_poses(scene)
    goal_of = np.array([g for g, obj in enumerate(scene.objects) for _ in obj.grasps])
    log_prior_grasp = np.array(
        [-math.log(len(scene.objects) * len(obj.grasps)) for obj in scene.objects for _ in obj.grasps]
    )
    hyps: list[list[Any]] = []  # (grasp, sigma, lapse, phases, log prior)
    for grasp in range(len(gp)):
        for _, sigma, lapse in kinds:
            for orient_first in (True, False):
                phases = ("rotate", "translate") if orient_first else ("translate", "rotate")
                hyps.append([grasp, sigma, lapse, phases, 0, log_prior_grasp[grasp] - math.log(2 * len(kinds))])
    aligned = ModalOperator().aligned_below
    ll = np.array([h[5] for h in hyps])
    out = np.empty((len(p), len(scene.objects)))
    for t in range(len(p)):
        twist = twists[t]
        lapse_only = _is_unit_action(twist, units)
        for i, h in enumerate(hyps):
            grasp, sigma, lapse, phases, phase = h[:5]
            error = None
            while phase < 2:  # the phase this operator is in here (a phase ends below its threshold)
                if phases[phase] == "translate":
                    error = gp[grasp] - p[t]
                    if np.linalg.norm(error) >= actions.linear_speed * dt:
                        break
                else:
                    error = quat_log(quat_mul(gq[grasp], quat_conj(q[t])))
                    if np.linalg.norm(error) >= max(aligned, actions.angular_speed * dt):
                        break
                phase += 1
            h[4] = phase
            if phase == 2:  # it would have stopped before this command
                ll[i] += math.log(IMPOSSIBLE)
            elif lapse_only:
                ll[i] += math.log(lapse / len(units)) if lapse > 0 else math.log(IMPOSSIBLE)
            else:
                part = twist[:3] if phases[phase] == "translate" else twist[3:]
                other = twist[3:] if phases[phase] == "translate" else twist[:3]
                if np.any(other != 0.0) or not np.any(part != 0.0):
                    ll[i] += math.log(IMPOSSIBLE)
                else:
                    assert error is not None  # phase < 2: the loop above set it
                    c = float(part @ error / (np.linalg.norm(part) * np.linalg.norm(error)))
                    ll[i] += math.log(1.0 - lapse) + projected_normal_log_density(min(max(c, -1.0), 1.0), sigma)
        z = np.exp(ll - ll.max())
        out[t] = np.bincount(goal_of[[h[0] for h in hyps]], weights=z, minlength=len(scene.objects)) / z.sum()
    return out
