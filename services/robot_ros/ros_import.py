"""Makes Debian's ROS 1 Python packages importable in this process, and only in it.

Why this way: Debian 12 ships rospy, actionlib and the message packages for its own Python 3.11
in /usr/lib/python3/dist-packages, pure Python apart from a few stdlib-ABI extensions; the rig
runs in a virtualenv of another 3.11 build (pyenv's, or the image's /opt/venv). Appending that
directory to sys.path *last* lets the bridge import rospy while every package the venv has
(numpy, pinocchio, zenoh, msgspec) still comes from the venv. A second process under
/usr/bin/python3 behind a pipe would also work, but would have to redo the state and limit
computation (pinocchio is in the venv only) or add a hop and a second watchdog to every
command. Nothing else in the project imports ROS: it stays ROS-free.
"""

from __future__ import annotations

import os
import sys

__all__ = ["ROS_DIST_PACKAGES", "import_ros", "RosMissing"]

#: Where Debian installs python3-rospy and friends; SC_ROS_PYTHONPATH overrides it (a ROS
#: install elsewhere, e.g. /opt/ros/noetic/lib/python3/dist-packages).
ROS_DIST_PACKAGES = os.environ.get("SC_ROS_PYTHONPATH", "/usr/lib/python3/dist-packages")


class RosMissing(RuntimeError):
    """rospy (or a message package) cannot be imported: says which and how to install it."""


def import_ros() -> None:
    """Put the ROS packages on sys.path (after everything else) and check they import."""
    for path in ROS_DIST_PACKAGES.split(os.pathsep):
        if path and path not in sys.path:
            sys.path.append(path)
    try:
        import actionlib  # noqa: F401
        import genpy  # noqa: F401
        import geometry_msgs.msg  # noqa: F401
        import rospy  # noqa: F401
        import sensor_msgs.msg  # noqa: F401
    except ImportError as exc:
        raise RosMissing(
            f"ROS 1 Python packages are missing ({exc}); on Debian 12: apt-get install ros-core "
            "python3-rospy python3-sensor-msgs python3-geometry-msgs python3-actionlib python3-genpy "
            "python3-trajectory-msgs "
            f"(looked in {ROS_DIST_PACKAGES}; set SC_ROS_PYTHONPATH for another ROS install)"
        ) from exc
