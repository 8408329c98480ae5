"""Rate-limited warnings: a repeated problem (bad payloads, lockstep timeouts, overruns) is
logged at most once per period, with a running count, instead of flooding the log."""

from __future__ import annotations

import time

__all__ = ["LOG_EVERY_S", "Throttle"]

#: The rig's period between two warnings about the same thing.
LOG_EVERY_S = 5.0


class Throttle:
    """``ready()`` is True at most once per ``every_s`` (the first call always is)."""

    def __init__(self, every_s: float = LOG_EVERY_S) -> None:
        self.every_s = every_s
        self._last = -float("inf")

    def ready(self) -> bool:
        now = time.monotonic()
        if now - self._last < self.every_s:
            return False
        self._last = now
        return True
