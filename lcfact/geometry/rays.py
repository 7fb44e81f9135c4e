"""Projection lines of observations from the LC factors (paper §3.2, (3.7), (3.8)).

For an observation u_i of view v, the 3D image ``X_i = two2three_v (u_i, 1)`` lies on the
view's image plane; the line's direction is ``W_i = unit(S_v - X_i)`` for a pinhole view and
the projection direction ``n_v`` for affine and general views (docs/conventions.md §4, §6).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lcfact.geometry.factorize import PARAM_NAMES, Factorization, compose
from lcfact.types import F64


@dataclass(frozen=True)
class ViewGeometry:
    """Per-view LC geometry for building rays; views without factors have NaN entries.

    Attributes
    ----------
    two2three : ndarray, shape (V, 4, 3)
    centre : ndarray, shape (V, 3)
        NaN for parallel projections.
    direction : ndarray, shape (V, 3)
        Unit projection direction of parallel projections; NaN for pinhole views.
    pinhole : ndarray of bool, shape (V,)
    valid : ndarray of bool, shape (V,)
    """

    two2three: F64
    centre: F64
    direction: F64
    pinhole: NDArray[np.bool_]
    valid: NDArray[np.bool_]


def view_geometry(factors: Factorization) -> ViewGeometry:
    """Compose every factorized view's two2three, centre and direction."""
    n = len(factors)
    two = np.full((n, 4, 3), np.nan)
    centre = np.full((n, 3), np.nan)
    direction = np.full((n, 3), np.nan)
    ok = factors.ok
    for kind in ("pinhole", "affine", "general"):
        idx = np.flatnonzero(ok & (factors.kind == kind))
        if not len(idx):
            continue
        vals = {k: factors.values[k][idx] for k in PARAM_NAMES[kind] + ("c",)}
        comp = compose(kind, vals, perm=factors.perm[idx], mirror=factors.mirror)
        two[idx] = comp.two2three
        if kind == "pinhole":
            centre[idx] = comp.centre
        else:
            direction[idx] = comp.normal
    return ViewGeometry(two, centre, direction, ok & (factors.kind == "pinhole"), ok)


def line_components(
    geometry: ViewGeometry, view: NDArray[np.int64], x: F64, y: F64
) -> tuple[F64, F64, F64, F64, F64, F64]:
    """:func:`rays` as six contiguous (M,) arrays: X_i (px, py, pz) and unit W_i (wx, wy, wz).

    Component-major, so that callers working in cache-sized chunks touch each value once.
    """
    t = geometry.two2three.reshape(-1, 12)
    h = [t[:, 3 * i][view] * x + t[:, 3 * i + 1][view] * y + t[:, 3 * i + 2][view]
         for i in range(4)]
    inv = 1.0 / h[3]
    px, py, pz = h[0] * inv, h[1] * inv, h[2] * inv
    c, d = geometry.centre, geometry.direction
    if geometry.pinhole.all():
        w = [c[:, 0][view] - px, c[:, 1][view] - py, c[:, 2][view] - pz]
    elif not geometry.pinhole.any():
        w = [d[:, 0][view], d[:, 1][view], d[:, 2][view]]
    else:
        pin = geometry.pinhole[view]
        w = [np.where(pin, c[:, i][view] - p, d[:, i][view]) for i, p in
             enumerate((px, py, pz))]
    norm = 1.0 / np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    return px, py, pz, w[0] * norm, w[1] * norm, w[2] * norm


def rays(geometry: ViewGeometry, view: NDArray[np.int64], xy: F64) -> tuple[F64, F64]:
    """Projection lines of observations.

    Parameters
    ----------
    geometry : ViewGeometry
    view : ndarray of int, shape (M,)
    xy : ndarray, shape (M, 2)
        Pixels in the frame of the views' linear cameras (distortion removed).

    Returns
    -------
    point : ndarray, shape (M, 3)
        X_i, the observation's 3D image on its view's image plane.
    direction : ndarray, shape (M, 3)
        Unit W_i. Both NaN for views without factors.

    References
    ----------
    (3.1), (3.7), (3.8); docs/conventions.md §4 (general cameras), §6.
    """
    px, py, pz, wx, wy, wz = line_components(geometry, view, np.ascontiguousarray(xy[:, 0]),
                                             np.ascontiguousarray(xy[:, 1]))
    return np.stack([px, py, pz], axis=1), np.stack([wx, wy, wz], axis=1)
