"""The fixed-rate loop keeps its rate and reports overruns instead of drifting."""

from __future__ import annotations

import threading
import time

import pytest

from common.runtime import RateLoop


def test_rate_loop_runs_at_its_rate():
    stop = threading.Event()
    loop = RateLoop(100.0, stop)
    stamps: list[float] = []

    def step():
        stamps.append(time.monotonic())
        if len(stamps) == 51:
            stop.set()

    loop.run(step)
    span = stamps[-1] - stamps[0]
    assert span == pytest.approx(0.5, abs=0.1)  # 50 periods of 10 ms
    assert loop.ticks == 51


def test_rate_loop_counts_overruns_and_does_not_burst():
    stop = threading.Event()
    loop = RateLoop(200.0, stop)
    stamps: list[float] = []

    def step():
        stamps.append(time.monotonic())
        if len(stamps) == 3:
            time.sleep(0.05)  # ten periods late
        if len(stamps) == 8:
            stop.set()

    loop.run(step)
    assert loop.overruns == 1
    gaps = [b - a for a, b in zip(stamps[3:], stamps[4:])]
    assert min(gaps) > 0.003  # no catch-up burst after the overrun


@pytest.mark.parametrize("rate", [0.0, -5.0, 1e6])
def test_rate_loop_rejects_bad_rate_naming_it(rate):
    with pytest.raises(ValueError, match="rate_hz"):
        RateLoop(rate, threading.Event())


def test_a_log_line_is_cut_to_its_bound_and_says_so():
    import io
    import logging

    from common.runtime import MAX_LOG_LINE, BoundedFormatter

    out = io.StringIO()
    handler = logging.StreamHandler(out)
    handler.setFormatter(BoundedFormatter("%(levelname)s %(message)s"))
    log = logging.getLogger("test.bounded")
    log.addHandler(handler)
    log.propagate = False
    try:
        log.warning("bad payload: %s", "é" * 600_000)  # 1.2 MB of UTF-8
        try:
            raise ValueError("end of story")
        except ValueError:
            log.exception("handler failed on %s", "y" * 10_000)
        log.warning("short and whole")
    finally:
        log.removeHandler(handler)
    text = out.getvalue()
    lines = text.splitlines()
    assert all(len(line.encode()) <= MAX_LOG_LINE for line in lines)
    assert lines[0].startswith("WARNING bad payload: éé") and "bytes cut]" in lines[0]
    record = text[text.index("ERROR handler failed") : text.index("WARNING short")]
    assert "Traceback" in record and "bytes cut]" in record and len(record.encode()) <= MAX_LOG_LINE + 1
    assert record.rstrip().endswith("ValueError: end of story")  # the exception itself is kept
    assert lines[-1] == "WARNING short and whole"
