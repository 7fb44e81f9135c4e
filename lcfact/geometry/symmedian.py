"""Symmedian points: the point nearest (least squares) to all projection lines of a track.

For lines ``l_i = <X_i, W_i>`` with unit ``W_i``, the symmedian point solves
``(sum_i P_i) X = sum_i P_i X_i`` with ``P_i = I - W_i W_i^T`` (paper (3.2)-(3.4)). Sums run
over flat observation arrays with ``np.bincount`` (no loop per track); the 3x3 systems are
solved in closed form with one step of iterative refinement, after a conditioning test:
``solve`` does not fail on a singular system, it returns garbage (docs/conventions.md §6).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lcfact.geometry.linalg import on_threads, sorted_unique
from lcfact.geometry.rays import ViewGeometry, line_components
from lcfact.scene import Groups
from lcfact.types import F64

DEGENERATE_COND = 1e10
"""Tracks whose normal matrix ``sum P_i`` has ``cond > DEGENERATE_COND`` are ``degenerate``.

For two lines at angle delta, ``cond ~ 4 / delta^2``, so the threshold is a triangulation
angle of about 2e-5 rad (0.001 deg); beyond it the noise-free error of docs/conventions.md §6 grows
past 1e-4 of the scene scale and the point is not reported.
"""

STATUSES = ("ok", "too_few_views", "degenerate", "behind_camera", "no_consensus")
"""Track statuses. ``behind_camera`` points are triangulated and kept, but flagged;
``no_consensus`` (``--robust`` only): fewer than 2 observations agree on a point."""


@dataclass(frozen=True)
class Symmedian:
    """Symmedian points of T tracks.

    Attributes
    ----------
    xyz : ndarray, shape (T, 3)
        NaN for tracks with status ``too_few_views`` or ``degenerate``.
    views : ndarray of int, shape (T,)
        Number of projection lines used.
    cond : ndarray, shape (T,)
        Condition number of ``sum P_i`` (inf where singular): exact where it exceeds
        :data:`DEGENERATE_COND`, else the upper bound ``tr(A) tr(adj A) / det A``.
    """

    xyz: F64
    views: NDArray[np.int64]
    cond: F64


def _sym_eig_extremes(a: list[F64]) -> tuple[F64, F64]:
    """Largest and smallest eigenvalue of symmetric 3x3 stacks (closed form, Smith 1961).

    ``a`` holds the entries a11, a12, a13, a22, a23, a33, each shape (T,).
    """
    a11, a12, a13, a22, a23, a33 = a
    q = (a11 + a22 + a33) / 3.0
    p1 = a12 * a12 + a13 * a13 + a23 * a23
    b11, b22, b33 = a11 - q, a22 - q, a33 - q
    p = np.sqrt((b11 * b11 + b22 * b22 + b33 * b33 + 2.0 * p1) / 6.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        det_b = (b11 * (b22 * b33 - a23 * a23) - a12 * (a12 * b33 - a23 * a13)
                 + a13 * (a12 * a23 - b22 * a13))
        r = np.clip(det_b / (2.0 * p**3), -1.0, 1.0)
    r = np.where(p > 0, r, 0.0)
    phi = np.arccos(r) / 3.0
    big = q + 2.0 * p * np.cos(phi)
    small = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    return big, small


def _sums(t: NDArray[np.int64], comps: tuple[F64, ...], n: int) -> list[F64]:
    """Normal-equation sums per track: count, six of sum w w^T, sum x, sum w (w . x)."""
    px, py, pz, wx, wy, wz = comps
    wp = wx * px + wy * py + wz * pz

    def acc(weights: F64) -> F64:
        return np.bincount(t, weights=weights, minlength=n).astype(np.float64)

    return [np.bincount(t, minlength=n).astype(np.float64),
            acc(wx * wx), acc(wx * wy), acc(wx * wz), acc(wy * wy), acc(wy * wz), acc(wz * wz),
            acc(px - wx * wp), acc(py - wy * wp), acc(pz - wz * wp)]


def _solve(s: list[F64]) -> tuple[F64, F64]:
    """Closed-form solve of ``(sum P_i) X = sum P_i X_i`` with one refinement step.

    Returns the points (T, 3), NaN where not solvable (< 2 lines or ``cond`` above
    :data:`DEGENERATE_COND`), and the condition numbers.
    """
    n = s[0]
    a = [n - s[1], -s[2], -s[3], n - s[4], -s[5], n - s[6]]  # sum (I - w w^T)
    b = s[7:10]                                               # sum (I - w w^T) x
    a11, a12, a13, a22, a23, a33 = a
    c11, c12, c13 = a22 * a33 - a23 * a23, a13 * a23 - a12 * a33, a12 * a23 - a13 * a22
    c22, c23, c33 = a11 * a33 - a13 * a13, a12 * a13 - a11 * a23, a11 * a22 - a12 * a12
    det = a11 * c11 + a12 * c12 + a13 * c13
    # cond <= trace * (sum of principal 2x2 minors) / det for a PSD matrix; the closed-form
    # eigenvalues only where that bound does not already settle the test
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = np.where(det > 0, (a11 + a22 + a33) * (c11 + c22 + c33) / det, np.inf)
        check = ~(cond <= DEGENERATE_COND)
        if check.any():
            big, small = _sym_eig_extremes([e[check] for e in a])
            cond[check] = np.where(small > 0, big / small, np.inf)
    good = (n >= 2) & (cond <= DEGENERATE_COND)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / np.where(good, det, 1.0)

        def solve(r: list[F64]) -> list[F64]:
            return [
                (c11 * r[0] + c12 * r[1] + c13 * r[2]) * inv,
                (c12 * r[0] + c22 * r[1] + c23 * r[2]) * inv,
                (c13 * r[0] + c23 * r[1] + c33 * r[2]) * inv,
            ]

        xyz = solve(b)
        res = [
            b[0] - (a11 * xyz[0] + a12 * xyz[1] + a13 * xyz[2]),
            b[1] - (a12 * xyz[0] + a22 * xyz[1] + a23 * xyz[2]),
            b[2] - (a13 * xyz[0] + a23 * xyz[1] + a33 * xyz[2]),
        ]
        corr = solve(res)
    out = np.stack([xyz[i] + corr[i] for i in range(3)], axis=-1)
    out[~good] = np.nan
    return out, cond


def symmedian_points(
    track: NDArray[np.int64], point: F64, direction: F64, num_tracks: int
) -> Symmedian:
    """Symmedian point of every track, from explicit lines.

    Parameters
    ----------
    track : ndarray of int, shape (M,)
        Track index of each line; lines with NaN entries are ignored.
    point, direction : ndarray, shape (M, 3)
        ``X_i`` and unit ``W_i`` of each line (see :func:`lcfact.geometry.rays.rays`).
    num_tracks : int

    Returns
    -------
    Symmedian

    References
    ----------
    (3.2)-(3.6); docs/conventions.md §6.
    """
    use = np.isfinite(point).all(axis=1) & np.isfinite(direction).all(axis=1)
    t, x, w = (track, point, direction) if use.all() else (track[use], point[use],
                                                          direction[use])
    comps = (x[:, 0], x[:, 1], x[:, 2], w[:, 0], w[:, 1], w[:, 2])
    s = _sums(t, comps, num_tracks)
    xyz, cond = _solve(s)
    return Symmedian(xyz, s[0].astype(np.int64), cond)


CHUNK_OBS = 1 << 16
"""Observations per chunk of :func:`symmedian_chunks` (cache-sized), on threads."""

Pixels = Callable[[int, int], F64]
"""``pixels(a, b)``: the (b - a, 2) undistorted pixels of observations a..b-1."""


def symmedian_chunks(
    geometry: ViewGeometry, view: NDArray[np.int64], pixels: Pixels, by_track: Groups,
) -> Symmedian:
    """Projection lines and symmedian points in one pass over cache-sized chunks.

    The same result as :func:`lcfact.geometry.rays.rays` followed by :func:`symmedian_points`,
    but chunks of whole tracks are processed start to finish while they are in cache, on all
    cores (numpy releases the GIL in its loops).

    Parameters
    ----------
    geometry : ViewGeometry
    view : ndarray of int, shape (M,)
        In track order (``by_track.sort(obs_view)``).
    pixels : callable
        A :data:`Pixels` function giving the undistorted pixels of observations a..b-1 in
        track order, chunk by chunk (so they never exist for all observations at once).
    by_track : Groups
        The observations grouped by track.
    """
    first_obs = by_track.offsets
    num_tracks = len(first_obs) - 1
    track = np.repeat(np.arange(num_tracks), by_track.sizes)
    xyz = np.full((num_tracks, 3), np.nan)
    views = np.zeros(num_tracks, dtype=np.int64)
    cond = np.full(num_tracks, np.inf)

    def chunk(bounds: tuple[int, int]) -> None:
        t0, t1 = bounds
        o0, o1 = int(first_obs[t0]), int(first_obs[t1])
        p = pixels(o0, o1)
        comps: tuple[F64, ...] = line_components(geometry, view[o0:o1], p[:, 0], p[:, 1])
        tl = track[o0:o1] - t0
        ok = np.isfinite(comps[0]) & np.isfinite(comps[3])
        if not ok.all():
            tl, comps = tl[ok], tuple(c[ok] for c in comps)
        s = _sums(tl, comps, t1 - t0)
        xyz[t0:t1], cond[t0:t1] = _solve(s)
        views[t0:t1] = s[0]

    on_threads(chunk, track_chunks(first_obs, int(first_obs[-1]), CHUNK_OBS))
    return Symmedian(xyz, views, cond)


def track_chunks(first_obs: NDArray[np.int64], m: int, size: int) -> list[tuple[int, int]]:
    """Ranges of whole tracks holding about ``size`` observations each."""
    num_tracks = len(first_obs) - 1
    cuts = sorted_unique(np.concatenate([
        np.searchsorted(first_obs, np.arange(0, m, size), side="right") - 1, [num_tracks]]))
    return [(int(a), int(b)) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
