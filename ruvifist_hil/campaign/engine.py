"""Dask runs the cases: a local cluster (one single-threaded worker process per core) by
default, or an existing scheduler (``--scheduler tcp://host:8786``: a lab server, or a cluster
of dask-jobqueue, docs/campaigns.md).

The cases still to fly are cut into chunks of one mission (each chunk one call of the batch
kernel on a worker, :func:`.worker.run_chunk`); each finished chunk goes to the store at once.
Dask reschedules the chunks of a worker that dies (``distributed.scheduler.allowed-failures``
times); a chunk that kills its workers every time, or raises, becomes rows with the reason.
"""
from __future__ import annotations

import hashlib
import logging
import math
import os
import queue
import threading
from dataclasses import dataclass

from . import cases as cases_mod
from . import rows as rows_mod
from .spec import Campaign


@dataclass
class Outcome:
    done: int  # cases finished in this run
    failures: int
    interrupted: bool


#: Cases per task at most: each finished task is a Parquet part and a CSV append in the sweep
#: process (~17 ms) and a few ms of the scheduler's; the worker cuts a task into kernel batches
#: itself (batch.fly_setups). At least CHUNK_MIN, but for a mission of fewer cases.
CHUNK_MAX, CHUNK_MIN = 256, 4


def chunks(campaign: Campaign, todo: list[int], workers: int) -> list[list[int]]:
    """Chunks of the cases ``todo``, one mission each, in the order they are submitted: as large
    as CHUNK_MAX while much is left, then each a ``2 * workers``-th of what is left (guided
    self-scheduling), so that the workers finish within a few cases of each other, few tasks
    are made (10,000 cases on 2 workers: ~50) and a kill loses little."""
    per_mission = campaign.n_cases // len(campaign.missions)
    by_mission: dict[int, list[int]] = {}
    for i in sorted(todo):
        by_mission.setdefault(i // per_mission, []).append(i)
    out = []
    for idx in by_mission.values():
        k = 0
        for size in chunk_sizes(len(idx), workers):
            out.append(idx[k:k + size])
            k += size
    return out


def chunk_sizes(n: int, workers: int):
    """The sizes :func:`chunks` cuts ``n`` cases of one mission into."""
    share = 2 * max(workers, 1)
    left = n
    while left > 0:
        size = min(CHUNK_MAX, max(CHUNK_MIN, math.ceil(left / share)), left)
        yield size
        left -= size


def local_workers() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _reachable(address: str) -> None:
    """OSError at once if nothing listens at a tcp:// scheduler address (Dask's own connect
    retries a refused connection until its time-out, 10 s, and then says only "timed out")."""
    import socket
    from urllib.parse import urlsplit

    url = urlsplit(address if "://" in address else f"tcp://{address}")
    if url.scheme != "tcp":
        return  # tls://, ucx://, inproc://: Dask's connect alone
    try:
        port = url.port
    except ValueError:
        port = None
    if not url.hostname or port is None:
        raise OSError(f"{address!r} is not an address of the form tcp://host:port")
    try:
        socket.create_connection((url.hostname, port), timeout=10).close()
    except OSError as exc:
        raise OSError(f"nothing answers at {url.hostname}:{port} "
                      f"({exc.strerror or type(exc).__name__}); is the scheduler running?") from None


def client_for(workers: int | None, scheduler: str | None):
    """(client, cluster or None): an existing scheduler, else a local cluster."""
    if scheduler:
        _reachable(scheduler)  # before importing distributed (~2-5 s): an error said at once
    from distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler, timeout="10s"), None
    import dask

    # Dask's sampling profiler costs each worker 1-3 ms of CPU per case (a case's kernel is ~6 ms),
    # its system monitor and event-loop tick ~3 s of CPU per minute in the three processes, and
    # the few large tasks leave work stealing nothing to do (docs/campaigns.md). The nannies hand
    # the workers the config in force when they are made.
    with dask.config.set({"distributed.worker.profile.enabled": False,
                          "distributed.admin.system-monitor.interval": "2s",
                          "distributed.admin.tick.interval": "200ms",
                          "distributed.scheduler.work-stealing": False}):
        cluster = LocalCluster(n_workers=workers or local_workers(), threads_per_worker=1,
                               processes=True, dashboard_address=":0", silence_logs=logging.ERROR,
                               preload=["ruvifist_hil.campaign.worker_setup"])  # Ctrl-C: see there
    return Client(cluster), cluster


def run_chunk(campaign_json: str, indices: list[int], engine: str = "batch") -> list[dict]:
    """The task: :func:`.worker.run_chunk`, imported on the worker (the sweep process itself
    never loads numba or the kernel)."""
    from .worker import run_chunk as fly

    return fly(campaign_json, indices, engine)


def run(campaign: Campaign, store, todo: list[int], progress, stop: threading.Event,
        workers: int | None = None, scheduler: str | None = None, engine: str = "batch") -> Outcome:
    """Fly the cases ``todo`` and store their rows as they finish."""
    if not todo:
        return Outcome(0, 0, False)
    client, cluster = client_for(workers, scheduler)
    n_workers = max(len(client.scheduler_info().get("workers", {})), 1)
    done = failures = 0
    try:
        if stop.is_set():  # a signal while the cluster started: submit nothing
            return Outcome(0, 0, True)
        finished: queue.Queue = queue.Queue()
        cj = campaign.to_json()
        futures = {}
        for chunk in chunks(campaign, todo, workers or n_workers):
            if stop.is_set():  # a signal while submitting: what was submitted is cancelled below
                break
            # the key names the cases (a scheduler that still holds a key answers with its result)
            which = hashlib.sha256(repr((engine, chunk)).encode()).hexdigest()[:12]
            fut = client.submit(run_chunk, cj, chunk, engine, pure=False,
                                key=f"ruvifist-{campaign.digest}-{chunk[0]:06d}-{which}")
            futures[fut.key] = (fut, chunk)
            fut.add_done_callback(finished.put)
        pending = set(futures)
        interrupted = stop.is_set()
        while pending and not stop.is_set():
            try:
                fut = finished.get(timeout=0.25)
            except queue.Empty:
                continue
            if fut.key not in pending:
                continue
            pending.discard(fut.key)
            chunk = futures[fut.key][1]
            try:
                rows = fut.result()
            except Exception as exc:  # noqa: BLE001 - KilledWorker, a bug: rows with the reason
                why = f"error: {type(exc).__name__}: {exc}".splitlines()[0]
                rows = [rows_mod.row(campaign, cases_mod.case(campaign, i), None, why) for i in chunk]
            fut.release()  # the cluster forgets the rows once they are stored
            store.add(campaign, rows)
            n_fail = sum(1 for r in rows if not r["success"])
            done += len(rows)
            failures += n_fail
            progress.update(len(rows), n_fail)
        if pending:
            client.cancel([futures[k][0] for k in pending])
        return Outcome(done, failures, bool(pending) or interrupted)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
