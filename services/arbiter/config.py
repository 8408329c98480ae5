"""The arbiter's settings: the arbitration factor, when assistance engages, the assistive
controller's speeds and look-ahead, keypoint tolerances, staleness limits and lockstep.

Every default is documented where it is defined; a bad value raises ValueError naming the
field and its allowed range, so a typo in a flag fails at start rather than mid-study.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from common.config import check_bool, check_range
from common.geometry import DEFAULT_W_ROT
from common.keypoints import DEFAULT_BYPASS_RADIUS

__all__ = ["ArbiterConfig"]


@dataclass(frozen=True)
class ArbiterConfig:
    """Settings of the assistive controller, the blend and the arbiter node."""

    #: Arbitration factor of u* = alpha u_r + (1 - alpha) u_h, in [0, 1]. 0 is pure
    #: teleoperation; the study's levels are 0, 0.25, 0.5 and 0.99 (set per round at run time).
    alpha: float = 0.0
    #: A goal whose probability exceeds this is the target of assistance (paper: 50 %). In
    #: [0, 1); at 0.5 or above at most one goal can qualify.
    threshold: float = 0.5
    #: With no inferred goal: False lets the user's command pass through unblended (the
    #: brief's default, so the arm does not slow down while the assistant has nothing to
    #: offer); True is the paper's literal u* = (1 - alpha) u_h with u_r = 0.
    literal_blend: bool = False
    #: Speed limits (m/s, rad/s): those of the action set U, the saturation of the straight-line
    #: candidates of u_r, and the clip of every twist the arbiter sends.
    linear_speed: float = 0.10
    angular_speed: float = 0.50
    #: Look-ahead (s) of tau(s, u) when u_r is chosen: one robot_sim tick at 100 Hz, so the
    #: straight-line candidate reaches a keypoint closer than one step exactly, not past it.
    dt: float = 0.01
    #: A keypoint counts as reached within this position (m) and angle (rad) of gripper_link.
    #: 2 cm / 10 deg: inside what the simulator's grasp check accepts at the final keypoint,
    #: and many control steps (1 mm, 0.3 deg at full speed) wide so a keypoint is never skipped.
    keypoint_position_tol: float = 0.02
    keypoint_angle_tol: float = math.radians(10.0)
    #: A keypoint the operator led the gripper past counts as passed: the gripper lies beyond it
    #: along the segment to the next keypoint and within this distance (m) of that segment's
    #: line. 3 cm: on the demonstrated approach line, not merely somewhere near the object.
    keypoint_bypass_radius: float = DEFAULT_BYPASS_RADIUS
    #: Metres per radian in dist(a, b) (common.geometry.DEFAULT_W_ROT, shared with inference).
    w_rot: float = DEFAULT_W_ROT
    #: A belief older than this (message time, s, against the RobotState being answered) is
    #: stale: the arbiter falls back to pure teleoperation. 0.2 s is 20 ticks at 100 Hz.
    belief_timeout_s: float = 0.2
    #: A user command older than this (message time, s) is stale: u_h = 0, no gripper request.
    #: Stops the arm when the input source dies instead of repeating its last twist.
    user_timeout_s: float = 0.2
    #: Lockstep: answer state k only once a UserCommand and a Belief for k are held (or
    #: ``lockstep_timeout_s`` of wall time passes). False: answer every new state or command.
    lockstep: bool = False
    #: Wall-clock wait (s) for the answers to state k in lockstep mode before going ahead.
    lockstep_timeout_s: float = 0.2

    def __post_init__(self) -> None:
        check_range("alpha", self.alpha, 0.0, 1.0, allowed="[0, 1]")
        check_range("threshold", self.threshold, 0.0, math.nextafter(1.0, 0.0), allowed="[0, 1)")
        check_range("linear_speed", self.linear_speed, 1e-9, 10.0, allowed="(0, 10] m/s")
        check_range("angular_speed", self.angular_speed, 1e-9, 10.0, allowed="(0, 10] rad/s")
        check_range("dt", self.dt, 1e-6, 1.0, allowed="[1e-6, 1] s")
        check_range("keypoint_position_tol", self.keypoint_position_tol, 1e-6, 1.0, allowed="[1e-6, 1] m")
        check_range("keypoint_angle_tol", self.keypoint_angle_tol, 1e-6, math.pi, allowed="[1e-6, pi] rad")
        check_range("keypoint_bypass_radius", self.keypoint_bypass_radius, 0.0, 1.0, allowed="[0, 1] m")
        check_range("w_rot", self.w_rot, 0.0, 10.0, allowed="[0, 10] m/rad")
        check_range("belief_timeout_s", self.belief_timeout_s, 1e-6, 60.0, allowed="[1e-6, 60] s")
        check_range("user_timeout_s", self.user_timeout_s, 1e-6, 60.0, allowed="[1e-6, 60] s")
        check_range("lockstep_timeout_s", self.lockstep_timeout_s, 1e-6, 60.0, allowed="[1e-6, 60] s")
        for name in ("literal_blend", "lockstep"):
            check_bool(name, getattr(self, name))
