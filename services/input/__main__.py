"""python -m services.input: the operator's input on the rig (gamepad, keyboard, simulated
operator or replay of a recording), publishing UserCommand. See services/input/node.py."""

import sys

from common.runtime import service_main
from services.input.node import add_args, run

if __name__ == "__main__":
    sys.exit(service_main("input", __doc__, add_args, run))
