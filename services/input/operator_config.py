"""Parameters of the simulated operator, each with the reason for its default.

Times are message time (the RobotState stamps), so a lockstep run behaves the same however
fast it goes. Rewards are normalized by the best action's reward at each decision (see
``beta``), which keeps the operator equally decisive at 30 cm and at 1 cm from its target.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from common.config import check_ranges
from common.geometry import DEFAULT_W_ROT
from common.keypoints import DEFAULT_BYPASS_RADIUS

__all__ = ["OperatorConfig", "DEFAULT_HANDOVER"]

#: Probability, per decision, of letting go of the stick while the arm's own motion heads
#: toward the operator's target, by visualization condition. Once let go, the operator keeps
#: its hands off with probability ``handover_persistence`` (0.9) per decision while the
#: assistance keeps working, so while it works the share of decisions without input settles
#: at p / (p + 1 - persistence): 0.33, 0.41 and 0.67 for these defaults, ordered and scaled
#: like the paper's acceptance of assistance (No Visualization 32.7 %, Goal 38.8 %,
#: Goal+Trajectory 58.2 % of a successful grasp's trajectory without user input). The measured
#: acceptance is lower, since there is no assistance to accept before a goal is inferred.
#: Calibrate against the study's measures before reading numbers off a simulation.
DEFAULT_HANDOVER: dict[str, float] = {"none": 0.05, "goal": 0.07, "goal+trajectory": 0.2}
CONDITIONS = ("none", "goal", "goal+trajectory")


@dataclass(frozen=True)
class OperatorConfig:
    """How the simulated person behaves.

    Decisions:
      ``decision_period_s`` (0.15 s): a new action is chosen this often and held in between;
        people adjust a joystick a few times a second.
      ``reaction_delay_s`` (0.2 s): each decision sees the arm as it was this long ago
        (visuo-motor reaction time).
      ``beta`` (8.0): Boltzmann rationality, p(u) ~ exp(beta * R(u) / R_best). R(u) is the
        decrease of pose_distance to the next keypoint after holding u for a decision period;
        dividing by the best action's R makes beta scale-free: an action half as good as the
        best is exp(-4) = 1/55 times as likely as the best.
      ``switch_cost`` (0.3): penalty, in the same normalized units, on actions of the other
        mode, so the operator does not dither between modes.
      ``mode_switch_s`` (0.1 s): time a mode switch takes (pressing the button); the press
        is one active tick with zero twist, then no input until this has passed.
    Speeds: ``linear_speed`` (0.10 m/s) and ``angular_speed`` (0.5 rad/s) of a full
      deflection: the action set U's speeds. ``w_rot`` (common.geometry.DEFAULT_W_ROT): the
      distance's metres per radian.
    Precision ("fine speed"): a person slows down near the target. An action along an axis
      with remaining error e moves at min(1, |e| / (speed * ``fine_horizon_s``)) of full
      speed, but at least ``fine_min_fraction``: ``fine_horizon_s`` (0.5 s) is how far ahead
      the person starts slowing, ``fine_min_fraction`` (0.15) the gentlest stick deflection
      (above the 5 % inference threshold, so it still counts as an action).
    Keypoints: an intermediate keypoint counts as reached within ``waypoint_tolerance_m``
      (0.025 m) and ``waypoint_tolerance_rad`` (0.2 rad, 11.5 deg), or as passed once the arm
      lies beyond it on the demonstrated line to the next keypoint, within ``bypass_radius_m``
      (common.keypoints, 0.03 m: the assistant's rule too); the operator closes the
      gripper within ``grasp_tolerance_m`` (0.01 m) and ``grasp_tolerance_rad`` (8 deg) of
      the grasp pose, tighter than robot_sim's success check (2 cm, 15 deg) as a careful
      person would aim. ``confirm_s`` (0.5 s): after closing, how long it waits to see the
      object held before reopening and trying again.
    Hand-over: ``handover_probability`` (DEFAULT_HANDOVER) per condition of letting go, and
      ``handover_persistence`` (0.9) of staying hands-off, per decision; the arm counts as
      heading to the target when its applied twist would cover at least
      ``handover_min_progress`` (0.3) of a full-speed action's progress toward it, and is
      moving on its own when the applied twist differs from the operator's own command by
      more than ``assist_threshold`` (0.25) of the speed limits on some axis.
    """

    decision_period_s: float = 0.15
    reaction_delay_s: float = 0.2
    beta: float = 8.0
    switch_cost: float = 0.3
    mode_switch_s: float = 0.1
    linear_speed: float = 0.10
    angular_speed: float = 0.5
    w_rot: float = DEFAULT_W_ROT
    fine_horizon_s: float = 0.5
    fine_min_fraction: float = 0.15
    waypoint_tolerance_m: float = 0.025
    waypoint_tolerance_rad: float = 0.2
    bypass_radius_m: float = DEFAULT_BYPASS_RADIUS
    grasp_tolerance_m: float = 0.01
    grasp_tolerance_rad: float = math.radians(8.0)
    confirm_s: float = 0.5
    handover_probability: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_HANDOVER))
    handover_persistence: float = 0.9
    handover_min_progress: float = 0.3
    assist_threshold: float = 0.25

    def __post_init__(self) -> None:
        ranges = {
            "decision_period_s": (0.01, 5.0), "reaction_delay_s": (0.0, 5.0), "beta": (0.0, 1000.0),
            "switch_cost": (0.0, 10.0), "mode_switch_s": (0.0, 5.0), "linear_speed": (1e-4, 10.0),
            "angular_speed": (1e-4, 10.0), "w_rot": (0.0, 10.0), "fine_horizon_s": (0.01, 10.0),
            "fine_min_fraction": (0.05, 1.0), "waypoint_tolerance_m": (1e-4, 1.0),
            "waypoint_tolerance_rad": (1e-4, math.pi), "bypass_radius_m": (0.0, 1.0), "grasp_tolerance_m": (1e-4, 1.0),
            "grasp_tolerance_rad": (1e-4, math.pi), "confirm_s": (0.0, 10.0),
            "handover_persistence": (0.0, 1.0), "handover_min_progress": (0.0, 1.0), "assist_threshold": (0.0, 2.0),
        }
        check_ranges(self, ranges)
        for cond, p in self.handover_probability.items():
            if cond not in CONDITIONS:
                raise ValueError(f"handover_probability: condition {cond!r} is not one of {', '.join(CONDITIONS)}")
            if not (isinstance(p, (int, float)) and 0.0 <= p < 1.0):
                raise ValueError(f"handover_probability[{cond!r}]: {p} is outside [0, 1)")

    def handover(self, condition: str) -> float:
        """Hand-over probability for ``condition`` (0 for a condition not listed)."""
        return self.handover_probability.get(condition, 0.0)
