"""rig.early_tables: a reader of the pool that dies (killed, crashed) costs its early results
only, never the study: ``submit`` does not raise on the broken pool (a study on main failed so,
BrokenProcessPool from submit, its tables unwritten), ``results`` leaves those participants out
(``write_tables`` reads them itself) and ``close`` returns."""

from __future__ import annotations

import os
import signal

from rig.early_tables import EarlyTables
from tests.conftest import wait_for


def test_a_killed_reader_costs_its_early_results_and_never_raises(tmp_path):
    recordings = tmp_path / "recordings"
    recordings.mkdir()
    for participant in ("P01", "P02"):
        (recordings / f"participant-{participant}.mcap").write_bytes(b"not read: its reader is killed first")
    tables = EarlyTables(max_attempt_s=60.0, workers=1)
    try:
        tables.submit(recordings, "P01")
        pool = tables._pool
        assert pool is not None
        assert wait_for(lambda: len(pool._processes) == 1, timeout=30.0)
        for pid in list(pool._processes):
            os.kill(pid, signal.SIGKILL)
        assert wait_for(lambda: pool._broken, timeout=30.0)
        tables.submit(recordings, "P02")  # the pool is broken: not read early, and no exception
        assert tables.results() == {}
    finally:
        tables.close()
