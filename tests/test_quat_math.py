"""common.quat_math (scalar, for the assistant's hot path) against common.geometry (numpy, the
reference): the same numbers for products, exponentials, logarithms, angles, straight-line
twists and expected distances, on random poses including near-identity and half turns."""

from __future__ import annotations

import numpy as np
import pytest

from common import quat_math as qm
from common.geometry import pose_distance, quat_angle, quat_exp, quat_log, quat_mul, tau
from services.arbiter.assist import straight_line_twist

RNG = np.random.default_rng(7)


def unit_quats(n: int) -> np.ndarray:
    q = RNG.normal(size=(n, 4))
    q[: n // 4, :3] *= 1e-9  # near identity: the small-angle branches
    q[n // 4: n // 2, 3] *= 1e-9  # near a half turn: w ~ 0, either sign
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_product_exp_log_and_angle_match_geometry():
    a, b = unit_quats(500), unit_quats(500)
    for x, y in zip(a, b):
        assert qm.mul(tuple(x), tuple(y)) == pytest.approx(quat_mul(x, y), abs=1e-14)
        assert qm.angle(tuple(x)) == pytest.approx(float(quat_angle(np.array([0, 0, 0, 1.0]), x)), abs=1e-12)
        assert qm.log(tuple(x)) == pytest.approx(quat_log(x), abs=1e-9)
    for w in RNG.normal(size=(500, 3)) * np.array([[1.0], [1e-10]]).repeat(250, axis=0):
        assert qm.exp_rotvec(tuple(w), 0.01) == pytest.approx(quat_exp(w * 0.01), abs=1e-15)


def test_straight_line_matches_the_assistants_numpy_twist():
    for _ in range(300):
        p, kp = RNG.uniform(-1, 1, 3), RNG.uniform(-1, 1, 3) * RNG.choice([1.0, 1e-4])
        q, kq = unit_quats(2)
        r = qm.mul(tuple(kq), qm.conj(tuple(q)))
        got = qm.straight_line(tuple(p), tuple(p + kp), r, 0.01, 0.1, 0.5)
        assert got == pytest.approx(straight_line_twist(p, q, p + kp, kq, 0.01, 0.1, 0.5), abs=1e-12)


def test_expected_distance_is_the_weighted_pose_distance_after_tau():
    for _ in range(300):
        p, q = RNG.uniform(-1, 1, 3), unit_quats(1)[0]
        u = np.concatenate([RNG.uniform(-0.1, 0.1, 3), RNG.uniform(-0.5, 0.5, 3)])
        kps, kqs = RNG.uniform(-1, 1, (3, 3)), unit_quats(3)
        w = RNG.dirichlet(np.ones(3))
        got = qm.expected_distance(tuple(p), tuple(q), tuple(u), qm.exp_rotvec(tuple(u[3:]), 0.01),
                                   [tuple(k) for k in kps], [qm.conj(tuple(k)) for k in kqs], list(w), 0.01, 0.2)
        p1, q1 = tau(p, q, u, 0.01)
        want = sum(wk * float(pose_distance(p1, q1, kp, kq, 0.2)) for wk, kp, kq in zip(w, kps, kqs))
        assert got == pytest.approx(want, abs=1e-12)
