"""The linear blend equals the paper's formula at the study's alphas, and bad alphas, twists
and configuration values fail naming what is wrong."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.arbiter.blend import blend
from services.arbiter.config import ArbiterConfig

STUDY_ALPHAS = [0.0, 0.25, 0.5, 0.99]


@pytest.mark.parametrize("alpha", STUDY_ALPHAS)
def test_blend_is_alpha_u_r_plus_one_minus_alpha_u_h(alpha):
    rng = np.random.default_rng(int(alpha * 100))
    for _ in range(50):
        u_r, u_h = rng.uniform(-0.5, 0.5, 6), rng.uniform(-0.5, 0.5, 6)
        u = blend(u_r, u_h, alpha)
        for i in range(6):
            assert u[i] == pytest.approx(alpha * u_r[i] + (1 - alpha) * u_h[i], abs=1e-15)


def test_blend_endpoints_and_the_slowdown_of_opposite_commands():
    u_r = np.array([0.1, 0, 0, 0, 0, 0.5])
    assert np.array_equal(blend(u_r, -u_r, 0.0), -u_r)
    assert np.array_equal(blend(u_r, -u_r, 1.0), u_r)
    # The paper's remark: opposite commands at alpha 0.5 cancel, and no user input at 0.5 halves u_r.
    assert np.array_equal(blend(u_r, -u_r, 0.5), np.zeros(6))
    assert np.array_equal(blend(u_r, np.zeros(6), 0.5), u_r / 2)


@pytest.mark.parametrize("alpha", [-0.01, 1.01, math.nan, math.inf, "0.5"])
def test_blend_rejects_alpha_outside_0_1(alpha):
    with pytest.raises(ValueError, match=r"alpha.*\[0, 1\]"):
        blend(np.zeros(6), np.zeros(6), alpha)


@pytest.mark.parametrize("bad", [np.zeros(5), np.array([0, 0, math.nan, 0, 0, 0]), np.full(6, math.inf)])
def test_blend_rejects_twists_it_cannot_blend(bad):
    with pytest.raises(ValueError, match="u_r"):
        blend(bad, np.zeros(6), 0.5)
    with pytest.raises(ValueError, match="u_h"):
        blend(np.zeros(6), bad, 0.5)


def test_config_defaults_are_the_documented_ones():
    c = ArbiterConfig()
    assert (c.alpha, c.threshold, c.literal_blend, c.lockstep) == (0.0, 0.5, False, False)
    assert (c.linear_speed, c.angular_speed, c.dt) == (0.10, 0.50, 0.01)
    assert (c.keypoint_position_tol, c.keypoint_angle_tol) == (0.02, pytest.approx(math.radians(10)))
    assert (c.belief_timeout_s, c.user_timeout_s, c.lockstep_timeout_s, c.w_rot) == (0.2, 0.2, 0.2, 0.1)


@pytest.mark.parametrize(
    "field, value, allowed",
    [
        ("alpha", 1.5, "[0, 1]"),
        ("alpha", -0.1, "[0, 1]"),
        ("alpha", math.nan, "[0, 1]"),
        ("threshold", 1.0, "[0, 1)"),
        ("threshold", -0.5, "[0, 1)"),
        ("linear_speed", 0.0, "(0, 10]"),
        ("angular_speed", 11.0, "(0, 10]"),
        ("dt", 0.0, "[1e-6, 1]"),
        ("keypoint_position_tol", -1.0, "[1e-6, 1]"),
        ("keypoint_angle_tol", 4.0, "[1e-6, pi]"),
        ("w_rot", -0.1, "[0, 10]"),
        ("belief_timeout_s", 0.0, "[1e-6, 60]"),
        ("user_timeout_s", math.inf, "[1e-6, 60]"),
        ("lockstep_timeout_s", -1.0, "[1e-6, 60]"),
        ("literal_blend", 1, "true or false"),
        ("lockstep", "yes", "true or false"),
    ],
)
def test_bad_config_names_the_field_and_its_range(field, value, allowed):
    with pytest.raises(ValueError) as exc:
        ArbiterConfig(**{field: value})
    assert str(exc.value).startswith(field + ":")
    assert allowed in str(exc.value)
