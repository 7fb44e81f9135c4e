"""Summary statistics of large arrays in bounded memory: count, mean, RMS, max, percentiles.

Percentiles are exact (numpy's default ``linear`` method) without a compacted or sorted copy
of the data: one blockwise pass histograms the values by the leading bits of their IEEE
pattern (an order-preserving key), a second pass collects only the values in the bins that
hold the wanted ranks, and those few are sorted.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from lcfact.geometry.linalg import sorted_unique
from lcfact.types import F64

BLOCK = 1 << 18
"""Entries per block of each pass (temporaries of a few MB)."""
SHIFT = 44
"""Bins are the top 64 - SHIFT = 20 bits of the key: sign, exponent, 8 mantissa bits."""


def _key_bins(v: F64) -> NDArray[np.int64]:
    """Bin of each finite value; bins are ordered as the values are."""
    half = 1 << (63 - SHIFT)
    key = v.view(np.int64) >> SHIFT  # sign bit clear: the IEEE order is the integer order
    if len(key) and key.min() < 0:  # negative numbers (or -0.0): the order-preserving key
        bits = v.view(np.uint64)
        flipped = np.where(v < 0, ~bits, bits | np.uint64(1 << 63))
        return (flipped >> np.uint64(SHIFT)).astype(np.int64)
    out: NDArray[np.int64] = key + half
    return out


def _blocks(m: int) -> list[tuple[int, int]]:
    return [(a, min(a + BLOCK, m)) for a in range(0, m, BLOCK)]


def _selected(e: F64, where: NDArray[np.bool_] | None, a: int, b: int) -> F64:
    v = e[a:b]
    keep = np.isfinite(v) if where is None else where[a:b] & np.isfinite(v)
    out: F64 = v[keep]
    return out


def summary(e: F64, where: NDArray[np.bool_] | None = None,
            percentiles: tuple[float, ...] = (50.0, 90.0, 99.0),
            ) -> dict[str, float | int] | None:
    """Count, mean, RMS, max and percentiles of the finite entries of ``e``.

    Parameters
    ----------
    e : ndarray, shape (M,)
    where : ndarray of bool, shape (M,), optional
        Only these entries.
    percentiles : tuple of float
        In 0..100; each is returned under the key ``p<value>`` (e.g. ``p50``).

    Returns
    -------
    dict or None
        ``n``, ``mean``, ``rms``, ``max`` and the percentiles; None if no entry counts.
    """
    bins = 1 << (64 - SHIFT)
    hist = np.zeros(bins, dtype=np.int64)
    n, total, squares, top = 0, 0.0, 0.0, -np.inf
    for a, b in _blocks(len(e)):
        v = _selected(e, where, a, b)
        if not len(v):
            continue
        n += len(v)
        total += float(v.sum())
        with np.errstate(over="ignore"):  # absurd values: an infinite RMS
            squares += float(np.sum(v * v))  # not np.dot: BLAS threads reorder the sum
        top = max(top, float(v.max()))
        key = _key_bins(v)
        low = int(key.min())
        counts = np.bincount(key - low)  # only the bins this block touches
        hist[low:low + len(counts)] += counts
    if n == 0:
        return None
    q = np.asarray(percentiles, dtype=np.float64) / 100
    virtual = (n - 1) * q
    prev = np.floor(virtual).astype(np.int64)
    nxt = np.minimum(prev + 1, n - 1)
    ranks = sorted_unique(np.concatenate([prev, nxt]))
    values = dict(zip(ranks.tolist(), _order_statistics(e, where, hist, ranks), strict=True))
    lo, hi = np.array([values[r] for r in prev]), np.array([values[r] for r in nxt])
    gamma = virtual - prev
    diff = hi - lo
    interp = np.where(gamma >= 0.5, hi - diff * (1 - gamma), lo + diff * gamma)
    out: dict[str, float | int] = {"n": n, "mean": total / n, "rms": float(np.sqrt(squares / n)),
                                   "max": top}
    for p, value in zip(percentiles, interp, strict=True):
        out[f"p{p:g}"] = float(value)
    return out


def quantiles(a: F64, q: tuple[float, ...]) -> tuple[float, ...]:
    """``np.quantile(a, q)`` (the ``linear`` method, the same numbers) of a small array of
    finite values, by partition: without np.quantile's first-call import of ``numpy.ma``
    (numpy 2 calls ``np.unique``, which asks ``np.ma.is_masked``), 15 ms of a small run."""
    n = len(a)
    virtual = (n - 1) * np.asarray(q, dtype=np.float64)
    prev = np.floor(virtual).astype(np.int64)
    nxt = np.minimum(prev + 1, n - 1)
    part = np.partition(a, sorted_unique(np.concatenate([prev, nxt])))
    lo, hi = part[prev], part[nxt]
    gamma = virtual - prev
    diff = hi - lo
    return tuple(float(v) for v in np.where(gamma >= 0.5, hi - diff * (1 - gamma),
                                             lo + diff * gamma))


def _order_statistics(e: F64, where: NDArray[np.bool_] | None, hist: NDArray[np.int64],
                      ranks: NDArray[np.int64]) -> list[float]:
    """The values of 0-based ``ranks`` among the selected entries, given their bins."""
    cum = np.cumsum(hist)
    at = np.searchsorted(cum, ranks, side="right")  # the bin holding each rank
    wanted = np.zeros(len(hist), dtype=bool)
    wanted[at] = True
    parts = []
    for a, b in _blocks(len(e)):
        v = _selected(e, where, a, b)
        parts.append(v[wanted[_key_bins(v)]])
    candidates = np.sort(np.concatenate(parts))
    # the chosen bins, in order, fill the sorted candidates one after another
    chosen = np.flatnonzero(wanted)
    start = np.concatenate([[0], np.cumsum(hist[chosen])])[np.searchsorted(chosen, at)]
    before = cum[at] - hist[at]
    return [float(candidates[s + r - b]) for s, r, b in zip(start, ranks, before, strict=True)]
