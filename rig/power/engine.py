"""Running a power analysis's simulations as Dask tasks: one task a pool participant, one task a
study's analysis.

The engine is ``distributed``: a ``LocalCluster`` (a worker process per core, one thread each:
the simulations are pure Python) unless ``scheduler`` names one the lab already runs
(``tcp://HOST:8786``; its workers need this project importable: run ``dask worker`` from the
repository with ``PYTHONPATH`` set to it, or with the package installed). Each result is kept in
the output folder as it arrives (rig/power/cache.py), so an interrupted run resumes with what is
missing. A worker that dies loses only the tasks it was running: the scheduler runs them again
elsewhere (each is a function of its arguments alone, so any worker gives the same result).

Two phases: the pool, then the studies, each study task reading the pool from every worker's
memory (scattered to all of them once: a worker that comes back after a death gets it from
another).
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from typing import Callable, Iterator

from rig.power.cache import ResultCache
from rig.power.draws import study_members
from rig.power.outcome import study_outcome
from rig.power.pool import PoolEntry, PoolKey, pool_keys, run_pool_entry
from rig.power.settings import PowerSettings

__all__ = ["cluster_client", "run_simulations", "Simulations"]

Simulations = tuple[dict[PoolKey, PoolEntry], dict[tuple[int, int], dict]]


@contextlib.contextmanager
def cluster_client(scheduler: str | None = None, workers: int | None = None) -> Iterator[object]:
    """A ``distributed.Client``: of ``scheduler``, or of a LocalCluster of ``workers`` processes
    (default: one per core) closed on exit."""
    from distributed import Client, LocalCluster

    if scheduler:
        with Client(scheduler, timeout="30s") as client:
            yield client
        return
    n = workers or os.cpu_count() or 1
    logging.getLogger("distributed").setLevel(logging.WARNING)  # the in-process scheduler's INFO lines
    # On loopback, on free ports, no dashboard (a power run is read from its progress bar).
    with (
        LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            scheduler_port=0,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


def _study_task(pool: dict[PoolKey, PoolEntry], seed: int, participants: int, study: int, per_condition: int) -> dict:
    return study_outcome([pool[k] for k in study_members(seed, participants, study, per_condition)])


def run_simulations(
    settings: PowerSettings,
    cache: ResultCache,
    client,
    progress: Callable[[str, int, int], Callable[[], None]] | None = None,
) -> Simulations:
    """Every pool participant and every study of ``settings``, from the cache or from ``client``'s
    workers. ``progress(phase, total, done)`` returns a callable called once per completed task."""
    from distributed import as_completed

    tag = _tag(settings)
    pool = {e.key: e for e in map(PoolEntry.from_json, cache.read("pool.jsonl"))}
    keys = [k for k in pool_keys(settings.pool) if k not in pool]
    tick = progress("pool", settings.pool * 3, settings.pool * 3 - len(keys)) if progress else (lambda: None)
    futures = [
        client.submit(
            run_pool_entry,
            settings.seed,
            k,
            settings.people,
            settings.objects,
            settings.max_attempt_s,
            key=f"sc-pool-{k.name}-{tag}",
            pure=False,
        )
        for k in keys
    ]
    for future in as_completed(futures):
        entry: PoolEntry = future.result()
        pool[entry.key] = entry
        cache.append("pool.jsonl", entry.as_json())
        tick()
    pool = {k: pool[k] for k in pool_keys(settings.pool)}

    studies: dict[tuple[int, int], dict] = {}
    for d in cache.read("studies.jsonl"):
        studies[(int(d["participants"]), int(d["study"]))] = d["outcome"]
    todo = [(n, i) for n in settings.participants for i in range(settings.studies) if (n, i) not in studies]
    total = len(settings.participants) * settings.studies
    tick = progress("studies", total, total - len(todo)) if progress else (lambda: None)
    if todo:
        # One object on every worker (scatter of a dict would scatter each value under its key).
        [shared] = client.scatter([pool], broadcast=True, hash=False)
        study_of = {
            client.submit(
                _study_task, shared, settings.seed, n, i, settings.pool, key=f"sc-study-{n}-{i}-{tag}", pure=False
            ): (n, i)
            for n, i in todo
        }
        for future in as_completed(study_of):
            n, i = study_of[future]
            outcome = future.result()
            studies[(n, i)] = outcome
            cache.append("studies.jsonl", {"participants": n, "study": i, "outcome": outcome})
            tick()
    return pool, studies


def _tag(settings: PowerSettings) -> str:
    """Task keys unique to these settings: a scheduler shared by several runs keeps them apart."""
    import hashlib
    import json

    return hashlib.sha256(json.dumps(settings.fingerprint(), sort_keys=True).encode()).hexdigest()[:12]


def tqdm_progress(phase: str, total: int, done: int) -> Callable[[], None]:
    """A progress bar on stderr (none when stderr is not a terminal)."""
    from tqdm import tqdm

    bar = tqdm(
        total=total,
        initial=done,
        unit="participant" if phase == "pool" else "study",
        desc=phase,
        file=sys.stderr,
        disable=None,
    )
    if done >= total:
        bar.close()

    def tick() -> None:
        bar.update(1)
        if bar.n >= total:
            bar.close()

    return tick
