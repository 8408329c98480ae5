"""python -m services.arbiter: NOT IMPLEMENTED YET beyond joining the rig (see README)."""

import sys

from common.runtime import placeholder, service_main

WHAT = "the arbiter body comes in its own issue"

if __name__ == "__main__":
    sys.exit(service_main("arbiter", "The arbiter service. NOT IMPLEMENTED YET: " + WHAT
                          + "; for now it only joins the rig and holds its liveliness token.",
                          None, placeholder("arbiter", WHAT)))
