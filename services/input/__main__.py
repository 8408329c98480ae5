"""python -m services.input: NOT IMPLEMENTED YET beyond joining the rig (see README)."""

import sys

from common.runtime import placeholder, service_main

WHAT = "the input body comes in its own issue"

if __name__ == "__main__":
    sys.exit(service_main("input", "The input service. NOT IMPLEMENTED YET: " + WHAT
                          + "; for now it only joins the rig and holds its liveliness token.",
                          None, placeholder("input", WHAT)))
