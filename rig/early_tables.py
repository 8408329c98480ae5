"""Reading each participant's recording for the tables as soon as the participant is complete,
while the other participants run, at the lowest CPU priority: on a machine whose cores the rigs
keep busy the reading takes the moments they leave idle (a rig waiting for its next
participant's recorder, the last participant running alone), so that little of it is left for
after the trials. The tables stay what ``write_tables`` makes of the recordings alone: it takes
a result read here only for the very files it would read (same paths, sizes and modification
times), and reads the others itself.

The readers are a process pool of the ``spawn`` kind (the study's process has zenoh's threads
running: a fork could copy a lock one of them holds), each at ``nice`` 19 and gone within a
second of the study's process, like every other process the study starts.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import threading
import time
from concurrent.futures import BrokenExecutor, Future, ProcessPoolExecutor
from pathlib import Path

__all__ = ["EarlyTables", "Fingerprint", "fingerprint"]

log = logging.getLogger("sc.study")

#: (path, size, mtime_ns) of each segment, in order: what a result read early was read from.
Fingerprint = tuple[tuple[str, int, int], ...]


def fingerprint(paths: list[Path]) -> Fingerprint:
    return tuple((str(p), (st := p.stat()).st_size, st.st_mtime_ns) for p in paths)


def _lowly(parent: int) -> None:
    """Pool worker initializer: lowest priority, and gone within a second of the study's
    process (a watch of the parent's pid; not PR_SET_PDEATHSIG, which fires when the *thread*
    that started the worker ends: a rig's thread that ran out of participants)."""
    os.nice(19)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


class EarlyTables:
    """``submit`` a complete participant's segments; ``results`` gives what was read, by
    participant, with the fingerprint of the files it was read from. ``close`` when done."""

    def __init__(self, max_attempt_s: float, workers: int | None = None) -> None:
        self.max_attempt_s = max_attempt_s
        self._workers = max(1, workers or os.cpu_count() or 1)
        self._pool: ProcessPoolExecutor | None = None
        self._jobs: dict[str, tuple[Fingerprint, Future]] = {}
        self._lock = threading.Lock()  # each rig's thread submits its own participants
        self._closed = False

    def submit(self, recordings: Path, participant: str) -> None:
        """Start reading ``participant``'s segments in ``recordings`` (it is complete: its
        recorder has stopped). Never raises: what is not read here ``write_tables`` reads."""
        from services.recorder.segments import expand_recordings
        from services.recorder.tables import read_participant

        try:
            paths = expand_recordings([recordings]).get(participant, [])
            print_ = fingerprint(paths)
        except OSError as exc:
            log.warning("not reading %s's recording early: %s", participant, exc)
            return
        if not paths:
            return
        with self._lock:
            if self._closed:
                return
            if self._pool is None:  # started with the first complete participant, not before
                self._pool = ProcessPoolExecutor(
                    self._workers,
                    mp_context=multiprocessing.get_context("spawn"),
                    initializer=_lowly,
                    initargs=(os.getpid(),),
                )
            try:
                job = self._pool.submit(read_participant, (paths, self.max_attempt_s))
            except BrokenExecutor as exc:  # a reader died (killed, crashed): the pool takes no more
                log.warning("not reading %s's recording early: %s", participant, exc)
                return
            self._jobs[participant] = (print_, job)

    def results(self) -> dict[str, tuple[Fingerprint, tuple[list, list, list]]]:
        """Participant -> (fingerprint, what ``services.recorder.tables.read_participant`` returned), for every job that
        succeeded (one that failed is left out: ``write_tables`` reads that participant itself)."""
        out = {}
        for participant, (print_, job) in self._jobs.items():
            try:
                out[participant] = (print_, job.result())
            except Exception:  # noqa: BLE001 - read again by write_tables, which reports its own errors
                continue
        return out

    def close(self) -> None:
        with self._lock:
            pool, self._pool, self._closed = self._pool, None, True
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
