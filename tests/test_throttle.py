"""Rate-limited warnings: at most one per period."""

from __future__ import annotations

import time

from common.throttle import Throttle


def test_throttle_is_ready_once_per_period():
    t = Throttle(0.1)
    assert t.ready() and not t.ready() and not t.ready()
    time.sleep(0.12)
    assert t.ready() and not t.ready()
