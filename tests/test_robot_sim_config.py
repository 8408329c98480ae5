"""SimConfig: documented defaults, errors that name the field, TOML file and flags."""

from __future__ import annotations

import argparse
import math

import pytest

from services.robot_sim.__main__ import add_args, config_from_args
from services.robot_sim.config import SimConfig


def test_defaults_are_the_documented_ones():
    c = SimConfig()
    assert (c.rate_hz, c.command_timeout_s, c.grasp_position_tol) == (100.0, 0.1, 0.02)
    assert c.grasp_angle_tol == pytest.approx(math.radians(15)) and c.lockstep is False
    assert (c.dt_ns, c.command_timeout_ns) == (10_000_000, 100_000_000)
    assert (c.max_linear_speed, c.max_angular_speed, c.table_margin) == (0.18, 0.9, 0.01)
    assert (c.workspace_min, c.workspace_max) == ((-0.10, -0.80, 0.40), (1.10, 0.80, 1.60))


@pytest.mark.parametrize(
    "field,value",
    [
        ("rate_hz", 0.0),
        ("rate_hz", math.nan),
        ("command_timeout_s", -0.1),
        ("grasp_position_tol", 1.0),
        ("grasp_angle_tol", 4.0),
        ("torso_height", 0.5),
        ("lockstep_timeout_s", 0.0),
        ("max_linear_speed", math.inf),
        ("ik_damping", 0.0),
        ("ik_posture_gain", -1.0),
        ("lockstep", "yes"),
        ("rate_hz", True),
        ("max_angular_speed", 0.0),
        ("table_margin", -0.01),
        ("table_margin", 0.5),
        ("workspace_min", (0.0, 0.0)),
        ("workspace_min", (0.0, 0.0, math.nan)),
        ("workspace_min", "abc"),
        ("workspace_max", (0.0, 0.0, 3.0)),
        ("workspace_max", (0.0, 0.0, True)),
        ("workspace_max", (-0.5, 0.0, 1.0)),
    ],
)
def test_a_bad_value_raises_naming_the_field_and_its_range(field, value):
    with pytest.raises(ValueError, match=f"^{field}: "):
        SimConfig(**{field: value})


def test_a_bad_range_names_the_allowed_range():
    with pytest.raises(ValueError, match=r"^table_margin: .*\[0.0, 0.2\]"):
        SimConfig(table_margin=1.0)
    with pytest.raises(ValueError, match=r"^workspace_min: .* each in \[-2.5, 2.5\] m"):
        SimConfig(workspace_min=(0.0, 0.0, 9.0))
    with pytest.raises(ValueError, match="^workspace_max: .* must exceed workspace_min"):
        SimConfig(workspace_min=(0.0, 0.0, 1.0), workspace_max=(1.0, 1.0, 1.0))


def test_toml_file_then_flags(tmp_path):
    path = tmp_path / "sim.toml"
    path.write_text("rate_hz = 50.0\nlockstep = true\ngrasp_position_tol = 0.03\nworkspace_min = [0, -0.5, 0.5]\n")
    parser = argparse.ArgumentParser()
    add_args(parser)
    args = parser.parse_args(
        [
            "--sim-config",
            str(path),
            "--rate",
            "200",
            "--grasp-angle-tol-deg",
            "10",
            "--torso-height",
            "0.3",
            "--command-timeout",
            "0.2",
        ]
    )
    c = config_from_args(args)
    assert (c.rate_hz, c.lockstep, c.grasp_position_tol, c.torso_height, c.command_timeout_s) == (
        200.0,
        True,
        0.03,
        0.3,
        0.2,
    )
    assert c.grasp_angle_tol == pytest.approx(math.radians(10))
    assert c.workspace_min == (0.0, -0.5, 0.5) and isinstance(c.workspace_min, tuple)  # a TOML list, as floats
    assert config_from_args(parser.parse_args([])) == SimConfig()


def test_an_unknown_or_bad_field_in_the_file_is_named(tmp_path):
    path = tmp_path / "sim.toml"
    path.write_text("rate = 50.0\n")
    with pytest.raises(ValueError, match="^rate: not a robot_sim setting"):
        SimConfig.from_toml(path)
    path.write_text("rate_hz = -5.0\n")
    with pytest.raises(ValueError, match="^rate_hz: "):
        SimConfig.from_toml(path)
