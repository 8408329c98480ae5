"""python -m services.arbiter: the assistive controller and the linear blend on the rig.

Answers every RobotState / UserCommand with a RobotCommand u* = alpha u_r + (1 - alpha) u_h
and an AssistPlan for the viz bridge (see services/arbiter/node.py). Examples:

  python -m services.arbiter --alpha 0.5
  python -m services.arbiter --lockstep --rig study1 --connect tcp/127.0.0.1:7447
"""

import sys

from common.runtime import service_main
from services.arbiter.node import add_args, run

if __name__ == "__main__":
    sys.exit(service_main("arbiter", __doc__, add_args, run))
