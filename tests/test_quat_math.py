"""common.quat_math (scalar, for the assistant's hot path) against common.geometry (numpy, the
reference): the same numbers for products, exponentials, logarithms, angles, straight-line
twists and expected distances, on random poses including near-identity and half turns."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common import quat_math as qm
from common.geometry import pose_distance, quat_angle, quat_exp, quat_log, quat_mul, tau
from services.arbiter.assist import straight_line_twist

RNG = np.random.default_rng(7)


def unit_quats(n: int) -> np.ndarray:
    q = RNG.normal(size=(n, 4))
    q[: n // 4, :3] *= 1e-9  # near identity: the small-angle branches
    q[n // 4 : n // 2, 3] *= 1e-9  # near a half turn: w ~ 0, either sign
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
        got = qm.expected_distance(
            tuple(p),
            tuple(q),
            tuple(u),
            qm.exp_rotvec(tuple(u[3:]), 0.01),
            [tuple(k) for k in kps],
            [qm.conj(tuple(k)) for k in kqs],
            list(w),
            0.01,
            0.2,
        )
        p1, q1 = tau(p, q, u, 0.01)
        want = sum(wk * float(pose_distance(p1, q1, kp, kq, 0.2)) for wk, kp, kq in zip(w, kps, kqs))
        assert got == pytest.approx(want, abs=1e-12)


def _libm_like_numpy() -> bool:
    """Whether numpy's float64 sin, cos, arctan2 and exp are the C library's here (x86-64
    without AVX-512: yes); elsewhere numpy may take its own SIMD versions, an ulp apart."""
    x, y = RNG.uniform(-4, 4, 4000), RNG.uniform(-4, 4, 4000)
    pairs = zip(x.tolist(), y.tolist())
    return all(
        a == math.sin(u) and b == math.cos(u) and c == math.atan2(v, u) and d == math.exp(u)
        for (u, v), a, b, c, d in zip(
            pairs, np.sin(x).tolist(), np.cos(x).tolist(), np.arctan2(y, x).tolist(), np.exp(x).tolist()
        )
    )


LIBM = _libm_like_numpy()


def same(got, want, transcendental: bool = True) -> bool:
    """Equal to the bit (to rounding when numpy's elementary functions are not the C library's)."""
    got, want = np.asarray(got, float), np.asarray(want, float)
    if LIBM or not transcendental:
        return np.array_equal(got, want)
    return np.allclose(got, want, rtol=1e-15, atol=1e-15)


def test_the_mirrors_compute_geometrys_numbers_to_the_bit():
    """mul_vec, dist3, angle_between, log, exp_rotvec, tau and pose_distance do geometry's numpy
    operations in their order: the simulated operator and the keypoint rule moved onto them
    without changing a decision."""
    a, b = unit_quats(400), unit_quats(400)
    for x, y in zip(a, b):
        tx, ty = tuple(x.tolist()), tuple(y.tolist())
        assert same(qm.mul_vec(tx, ty), quat_mul(x, y), transcendental=False)
        assert same(qm.angle_between(tx, ty), quat_angle(x, y))
        assert same(qm.log(tx), quat_log(x))
    for _ in range(400):
        p, kp = RNG.uniform(-1, 1, 3), RNG.uniform(-1, 1, 3)
        assert same(qm.dist3(tuple(p), tuple(kp)), np.linalg.norm(p - kp), transcendental=False)
        q, kq = unit_quats(2)
        twists = RNG.uniform(-0.5, 0.5, (12, 6)) * (RNG.random((12, 6)) < 0.5)  # some parts zero
        p1, q1 = tau(p, q, twists, 0.3)
        want = pose_distance(p1, q1, kp, kq, 0.1)
        for u, pu, qu, d in zip(twists, p1, q1, want):
            got_p, got_q = qm.tau(tuple(p), tuple(q), tuple(u), 0.3)
            assert same(got_p, pu, transcendental=False) and same(got_q, qu)
            assert same(qm.exp_rotvec(tuple(u[3:]), 0.3), quat_exp(u[3:] * 0.3))
            assert same(qm.pose_distance(got_p, got_q, tuple(kp), tuple(kq), 0.1), d)


@pytest.mark.parametrize("n", [0, 1, 3, 7, 8, 9, 12, 16, 17, 64, 127, 128, 129, 200, 1000])
def test_pairwise_sum_adds_in_numpys_order(n):
    for _ in range(50):
        x = RNG.normal(size=n) * RNG.uniform(0, 100, n)
        assert qm.pairwise_sum(x.tolist()) == float(x.sum())


def test_best_candidate_is_the_first_least_expected_distance():
    """The skipped candidates never matter: the index and E are those of the first minimum of
    expected_distance over all candidates, on the assistant's kind of candidate set (straight
    lines, then the unit actions, then standing still) near and far from the keypoints."""
    fixed = [
        tuple(u)
        for u in np.vstack([np.kron(np.eye(6), [[1.0], [-1.0]]) * np.repeat([0.1, 0.5], 3), np.zeros((1, 6))]).tolist()
    ]
    for _ in range(400):
        k = int(RNG.integers(1, 4))
        p, q = tuple(RNG.uniform(-1, 1, 3)), tuple(unit_quats(1)[0])
        kps = [tuple(p + RNG.normal(size=3) * RNG.choice([1e-4, 1e-3, 0.05, 0.5])) for _ in range(k)]
        kqs = [tuple(x) for x in unit_quats(k)]
        w = list(RNG.dirichlet(np.ones(k)))
        lines = [qm.straight_line(p, kp, qm.mul(kq, qm.conj(q)), 0.01, 0.1, 0.5) for kp, kq in zip(kps, kqs)]
        if RNG.random() < 0.5:  # other first candidates, so that unit actions win too
            lines = [tuple(RNG.uniform(-1, 1, 6) * np.repeat([0.1, 0.5], 3) * RNG.random()) for _ in lines]
        candidates = lines + fixed
        turns = [qm.exp_rotvec(u[3:], 0.01) for u in candidates]
        conjs = [qm.conj(kq) for kq in kqs]
        every = [qm.expected_distance(p, q, u, t, kps, conjs, w, 0.01, 0.1) for u, t in zip(candidates, turns)]
        first = every.index(min(every))
        now = sum(wk * (qm.dist3(kp, p) + 0.1 * qm.angle_between(q, kq)) for wk, kp, kq in zip(w, kps, kqs))
        reaches = [qm.reach(u, 0.01, 0.1) for u in candidates]
        assert qm.best_candidate(p, q, candidates, turns, reaches, kps, conjs, w, 0.01, 0.1, now) == (
            first,
            every[first],
        )
