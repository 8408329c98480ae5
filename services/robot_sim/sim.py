"""The simulator's pure core: the kinematic Fetch arm stepped one tick at a time.

``ArmSim.step(command)`` turns the commanded gripper twist into joint velocities (damped least
squares, velocity and position limits, see ik.py), integrates them with pinocchio over one
tick, applies the gripper request, and returns the new RobotState with any GraspEvents. No
I/O and no wall clock: the same commands give the same states, which is what lockstep runs and
tests rely on.

Message time: the simulator is the rig's clock. Tick k has stamp ``k * dt_ns``. The clock never
goes back, not even on reset: a reset takes one tick, so a command answering a state from
before the reset is recognisably older than it and is ignored. Tick 0 (stamp 0) is never
published, because a Publisher fills a zero stamp with wall time: construction performs the
first reset, so the first state is tick 1.

Which commands move the arm (checked in this order). robot_sim is the rig's last line of
defence, so these hold whatever the sender:

- None, or a command stamped before the last reset: no command, the arm holds still.
- stale: stamped earlier than ``command_timeout_s`` of message time before the current state
  (a command stamped with the state it answers is fresh; counted in ``stale_ticks``), or
  stamped after the current state (not a sim time at all, e.g. a wall-clock stamp a Publisher
  filled in; counted in ``clock_mismatch_ticks``): the arm holds still.
- rejected: any non-finite twist component or an unknown gripper request: counted once per
  command object in ``rejected_commands``, the arm holds still.
- too fast: a twist whose linear part is faster than ``max_linear_speed`` or whose angular part
  is faster than ``max_angular_speed`` is scaled down as a whole (direction kept) until both
  fit, counted once per command object in ``speed_clipped_commands``, and followed.
- otherwise the twist is followed as far as the limits allow, and the gripper request (an
  edge) is applied once per command (seq, stamp, request), however often it is stepped.

The limits of the motion actually made (each tick, after IK):

- speed: the applied twist ``J @ dq`` is within both speed limits, and so is the real motion of
  gripper_link between two ticks (distance and rotation angle over ``dt``, which second-order
  effects of a turning arm could push past ``J @ dq``); ``dq`` is scaled down if not (counted
  in ``speed_scaled_ticks``).
- table and workspace: no point of the arm or gripper (body.py) enters the table's solid
  grown by ``table_margin`` or leaves the box ``workspace_min .. workspace_max`` (limits.py).
  A step that would is first slid along the boundary (the linear velocity loses its
  component into it at each point that would cross, allowing half the gap a tick, so the
  gripper settles ~20 um above the margin; IK solved again), else cut to the largest fraction
  of it that stays out (bisection; every candidate is checked, so the guarantee needs no
  monotonicity), else the arm holds; counted in ``motion_clipped_ticks``. If the arm is
  already in violation (after ``set_joint_positions``, or a scene whose start pose is), a step
  is allowed only if no point goes deeper.
- joint limits: positions and velocities (ik.py).

Grasping (grasping.py): a ``close`` while the gripper is already closed is not a new attempt
(counted in ``refused_closes``); ``open`` reopens it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import pinocchio as pin

from common.messages import GraspEvent, LinkPose, RobotCommand, RobotState, Scene
from services.robot_sim.body import ARM_POINT_COUNT, CHAIN_LINKS, body_points
from services.robot_sim.config import SimConfig
from services.robot_sim.grasping import Gripper, pose_of
from services.robot_sim.ik import clamp_configuration, limited_joint_velocity
from services.robot_sim.limits import BodyLimits, within_speed_limits
from services.robot_sim.model import ARM_JOINTS, ARM_LINKS, fetch_model, from_angles, to_angles
from services.robot_sim.start import start_configuration

__all__ = ["ArmSim", "StepResult"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_GRIPPER_REQUESTS = ("open", "close", "none")
#: What _accept returns for a command that does not move the arm: no twist, no request.
_HOLD = ((0.0,) * 6, "none", 0)
#: Bisection steps when a step must be cut at a boundary: the step is kept to 1/1024 of itself
#: (under 2 um at the default speed limit).
_BISECTIONS = 10
#: Sliding: a point may close this fraction of its gap to a boundary in one step (first
#: order), so the gripper comes down onto the table ever slower instead of stopping short...
_SLIDE_APPROACH = 0.5
#: ...and a point at the boundary moves off it at this speed (m/s): together, a gripper pressed
#: onto the table hovers 2 * 1e-3 * dt = 20 um above the margin, room enough for the
#: second-order motion and IK tracking error (~1e-7 m a tick) of an arm turning as it slides.
_SLIDE_CLEARANCE = 1e-3
#: Speed checks on the integrated motion scale a step below the limit by this factor.
_SPEED_BACKOFF = 1.0 - 1e-6


@dataclass(frozen=True)
class StepResult:
    """One tick's outcome: the new state and the grasp events it produced."""

    state: RobotState
    events: list[GraspEvent]


class _Candidate:
    """A configuration one step could reach, with what the limits need to judge it: gripper_link's
    position and rotation, the body points (body.py) and their depths into the forbidden regions
    (limits.py), and gripper_link's travel (m) and rotation (rad) from the current configuration.
    (A plain class with slots: one is made per candidate, several a tick.)"""

    __slots__ = ("dq", "q", "position", "rotation", "points", "depths", "distance", "angle")

    def __init__(
        self,
        dq: np.ndarray,
        q: np.ndarray,
        position: np.ndarray,
        rotation: np.ndarray,
        points: np.ndarray,
        depths: np.ndarray,
        distance: float,
        angle: float,
    ) -> None:
        self.dq, self.q, self.position, self.rotation = dq, q, position, rotation
        self.points, self.depths, self.distance, self.angle = points, depths, distance, angle


class ArmSim:
    """The simulated arm, gripper and objects of one scene."""

    def __init__(self, scene: Scene, config: SimConfig | None = None) -> None:
        self.scene = scene
        self.config = config or SimConfig()
        self.model = fetch_model(self.config.torso_height)
        self.data = self.model.createData()
        self.gripper_frame = self.model.getFrameId("gripper_link")
        self._chain_frames = [self.model.getFrameId(name) for name in CHAIN_LINKS]
        # pinocchio hands out references into self.data's storage: the placements (and their
        # translation and rotation arrays) below always show the latest forward kinematics, so
        # a tick reads them without looking the frames up again. (Copy what must be kept.)
        oMf = self.data.oMf
        self._gripper_placement = oMf[self.gripper_frame]
        self._gripper_rotation = self._gripper_placement.rotation
        self._chain_translations = [oMf[f].translation for f in self._chain_frames]
        # ARM_LINKS: the torso first (fixed to the base: its pose is the same every tick), the
        # gripper last (its pose is also the state's gripper_pose).
        assert ARM_LINKS[0] == "torso_lift_link" and ARM_LINKS[-1] == "gripper_link"
        self._moving_links = [(name, oMf[self.model.getFrameId(name)]) for name in ARM_LINKS[1:]]
        self.limits = BodyLimits(
            scene.table, self.config.table_margin, self.config.workspace_min, self.config.workspace_max
        )
        self.dt_ns = self.config.dt_ns
        self.dt = self.dt_ns / 1e9
        self._max_v, self._max_w = self.config.max_linear_speed, self.config.max_angular_speed
        self._max_step, self._max_turn = self._max_v * self.dt, self._max_w * self.dt
        self.q_start = start_configuration(self.config.torso_height, scene.start_pose)
        self.gripper = Gripper(scene, self.config.grasp_position_tol, self.config.grasp_angle_tol)
        self.tick = 0
        self.trial_id = 0
        self.rejected_commands = 0  # distinct commands refused (non-finite or unknown gripper request)
        self.speed_clipped_commands = 0  # distinct commands whose twist was scaled into the speed limits
        self.speed_scaled_ticks = 0  # ticks whose motion was scaled down after IK to the speed limits
        self.motion_clipped_ticks = 0  # ticks whose motion was slid or cut at the table or workspace
        self.stale_ticks = 0  # ticks that had a command but it was stale
        self.clock_mismatch_ticks = 0  # ticks whose command was stamped ahead of sim time
        self._last_rejected: object | None = None
        self._last_clipped: object | None = None
        self._last_gripper_key: tuple[int, int, str] | None = None
        self._reset_ns = 0
        self._q = np.array(self.q_start)
        self._dq = np.zeros(self.model.nv)
        self._applied = np.zeros(6)
        self._command_seq = 0
        self._state: RobotState | None = None
        self._position = np.zeros(3)  # gripper_link now (copies, for the motion checks)
        self._rotation = np.eye(3)
        self._zero_depths = np.zeros(len(body_points(np.zeros((len(CHAIN_LINKS), 3)), np.eye(3))))
        self._zero_depths.setflags(write=False)
        self._depths = self._zero_depths  # body points' depths now: no step may increase any of them
        self._points = np.zeros((len(self._zero_depths), 3))
        self._evaluated: _Candidate | None = None  # the candidate self.data holds
        self._angles_of: np.ndarray | None = None  # the configuration self._angles_now is of
        self._angles_now = np.zeros(len(ARM_JOINTS))
        pin.framesForwardKinematics(self.model, self.data, self.q_start)  # the torso is where it always is
        self._torso_pose = LinkPose(ARM_LINKS[0], pose_of(self.data.oMf[self.model.getFrameId(ARM_LINKS[0])]))
        self.reset(0)
        #: How deep the start configuration is in the table or outside the workspace (m; 0 for
        #: a scene whose start pose respects the limits, as the default scene's does).
        self.start_depth = float(self._depths.max(initial=0.0))

    # --- clock ---
    @property
    def time_ns(self) -> int:
        """Message time of the current state (ns)."""
        return self.tick * self.dt_ns

    @property
    def state(self) -> RobotState:
        """The latest state."""
        assert self._state is not None
        return self._state

    @property
    def q(self) -> np.ndarray:
        """The current pinocchio configuration (nq = 10), a copy."""
        return self._q.copy()

    @property
    def refused_closes(self) -> int:
        """Close requests refused because the gripper was already closed (see grasping.py)."""
        return self.gripper.refused_closes

    @property
    def body_points(self) -> np.ndarray:
        """The arm's and gripper's points (body.py) at the current configuration, a copy."""
        return self._points.copy()

    def counters(self) -> dict[str, int]:
        """Every count of stale, rejected, clipped or refused input, by name."""
        return {
            name: int(getattr(self, name))
            for name in (
                "rejected_commands",
                "speed_clipped_commands",
                "speed_scaled_ticks",
                "motion_clipped_ticks",
                "refused_closes",
                "stale_ticks",
                "clock_mismatch_ticks",
            )
        }

    # --- lifecycle ---
    def reset(self, trial_id: int = 0) -> RobotState:
        """Arm at its start pose, objects back, gripper open; takes one tick of message time."""
        self.tick += 1
        self.trial_id = int(trial_id)
        self._reset_ns = self.time_ns
        self._q = np.array(self.q_start)
        self._dq = np.zeros(self.model.nv)
        self._applied = np.zeros(6)
        self._command_seq = 0
        self.gripper.reset()
        self._place()
        self._state = self._make_state()
        return self._state

    def set_joint_positions(self, angles: np.ndarray) -> RobotState:
        """Place the arm at 7 joint angles (clipped into the position limits), without a tick.
        For tests and tools that need the arm somewhere other than the start pose. The table
        and workspace are not checked here; from a configuration that violates them, the arm
        may only make steps that take no point deeper."""
        self._q = clamp_configuration(self.model, from_angles(self.model, np.asarray(angles, float)))
        self._dq = np.zeros(self.model.nv)
        self._applied = np.zeros(6)
        self.gripper.follow(self._place())  # a held object comes along
        self._state = self._make_state()
        return self._state

    # --- one tick ---
    def step(self, command: RobotCommand | None) -> StepResult:
        """Advance one tick with ``command`` (see the module docstring for which commands move
        the arm) and return the new state and the grasp events of this tick."""
        twist, request, seq = self._accept(command)
        if not (any(twist) and self._move(np.array(twist))):
            self._dq = np.zeros(self.model.nv)
            self._applied = np.zeros(6)
            pin.framesForwardKinematics(self.model, self.data, self._q)
        self._command_seq = seq
        self.tick += 1
        gripper_pose = self._gripper_placement
        events: list[GraspEvent] = []
        if request in ("open", "close"):
            events = self.gripper.request(request, gripper_pose, self.time_ns, self.trial_id)
        self.gripper.follow(gripper_pose)
        self._state = self._make_state()
        return StepResult(self._state, events)

    def _accept(self, command: RobotCommand | None) -> tuple[Sequence[float], str, int]:
        """(twist to follow, gripper request to apply, command seq) for ``command``."""
        hold = _HOLD
        if command is None or command.stamp_ns < self._reset_ns:
            return hold
        now = self.time_ns
        if command.stamp_ns > now:
            self.clock_mismatch_ticks += 1
            return hold
        if command.stamp_ns < now - self.config.command_timeout_ns:
            self.stale_ticks += 1
            return hold
        twist = self._valid_twist(command)
        if twist is None:
            if command is not self._last_rejected:
                self._last_rejected = command
                self.rejected_commands += 1
            return hold
        key = (command.seq, command.stamp_ns, command.gripper)
        request = "none"
        if key != self._last_gripper_key:
            self._last_gripper_key = key
            request = command.gripper
        return twist, request, command.seq

    def _valid_twist(self, command: RobotCommand) -> list[float] | None:
        """The twist to follow (scaled into the speed limits), or None to reject the command."""
        if command.gripper not in _GRIPPER_REQUESTS:
            return None
        try:
            values = [float(v) for v in command.twist]
        except (TypeError, ValueError):
            return None
        if len(values) != 6 or not all(map(math.isfinite, values)):
            return None
        scaled = self._within_speed_limits(values)
        if scaled is None:
            return values
        if command is not self._last_clipped:
            self._last_clipped = command
            self.speed_clipped_commands += 1
        return scaled

    def _within_speed_limits(self, values: list[float]) -> list[float] | None:
        """None if the twist ``values`` (six finite floats) is within both speed limits, else
        the twist scaled down to fit (limits.within_speed_limits, shared with the ROS bridge)."""
        return within_speed_limits(values, self._max_v, self._max_w)

    # --- motion within the limits ---
    def _move(self, twist: np.ndarray) -> bool:
        """Step the arm toward ``twist`` as far as every limit allows; False if it holds.
        On return ``self.data`` holds the forward kinematics of the (new) current configuration."""
        J = pin.computeFrameJacobian(self.model, self.data, self._q, self.gripper_frame, _LWA)
        angles = self._angles()
        scaled = [False]
        dq = self._solve(J, twist, angles, scaled)
        candidate = self._speed_checked(dq, scaled)
        if candidate is not None and not self._body_ok(candidate):
            self.motion_clipped_ticks += 1
            candidate = self._clipped(J, twist, angles, candidate, scaled)
        if scaled[0]:
            self.speed_scaled_ticks += 1
        if candidate is None:
            return False
        if candidate is not self._evaluated:
            self._evaluate(candidate.dq)  # self.data back at the chosen configuration
        self._q, self._dq = candidate.q, candidate.dq
        self._applied = J @ candidate.dq
        self._position, self._rotation = candidate.position, candidate.rotation
        self._points, self._depths = candidate.points, candidate.depths
        return True

    def _solve(self, J: np.ndarray, twist: np.ndarray, angles: np.ndarray, scaled: list[bool]) -> np.ndarray:
        """IK for ``twist``, then ``dq`` scaled down if ``J @ dq`` is faster than a speed limit
        (the joint-limit re-solve can ask more of the free joints than the twist did)."""
        dq = limited_joint_velocity(
            J,
            twist,
            angles,
            self.dt,
            self.config.ik_damping,
            self.config.ik_singular_threshold,
            self.config.ik_posture_gain,
        )
        vx, vy, vz, wx, wy, wz = (J @ dq).tolist()
        lin, ang = math.sqrt(vx * vx + vy * vy + vz * vz), math.sqrt(wx * wx + wy * wy + wz * wz)
        k = 1.0
        if lin > self._max_v:
            k = self._max_v / lin
        if ang > self._max_w:
            k = min(k, self._max_w / ang)
        if k < 1.0:
            scaled[0] = True
            dq = dq * (k * _SPEED_BACKOFF)
        return dq

    def _evaluate(self, dq: np.ndarray) -> _Candidate:
        """Integrate ``dq`` over one tick from the current configuration and judge the result.
        Leaves its forward kinematics in ``self.data``."""
        q = clamp_configuration(self.model, pin.integrate(self.model, self._q, dq * self.dt))
        pin.framesForwardKinematics(self.model, self.data, q)
        origins = np.array(self._chain_translations)
        rotation = np.array(self._gripper_rotation)
        position = origins[-1]
        points = body_points(origins, rotation)
        depths = self._zero_depths if self.limits.allowed(points) else self.limits.depths(points)
        dx, dy, dz = (position - self._position).tolist()
        wx, wy, wz = pin.log3(self._rotation.T @ rotation).tolist()
        # |d| and |w| in floats: numpy's dot of three sums in the same order
        candidate = _Candidate(
            dq,
            q,
            position,
            rotation,
            points,
            depths,
            math.sqrt(dx * dx + dy * dy + dz * dz),
            math.sqrt(wx * wx + wy * wy + wz * wz),
        )
        self._evaluated = candidate
        return candidate

    def _speed_ok(self, c: _Candidate) -> bool:
        return c.distance <= self._max_step and c.angle <= self._max_turn

    def _body_ok(self, c: _Candidate) -> bool:
        """No point deeper than it is now (so: none at all from an allowed configuration)."""
        return c.depths is self._zero_depths or bool(np.all(c.depths <= self._depths))

    def _speed_checked(self, dq: np.ndarray, scaled: list[bool]) -> _Candidate | None:
        """The candidate of ``dq``, scaled down until gripper_link's real motion over the tick
        is within the speed limits (None if that fails: the arm holds)."""
        candidate = self._evaluate(dq)
        for _ in range(4):
            if self._speed_ok(candidate):
                return candidate
            scaled[0] = True
            k = 1.0
            if candidate.distance > self._max_step:
                k = self._max_step / candidate.distance
            if candidate.angle > self._max_turn:
                k = min(k, self._max_turn / candidate.angle)
            candidate = self._evaluate(candidate.dq * (k * _SPEED_BACKOFF))
        return candidate if self._speed_ok(candidate) else None

    def _ok(self, c: _Candidate) -> bool:
        return self._speed_ok(c) and self._body_ok(c)

    def _clipped(
        self, J: np.ndarray, twist: np.ndarray, angles: np.ndarray, first: _Candidate, scaled: list[bool]
    ) -> _Candidate | None:
        """The step to take when ``first`` (the full step) crosses the table or workspace: slid
        along the boundary if that passes every check, else the largest feasible fraction of
        the slid step, else of the full step, else None (hold)."""
        rows: dict[tuple[float, ...], tuple[np.ndarray, float]] = {}
        bad, slid_dq = first, None
        for _ in range(2):  # a second round adds the points the first slide brought in
            self._slide_rows(bad, twist, rows)
            slid_dq = self._solve(J, _slide(twist, list(rows.values())), angles, scaled)
            bad = self._evaluate(slid_dq)
            if self._ok(bad):
                return bad
        best = self._largest_fraction(slid_dq) if slid_dq is not None else None
        return best if best is not None else self._largest_fraction(first.dq)

    def _slide_rows(
        self, c: _Candidate, twist: np.ndarray, rows: dict[tuple[float, ...], tuple[np.ndarray, float]]
    ) -> None:
        """Add to ``rows`` a constraint ``a . twist >= b`` per point that ``c`` takes too deep:
        ``a . twist`` is the point's speed out of the forbidden region (v + w x r for a gripper
        point; the gripper's linear velocity stands in for an arm point's), and ``b`` lets it
        close most of its gap to the boundary. Sliding changes only the linear velocity, and
        only along each escape direction, so per direction the most demanding point is kept."""
        bad = np.flatnonzero(c.depths > self._depths)
        if bad.size == 0:
            return
        escapes = self.limits.escapes(c.points[bad])
        now = self._points[bad]
        gaps = np.einsum("ij,ij->i", escapes, now - c.points[bad]) - (c.depths[bad] - self._depths[bad])
        # a point short of the boundary may close most of its gap; one past it (a point that
        # rides up over the table's edge, see limits.RIDE_UP) must get back by a bit more
        bounds = -np.where(gaps > 0.0, _SLIDE_APPROACH, 2.0 - _SLIDE_APPROACH) * gaps / self.dt + _SLIDE_CLEARANCE
        turning = np.where((bad >= ARM_POINT_COUNT)[:, None], np.cross(now - self._position, escapes), 0.0)
        a_all = np.concatenate([escapes, turning], axis=1)
        demands = bounds - a_all @ twist
        for a, b, demand in zip(a_all, bounds.tolist(), demands.tolist()):
            key = tuple(np.round(a[:3], 3).tolist())
            old = rows.get(key)
            if old is None or demand > old[1] - float(old[0] @ twist):
                rows[key] = (a, b)

    def _largest_fraction(self, dq: np.ndarray) -> _Candidate | None:
        """Bisection for the largest fraction of ``dq`` whose candidate passes every check;
        only checked candidates are returned (None if no tried fraction passes)."""
        lo, hi, best = 0.0, 1.0, None
        for _ in range(_BISECTIONS):
            mid = 0.5 * (lo + hi)
            candidate = self._evaluate(dq * mid)
            if self._ok(candidate):
                lo, best = mid, candidate
            else:
                hi = mid
        return best

    # --- state ---
    def _place(self) -> pin.SE3:
        """Forward kinematics of the current configuration, taken as the reference for the next
        step's checks (after a reset or a placement); returns gripper_link's placement."""
        c = self._evaluate(np.zeros(self.model.nv))
        self._position, self._rotation = c.position, c.rotation
        self._points, self._depths = c.points, c.depths
        return self.data.oMf[self.gripper_frame]

    def _angles(self) -> np.ndarray:
        """The 7 joint angles of the current configuration, computed once per configuration
        (the state reports them and the next step's IK starts from them)."""
        if self._angles_of is not self._q:
            self._angles_of, self._angles_now = self._q, to_angles(self.model, self._q)
        return self._angles_now

    def _make_state(self) -> RobotState:
        """The state message of the current configuration (forward kinematics already done)."""
        links = [LinkPose(name, pose_of(placement)) for name, placement in self._moving_links]
        links.insert(0, self._torso_pose)
        return RobotState(
            stamp_ns=self.time_ns,
            tick=self.tick,
            q=self._angles().tolist(),
            dq=self._dq.tolist(),
            gripper_pose=links[-1].pose,  # ARM_LINKS ends with gripper_link
            gripper_aperture=self.gripper.aperture,
            held_object=self.gripper.held,
            object_poses=self.gripper.object_poses(),
            link_poses=links,
            applied_twist=tuple(self._applied.tolist()),  # type: ignore[arg-type]
            command_seq=self._command_seq,
            trial_id=self.trial_id,
        )

    def gripper_placement(self) -> pin.SE3:
        """gripper_link in base_link at the current configuration (a copy)."""
        pin.framesForwardKinematics(self.model, self.data, self._q)
        return pin.SE3(self.data.oMf[self.gripper_frame])


def _slide(twist: np.ndarray, rows: list[tuple[np.ndarray, float]]) -> np.ndarray:
    """The twist nearest ``twist`` whose linear velocity alone is changed so that
    ``a . t >= b`` for every row (Hildreth's dual coordinate ascent: the rows' linear parts
    are unit escape directions, and a handful of sweeps settle a handful of rows)."""
    t = twist.copy()
    lam = [0.0] * len(rows)
    for _ in range(30):
        change = 0.0
        for i, (a, b) in enumerate(rows):
            e = a[:3]
            step = max(-lam[i], (b - float(a @ t)) / float(e @ e))
            if step != 0.0:
                lam[i] += step
                t[:3] += step * e
                change = max(change, abs(step))
        if change < 1e-12:
            break
    return t
