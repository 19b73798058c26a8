"""A batch from start to end: its output folders locked, what killed runs left removed, the
cache asked for every asset, the rest baked by local worker processes or a Dask cluster, one
summary entry per asset in the jobs' order."""

from __future__ import annotations

import contextlib
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ..atomic import remove_stale_temporaries
from ..errors import OptionsError
from .cache import cache_record, cached_report
from .jobs import AssetJob
from .local import default_jobs, run_in_workers
from .task import STATUSES, asset_summary, bake_job, failed_summary

LOCK_NAME = ".bake.lock"


@dataclass(frozen=True)
class BatchProgress:
    """What a batch has done so far, for a progress display (the library prints nothing)."""

    done: int
    total: int
    counts: dict  # {status: assets}
    running: tuple[str, ...]  # the inputs being baked
    elapsed: float  # seconds since the batch started
    finished: dict | None = field(default=None)  # the summary of the asset that just finished; None: time passed


def run_batch(jobs: list[AssetJob], workers: int | None = None, scheduler=None, force: bool = False,
              progress: Callable[[BatchProgress], None] | None = None) -> list[dict]:
    """Bake every job that its cache does not hold (all with force) and return the summary
    entries (task.asset_summary), in the jobs' order.

    workers: local worker processes (default: one per two cores). scheduler: a Dask
    scheduler's address, a scheduler file, or a distributed.Client: the bakes become tasks
    on that cluster instead (cluster.py), each job's second bounce split into
    `job.split_texels` tasks where that is above 1.
    """
    tracker = _Tracker(jobs, progress)
    with contextlib.ExitStack() as locks:
        for out_dir in sorted({job.folder.parent for job in jobs}):
            out_dir.mkdir(parents=True, exist_ok=True)
            locks.enter_context(_locked(out_dir))
        todo = []
        for index, job in enumerate(jobs):
            started = time.perf_counter()
            for path in job.every_output():  # a killed run's temporary files
                remove_stale_temporaries(path)
            record = cache_record(job)
            report = None if force else cached_report(job, record["key"])
            if report is None:
                todo.append((index, job, record))
            else:
                tracker.finish(index, asset_summary(job, "cached", time.perf_counter() - started, report))
        if todo and scheduler is not None:
            from .cluster import run_on_cluster

            run_on_cluster(todo, scheduler, tracker.start, tracker.finish, tracker.tick)
        elif todo:
            def done(index, result):
                if not isinstance(result, dict):  # the worker died under it
                    result = failed_summary(jobs[index], str(result), time.perf_counter() - tracker.started[index])
                tracker.finish(index, result)

            run_in_workers([(index, bake_job, (job, record)) for index, job, record in todo],
                           workers or default_jobs(), done, on_start=tracker.start, on_tick=tracker.tick)
    return tracker.summaries


def exit_code(summaries: list[dict]) -> int:
    """0 when every asset baked or was cached, 1 when some failed."""
    return 1 if any(entry["status"] == "failed" for entry in summaries) else 0


class _Tracker:
    """The summaries as they arrive, and the progress events they make."""

    def __init__(self, jobs, progress):
        self.jobs, self.progress = jobs, progress
        self.summaries: list[dict | None] = [None] * len(jobs)
        self.started: dict[int, float] = {}
        self.begin = time.perf_counter()

    def start(self, index: int) -> None:
        self.started[index] = time.perf_counter()
        self._tell(None)

    def finish(self, index: int, summary: dict) -> None:
        self.summaries[index] = summary
        self.started.pop(index, None)
        self._tell(summary)

    def tick(self) -> None:
        self._tell(None)

    def _tell(self, finished) -> None:
        if self.progress is None:
            return
        done = [s for s in self.summaries if s is not None]
        counts = {status: sum(s["status"] == status for s in done) for status in STATUSES}
        running = tuple(str(self.jobs[i].input) for i in self.started)
        self.progress(BatchProgress(len(done), len(self.jobs), counts, running, time.perf_counter() - self.begin,
                                    finished))


@contextlib.contextmanager
def _locked(out_dir: Path):
    """Hold `out_dir` for this batch alone: two batches writing one folder would remove each
    other's temporary files. The lock goes with the process, however it ends."""
    try:
        import fcntl
    except ImportError:  # not POSIX: unlocked
        yield
        return
    path = out_dir / LOCK_NAME
    with open(path, "a+") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.seek(0)
            owner = lock.read().strip() or "?"
            raise OptionsError(f"{out_dir} is being baked by another batch (process {owner}); wait for it "
                               "to end") from None
        lock.seek(0)
        lock.truncate()
        lock.write(str(os.getpid()))
        lock.flush()
        yield
