"""The recorder on the rig: every sample under ``sc/<rig>/**`` and every liveliness change into
one MCAP segment of the participant (``recording.Recorder``), beside the rig, in its own process
(so a crash of the study orchestrator loses nothing).

Samples are received into a zenoh FIFO channel (``RX_CAPACITY``), filled by zenoh's own threads
without Python: a recorder busy writing (or starved of CPU) never stalls zenoh's delivery, which
would make the publishers drop samples for it (the rig's publishers drop rather than block for
a slow subscriber). A receiver thread takes them in arrival order, in batches (everything waiting, at most every
``BATCH_S``), stamps them with the wall clock and queues them, with the liveliness changes, under
one lock (so the file's order is the order of the stamps); the writer thread decodes, writes and
flushes:
after each TrialEvent, ParticipantInfo or SurveyResponse and at least every ``flush_s``
(closing the chunk and fsyncing). The recorder drops nothing it received (the queue is
unbounded; its depth is logged when it grows past ``BACKLOG_WARN``); a publisher starved of CPU
can still drop a stream sample (state, command, belief, plan, hologram) before it leaves: those
topics drop on congestion, while trial events, acknowledgements, grasp events, participant info
and survey answers block instead (``common.keys.BLOCKING``).
robot_sim's scene (served, never published) is asked for until it answers and recorded on
``/scene``. On stop it records for ``STOP_LINGER_S``
more (what was sent just before the stop is still on its way), then the
subscription is undeclared, the queue drained and the segment finished (summary and footer).
If writing fails (a full disk) the recorder logs it and stops with an error, rather than run on
recording nothing.
"""

from __future__ import annotations

import logging
import queue
import threading
import time

import zenoh

from common import keys
from common.scene import fetch_scene
from common.service import Node
from common.throttle import Throttle
from services.recorder.recording import Recorder

__all__ = ["RecorderNode", "RX_CAPACITY", "BACKLOG_WARN", "STOP_LINGER_S", "BATCH_S"]

log = logging.getLogger("sc.recorder")
#: Samples zenoh holds for the receiver thread (beyond that zenoh's delivery to the recorder waits).
RX_CAPACITY = 1 << 16
#: Samples waiting for the writer above which the recorder says it is falling behind.
BACKLOG_WARN = 10_000
#: Told to stop, the recorder keeps recording this long (s) first: what was sent just before
#: (the last trial_end, the surveys of a runner that stops it right after them) is on its way.
STOP_LINGER_S = 0.3
#: The receiver takes what zenoh delivered at most this often (s), all of it at once: two thread
#: wake-ups per batch instead of per sample (~600 samples/s per rig in lockstep) halves the
#: recorder's CPU. Log times are when a batch was taken, so up to this much after arrival.
BATCH_S = 0.02
_STOP = object()


class RecorderNode:
    """Wires a Recorder to ``node``. ``run(stop)`` blocks until ``stop`` is set, then finishes."""

    def __init__(
        self,
        node: Node,
        recorder: Recorder,
        flush_s: float = 1.0,
        scene_retry_s: float = 1.0,
        linger_s: float = STOP_LINGER_S,
        batch_s: float = BATCH_S,
    ) -> None:
        if not 0.0 < flush_s <= 3600.0:
            raise ValueError(f"flush-s: {flush_s} is outside (0, 3600]")
        self.node, self.recorder, self.flush_s, self.scene_retry_s = node, recorder, flush_s, scene_retry_s
        self.linger_s = linger_s
        self.batch_s = batch_s
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._closed = False
        self._backlog_warn = Throttle()
        self.error: BaseException | None = None
        self.key_expr = keys.rig_wildcard(node.rig)  # every key of the rig
        self._sub = node.session.declare_subscriber(self.key_expr, zenoh.handlers.FifoChannel(RX_CAPACITY))
        self._samples = self._sub.handler
        node.watch_alive(self._on_alive)  # with history: the services already there come first
        node.announce()

    # --- the receiver thread and zenoh's (liveliness): stamp and queue, nothing more ---
    def _put(self, item: tuple) -> None:
        self._put_all([item])

    def _put_all(self, items: list[tuple]) -> None:
        """Stamp ``items`` (in order, strictly increasing) and queue them as one batch."""
        with self._lock:
            if not self._closed:
                t = time.time_ns()
                self._queue.put([(t,) + item for item in items])

    def _receive(self) -> None:
        while True:
            try:
                sample = self._samples.recv()
            except zenoh.ZError:  # undeclared, and everything received taken
                return
            batch = [("sample", str(sample.key_expr), sample.payload.to_bytes())]
            try:
                while (more := self._samples.try_recv()) is not None:
                    batch.append(("sample", str(more.key_expr), more.payload.to_bytes()))
            except zenoh.ZError:  # undeclared while draining: keep what was taken, then stop
                self._put_all(batch)
                return
            self._put_all(batch)
            time.sleep(self.batch_s)  # let the next samples gather: one wake-up per batch, not per sample

    def _on_alive(self, service: str, alive: bool) -> None:
        self._put(("alive", service, alive))

    # --- the writer thread ---
    def _handle(self, item: tuple) -> bool:
        t, kind = item[0], item[1]
        if kind == "sample":
            return self.recorder.on_sample(item[2], item[3], t)
        if kind == "alive":
            self.recorder.on_liveliness(item[2], item[3], t)
        elif kind == "scene":
            self.recorder.on_scene(item[2], t)
        return False

    def _write_loop(self, stop: threading.Event) -> None:
        try:
            self._write()
        except BaseException as exc:  # noqa: BLE001 - a recorder that cannot write must stop, visibly
            log.exception("recording failed; stopping")
            self.error = exc
            stop.set()

    def _write(self) -> None:
        next_flush = time.monotonic() + self.flush_s
        while True:
            try:
                item = self._queue.get(timeout=max(0.0, min(0.2, next_flush - time.monotonic())))
            except queue.Empty:
                item = None
            if item is _STOP:
                return
            if item is not None:
                flush = False
                for one in item:
                    flush = self._handle(one) or flush
                if flush:  # a trial boundary, participant or survey answer: durable before the next batch
                    self.recorder.flush()
                depth = self._queue.qsize()
                if depth > BACKLOG_WARN and self._backlog_warn.ready():
                    log.warning("the writer is %d batches behind", depth)
            if time.monotonic() >= next_flush:
                if self.recorder.unflushed:
                    self.recorder.flush()
                next_flush = time.monotonic() + self.flush_s

    def _fetch_scene(self, stop: threading.Event) -> None:
        while not stop.is_set():
            try:
                scene = fetch_scene(self.node, timeout=self.scene_retry_s)
            except Exception:  # noqa: BLE001 - the session is closing
                return
            if scene is not None:
                self._put(("scene", scene))
                return
            stop.wait(self.scene_retry_s)

    def run(self, stop: threading.Event) -> None:
        receiver = threading.Thread(target=self._receive, name="recorder-receiver", daemon=True)
        receiver.start()
        writer = threading.Thread(target=self._write_loop, args=(stop,), name="recorder-writer", daemon=True)
        writer.start()
        scene_stop = threading.Event()
        scene = threading.Thread(target=self._fetch_scene, args=(scene_stop,), name="recorder-scene", daemon=True)
        scene.start()
        try:
            stop.wait()
            if self.error is None:
                time.sleep(self.linger_s)
        finally:
            scene_stop.set()
            self._sub.undeclare()
            receiver.join(timeout=5.0)
            with self._lock:
                self._closed = True
                self._queue.put(_STOP)
            writer.join()
            scene.join(timeout=self.scene_retry_s + 1.0)
        if self.error is not None:
            raise RuntimeError(f"recording failed: {self.error}") from self.error
        self.recorder.finish()
        r = self.recorder
        log.info(
            "recorded %d messages (%d undecodable) in %d flushes: %s",
            sum(r.counts.values()),
            r.undecodable,
            r.flushes,
            dict(sorted(r.counts.items())),
        )
