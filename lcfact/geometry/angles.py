"""Triangulation angles: the largest angle between two of a track's rays at its point.

Between two pinhole views the angle is COLMAP's ``CalculateTriangulationAngle(C1, C2, X)``
(law of cosines on the baseline and the two ray lengths, the argument of ``acos`` clamped to
[-1, 1], then ``min(angle, pi - angle)``: in [0, pi/2]). A parallel (affine or general
rank-2) view has no centre, so its ray is its projection direction; a pair with such a view
takes the angle between the two ray directions, folded the same way. docs/conventions.md §12.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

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
    a = 0
    while a < t:  # blocks of whole tracks holding about PAIR_BLOCK pairs
        b = int(np.searchsorted(cum, cum[a] + PAIR_BLOCK, side="right")) - 1
        b = min(max(b, a + 1), t)
        i, j = group_pairs(offsets[a:b + 1])
        if len(i):
            track = np.repeat(np.arange(a, b), pairs[a:b])
            angle = _pair_angles(xyz[track], view[i], view[j], centre, direction, pinhole)
            has = pairs[a:b] > 0
            first = (cum[a:b] - cum[a])[has]
            out[a:b][has] = np.maximum.reduceat(np.nan_to_num(angle, nan=-1.0), first)
        a = b
    out[out < 0] = np.nan
    out[~np.isfinite(xyz).all(axis=1)] = np.nan
    return out


def _pair_angles(x: F64, v1: I64, v2: I64, centre: F64, direction: F64,
                 pinhole: NDArray[np.bool_]) -> F64:
    """Angle of each pair of rays at its point, shape (P,)."""
    p1, p2 = pinhole[v1], pinhole[v2]
    out = np.empty(len(x))
    both = p1 & p2
    if both.any():
        c1, c2, xb = centre[v1[both]], centre[v2[both]], x[both]
        baseline = np.sum((c1 - c2) ** 2, axis=1)
        r1 = np.sum((xb - c1) ** 2, axis=1)
        r2 = np.sum((xb - c2) ** 2, axis=1)
        den = 2.0 * np.sqrt(r1 * r2)
        with np.errstate(invalid="ignore", divide="ignore"):
            ang = np.arccos(np.clip((r1 + r2 - baseline) / den, -1.0, 1.0))
        out[both] = np.where(den == 0.0, 0.0, np.minimum(ang, np.pi - ang))
    other = ~both
    if other.any():
        w1 = np.where(p1[other, None], x[other] - centre[v1[other]], direction[v1[other]])
        w2 = np.where(p2[other, None], x[other] - centre[v2[other]], direction[v2[other]])
        den = np.linalg.norm(w1, axis=1) * np.linalg.norm(w2, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            ang = np.arccos(np.clip(np.sum(w1 * w2, axis=1) / den, -1.0, 1.0))
        out[other] = np.where(den == 0.0, 0.0, np.minimum(ang, np.pi - ang))
    return out
