"""The batch on a Dask cluster (`bake --scheduler ADDRESS`; pip install 'baker[cluster]').

One task per asset runs the same task.bake_job as a local worker, on the worker, so the
summary, the cache and the exit codes are the local batch's; the workers read the inputs and
write DIR/<stem>/ at the paths the client gave, so they need the client's file system (a
shared one, across machines). A worker process bakes one asset at a time whatever its
--nthreads, since a bake's numba kernels already use all of its cores: start one worker
process per machine (`dask worker ADDRESS --nthreads 1`).

An asset with split_texels N > 1 is split instead: `prepare` runs the bake up to its second
bounce and plans it (pipeline.prepare_bake: the light trees, texel tiles, method and
visibility, built once), `plan` takes the plan out of it, N `part` tasks each evaluate one
share of the texel tiles (gather.indirect_parts), the plan sent to every worker that runs
one, and `finish` assembles the parts, bakes the bounces after the second (each needs the one
before it whole), dilates and writes the outputs as a whole bake does. With sparse receivers
(--sparse-levels, receivers.py) the gather runs in rounds, each N parts: a `round` task
between two puts the parts into every texel's sums (a check's parts measure the interpolation
instead, gather.next_round) and plans the next round's texels.
The lightmap is the whole bake's, bit for bit (tests/test_cluster.py).

dask.distributed is imported only here, when a batch asks for a cluster.
"""

from __future__ import annotations

import threading
import time
import uuid
import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

from ..errors import BakeWarning, ClusterError
from ..gather import GatherSums, IndirectPart, evaluate_indirect, gather_sums, indirect_parts, next_round
from ..pipeline import PreparedBake, finish_bake, prepare_bake
from ..receivers import most_gather_rounds
from .task import asset_summary, bake_job, failed_summary, write_job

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
    client = connect(scheduler)
    try:
        _run(client, todo, on_start, on_finish, on_tick, tick_seconds)
    finally:
        if client is not scheduler:  # made here: closed here
            client.close()


def _run(client, todo, on_start, on_finish, on_tick, tick_seconds) -> None:
    distributed = _distributed()
    futures, jobs, started = {}, {}, {}
    for index, job, record in todo:
        tag = f"{job.stem}-{uuid.uuid4().hex[:8]}"
        if job.split_texels > 1:
            future = _submit_split(client, job, record, tag)
        else:
            future = client.submit(_bake_on_worker, job, record, key=f"bake-{tag}", pure=False)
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
    the worker (`workers`, as a split asset's names those of its tasks)."""
    with _ONE_BAKE:
        summary = bake_job(job, record)
    return dict(summary, workers=[_worker()])


def _submit_split(client, job, record, tag: str):
    """The tasks of an asset whose second bounce is split (see the module); the future of its
    summary."""
    prepared = client.submit(_prepare_on_worker, job, key=f"prepare-{tag}", pure=False)
    state = client.submit(_first_round, prepared, key=f"plan-{tag}", pure=False)
    # as many rounds as the gather may take: those after its last carry its parts to `finish`
    for number in range(most_gather_rounds(job.options.sparse_levels)):
        if number:
            state = client.submit(_next_round_on_worker, state, *parts, key=f"round-{tag}-{number}", pure=False)
        parts = [client.submit(_part_on_worker, state, job.split_texels, share, key=f"part-{tag}-{number}-{share}",
                               pure=False) for share in range(job.split_texels)]
    return client.submit(_finish_on_worker, job, record, prepared, state, *parts, key=f"finish-{tag}", pure=False)


# A failing task returns its exception rather than raising it (a raised one is a traceback in
# the worker's log), and the tasks after it hand it on to `finish`, which makes it the summary.


@dataclass(frozen=True)
class _Prepared:
    bake: PreparedBake | None
    warnings: list
    seconds: float
    worker: str
    error: Exception | None = None


@dataclass(frozen=True)
class _Part:
    part: IndirectPart | None  # None: it failed, or there were fewer tiles than parts
    seconds: float
    worker: str
    error: Exception | None = None


def _prepare_on_worker(job) -> _Prepared:
    started = time.perf_counter()
    prepared, error = None, None
    with _ONE_BAKE, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", BakeWarning)
        try:
            prepared = prepare_bake(job.source, job.options, lights_file=job.lights_file,
                                    extra_lights=job.extra_lights)
        except Exception as exc:  # noqa: BLE001 (see above)
            error = exc
    messages = [str(w.message) for w in caught if issubclass(w.category, BakeWarning)]
    return _Prepared(prepared, messages, time.perf_counter() - started, _worker(), error)


@dataclass(frozen=True)
class _Round:
    """A round of the second bounce's gather (gather.next_round): its plan, and every texel's
    sums, which the rounds before it filled (None for a gather in one round)."""

    plan: object
    sums: GatherSums | None
    error: Exception | None = None
    most_parts: int = 0  # the most parts a round before it was evaluated in
    carried: tuple = ()  # after the gather's last round (its plan took fewer than were laid out): that round's parts

    def over(self) -> bool:
        """Was the plan's round the gather's last?"""
        return self.plan is not None and self.plan.last_round()


def _first_round(prepared: _Prepared) -> _Round:
    plan = prepared.bake.plan if prepared.bake is not None else None
    rounds = plan is not None and not plan.last_round()
    return _Round(plan, gather_sums(plan) if rounds else None)


def _next_round_on_worker(state: _Round, *parts: _Part) -> _Round:
    error = state.error or next((part.error for part in parts if part.error is not None), None)
    if state.plan is None or error is not None:
        return _Round(None, None, error)
    if state.over():
        return replace(state, carried=state.carried or parts)
    done = [part.part for part in parts if part.part is not None]
    try:
        plan = next_round(state.plan, state.sums, done)
    except Exception as exc:  # noqa: BLE001 (see above)
        return _Round(None, None, exc)
    return _Round(plan, state.sums, most_parts=max(state.most_parts, len(done)))


def _part_on_worker(state: _Round, count: int, number: int) -> _Part:
    started = time.perf_counter()
    part, error = None, None
    plan = state.plan
    if plan is not None and not state.carried:
        shares = indirect_parts(plan, count)
        if number < len(shares):
            with _ONE_BAKE:
                try:
                    part = evaluate_indirect(plan, shares[number])
                except Exception as exc:  # noqa: BLE001 (see above)
                    error = exc
    return _Part(part, time.perf_counter() - started, _worker(), error)


def _finish_on_worker(job, record, prepared: _Prepared, state: _Round, *parts: _Part) -> dict:
    started = time.perf_counter()
    parts = state.carried or parts
    evaluated = sum(part.seconds for part in parts)
    error = prepared.error or state.error or next((part.error for part in parts if part.error is not None), None)
    if error is None:
        with _ONE_BAKE:
            try:
                done = [part.part for part in parts if part.part is not None]
                result = finish_bake(prepared.bake, done, evaluated, state.plan, state.sums,
                                     max(state.most_parts, len(done)))
                report = write_job(job, result, record, prepared.warnings)
            except Exception as exc:  # noqa: BLE001 (see above)
                error = exc
    seconds = prepared.seconds + evaluated + time.perf_counter() - started
    if error is not None:
        return failed_summary(job, error, seconds)
    workers = sorted({prepared.worker, _worker(), *(part.worker for part in parts)})
    return dict(asset_summary(job, "baked", seconds, report), workers=workers)


def _worker() -> str:
    from distributed import get_worker

    return get_worker().address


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
