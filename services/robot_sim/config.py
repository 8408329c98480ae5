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

__all__ = ["SimConfig", "WORKSPACE_MIN", "WORKSPACE_MAX", "WORKSPACE_RANGE"]

#: Default workspace box (m, base_link): every point of the arm and gripper stays inside it.
#: Measured with ``bench/robot_sim.py --extents`` over 480 in-process trials (objects A-D x
#: alphas 0, 0.25, 0.5, 0.99 x operator seeds 0-9 x the three conditions, ~305,000 ticks),
#: the body points spanned x 0.045 .. 0.851, y -0.615 .. 0.445, z 0.740 .. 1.367. The box
#: leaves 14-25 cm around that: x from -0.10 (behind the shoulder, which itself never comes
#: behind x = 0.03) to 1.10 (over the table, whose far edge is 1.15); y +-0.80 (the table is
#: +-0.60 wide; the elbow swings out to -0.615 for the bottle D); z 0.40 .. 1.60, so nothing
#: goes below 0.40 m even beside the table (the attack of issue 9 reached z = 0.24).
WORKSPACE_MIN: tuple[float, float, float] = (-0.10, -0.80, 0.40)
WORKSPACE_MAX: tuple[float, float, float] = (1.10, 0.80, 1.60)
#: Each coordinate of the workspace box must lie in this range (m): the Fetch arm reaches
#: about 1.1 m from its shoulder, so a box beyond +-2.5 m is a typo.
WORKSPACE_RANGE = (-2.5, 2.5)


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
    #: Lockstep mode: advance one tick only when the command answering the last state arrived,
    #: never without it. Off: real time at ``rate_hz`` with the latest command.
    lockstep: bool = False
    #: Wall-clock wait (s) for the answering command in lockstep before publishing the same state
    #: again (a new seq; the orchestrator makes that a rig fault during a trial). 2 s is hundreds
    #: of times a healthy tick even on a loaded machine, so it fires only when a node is missing
    #: or hung, never because the machine is busy (a spurious fault would only cost a rerun).
    lockstep_timeout_s: float = 2.0
    #: The fastest gripper motion (m/s, norm of the linear part) robot_sim ever produces. A
    #: faster command is scaled down as a whole (direction kept) and counted, not refused, and
    #: the arm's real motion is held to it too (after IK and between ticks). 0.18 m/s is just
    #: above the fastest the rig asks for: the modal gamepad gives 0.10 m/s per axis (0.173 m/s
    #: with three axes at once) and the arbiter's assistance 0.10 m/s, and a blend of the two
    #: is never faster than the faster of them.
    max_linear_speed: float = 0.18
    #: Likewise for the angular part (rad/s): 0.5 rad/s per axis on the gamepad (0.866 rad/s
    #: with three), 0.5 rad/s from the assistance.
    max_angular_speed: float = 0.9
    #: No point of the arm or gripper (services/robot_sim/body.py) may come closer than this
    #: (m) to the table: the table's solid, grown by the margin on every side and on top, is
    #: forbidden. 1 cm keeps the default scene's lowest grasp (A's front grasp, palm 2 cm above
    #: the top) free, and stands in for the links' thickness, which the points do not model.
    table_margin: float = 0.01
    #: The workspace box (m, base_link) every point of the arm and gripper must stay inside;
    #: motion is cut at its faces. See WORKSPACE_MIN/WORKSPACE_MAX for how it was chosen.
    workspace_min: tuple[float, float, float] = WORKSPACE_MIN
    workspace_max: tuple[float, float, float] = WORKSPACE_MAX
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
        "table_margin": (0.0, 0.2),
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
        self._check_workspace()
        return self

    def _check_workspace(self) -> None:
        lo, hi = WORKSPACE_RANGE
        boxes = {}
        for name in ("workspace_min", "workspace_max"):
            value = getattr(self, name)
            vec = tuple(value) if isinstance(value, (tuple, list)) else ()
            if len(vec) != 3 or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and lo <= v <= hi
                for v in vec
            ):
                raise ValueError(f"{name}: {value!r} is not 3 numbers (x, y, z) each in [{lo}, {hi}] m")
            boxes[name] = tuple(float(v) for v in vec)
            object.__setattr__(self, name, boxes[name])  # a TOML list becomes a tuple of floats
        if not all(a < b for a, b in zip(boxes["workspace_min"], boxes["workspace_max"])):
            raise ValueError(
                f"workspace_max: {boxes['workspace_max']} must exceed workspace_min "
                f"{boxes['workspace_min']} in every coordinate"
            )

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
