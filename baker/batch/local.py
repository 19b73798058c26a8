"""Calls run in worker processes on this machine, N at a time (`bake --jobs N`).

Each worker runs one call at a time and sends back its return value, which for a bake is a
small summary: a bake's arrays never leave its worker, so the batch's memory is about N
bakes'. Workers are started fresh (spawn: numba's thread pools do not survive a fork) with
numba's threads divided among them, so N workers do not oversubscribe the cores. A worker
that dies (killed, out of memory, a crash in native code) fails its call only; another
takes its place. Workers die with the batch: a killed batch leaves no worker writing.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from multiprocessing.connection import wait
from typing import Callable


def cores() -> int:
    """The cores this process may run on, or NUMBA_NUM_THREADS where it is set lower."""
    available = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    with contextlib.suppress(ValueError):
        return max(1, min(available, int(os.environ.get("NUMBA_NUM_THREADS", available))))
    return available


def default_jobs() -> int:
    """One bake per two cores: each bake's kernels use its two cores' threads."""
    return max(1, cores() // 2)


@dataclass(frozen=True)
class WorkerDied:
    """What a call gets instead of a return value when its worker process died under it."""

    exitcode: int | None

    def __str__(self) -> str:
        code = self.exitcode
        how = (f"killed by signal {-code} ({signal.Signals(-code).name})" if code is not None and code < 0
               else f"exit code {code}")
        hint = " (out of memory?)" if code == -signal.SIGKILL else ""
        return f"the worker process baking it died: {how}{hint}"


def run_in_workers(calls: list[tuple[object, Callable, tuple]], workers: int, on_done: Callable,
                   on_start: Callable | None = None, on_tick: Callable | None = None,
                   tick_seconds: float = 0.5) -> None:
    """Run every (key, function, args) of `calls` in up to `workers` processes, in order;
    on_start(key) as each is handed to a worker, on_done(key, result or WorkerDied) as each
    ends, on_tick() every tick_seconds in between. Functions must be importable by name
    (they are pickled by reference)."""
    pending = list(reversed(calls))
    threads = max(1, cores() // max(1, min(workers, len(calls))))
    context = multiprocessing.get_context("spawn")
    pool: list[_Worker] = []
    busy: dict[_Worker, object] = {}
    finished = False
    try:
        with _environment(NUMBA_NUM_THREADS=str(threads)):  # read by numba as a worker imports it
            pool = [_Worker.start(context, threads) for _ in range(min(workers, len(pending)))]
        while pending or busy:
            for worker in pool:
                if pending and worker not in busy:
                    key, function, args = pending.pop()
                    busy[worker] = key
                    worker.send((function, args))
                    if on_start is not None:
                        on_start(key)
            ready = wait([w.connection for w in busy] + [w.process.sentinel for w in busy], timeout=tick_seconds)
            if not ready and on_tick is not None:
                on_tick()
            for worker in [w for w in busy if w.connection in ready or w.process.sentinel in ready]:
                result = worker.receive()
                key = busy.pop(worker)
                if isinstance(result, WorkerDied):
                    pool.remove(worker)
                    if pending:
                        with _environment(NUMBA_NUM_THREADS=str(threads)):
                            pool.append(_Worker.start(context, threads))
                on_done(key, result)
        finished = True
    finally:
        for worker in pool:  # interrupted: at once; finished: each once it has read its stop
            worker.stop(wait=finished)


class _Worker:
    def __init__(self, process, connection):
        self.process, self.connection = process, connection

    @staticmethod
    def start(context, threads: int) -> "_Worker":
        ours, theirs = context.Pipe()
        process = context.Process(target=_serve, args=(theirs, threads, os.getpid()), daemon=True,
                                  name="bake-worker")
        process.start()
        theirs.close()
        return _Worker(process, ours)

    def send(self, message) -> None:
        with contextlib.suppress(OSError):  # a dead worker is found by its sentinel
            self.connection.send(message)

    def receive(self):
        """The call's result, or WorkerDied if the worker is gone."""
        try:
            if self.connection.poll():
                return self.connection.recv()
        except (EOFError, OSError):
            pass
        self.process.join(timeout=5)
        return WorkerDied(self.process.exitcode)

    def stop(self, wait: bool = True) -> None:
        self.send(None)
        self.process.join(timeout=5 if wait else 0)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.connection.close()


def _serve(connection, threads: int, parent: int) -> None:
    """A worker's life: calls in, return values out, until told to stop (None)."""
    _die_with(parent)
    import numba

    numba.set_num_threads(threads)
    try:
        while (message := connection.recv()) is not None:
            function, args = message
            connection.send(function(*args))
    except (EOFError, BrokenPipeError, KeyboardInterrupt):  # the batch is gone, or interrupted with it
        return


def _die_with(parent: int) -> None:
    """End this process when `parent` ends, even by SIGKILL: at once through the kernel on
    Linux, by watching the parent elsewhere."""
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
            if os.getppid() != parent:  # the parent was gone before the line above
                os._exit(1)
            return

    def watch():
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


@contextlib.contextmanager
def _environment(**variables):
    saved = {name: os.environ.get(name) for name in variables}
    os.environ.update(variables)
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
