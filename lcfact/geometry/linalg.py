"""Closed-form batched 3x3 linear algebra (no per-matrix LAPACK call) and array helpers."""

from __future__ import annotations

import contextvars
import os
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
    """``[fn(x) for x in items]`` on :func:`workers` threads; one item runs inline, without
    loading ``concurrent.futures`` (a small run's start-up)."""
    if len(items) <= 1:
        return [fn(x) for x in items]
    from concurrent.futures import ThreadPoolExecutor

    # each item in a copy of the caller's context (the progress shown, lcfact.progress)
    contexts = [contextvars.copy_context() for _ in items]
    with ThreadPoolExecutor(max_workers=workers()) as pool:
        return list(pool.map(lambda c, x: c.run(fn, x), contexts, items))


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
