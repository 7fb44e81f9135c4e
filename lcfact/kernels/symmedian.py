"""Symmedian points of every track: the compiled kernel where it pays, numpy elsewhere."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from lcfact.geometry.rays import ViewGeometry
from lcfact.geometry.symmedian import (
    DEGENERATE_COND,
    Pixels,
    Symmedian,
    symmedian_chunks,
    track_chunks,
)
from lcfact.kernels import dispatch
from lcfact.scene import Groups
from lcfact.types import F64

CHUNK_OBS = 1 << 20
"""Observations per call of the compiled kernel: bounds the pixels asked for at once."""


def triangulate_observations(
    geometry: ViewGeometry, track: NDArray[np.int64], view: NDArray[np.int64],
    xy: F64 | Pixels, num_tracks: int, *, by_track: Groups | None = None,
    jit: bool | None = None,
) -> Symmedian:
    """Projection lines and symmedian points of every track, in one pass.

    Parameters
    ----------
    geometry : ViewGeometry
    track, view : ndarray of int, shape (M,)
    xy : ndarray, shape (M, 2), or callable
        Pixels of the views' linear cameras (undistorted), or a :data:`Pixels` function
        giving them chunk by chunk, in the observations' order.
    num_tracks : int
    by_track : Groups, optional
        The observations grouped by track (``Scene.by_track``), if known.
    jit : bool, optional
        Use the compiled kernel (numba); default: where it pays
        (:mod:`lcfact.kernels.dispatch`). Both give the same points within roundoff.
    """
    groups = by_track if by_track is not None else Groups.of(track, num_tracks)
    if groups.order is not None:  # pixels in track order: the whole set at once
        whole = xy(0, len(track)) if callable(xy) else xy
        xy = whole[groups.order]
    if callable(xy):
        pixels = xy
    else:
        sorted_xy: F64 = xy

        def pixels(a: int, b: int) -> F64:
            return sorted_xy[a:b]

    view = groups.sort(view)
    if not dispatch.use_compiled("symmedian", len(track), jit):
        return symmedian_chunks(geometry, view, pixels, groups)
    from lcfact.kernels import numba_symmedian

    first_obs = groups.offsets
    xyz = np.full((num_tracks, 3), np.nan)
    views = np.zeros(num_tracks, dtype=np.int64)
    cond = np.full(num_tracks, np.inf)
    view = np.ascontiguousarray(view)
    for t0, t1 in track_chunks(first_obs, len(track), CHUNK_OBS):
        o0, o1 = int(first_obs[t0]), int(first_obs[t1])
        xyz[t0:t1], views[t0:t1], cond[t0:t1] = numba_symmedian.symmedian_tracks(
            first_obs[t0:t1 + 1] - o0, view[o0:o1], pixels(o0, o1), geometry.two2three,
            geometry.centre, geometry.direction, geometry.pinhole, DEGENERATE_COND)
    return Symmedian(xyz, views, cond)
