"""control_msgs' GripperCommand action classes, generated with genpy from its definitions.

Debian packages no control_msgs, so the definitions are kept here (msg/GripperCommand.msg and
msg/GripperCommand.action, as control_msgs defines them) and expanded the way actionlib's
genaction does (Action, ActionGoal, ActionResult, ActionFeedback, Goal, Result, Feedback), then
turned into classes by ``genpy.dynamic.generate_dynamic``. A ROS peer checks the md5sum of a
topic's type: ``REAL_MD5`` holds control_msgs' own (what a Fetch's gripper controller expects),
and ``classes`` refuses to hand out classes whose md5sums differ.

Needs the ROS packages on sys.path (ros_import.import_ros).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

__all__ = ["classes", "REAL_MD5", "PKG"]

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
}


def _strip(text: str) -> str:
    return "\n".join(line.split("#", 1)[0].rstrip() for line in text.splitlines() if line.split("#", 1)[0].strip())


def _definitions() -> dict[str, str]:
    """Type name (without package) -> .msg text, the action expanded as genaction does."""
    goal, result, feedback = (_strip(part) for part in (_HERE / "GripperCommand.action").read_text().split("\n---\n"))
    name = "GripperCommand"
    return {
        name: _strip((_HERE / "GripperCommand.msg").read_text()),
        f"{name}Goal": goal,
        f"{name}Result": result,
        f"{name}Feedback": feedback,
        f"{name}ActionGoal": f"Header header\nactionlib_msgs/GoalID goal_id\n{name}Goal goal",
        f"{name}ActionResult": f"Header header\nactionlib_msgs/GoalStatus status\n{name}Result result",
        f"{name}ActionFeedback": f"Header header\nactionlib_msgs/GoalStatus status\n{name}Feedback feedback",
        f"{name}Action": (f"{name}ActionGoal action_goal\n{name}ActionResult action_result\n"
                          f"{name}ActionFeedback action_feedback"),
    }


def _own_text(cls: type) -> str:
    """A generated ROS class's own definition (its _full_text without the dependencies)."""
    return cls._full_text.split(_SEP)[0]


@lru_cache(maxsize=1)
def classes() -> dict[str, type]:
    """Type name (e.g. "GripperCommandAction") -> genpy class, md5sums checked."""
    import actionlib_msgs.msg
    import std_msgs.msg
    from genpy.dynamic import generate_dynamic

    defs = _definitions()
    core = "GripperCommandAction"
    deps = [f"MSG: {PKG}/{n}\n{t}" for n, t in defs.items() if n != core]
    deps += [f"MSG: std_msgs/Header\n{_own_text(std_msgs.msg.Header)}",
             f"MSG: actionlib_msgs/GoalID\n{_own_text(actionlib_msgs.msg.GoalID)}",
             f"MSG: actionlib_msgs/GoalStatus\n{_own_text(actionlib_msgs.msg.GoalStatus)}"]
    generated = generate_dynamic(f"{PKG}/{core}", _SEP.join([defs[core]] + deps))
    out = {name: generated[f"{PKG}/{name}"] for name in defs}
    wrong = {n: out[n]._md5sum for n, md5 in REAL_MD5.items() if out[n]._md5sum != md5}
    if wrong:
        raise RuntimeError(f"generated control_msgs md5sums differ from control_msgs' own: {wrong}")
    return out
