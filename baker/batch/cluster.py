"""The batch on a Dask cluster (`bake --scheduler ADDRESS`; pip install 'baker[cluster]').

One task per asset runs the same task.bake_job as a local worker, on the worker, so the
summary, the cache and the exit codes are the local batch's; the workers read the inputs and
write DIR/<stem>/ at the paths the client gave, so they need the client's file system (a
shared one, across machines). A worker process bakes one asset at a time whatever its
--nthreads, since a bake's numba kernels already use all of its cores: start one worker
process per machine (`dask worker ADDRESS --nthreads 1`).

dask.distributed is imported only here, when a batch asks for a cluster.
"""

from __future__ import annotations

import threading
import time
import uuid
from pathlib import Path
from typing import Callable

from ..errors import ClusterError
from .task import bake_job, failed_summary

_INSTALL_HINT = "pip install 'baker[cluster]'"
# One bake at a time in a worker process (see the module).
_ONE_BAKE = threading.Lock()


def connect(scheduler, timeout: float = 10.0):
    """A distributed.Client for a scheduler's address or scheduler file (or the Client given)."""
    distributed = _distributed()
    if isinstance(scheduler, distributed.Client):
        return scheduler
    target = {"scheduler_file": str(scheduler)} if Path(str(scheduler)).is_file() else {"address": str(scheduler)}
    try:
        return distributed.Client(**target, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ClusterError(f"cannot reach the Dask scheduler at {scheduler}: {' '.join(str(exc).split())}") from None


def run_on_cluster(todo: list[tuple], scheduler, on_start: Callable, on_finish: Callable, on_tick: Callable,
                   tick_seconds: float = 0.5) -> None:
    """Bake every (index, job, record) of `todo` on the cluster; on_start(index) as its tasks
    are sent, on_finish(index, summary) as each asset ends, on_tick() in between."""
    distributed = _distributed()
    client = connect(scheduler)
    futures, jobs, started = {}, {}, {}
    for index, job, record in todo:
        future = client.submit(_bake_on_worker, job, record, key=f"bake-{job.stem}-{uuid.uuid4().hex[:8]}",
                               pure=False)
        futures[future], jobs[index], started[index] = index, job, time.perf_counter()
        on_start(index)
    pending = distributed.as_completed(list(futures), loop=client.loop)
    ticked = time.perf_counter()
    while not pending.is_empty():
        if not pending.has_ready():
            time.sleep(0.05)
            if time.perf_counter() - ticked >= tick_seconds:
                ticked = time.perf_counter()
                on_tick()
            continue
        for future in pending.next_batch(block=False):
            index = futures.pop(future)
            on_finish(index, _summary(future, jobs[index], time.perf_counter() - started[index]))
            future.release()


def _bake_on_worker(job, record) -> dict:
    """task.bake_job on a worker, one bake at a time per worker process; the summary names
    the worker."""
    from distributed import get_worker

    with _ONE_BAKE:
        summary = bake_job(job, record)
    return dict(summary, worker=get_worker().address)


def _summary(future, job, seconds: float) -> dict:
    """The task's summary, or a failed one saying why the cluster gave none."""
    if future.status == "finished":
        return future.result()
    if future.status == "cancelled":
        return failed_summary(job, "the cluster cancelled its task (the scheduler went away?)", seconds)
    error = future.exception()
    if type(error).__name__ == "KilledWorker":
        return failed_summary(job, f"every cluster worker that baked it died ({error})", seconds)
    return failed_summary(job, error, seconds)


def _distributed():
    try:
        import distributed
    except ImportError:
        raise ClusterError(f"--scheduler needs dask.distributed, which is not installed: {_INSTALL_HINT}") from None
    return distributed
