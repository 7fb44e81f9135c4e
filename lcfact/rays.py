"""Projection lines of observations from the LC factors (paper §3.2, (3.7), (3.8)).

For an observation u_i of view v, the 3D image ``X_i = two2three_v (u_i, 1)`` lies on the
view's image plane; the line's direction is ``W_i = unit(S_v - X_i)`` for a pinhole view and
the projection direction ``n_v`` for affine and general views (ERRATA §4, §6).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lcfact._batched import F64
from lcfact.factorize import PARAM_NAMES, Factorization, compose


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


def view_geometry(fact: Factorization) -> ViewGeometry:
    """Compose every factorized view's two2three, centre and direction."""
    n = len(fact)
    two = np.full((n, 4, 3), np.nan)
    centre = np.full((n, 3), np.nan)
    direction = np.full((n, 3), np.nan)
    ok = fact.ok
    for kind in ("pinhole", "affine", "general"):
        idx = np.flatnonzero(ok & (fact.kind == kind))
        if not len(idx):
            continue
        vals = {k: fact.values[k][idx] for k in PARAM_NAMES[kind] + ("c",)}
        comp = compose(kind, vals, perm=fact.perm[idx], mirror=fact.mirror)
        two[idx] = comp.two2three
        if kind == "pinhole":
            centre[idx] = comp.centre
        else:
            direction[idx] = comp.normal
    return ViewGeometry(two, centre, direction, ok & (fact.kind == "pinhole"), ok)


def rays(geom: ViewGeometry, view: NDArray[np.int64], xy: F64) -> tuple[F64, F64]:
    """Projection lines of observations.

    Parameters
    ----------
    geom : ViewGeometry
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
    (3.1), (3.7), (3.8); ERRATA §4 (general cameras), §6.
    """
    t = geom.two2three.reshape(-1, 12)
    x, y = xy[:, 0], xy[:, 1]
    # per-entry gathers of the (V,) tables: no (M, 4, 3) temporary
    h = [t[:, 3 * i][view] * x + t[:, 3 * i + 1][view] * y + t[:, 3 * i + 2][view]
         for i in range(4)]
    point = np.stack([h[0] / h[3], h[1] / h[3], h[2] / h[3]], axis=1)
    if geom.pinhole.all():
        w = geom.centre[view] - point
    elif not geom.pinhole.any():
        w = geom.direction[view]
    else:
        w = np.where(geom.pinhole[view][:, None], geom.centre[view] - point,
                     geom.direction[view])
    w /= np.sqrt(np.einsum("ij,ij->i", w, w))[:, None]
    return point, w
