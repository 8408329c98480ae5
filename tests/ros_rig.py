"""A ROS 1 rig for the bridge's tests: Debian's roscore on a free port, the stand-in Fetch
(tests/ros_fetch.py), the project's zenoh router, the bridge and a stand-in arbiter, each a
process in its own process group (roscore's rosmaster and rosout go with it), logging to files,
all on loopback, every one stopped (and killed if need be) when the block ends.

``ros_missing()`` says why these tests cannot run here (no roscore, no rospy), or None.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np

from services.robot_ros.arm import MeasuredArm
from tests.conftest import ROOT, free_port, wait_for
from tests.processes import children

__all__ = ["ros_missing", "RosRig", "read_twists", "twist_violations"]

_INSTALL = (
    "apt-get install ros-core python3-rospy python3-sensor-msgs python3-geometry-msgs python3-actionlib "
    "python3-genpy python3-trajectory-msgs (make system does, as root)"
)


def ros_missing() -> str | None:
    """Why the ROS tests cannot run here, or None. (rospy is tried in a child process: the test
    process keeps its sys.path free of ROS.)"""
    if shutil.which("roscore") is None:
        return f"no roscore on PATH: {_INSTALL}"
    out = subprocess.run(
        [
            sys.executable,
            "-c",
            "from services.robot_ros.ros_import import import_ros; import_ros(); import trajectory_msgs.msg",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
    )
    if out.returncode != 0:
        return f"rospy cannot be imported ({out.stderr.strip().splitlines()[-1:]}): {_INSTALL}"
    return None


class RosRig:
    """roscore, router, stand-in Fetch; ``bridge()`` and ``pusher()`` start the others."""

    def __init__(self, tmp: Path, rig: str, fetch_args: tuple[str, ...] = ()) -> None:
        self.tmp, self.rig, self.fetch_args = tmp, rig, fetch_args
        self.ros_port, self.zenoh_port = free_port(), free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.zenoh_port}"
        self.master = f"http://127.0.0.1:{self.ros_port}"
        self.twist_log = tmp / "twists.jsonl"
        self.procs: dict[str, subprocess.Popen] = {}
        (tmp / "ros_home").mkdir(exist_ok=True)
        self.env = dict(
            os.environ,
            PYTHONPATH=str(ROOT),
            PYTHONUNBUFFERED="1",
            ROS_MASTER_URI=self.master,
            ROS_IP="127.0.0.1",
            ROS_HOME=str(tmp / "ros_home"),
        )
        self.env.pop("ROS_HOSTNAME", None)

    def log(self, name: str) -> str:
        path = self.tmp / f"{name}.log"
        return path.read_text(errors="replace") if path.exists() else ""

    def start(self, name: str, cmd: list[str]) -> subprocess.Popen:
        out = open(self.tmp / f"{name}.log", "w")
        try:
            proc = subprocess.Popen(
                cmd,
                cwd=ROOT,
                env=self.env,
                stdout=out,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
            )
        finally:
            out.close()
        self.procs[name] = proc
        return proc

    def module(self, name: str, module: str, *args: str) -> subprocess.Popen:
        return self.start(name, [sys.executable, "-m", module, *args])

    def _ready(self, name: str, text: str, timeout: float = 60.0) -> None:
        proc = self.procs[name]
        if not wait_for(
            lambda: text in self.log(name) or proc.poll() is not None, timeout=timeout, every=0.05
        ) or text not in self.log(name):
            raise AssertionError(f"{name} never said {text!r} (exit {proc.poll()}):\n{self.log(name)[-3000:]}")

    def __enter__(self) -> "RosRig":
        from services.robot_ros.ros_link import master_alive

        try:
            self.start("roscore", ["roscore", "-p", str(self.ros_port)])
            assert wait_for(lambda: master_alive(self.master) is None, timeout=30.0, every=0.1), self.log("roscore")
            self.module("router", "services.router", "--listen", self.endpoint)
            self._ready("router", "router ready")
            self.module("fetch", "tests.ros_fetch", "--log", str(self.twist_log), *self.fetch_args)
            self._ready("fetch", "fetch stand-in ready")
        except BaseException:
            self.close()
            raise
        return self

    def bridge(self, *args: str) -> subprocess.Popen:
        proc = self.module(
            "bridge",
            "services.robot_ros",
            "--rig",
            self.rig,
            "--connect",
            self.endpoint,
            "--listen",
            "tcp/127.0.0.1:0",
            *args,
        )
        self._ready("bridge", "robot_ros up")
        return proc

    def pusher(self, *args: str) -> subprocess.Popen:
        proc = self.module("pusher", "tests.ros_pusher", "--rig", self.rig, "--connect", self.endpoint, *args)
        self._ready("pusher", "pusher ready")
        return proc

    def stop(self, name: str, sig: int = signal.SIGTERM, timeout: float = 10.0) -> int:
        """Signal ``name``'s process group and wait; killed if it does not go. Every process
        below it goes too: roslaunch starts rosmaster and rosout in sessions of their own, so
        they are found (tests/processes.py) before the signal, and killed after it."""
        proc = self.procs[name]
        below = children(proc.pid)
        if proc.poll() is None:
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                pass
            if sig == signal.SIGKILL:  # a crash: the whole tree at once (roscore's master too)
                _kill(below)
            try:
                proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        try:  # what the leader left in its group, whatever happened
            os.killpg(proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        _kill(below)
        return proc.returncode

    def close(self) -> None:
        for name in reversed(list(self.procs)):
            self.stop(name, signal.SIGINT if name == "roscore" else signal.SIGTERM)

    def __exit__(self, *exc: object) -> None:
        self.close()


def _kill(procs: dict[int, str]) -> None:
    """SIGKILL each pid that still runs the same command line (not a reused pid)."""
    for pid, cmd in procs.items():
        try:
            if Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode() == cmd:
                os.kill(pid, signal.SIGKILL)
        except (OSError, ValueError):
            pass


def read_twists(path: Path) -> list[dict]:
    """The stand-in Fetch's record of every TwistStamped it received (a last line it is still
    writing is left for the next read)."""
    text = path.read_text()
    complete = text[: text.rfind("\n") + 1]
    return [json.loads(line) for line in complete.splitlines() if line.strip()]


def twist_violations(records: list[dict], scene, sim) -> list[str]:  # type: ignore[no-untyped-def]
    """What is wrong with the twists the Fetch received (wrist_roll_link's, as its controller
    takes them; the rig's gripper_link twist is the same motion): faster than a speed limit (of
    gripper_link's origin, the rig's convention); sent while the arm (at the joints it had when
    the twist arrived) was inside the table or outside the workspace; or pointing any body point
    deeper into them over the next controller period (10 ms of the twist's damped least-squares
    joint motion)."""
    import pinocchio as pin

    from services.robot_sim.ik import damped_solve
    from services.robot_sim.limits import BodyLimits

    arm = MeasuredArm(sim.torso_height)
    tip = arm.model.getFrameId("wrist_roll_link")
    limits = BodyLimits(scene.table, sim.table_margin, sim.workspace_min, sim.workspace_max)
    problems = []
    for r in records:
        arm.update(np.array(r["angles"]))
        wire = np.array(r["twist"], dtype=float)
        w = wire[3:]
        v = wire[:3] + np.cross(w, arm.origin("gripper_link") - arm.origin("wrist_roll_link"))
        lin, ang = float(np.linalg.norm(v)), float(np.linalg.norm(w))
        # (the lever from the wrist to the gripper is taken at the joints the Fetch had when the twist
        # arrived, up to a period after the bridge's: at 0.9 rad/s, ~0.1 % of the speed)
        if (
            not (math.isfinite(lin) and math.isfinite(ang))
            or lin > sim.max_linear_speed * 1.001
            or ang > sim.max_angular_speed * (1 + 1e-9)
        ):
            problems.append(f"too fast at {r['t']:.3f}: |v| {lin:.4f} m/s, |w| {ang:.4f} rad/s")
            continue
        now = limits.depths(arm.points())
        if now.max() > 0.0:
            problems.append(f"arm {now.max():.6f} m inside the table or outside the workspace at {r['t']:.3f}")
        if not wire.any():
            continue
        J = pin.computeFrameJacobian(arm.model, arm.data, arm.q, tip, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        dq = damped_solve(J, wire, sim.ik_damping, sim.ik_singular_threshold)
        after = limits.depths(arm.points_at(pin.integrate(arm.model, arm.q, dq * 0.01)))
        if np.any(after > now + 1e-6):
            problems.append(
                f"twist {wire.round(4).tolist()} at {r['t']:.3f} takes a point "
                f"{float((after - now).max()):.6f} m deeper"
            )
    return problems
