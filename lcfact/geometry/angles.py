"""Triangulation angles: the largest angle between two of a track's rays at its point.

Between two pinhole views the angle is COLMAP's ``CalculateTriangulationAngle(C1, C2, X)``:
the angle at X of the triangle C1 X C2, folded to ``min(angle, pi - angle)`` in [0, pi/2]
(COLMAP takes it by the law of cosines; here it is ``arccos |cos|`` of the unit rays
``X - C``, the same angle to roundoff, so the largest over a track's pairs is one arccos of
the smallest |cos|). A parallel (affine or general rank-2) view has no centre, so its ray is
its projection direction. docs/conventions.md §12.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from lcfact.geometry.linalg import on_threads, per_core
from lcfact.geometry.rays import ViewGeometry
from lcfact.types import F64, I64

PAIR_BLOCK = 1 << 21
"""Pairs of observations handled at once (bounds the temporaries)."""


def view_rays(cam_from_world: F64 | None, geometry: ViewGeometry | None = None,
              ) -> tuple[F64, F64]:
    """Each view's projection centre and (parallel views) projection direction.

    Posed views (COLMAP and the converted formats) take COLMAP's ``ProjectionCenter()``,
    ``-R^T t``; other views the LC factors' centre or direction (``geometry``).

    Parameters
    ----------
    cam_from_world : ndarray, shape (V, 3, 4), or None
    geometry : ViewGeometry, optional
        Needed where ``cam_from_world`` is None.

    Returns
    -------
    centre, direction : ndarray, shape (V, 3)
        NaN rows for the views without one.
    """
    if cam_from_world is not None:
        r, t = cam_from_world[:, :, :3], cam_from_world[:, :, 3]
        centre: F64 = -np.einsum("nji,nj->ni", r, t)
        return centre, np.full_like(centre, np.nan)
    if geometry is None:
        raise ValueError("views without poses need their LC geometry")
    return geometry.centre, geometry.direction


def pair_counts(sizes: I64) -> I64:
    """Pairs of observations within each group, ``n (n - 1) / 2``, shape (G,)."""
    out: I64 = sizes * (sizes - 1) // 2
    return out


def group_pairs(offsets: I64) -> tuple[I64, I64]:
    """Every pair (i < j) of positions within each group of a grouped array, group by group.

    Parameters
    ----------
    offsets : ndarray of int, shape (G + 1,)
        Group g holds the positions ``offsets[g]:offsets[g + 1]``.

    Returns
    -------
    i, j : ndarray of int, shape (P,)
        P = sum of ``n (n - 1) / 2``; the pairs of group g are contiguous, in group order.
    """
    sizes = np.diff(offsets)
    pos = np.arange(int(offsets[0]), int(offsets[-1]), dtype=np.int64)
    # position p of a group of size n pairs with the n - 1 - p' positions after it
    local = pos - np.repeat(offsets[:-1], sizes)
    later = np.repeat(sizes, sizes) - 1 - local
    i = np.repeat(pos, later)
    starts = np.cumsum(later) - later
    k = np.arange(len(i), dtype=np.int64) - np.repeat(starts, later)
    j = i + 1 + k
    return i, j


def triangulation_angles(
    xyz: F64,
    offsets: I64,
    view: I64,
    centre: F64,
    direction: F64,
) -> F64:
    """Largest triangulation angle of every track (radians, in [0, pi/2]).

    Parameters
    ----------
    xyz : ndarray, shape (T, 3)
        The tracks' points (NaN rows give NaN).
    offsets : ndarray of int, shape (T + 1,)
        Track t's observations are ``view[offsets[t]:offsets[t + 1]]``.
    view : ndarray of int, shape (M,)
        The view of each observation, grouped by track.
    centre : ndarray, shape (V, 3)
        Projection centre of each pinhole view; NaN rows for parallel views.
    direction : ndarray, shape (V, 3)
        Projection direction of each parallel view (ignored for pinhole views).

    Returns
    -------
    ndarray, shape (T,)
        NaN for tracks with fewer than two observations or without a point.
    """
    t = len(offsets) - 1
    out = np.full(t, np.nan)
    pairs = pair_counts(np.diff(offsets))
    cum = np.concatenate([[0], np.cumsum(pairs)])
    pinhole: NDArray[np.bool_] = np.asarray(np.isfinite(centre).all(axis=1))
    # blocks of whole tracks holding about PAIR_BLOCK pairs, fewer for a small input so
    # that every core gets one
    size = per_core(int(cum[-1]), 1 << 16, PAIR_BLOCK)
    bounds, a = [], 0
    while a < t:
        b = int(np.searchsorted(cum, cum[a] + size, side="right")) - 1
        b = min(max(b, a + 1), t)
        bounds.append((a, b))
        a = b

    def block(ab: tuple[int, int]) -> None:  # each block fills its own slice of out
        a, b = ab
        o0, o1 = int(offsets[a]), int(offsets[b])
        has = pairs[a:b] > 0
        if not has.any():
            return
        track = np.repeat(np.arange(a, b), np.diff(offsets[a:b + 1]))
        wx, wy, wz, zero = _unit_rays(xyz[track], view[o0:o1], centre, direction, pinhole)
        i, j = group_pairs(offsets[a:b + 1] - o0)
        # |cos| of each pair (1 where a ray has no length: COLMAP's angle 0), then the
        # largest angle is the arccos of the smallest |cos| (min(angle, pi - angle) is
        # arccos |cos|, decreasing in |cos|)
        cos = np.abs(wx[i] * wx[j] + wy[i] * wy[j] + wz[i] * wz[j])
        cos[zero[i] | zero[j]] = 1.0
        first = (cum[a:b] - cum[a])[has]
        smallest = np.fmin.reduceat(np.minimum(cos, 1.0), first)
        out[a:b][has] = np.arccos(smallest)

    on_threads(block, bounds)
    out[~np.isfinite(xyz).all(axis=1)] = np.nan
    return out


def _unit_rays(x: F64, view: I64, centre: F64, direction: F64,
               pinhole: NDArray[np.bool_]) -> tuple[F64, F64, F64, NDArray[np.bool_]]:
    """Unit ray of each observation at its point, as three (M,) arrays (``X - C`` for a
    pinhole view, the projection direction for a parallel one; NaN for views without
    either), and which rays have zero length."""
    p = pinhole[view]
    comps = [np.where(p, x[:, k] - centre[view, k], direction[view, k]) for k in range(3)]
    norm = np.sqrt(comps[0] * comps[0] + comps[1] * comps[1] + comps[2] * comps[2])
    zero: NDArray[np.bool_] = np.asarray(norm == 0)
    inv = 1.0 / np.where(zero, 1.0, norm)
    return comps[0] * inv, comps[1] * inv, comps[2] * inv, zero
