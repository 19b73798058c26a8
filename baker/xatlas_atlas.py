"""xatlas atlases that are destroyed only when destroying them cannot hang.

xatlas 0.0.11 (the PyPI binding, the latest) deadlocks now and then when an Atlas is
destroyed: its task scheduler's destructor sets each worker's wake-up flag and notifies the
worker's condition variable without holding the worker's mutex, so a worker that has just
checked the flag and not yet begun to wait misses the notification, and the destructor joins
it forever, holding the GIL. A worker is in that window only while it runs, on its way back to
sleep after a parallel section. It hung a CI run, and every one of three loops of unwraps run
side by side within 1,500-22,500 unwraps (tools/stress_unwrap.py; gdb: the main thread in
~TaskScheduler's join, a worker in its condition variable's wait).

So every Atlas is made here, which notes the threads its scheduler starts, and destroyed here
once all of them are asleep (Linux: their state in /proc). A worker asleep in its wait has
registered with the condition variable, so the destructor's notification reaches it.
"""

from __future__ import annotations

import os
import threading
import time

_TASKS = "/proc/self/task"
_QUIET_TIMEOUT = 2.0  # seconds; threads counted as workers that never sleep must not stall a bake
_creating = threading.Lock()  # so the threads that appear while an Atlas is made are its own


class XatlasAtlas:
    """An xatlas.Atlas (`.atlas`) and the worker threads it started; `close()` destroys it."""

    def __init__(self):
        import xatlas

        with _creating:
            before = _thread_ids()
            self.atlas = xatlas.Atlas()
            self._workers = _thread_ids() - before

    def close(self) -> None:
        if self.atlas is None:
            return
        wait_until_asleep(self._workers, _QUIET_TIMEOUT)
        self.atlas = None  # the last reference: xatlas::Destroy runs here

    def __enter__(self) -> XatlasAtlas:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def wait_until_asleep(thread_ids, timeout: float) -> bool:
    """Wait until each of these threads of this process sleeps or has ended; False if some
    still ran after `timeout` seconds. Without /proc, waits a few milliseconds instead."""
    if not os.path.isdir(_TASKS):
        time.sleep(0.005)
        return True
    deadline = time.monotonic() + timeout
    pending = set(thread_ids)
    while True:
        pending = {tid for tid in pending if _state(tid) not in ("S", None)}
        if not pending:
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(0.0002)


def _thread_ids() -> set[int]:
    try:
        return {int(name) for name in os.listdir(_TASKS)}
    except OSError:
        return set()


def _state(tid: int) -> str | None:
    """The thread's scheduler state (R running, S sleeping, ...), None once it has ended."""
    try:
        with open(f"{_TASKS}/{tid}/stat") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return None
