"""robot_ros on the rig: a real Fetch behind robot_sim's interface.

To the rig it is robot_sim (its liveliness token, ``robot/state``, ``robot/grasp_event``,
``scene``, ``robot/control``), so the orchestrator, the measures and the secured rig's access
list need no change. Each tick of a ``twist_rate_hz`` loop:

- a new joint state becomes a RobotState (stamped with the joint state's stamp: the rig's clock
  is the robot's; poses by the project's model, objects from the scene, the held one riding
  with the gripper);
- the objects are where the scene puts them, or where the lab's tracking says
  (``object_pose_topic``), the held one riding with the gripper;
- the twist to send is decided and published as a TwistStamped: zero unless a fresh command of
  the arbiter's session asks otherwise, and then only what the guard (guard.py) lets through
  from where the measured joints put the arm. Zero whenever: no joint state for
  ``joint_state_timeout_s``; the newest command older than ``command_timeout_s`` (message time
  against the joint states' clock, and wall time since it arrived); the arbiter's liveliness
  token gone; the study's ``hold`` or ``stop``; the master lost; the service stopping;
- a gripper request (an edge, once per command) becomes a gripper goal; its result a GraspEvent.

A reset (the study's, before each trial) drives the gripper back to the scene's start pose with
twists through the same guard, or sends the arm's trajectory controller a joint trajectory to the
start configuration (when its straight joint path keeps every limit), or waits for the
experimenter to move it (``reset_motion``), and is answered only once the arm is there: until then the query gets no
reply and the orchestrator
asks again, so it waits for the arm. Lockstep is the simulator's alone (refused in __main__).
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pinocchio as pin

from common.context import RESTART_GAP, continue_numbering, recover
from common.keys import Topic
from common.messages import ControlReply, ControlRequest, Pose, RobotCommand, RobotState, Scene
from common.scene import serve_scene
from common.service import Latest, Node
from common.throttle import Throttle
from common.trials import STUDY_SERVICE
from services.robot_sim.config import SimConfig
from services.robot_sim.grasping import se3_of
from services.robot_sim.model import bounded_mask, to_angles
from services.robot_sim.start import start_configuration
from services.robot_ros.arm import ARM_JOINT_NAMES, MeasuredArm
from services.robot_ros.config import RosConfig
from services.robot_ros.grasp import RealGripper
from services.robot_ros.guard import ZERO, TwistGuard
from services.robot_ros.ros_link import JointSample

__all__ = ["Bridge", "ARBITER_SERVICE", "SERVICE"]

#: The rig knows the robot by robot_sim's name: the bridge takes its place.
SERVICE = "robot_sim"
ARBITER_SERVICE = "arbiter"
_GRIPPER_REQUESTS = ("open", "close", "none")
#: Reset servo gains (1/s): a 10 cm error asks 0.15 m/s, capped at reset_speed.
_RESET_GAIN = 1.5
_RESET_TURN = 0.5  # rad/s, cap of the reset's rotation
#: Waypoints of the reset trajectory, and samples of its path checked against the limits.
_TRAJECTORY_POINTS = 10
_PATH_SAMPLES = 50


class Bridge:
    """Wires a RosLink (or anything with its methods) to a Node. ``run(stop)`` blocks."""

    def __init__(self, node: Node, scene: Scene, sim: SimConfig, ros: RosConfig) -> None:
        self.node, self.scene, self.sim, self.ros = node, scene, sim, ros
        self.arm = MeasuredArm(sim.torso_height)
        self.guard = TwistGuard(scene, sim, ros.lookahead_s, ros.joint_limit_margin, ros.guard_clearance)
        self.gripper = RealGripper(scene, sim.grasp_position_tol, sim.grasp_angle_tol)
        self.start = se3_of(scene.start_pose)
        self.link = None  # set by attach()
        self._lock = threading.Lock()
        self._joints: Latest[JointSample] = Latest()
        self._processed: JointSample | None = None
        self._states = node.publisher(Topic.ROBOT_STATE)
        self._events = node.publisher(Topic.GRASP_EVENT)
        self.commands: Latest = node.latest(Topic.ROBOT_COMMAND, only_from=ARBITER_SERVICE)
        self._alive = node.watch_alive(self._on_alive)
        serve_scene(node, scene)
        node.queryable(Topic.SIM_CONTROL, self._on_control, only_from=STUDY_SERVICE, foreign=self._on_foreign_control)
        self.tick = 0
        self.trial_id = 0
        self.now_ns = 0  # stamp of the newest joint state taken
        self._reset_ns = 0
        self._command_seq = 0
        self._last_gripper_key: tuple[int, int, str] | None = None
        self.held = False  # the study's hold (or stop): zero twists, the gripper left as is
        self.stopped = False
        self.arbiter_gone = False
        self.resetting: int | None = None  # trial id a reset is bringing the arm back for
        self.reset_mode = ros.reset_motion  # this reset's: a trajectory whose path fails falls back to twists
        self.trajectory_running = False  # no twists meanwhile: one would start the twist controller, stopping it
        self._trajectory_sent = False
        self.start_angles = to_angles(self.arm.model, start_configuration(sim.torso_height, scene.start_pose))
        self.sent: tuple[float, ...] = ZERO
        self.master_problem: str | None = None
        for name in (
            "rejected_commands",
            "speed_clipped_commands",
            "motion_clipped_ticks",
            "stale_ticks",
            "clock_mismatch_ticks",
            "stale_joint_states",
            "zero_twists",
            "twists",
            "rejected_object_poses",
        ):
            node.counters[name] = 0
        self._warn = Throttle()
        ctx = recover(node)  # restarted mid-study: the trial and the numbering go on (common/context.py)
        if ctx is not None and ctx.state_seq:
            self.tick = ctx.tick + RESTART_GAP - 1  # the first state takes the one tick left, as robot_sim's reset
            self.trial_id = ctx.trial.trial_id if ctx.trial else 0
            continue_numbering(self._states, ctx.state_seq + RESTART_GAP)

    # --- wiring ---
    def attach(self, link) -> None:
        self.link = link

    def on_joint_state(self, sample: JointSample) -> None:
        """rospy's thread: keep the newest."""
        self._joints.offer(sample)

    def on_gripper_result(self, kind: str, stalled: bool, reached: bool, position: float) -> None:
        """actionlib's thread: a goal ended."""
        with self._lock:
            stamp, trial = self.now_ns, self.trial_id
            if kind == "close":
                events = [self.gripper.closed_result(stalled, self.arm.gripper, stamp, trial)]
            else:
                events = self.gripper.opened_result(stamp, trial)
        for event in events:
            self._events.put(event)
        self.node.log.info(
            "gripper %s: stalled %s reached_goal %s position %.4f m -> %s",
            kind,
            stalled,
            reached,
            position,
            ", ".join(e.outcome for e in events) or "nothing held",
        )

    def on_object_pose(self, object_id: str, frame: str, position: tuple, orientation: tuple) -> None:
        """rospy's thread: the lab's tracking moved an object (ignored while it is held: it rides
        with the gripper; refused, and counted, in another frame or not finite)."""
        values = (*position, *orientation)
        norm = math.sqrt(sum(v * v for v in orientation)) if all(map(math.isfinite, values)) else 0.0
        if frame != self.ros.twist_frame or abs(norm - 1.0) > 1e-3:
            self.node.counters["rejected_object_poses"] += 1
            return
        with self._lock:
            if self.gripper.held != object_id:
                self.gripper.objects[object_id] = se3_of(Pose(tuple(position), tuple(v / norm for v in orientation)))

    def _on_alive(self, service: str, alive: bool) -> None:
        if service == ARBITER_SERVICE:
            self.arbiter_gone = not alive

    # --- a tick ---
    def step(self) -> tuple[float, ...]:
        """Publish the newest state (if a new joint state came) and the twist to send; returns it.
        The twist's stamp is the wall clock at the decision, taken with the decision, so its
        header says when the bridge last judged a command fresh (tests bound it by that)."""
        sample = self._joints.peek()
        fresh = sample is not None and time.monotonic() - self._joints.received_at <= self.ros.joint_state_timeout_s
        twist: tuple[float, ...] = ZERO
        request = "none"
        with self._lock:
            if self.trajectory_running:  # the trajectory controller has the arm: states only
                if fresh and sample is not self._processed:
                    self._take(sample)  # type: ignore[arg-type]
                return ZERO
            if not fresh:
                self.node.counters["stale_joint_states"] += 1
                if self._warn.ready():
                    self.node.log.warning(
                        "no joint state from the robot for over %.3f s: zero twist until one comes (%d ticks so far)",
                        self.ros.joint_state_timeout_s,
                        self.node.counters["stale_joint_states"],
                    )
            else:
                if sample is not self._processed:
                    self._take(sample)  # type: ignore[arg-type]
                twist, request = self._decide()
            self.sent = twist
            wire = self._at_twist_point(twist) if fresh else twist
            stamp_ns = time.time_ns()
            # published under the lock: a reset's trajectory started by the query thread must not
            # be followed by a twist decided before it (the twist controller would take the arm)
            if request != "none" and self.link is not None:
                self.link.send_gripper(request)
            if self.link is not None:
                self.link.publish_twist(wire, stamp_ns)
        self.node.counters["twists"] += 1
        if not any(twist):
            self.node.counters["zero_twists"] += 1
        return twist

    def _at_twist_point(self, twist: tuple[float, ...]) -> tuple[float, ...]:
        """The rig's twist (gripper_link's origin) as the controller means it (``twist_point``'s
        origin): the same rigid motion, v + w x (point - gripper)."""
        if self.ros.twist_point == "gripper_link" or not any(twist[3:]):
            return twist
        w = np.array(twist[3:])
        lever = self.arm.origin(self.ros.twist_point) - self.arm.origin("gripper_link")
        return tuple((np.array(twist[:3]) + np.cross(w, lever)).tolist()) + tuple(twist[3:])

    def _take(self, sample: JointSample) -> None:
        self._processed = sample
        self.arm.update(sample.angles, sample.torso)
        self.now_ns = max(self.now_ns + 1, sample.stamp_ns)  # the rig's clock never goes back
        if sample.aperture is not None:
            self.gripper.measured_aperture = max(0.0, sample.aperture)
        self.tick += 1
        self.gripper.follow(self.arm.gripper)
        links = self.arm.link_poses()
        state = RobotState(
            stamp_ns=self.now_ns,
            tick=self.tick,
            q=sample.angles.tolist(),
            dq=sample.velocities.tolist(),
            gripper_pose=links[-1].pose,
            gripper_aperture=self.gripper.aperture,
            held_object=self.gripper.held,
            object_poses=self.gripper.object_poses(),
            link_poses=links,
            applied_twist=self.sent,  # type: ignore[arg-type]
            command_seq=self._command_seq,
            trial_id=self.trial_id,
        )
        self._states.put(state)

    def _decide(self) -> tuple[tuple[float, ...], str]:
        """(twist, gripper request) for this tick (lock held, arm at the newest joint state)."""
        if self.held or self.stopped or self.master_problem is not None:
            return ZERO, "none"
        if self.resetting is not None:
            return self._reset_twist(), "none"
        command: RobotCommand | None = self.commands.peek()
        if command is None or command.stamp_ns < self._reset_ns or self.arbiter_gone:
            return ZERO, "none"
        c = self.node.counters
        if command.stamp_ns > self.now_ns:
            c["clock_mismatch_ticks"] += 1
            return ZERO, "none"
        if (
            self.now_ns - command.stamp_ns > self.sim.command_timeout_ns
            or time.monotonic() - self.commands.received_at > self.sim.command_timeout_s
        ):
            c["stale_ticks"] += 1
            return ZERO, "none"
        if command.gripper not in _GRIPPER_REQUESTS:
            c["rejected_commands"] += 1
            return ZERO, "none"
        verdict = self.guard.check(self.arm, command.twist)
        c["rejected_commands"] += verdict.rejected
        c["speed_clipped_commands"] += verdict.speed_scaled
        c["motion_clipped_ticks"] += verdict.cut
        if verdict.rejected:
            return ZERO, "none"
        self._command_seq = command.seq
        request = "none"
        key = (command.seq, command.stamp_ns, command.gripper)
        if key != self._last_gripper_key:
            self._last_gripper_key = key
            if command.gripper != "none" and self.gripper.may_request(command.gripper):
                request = command.gripper
        return verdict.twist, request

    # --- reset ---
    def _start_error(self) -> tuple[np.ndarray, np.ndarray]:
        """Position (m) and rotation (rad, base_link) from the gripper to the start pose."""
        g = self.arm.gripper
        return self.start.translation - g.translation, pin.log3(self.start.rotation @ g.rotation.T)

    def at_start(self) -> bool:
        dp, dw = self._start_error()
        return (
            float(np.linalg.norm(dp)) <= self.ros.reset_position_tol
            and float(np.linalg.norm(dw)) <= self.ros.reset_angle_tol
        )

    def _reset_twist(self) -> tuple[float, ...]:
        if self.reset_mode != "twist" or self.at_start():
            return ZERO
        dp, dw = self._start_error()
        v, w = _RESET_GAIN * dp, _RESET_GAIN * dw
        nv, nw = float(np.linalg.norm(v)), float(np.linalg.norm(w))
        v = v * min(1.0, self.ros.reset_speed / nv) if nv > 0 else v
        w = w * min(1.0, _RESET_TURN / nw) if nw > 0 else w
        verdict = self.guard.check(self.arm, tuple(np.concatenate([v, w]).tolist()))
        return verdict.twist

    def _reset(self, trial_id: int) -> ControlReply | None:
        """Begin (or go on with) a reset into ``trial_id``; the reply once the arm is at the start."""
        if self.resetting != trial_id:
            self.resetting = trial_id
            self.reset_mode = self.ros.reset_motion
            if self.gripper.closed or self.gripper.held is not None:
                if self.gripper.may_request("open") and self.link is not None:
                    self.link.send_gripper("open")
            self._trajectory_sent = False
            if self.reset_mode == "trajectory" and not self.held and self._processed is not None:
                self._trajectory_sent = self._send_home_trajectory(trial_id)
                if not self._trajectory_sent:  # first the gripper home by twists, then the joints from there
                    self.reset_mode = "twist"
            if self.reset_mode == "experimenter" and not self.at_start():
                self.node.log.warning(
                    "reset into trial %d: move the arm to the start pose %s (the trial starts "
                    "once it is within %.3f m and %.1f deg)",
                    trial_id,
                    self.scene.start_pose,
                    self.ros.reset_position_tol,
                    math.degrees(self.ros.reset_angle_tol),
                )
        if (
            self.ros.reset_motion == "trajectory"
            and not self._trajectory_sent
            and not self.trajectory_running
            and self._processed is not None
            and self.at_start()
        ):
            # home by twists: the start configuration from the start pose (the elbow where it should be)
            self._trajectory_sent = True
            if self._send_home_trajectory(trial_id):
                return None
        if self._processed is None or self.trajectory_running or not self.at_start() or self.gripper.closed:
            return None  # no reply: the orchestrator asks again, and so waits for the arm
        self.resetting = None
        self.trial_id = int(trial_id)
        self.gripper.reset()
        self.gripper.measured_aperture = self._processed.aperture or 0.0
        self._reset_ns = self.now_ns
        self._command_seq = 0
        return ControlReply(ok=True, stamp_ns=self.now_ns, detail=f"reset into trial {trial_id} at tick {self.tick}")

    def _send_home_trajectory(self, trial_id: int) -> bool:
        """A joint trajectory from the measured joints to the start configuration, if its straight
        joint path keeps every limit (guard.path_ok); False (and a note) if not. True when sent,
        or when the arm is there already."""
        now = self.arm.angles
        delta = np.where(
            bounded_mask(), self.start_angles - now, np.angle(np.exp(1j * (self.start_angles - now)))
        )  # continuous joints: the short way
        if float(np.abs(delta).max()) < 1e-3:
            return True  # already there
        duration = max(2.0, float(np.abs(delta).max()) / self.ros.reset_joint_speed)
        path = [now + delta * k / _TRAJECTORY_POINTS for k in range(1, _TRAJECTORY_POINTS + 1)]
        if self.link is None or not self.guard.path_ok(
            self.arm, [now + delta * k / _PATH_SAMPLES for k in range(1, _PATH_SAMPLES + 1)]
        ):
            self.node.log.info(
                "reset into trial %d: the joint path to the start configuration from here crosses "
                "the table or workspace limits",
                trial_id,
            )
            return False
        self.trajectory_running = True
        self.link.send_trajectory(
            ARM_JOINT_NAMES,
            [(p.tolist(), duration * k / _TRAJECTORY_POINTS) for k, p in enumerate(path, start=1)],
            self._trajectory_done,
        )
        self.node.log.info("reset into trial %d: joint trajectory home over %.1f s", trial_id, duration)
        return True

    def _trajectory_done(self, ok: bool, why: str) -> None:
        """actionlib's thread: the reset trajectory ended (a failure: the rest with twists)."""
        with self._lock:
            self.trajectory_running = False
            if not ok and self.resetting is not None:
                self.reset_mode = "twist"
        if not ok:
            self.node.log.warning("reset trajectory ended without reaching the start (%s): going on with twists", why)

    # --- control ---
    def _on_foreign_control(self, request: ControlRequest | None) -> ControlReply:
        if request is not None and request.command == "get":
            return self._on_control(request)  # type: ignore[return-value]
        self.node._foreign(Topic.SIM_CONTROL, STUDY_SERVICE)
        return ControlReply(
            ok=False,
            detail="refused: only the rig's study may control the robot (this session is not registered as its study)",
        )

    def _on_control(self, request: ControlRequest | None) -> ControlReply | None:
        if request is None:
            return ControlReply(ok=False, detail="send a ControlRequest (command: reset | hold | release | stop | get)")
        command = request.command
        with self._lock:
            if command in ("hold", "release", "stop"):
                self.held = command != "release"
                self.stopped = command == "stop" or (self.stopped and command != "release")
                if self.held:
                    self.resetting = None
                    if self.trajectory_running and self.link is not None:  # the arm stops where it is
                        self.link.cancel_trajectory()
                        self.trajectory_running = False
                self.node.log.info("%s by the study at %.3f s", command, self.now_ns * 1e-9)
                return ControlReply(ok=True, stamp_ns=self.now_ns or 1, detail=f"{command} at tick {self.tick}")
            if command == "reset":  # while held, the arm goes home once released (a pause is not undone)
                return self._reset(request.trial_id)
            if command == "get":
                c = self.node.counters
                counters = " ".join(f"{n} {c[n]}" for n in sorted(c))
                return ControlReply(
                    ok=True,
                    stamp_ns=self.now_ns or 1,
                    detail=f"robot_ros tick {self.tick} trial {self.trial_id} lockstep False "
                    f"held {self.held} stopped {self.stopped} resetting {self.resetting} {counters}",
                )
        return ControlReply(ok=False, detail=f"command {command!r} unknown (allowed: reset, hold, release, stop, get)")
