"""control_msgs' GripperCommand and FollowJointTrajectory action classes, generated with genpy.

Debian packages no control_msgs, so the definitions are kept here (msg/*.msg and msg/*.action,
as control_msgs defines them) and expanded the way actionlib's genaction does (Action,
ActionGoal, ActionResult, ActionFeedback, Goal, Result, Feedback), then turned into classes by
``genpy.dynamic.generate_dynamic``. A ROS peer checks the md5sum of a topic's type: ``REAL_MD5``
holds control_msgs' own (what a Fetch's controllers expect), and ``classes`` refuses to hand out
classes whose md5sums differ. FollowJointTrajectory also needs Debian's python3-trajectory-msgs.

Needs the ROS packages on sys.path (ros_import.import_ros).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Any

__all__ = ["classes", "REAL_MD5", "PKG", "ACTIONS"]

PKG = "control_msgs"
_HERE = Path(__file__).resolve().parent / "msg"
_SEP = "\n" + "=" * 80 + "\n"

#: control_msgs' md5sums (as every generated control_msgs library states them).
REAL_MD5 = {
    "GripperCommand": "680acaff79486f017132a7f198d40f08",
    "GripperCommandGoal": "86fd82f4ddc48a4cb6856cfa69217e43",
    "GripperCommandResult": "e4cbff56d3562bcf113da5a5adeef91f",
    "GripperCommandFeedback": "e4cbff56d3562bcf113da5a5adeef91f",
    "GripperCommandActionGoal": "aa581f648a35ed681db2ec0bf7a82bea",
    "GripperCommandAction": "950b2a6ebe831f5d4f4ceaba3d8be01e",
    "FollowJointTrajectoryResult": "493383b18409bfb604b4e26c676401d2",
    "FollowJointTrajectoryAction": "bc4f9b743838566551c0390c65f1a248",
}
#: Each action and the plain messages of control_msgs it uses.
ACTIONS = {"GripperCommand": ("GripperCommand",), "FollowJointTrajectory": ("JointTolerance",)}


def _strip(text: str) -> str:
    return "\n".join(line.split("#", 1)[0].rstrip() for line in text.splitlines() if line.split("#", 1)[0].strip())


def _definitions(name: str) -> dict[str, str]:
    """Type name (without package) -> .msg text: the action ``name`` expanded as genaction does,
    and the messages it uses."""
    goal, result, feedback = (_strip(part) for part in (_HERE / f"{name}.action").read_text().split("\n---\n"))
    out = {msg: _strip((_HERE / f"{msg}.msg").read_text()) for msg in ACTIONS[name]}
    out.update(
        {
            f"{name}Goal": goal,
            f"{name}Result": result,
            f"{name}Feedback": feedback,
            f"{name}ActionGoal": f"Header header\nactionlib_msgs/GoalID goal_id\n{name}Goal goal",
            f"{name}ActionResult": f"Header header\nactionlib_msgs/GoalStatus status\n{name}Result result",
            f"{name}ActionFeedback": f"Header header\nactionlib_msgs/GoalStatus status\n{name}Feedback feedback",
            f"{name}Action": (
                f"{name}ActionGoal action_goal\n{name}ActionResult action_result\n{name}ActionFeedback action_feedback"
            ),
        }
    )
    return out


def _own_text(cls: Any) -> str:  # a genpy message class (genpy has no types)
    """A generated ROS class's own definition (its _full_text without the dependencies)."""
    return cls._full_text.split(_SEP)[0]


@lru_cache(maxsize=2)
def classes(action: str = "GripperCommand") -> dict[str, type]:
    """Type name (e.g. "GripperCommandAction") -> genpy class of ``action``'s types, md5sums checked."""
    import actionlib_msgs.msg
    import std_msgs.msg
    from genpy.dynamic import generate_dynamic

    defs = _definitions(action)
    core = f"{action}Action"
    deps = [f"MSG: {PKG}/{n}\n{t}" for n, t in defs.items() if n != core]
    known = [std_msgs.msg.Header, actionlib_msgs.msg.GoalID, actionlib_msgs.msg.GoalStatus]
    if action == "FollowJointTrajectory":
        import trajectory_msgs.msg

        known += [trajectory_msgs.msg.JointTrajectory, trajectory_msgs.msg.JointTrajectoryPoint]
    deps += [f"MSG: {cls._type}\n{_own_text(cls)}" for cls in known]
    generated = generate_dynamic(f"{PKG}/{core}", _SEP.join([defs[core]] + deps))
    out = {name: generated[f"{PKG}/{name}"] for name in defs}
    wrong = {n: out[n]._md5sum for n, md5 in REAL_MD5.items() if n in out and out[n]._md5sum != md5}
    if wrong:
        raise RuntimeError(f"generated control_msgs md5sums differ from control_msgs' own: {wrong}")
    return out
