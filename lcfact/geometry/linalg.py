"""Closed-form batched 3x3 linear algebra (no per-matrix LAPACK call) and array helpers."""

from __future__ import annotations

import contextvars
import os
import threading
import time
from collections.abc import Callable, Sequence
from queue import SimpleQueue
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from lcfact.types import F64

T = TypeVar("T")
R = TypeVar("R")


def det3(m: F64) -> F64:
    """Determinant of a stack of 3x3 matrices.

    Parameters
    ----------
    m : ndarray, shape (..., 3, 3)

    Returns
    -------
    ndarray, shape (...)
    """
    return (
        m[..., 0, 0] * (m[..., 1, 1] * m[..., 2, 2] - m[..., 1, 2] * m[..., 2, 1])
        - m[..., 0, 1] * (m[..., 1, 0] * m[..., 2, 2] - m[..., 1, 2] * m[..., 2, 0])
        + m[..., 0, 2] * (m[..., 1, 0] * m[..., 2, 1] - m[..., 1, 1] * m[..., 2, 0])
    )


def on_threads(fn: Callable[[T], R], items: Sequence[T]) -> list[R]:
    """``[fn(x) for x in items]`` on :func:`workers` threads (the caller's and kept ones,
    :class:`_Pool`), each item in a copy of the caller's context (the progress shown,
    :mod:`lcfact.progress`); the first exception an item raises is raised here, once every
    thread has stopped. One item runs inline. Plain threads: ``concurrent.futures`` costs a
    small run 10 ms to import. An item that forks ends the child with ``os._exit``: the
    child has none of the threads this call waits for."""
    if len(items) <= 1:
        return [fn(x) for x in items]
    contexts = [contextvars.copy_context() for _ in items]  # of this thread
    results: list[Any] = [None] * len(items)
    failed: list[BaseException] = []
    todo = iter(range(len(items)))
    lock = threading.Lock()

    def work() -> None:
        while not failed:
            with lock:
                i = next(todo, None)
            if i is None:
                return
            try:
                results[i] = contexts[i].run(fn, items[i])
            except BaseException as e:  # raised again by the caller's thread
                failed.append(e)

    helpers = min(workers(), len(items)) - 1
    pool = None
    try:
        pool = _Pool.take(helpers)
        if pool is not None:
            pool.run(work, helpers)
    except BaseException as e:  # interrupted: the helpers stop after their items
        failed.append(e)
        if pool is not None:
            pool.retire()
        raise
    if pool is None:  # the kept threads are busy (a call from another thread, or an item)
        threads = [threading.Thread(target=work) for _ in range(helpers)]
        for t in threads:
            t.start()
        work()
        for t in threads:
            t.join()
    if failed:
        raise failed[0]
    return results


class _Pool:
    """Daemon threads kept for :func:`on_threads`, one call at a time: starting and joining
    a thread costs a call about 0.18 ms, handing work to a kept one 0.02 ms. Made on first
    use with ``workers() - 1`` threads, and made again where more cores are allowed, after
    an interrupted call and after ``fork``; the replaced threads stop (none is left waiting).
    Before ``fork`` the idle threads stop, so that the process forks with one thread (Python
    3.12 warns at a ``fork`` of a process with several)."""

    _kept: _Pool | None = None
    _making = threading.Lock()

    def __init__(self, size: int) -> None:
        self.size = size
        self.busy = threading.Lock()
        self.jobs: list[SimpleQueue[Callable[[], None] | None]] = [
            SimpleQueue() for _ in range(size)]
        self.done: SimpleQueue[None] = SimpleQueue()
        self.owner: int | None = None  # the thread of the call that has the pool
        self.threads = [threading.Thread(target=self._serve, args=(q,), daemon=True,
                                         name="lcfact-worker") for q in self.jobs]
        try:
            for t in self.threads:
                t.start()
        except BaseException:  # interrupted: those started stop
            self._stop()
            raise

    def _serve(self, jobs: SimpleQueue[Callable[[], None] | None]) -> None:
        while (job := jobs.get()) is not None:  # None: stop
            try:
                job()  # on_threads' work: keeps its items' exceptions
            finally:
                self.done.put(None)

    def _stop(self) -> None:
        """Each thread stops once its current job is done."""
        for q in self.jobs:
            q.put(None)

    @classmethod
    def take(cls, size: int) -> _Pool | None:
        """The kept threads, at least ``size`` of them, reserved for one call (release with
        :meth:`run`); None if another call has them."""
        with cls._making:
            pool = cls._kept
            if pool is None or pool.size < size:
                if pool is not None and pool.busy.acquire(blocking=False):
                    pool._stop()  # idle: its threads go
                pool = cls._kept = _Pool(max(size, workers() - 1))
            if not pool.busy.acquire(blocking=False):
                return None
            pool.owner = threading.get_ident()
            return pool

    def run(self, work: Callable[[], None], helpers: int) -> None:
        """``work`` on ``helpers`` kept threads and on this one; then the pool is free."""
        for q in self.jobs[:helpers]:
            q.put(work)
        work()
        for _ in range(helpers):
            self.done.get()
        with _Pool._making:
            self.owner = None
            if _Pool._kept is self:
                self.busy.release()
                return
        self._stop()  # replaced while it worked

    def retire(self) -> None:
        """After an interrupted call, if this thread's call still has the pool: its threads
        stop after their jobs, and the next call makes new ones."""
        with _Pool._making:
            if self.owner != threading.get_ident():
                return
            self.owner = None
            if _Pool._kept is self:
                _Pool._kept = None
        self._stop()

    @classmethod
    def stop_idle(cls) -> None:
        """Before ``fork``: the kept threads, if no call has them, stop and are joined."""
        with cls._making:
            pool = cls._kept
            if pool is None or not pool.busy.acquire(blocking=False):
                return
            cls._kept = None
        pool._stop()
        for t in pool.threads:
            t.join()
            # join returns before the system's thread is gone, which Python 3.12 counts
            task = f"/proc/self/task/{t.native_id}"
            for _ in range(500):  # 50 ms at most
                if not os.path.exists(task):
                    break
                time.sleep(1e-4)

    @classmethod
    def forget(cls) -> None:
        """After ``fork``: the child has none of the parent's threads."""
        cls._kept = None
        cls._making = threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(before=_Pool.stop_idle, after_in_child=_Pool.forget)


def per_core(n: int, floor: int, limit: int) -> int:
    """The block size that gives every core one block of ``n`` items, at least ``floor`` and
    at most ``limit`` (small work stays one block; big work stays in bounded blocks)."""
    return min(limit, max(floor, -(-n // workers())))


def sorted_unique(a: NDArray[Any]) -> NDArray[Any]:
    """``np.unique(a)`` (sorted distinct values) without its first call's import of
    ``numpy.ma`` (numpy 2 asks ``np.ma.is_masked``: 15 ms of a small run's start-up)."""
    s = np.sort(a, axis=None)
    keep = np.ones(len(s), dtype=bool)
    keep[1:] = s[1:] != s[:-1]
    out: NDArray[Any] = s[keep]
    return out


def workers() -> int:
    """Threads for chunked kernels: the usable cores (numpy releases the GIL in its loops)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)
