"""python -m services.viz_bridge: NOT IMPLEMENTED YET beyond joining the rig (see README)."""

import sys

from common.runtime import placeholder, service_main

WHAT = "the viz_bridge body comes in its own issue"

if __name__ == "__main__":
    sys.exit(service_main("viz_bridge", "The viz_bridge service. NOT IMPLEMENTED YET: " + WHAT
                          + "; for now it only joins the rig and holds its liveliness token.",
                          None, placeholder("viz_bridge", WHAT)))
