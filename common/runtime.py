"""How a service process runs: flags, logging, a fixed-rate loop, clean shutdown.

``service_main`` parses the shared session flags plus the service's own, installs SIGINT and
SIGTERM handlers that set a stop event, calls the service's ``run(args, opts, stop)`` and
returns 0 once it has returned (the service closes its node in a ``with`` block). A service
that needs a periodic step uses ``RateLoop``, which sleeps to absolute deadlines and reports
overruns instead of silently drifting.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from typing import Callable, Sequence

from common.extras import MissingExtra
from common.session import SessionOptions, add_session_args, options_from_args
from common.throttle import Throttle

__all__ = [
    "RateLoop",
    "service_main",
    "stop_on_signals",
    "setup_logging",
    "BoundedFormatter",
    "MAX_LOG_LINE",
    "one_zenoh_thread",
    "ZENOH_RUNTIME",
    "loop_overruns",
]

#: zenoh's own runtimes (receive, transmit, accept, network) handed over to its application
#: runtime: one zenoh worker thread per process instead of five. On two cores shared by a rig's
#: seven processes the fewer thread switches save ~22 % of the rig's CPU per simulated second
#: (lockstep demo, per-thread CPU from /proc) and cut a loopback round trip from ~450 to ~300 us.
#: RON syntax of zenoh-runtime; a ZENOH_RUNTIME already in the environment is left alone.
ZENOH_RUNTIME = "(rx: (handover: app), acc: (handover: app), tx: (handover: app), net: (handover: app))"


def one_zenoh_thread() -> None:
    """Set ``ZENOH_RUNTIME`` (unless the user set it) before this process opens its first zenoh
    session: zenoh reads it once, when its runtimes start."""
    os.environ.setdefault("ZENOH_RUNTIME", ZENOH_RUNTIME)


Run = Callable[[argparse.Namespace, SessionOptions, threading.Event], None]


#: Longest log line a service writes (bytes of UTF-8, before the newline): a hostile or broken
#: payload quoted in a warning must not turn one line into a megabyte.
MAX_LOG_LINE = 500


class BoundedFormatter(logging.Formatter):
    """Formats as usual, then cuts the record (traceback included) to ``MAX_LOG_LINE`` bytes,
    saying how much it cut. It keeps the start (time, level, message) and the end (a traceback's
    last frame and the exception, the part that tells what went wrong)."""

    def format(self, record: logging.LogRecord) -> str:
        line = super().format(record)
        raw = line.encode("utf-8", "replace")
        if len(raw) <= MAX_LOG_LINE:
            return line
        keep = MAX_LOG_LINE - 40
        head, tail = (keep * 2) // 5, keep - (keep * 2) // 5
        note = f" ... [{len(raw) - keep} bytes cut] ... "
        return raw[:head].decode("utf-8", "ignore") + note + raw[len(raw) - tail :].decode("utf-8", "ignore")


def setup_logging(name: str, level: str = "INFO") -> None:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(BoundedFormatter(f"%(asctime)s {name} %(levelname)s %(message)s"))
    logging.basicConfig(level=getattr(logging, level.upper(), logging.INFO), handlers=[handler])


_loops: list["RateLoop"] = []  # every RateLoop made in this process (a service makes one or two)


def loop_overruns() -> int:
    """Overruns of every RateLoop this process has made (what a service's stats report)."""
    return sum(loop.overruns for loop in list(_loops))


@dataclass
class RateLoop:
    """Call ``step()`` at ``rate_hz`` until ``stop`` is set.

    Deadlines are absolute (t0 + k/rate), so jitter does not accumulate. A step that ends
    past its deadline is an overrun: counted in ``overruns``, logged at most every 5 s, and
    the schedule restarts from now rather than bursting to catch up.
    """

    rate_hz: float
    stop: threading.Event
    log: logging.Logger = logging.getLogger("sc.rate")
    overruns: int = 0
    ticks: int = 0

    def __post_init__(self) -> None:
        if not (0.0 < self.rate_hz <= 10_000.0):
            raise ValueError(f"rate_hz: {self.rate_hz} is outside (0, 10000]")
        _loops.append(self)

    def run(self, step: Callable[[], object]) -> None:
        period = 1.0 / self.rate_hz
        deadline = time.monotonic() + period
        warn = Throttle()
        while not self.stop.is_set():
            step()
            self.ticks += 1
            now = time.monotonic()
            if now > deadline:
                self.overruns += 1
                if warn.ready():
                    self.log.warning(
                        "loop overrun by %.1f ms (%d overruns in %d ticks)",
                        (now - deadline) * 1e3,
                        self.overruns,
                        self.ticks,
                    )
                deadline = now + period
                continue
            self.stop.wait(deadline - now)
            deadline += period


#: Set by the SIGINT/SIGTERM handler of ``service_main`` with the service's stop event, for what
#: runs before the service's body has the event: a restarted service waiting for the study's
#: context (common.context.recover) gives up at once instead of holding the signal for seconds.
SHUTDOWN = threading.Event()


def stop_on_signals(*events: threading.Event, log: logging.Logger | None = None) -> None:
    """SIGINT and SIGTERM set ``events``: from a thread, never from the signal handler. Event.set
    takes a lock, and a second signal that arrives while the handler holds it (SIGTERM at a
    parent's death right after another, say) runs the handler again on the same thread, which then
    waits for its own lock for good: a robot_sim was found left running that way, its session long
    killed. So the Python handler does nothing; Python's C-level handler writes the signal's number
    to a pipe (``signal.set_wakeup_fd``) that a daemon thread reads. Call it from the main thread."""
    r, w = os.pipe()
    os.set_blocking(w, False)
    signal.set_wakeup_fd(w, warn_on_full_buffer=False)
    wanted = {int(signal.SIGINT), int(signal.SIGTERM)}

    def watch() -> None:
        while True:
            for signum in os.read(r, 64):
                if signum in wanted:
                    if log is not None:
                        log.info("signal %d: stopping", signum)
                    for event in events:
                        event.set()

    threading.Thread(target=watch, name="signals", daemon=True).start()
    for sig in wanted:
        signal.signal(sig, _no_op)


def _no_op(_signum: int, _frame: object) -> None:
    """A Python-level handler, so that the signal is caught (and its number written to the wakeup
    pipe) instead of killing the process."""


def service_main(
    name: str,
    description: str,
    add_args: Callable[[argparse.ArgumentParser], None] | None,
    run: Run,
    argv: Sequence[str] | None = None,
) -> int:
    """Entry point shared by every ``python -m services.<name>``."""
    parser = argparse.ArgumentParser(
        prog=f"python -m services.{name}", description=description, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    if add_args:
        add_args(parser)
    parser.add_argument("--log-level", default="INFO", help="logging level (default INFO)")
    add_session_args(parser)
    args = parser.parse_args(argv)
    setup_logging(name, args.log_level)
    one_zenoh_thread()
    try:
        opts = options_from_args(args)
    except ValueError as exc:
        parser.error(str(exc))
    stop = threading.Event()
    SHUTDOWN.clear()

    stop_on_signals(stop, SHUTDOWN, log=logging.getLogger(f"sc.{name}"))
    try:
        run(args, opts, stop)
    except (ValueError, MissingExtra) as exc:  # bad configuration, an extra missing: exit 2 like argparse
        logging.getLogger(f"sc.{name}").error("%s", exc)
        return 2
    return 0
