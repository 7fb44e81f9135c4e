"""Bounded-memory statistics equal numpy's on the same entries: percentiles bit for bit
(the same order statistics and numpy's own interpolation formula, in correctly rounded
arithmetic), sums to their roundoff bound (summation order differs)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from lcfact.reports.triangulation import quantiles

EPS = float(np.finfo(np.float64).eps)


@settings(max_examples=120, deadline=None, derandomize=True)
@given(e=arrays(np.float64, st.integers(0, 400),
                elements=st.one_of(st.floats(-1e300, 1e300), st.sampled_from(
                    [np.nan, np.inf, -np.inf, 0.0, -0.0, 0.25]))),
       block=st.integers(1, 64), data=st.data())
def test_summary_equals_numpy(e, block, data):
    where = data.draw(arrays(np.bool_, len(e))) if data.draw(st.booleans()) else None
    old, quantiles.BLOCK = quantiles.BLOCK, block
    try:
        got = quantiles.summary(e, where, percentiles=(0, 50, 90, 99, 100))
    finally:
        quantiles.BLOCK = old
    x = e[np.isfinite(e) & (True if where is None else where)]
    if not len(x):
        assert got is None
        return
    ref = np.percentile(x, [0, 50, 90, 99, 100])
    np.testing.assert_array_equal([got[k] for k in ("p0", "p50", "p90", "p99", "p100")], ref)
    assert got["n"] == len(x) and got["max"] == x.max()
    # two summation orders: each within (n - 1) eps/2 * sum |x| of the exact sum
    assert got["mean"] == pytest.approx(x.mean(), rel=2 * EPS,
                                        abs=len(x) * EPS * float(np.abs(x).mean()))


def test_summary_ties_and_large_blocks():
    rng = np.random.default_rng(2)
    e = np.concatenate([np.full(5000, 0.25), rng.random(700_000), [np.nan, np.inf]])
    got = quantiles.summary(e)
    assert got is not None
    x = e[np.isfinite(e)]
    np.testing.assert_array_equal([got["p50"], got["p90"], got["p99"]],
                                  np.percentile(x, [50, 90, 99]))
    # positive terms, two summation orders (BLAS dot, numpy's pairwise sum): the sums agree to
    # (n - 1) eps, the square roots to half that
    assert got["rms"] == pytest.approx(np.sqrt(np.mean(x * x)), rel=len(x) * EPS)


@pytest.mark.parametrize("n", [1, 2, 3, 10, 101, 5000])
def test_small_quantiles_are_numpys(n):
    """quantiles() gives np.quantile's numbers bit for bit (its linear method)."""
    from lcfact.reports.quantiles import quantiles

    rng = np.random.default_rng(n)
    for a in (rng.normal(size=n) * 10, np.round(rng.uniform(0, 3, n), 1), np.zeros(n)):
        q = (0.5, 0.1, 0.9, 0.0, 1.0, 0.37)
        assert quantiles(a.copy(), q) == tuple(float(v) for v in np.quantile(a, q))
