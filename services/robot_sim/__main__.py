"""python -m services.robot_sim: NOT IMPLEMENTED YET beyond joining the rig (see README)."""

import sys

from common.runtime import placeholder, service_main

WHAT = "the robot_sim body comes in its own issue"

if __name__ == "__main__":
    sys.exit(service_main("robot_sim", "The robot_sim service. NOT IMPLEMENTED YET: " + WHAT
                          + "; for now it only joins the rig and holds its liveliness token.",
                          None, placeholder("robot_sim", WHAT)))
