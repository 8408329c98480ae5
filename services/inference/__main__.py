"""python -m services.inference: HMM goal inference over grasps (paper Eqs. 1-5).

Answers every UserCommand with a Belief on sc/<rig>/inference/belief; see
services/inference/node.py for the wiring and services/inference/config.py for the defaults.
"""

import os
import sys

# One update is a few small numpy products; BLAS threads only add jitter (and, on a busy
# machine, milliseconds). Set before numpy is imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from common.runtime import service_main  # noqa: E402
from services.inference.node import NAME, add_args, run  # noqa: E402

if __name__ == "__main__":
    sys.exit(service_main(NAME, __doc__.split("\n\n")[0], add_args, run))
