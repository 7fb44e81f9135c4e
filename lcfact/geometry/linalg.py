"""Closed-form batched 3x3 linear algebra (no per-matrix LAPACK call) and array helpers."""

from __future__ import annotations

import contextvars
import os
import threading
from collections.abc import Callable, Sequence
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
    """``[fn(x) for x in items]`` on :func:`workers` threads, each item in a copy of the
    caller's context (the progress shown, :mod:`lcfact.progress`); the first exception an
    item raises is raised here, once every thread has stopped. One item runs inline. Plain
    threads: ``concurrent.futures`` costs a small run 10 ms to import."""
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

    threads = [threading.Thread(target=work) for _ in range(min(workers(), len(items)))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if failed:
        raise failed[0]
    return results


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
