"""robot_sim settings: one frozen dataclass, every default documented where it is defined.

Bad values raise ValueError naming the field and its allowed range, at construction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import msgspec

from common.config import check_bool, check_ranges
from services.robot_sim.model import DEFAULT_TORSO_HEIGHT, TORSO_RANGE

__all__ = ["SimConfig"]


@dataclass(frozen=True)
class SimConfig:
    """How the simulated arm runs."""

    #: Simulator tick rate (Hz). 100 Hz is the Fetch arm controller's rate and the rig's clock;
    #: one tick is the 10 ms budget the bench measures against.
    rate_hz: float = 100.0
    #: A command older than this much message time (s) is replaced by zero velocity, so the arm
    #: stops when the arbiter falls silent. 0.1 s is ten ticks: a few lost packets are bridged,
    #: a dead arbiter is not.
    command_timeout_s: float = 0.1
    #: Closing within this distance (m) of a grasp keypoint grasps the object. With Fetch's
    #: 10 cm finger opening, 2 cm off the demonstrated grasp still closes around the object.
    grasp_position_tol: float = 0.02
    #: ...and within this angle (rad) of its orientation. 15 degrees.
    grasp_angle_tol: float = math.radians(15.0)
    #: Fixed torso lift (m), within the torso's 0 .. 0.38615 m travel; see model.py for why.
    torso_height: float = DEFAULT_TORSO_HEIGHT
    #: Lockstep mode: advance one tick only when the command answering the last state arrived
    #: (or ``lockstep_timeout_s`` passed). Off: real time at ``rate_hz`` with the latest command.
    lockstep: bool = False
    #: Wall-clock wait (s) for the answering command in lockstep before stepping without one.
    #: 0.5 s is far above a healthy pipeline's few milliseconds, so it only fires when a node
    #: is missing, and the run still creeps forward instead of hanging.
    lockstep_timeout_s: float = 0.5
    #: Commands faster than this (m/s, norm of the linear part) are rejected, not scaled: no
    #: operator or assistant of this rig asks for more than ~0.1 m/s, so 1 m/s means a bug.
    max_linear_speed: float = 1.0
    #: Likewise for the angular part (rad/s); the rig's modal controller uses 0.5 rad/s.
    max_angular_speed: float = 3.0
    #: Damped least squares: the damping lambda (m or rad) reached at a singularity.
    ik_damping: float = 0.05
    #: Damping starts when the Jacobian's smallest singular value drops below this. In the
    #: default scene's workspace it stays around 0.1-0.2, so tracking there is undamped.
    ik_singular_threshold: float = 0.05
    #: Null-space drift of the bounded joints toward mid-range while the gripper moves (1/s;
    #: 0 disables). At 0.5 a joint at its limit is pulled back at up to half its half-range per
    #: second, without moving the gripper (see ik.limited_joint_velocity).
    ik_posture_gain: float = 0.5

    _RANGES = {
        "rate_hz": (1.0, 10_000.0),
        "command_timeout_s": (0.0, 60.0),
        "grasp_position_tol": (0.0, 0.5),
        "grasp_angle_tol": (0.0, math.pi),
        "torso_height": TORSO_RANGE,
        "lockstep_timeout_s": (0.001, 60.0),
        "max_linear_speed": (0.001, 10.0),
        "max_angular_speed": (0.001, 30.0),
        "ik_damping": (1e-6, 1.0),
        "ik_singular_threshold": (1e-6, 1.0),
        "ik_posture_gain": (0.0, 10.0),
    }

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> "SimConfig":
        """Raise ValueError naming the first field outside its allowed range."""
        check_bool("lockstep", self.lockstep)
        check_ranges(self, self._RANGES)
        return self

    @classmethod
    def from_toml(cls, path: str | Path) -> "SimConfig":
        """Settings from a TOML file of SimConfig fields (any subset; the rest keep defaults)."""
        try:
            data = msgspec.toml.decode(Path(path).read_bytes())
        except (OSError, msgspec.DecodeError) as exc:
            raise ValueError(f"sim config: cannot read {path}: {exc}") from exc
        return cls().with_overrides(**data)

    def with_overrides(self, **values: Any) -> "SimConfig":
        """A copy with the given fields replaced; None values are skipped (unset flags)."""
        names = {f.name for f in fields(self)}
        for name in values:
            if name not in names:
                raise ValueError(f"{name}: not a robot_sim setting (allowed: {', '.join(sorted(names))})")
        return replace(self, **{k: v for k, v in values.items() if v is not None})

    @property
    def dt_ns(self) -> int:
        """One tick of message time (ns)."""
        return round(1e9 / self.rate_hz)

    @property
    def command_timeout_ns(self) -> int:
        return round(self.command_timeout_s * 1e9)
