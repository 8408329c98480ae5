"""``python -m bench``: the benchmark suite's one table (bench/suite.py)."""

import sys

from bench.suite import main

if __name__ == "__main__":
    sys.exit(main())
