"""Linear projection of points into views, and reprojection errors."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from lcfact.geometry.linalg import det3
from lcfact.types import F64


def project_linear(cameras: F64, view: NDArray[np.int64], xyz: F64) -> tuple[F64, F64]:
    """Pixels and signed depths of points through linear cameras ``x ~ P X``.

    Parameters
    ----------
    cameras : ndarray, shape (V, 3, 4)
    view : ndarray of int, shape (M,)
    xyz : ndarray, shape (M, 3)
        The point of each observation.

    Returns
    -------
    predicted : ndarray, shape (M, 2)
    depth : ndarray, shape (M,)
        ``w sign(det M) / ||m3||`` (H&Z 6.2.3; 0 for parallel projections, where it is
        undefined).
    """
    h = affine_apply(cameras, view, xyz)
    with np.errstate(divide="ignore", invalid="ignore"):
        pred = h[:, :2] / h[:, 2:3]
    m = cameras[:, :, :3]
    norm3 = np.linalg.norm(m[:, 2], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        unit = np.where(norm3 > 0, np.sign(det3(m)) / norm3, 0.0)
    depth: F64 = h[:, 2] * unit[view]
    return pred, depth


def affine_apply(mats: F64, view: NDArray[np.int64], x: F64) -> F64:
    """``mats[view] @ (x, 1)`` per observation by per-entry gathers; mats (V,3,4), x (M,3)."""
    t = mats.reshape(-1, 12)
    return np.stack([t[:, 4 * i][view] * x[:, 0] + t[:, 4 * i + 1][view] * x[:, 1]
                     + t[:, 4 * i + 2][view] * x[:, 2] + t[:, 4 * i + 3][view]
                     for i in range(3)], axis=1)


def errors(predicted: F64, observed: F64) -> F64:
    """Euclidean reprojection error per observation in pixels; shape (M,)."""
    dx = predicted[:, 0] - observed[:, 0]
    dy = predicted[:, 1] - observed[:, 1]
    with np.errstate(over="ignore"):
        out: F64 = np.sqrt(dx * dx + dy * dy)  # 10x faster than np.hypot ...
    bad = ~np.isfinite(out) & np.isfinite(dx) & np.isfinite(dy)
    if bad.any():  # ... which is exact where the squares overflow (absurd coordinates)
        out[bad] = np.hypot(dx[bad], dy[bad])
    return out
