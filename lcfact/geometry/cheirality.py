"""The test for a point at or behind the camera that observes it (H&Z 6.2.3)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lcfact.types import F64


@dataclass(frozen=True)
class Cheirality:
    """The test for a point at or behind its observation's (pinhole) camera.

    At or behind: ``depth * front <= 1e-12 (1 + view_size[v] + point_size[t])``, with the
    signed depth (camera-frame z of COLMAP views, :func:`lcfact.geometry.projection.project_linear`
    of linear ones; the sizes bound the point's distance).

    Attributes
    ----------
    front : float or None
        +1 or -1: the sign of depth in front; None: the sign held by the majority of the
        pinhole observations (inputs without an oriented camera model: H&Z's oriented depth
        flips only when the whole reconstruction is mirrored).
    pinhole : ndarray of bool, shape (V,)
        Views with a centre (the test applies only to them).
    view_size : ndarray, shape (V,)
    point_size : ndarray, shape (T,)
    """

    front: float | None
    pinhole: NDArray[np.bool_]
    view_size: F64
    point_size: F64

    def behind(self, depth: F64, track: NDArray[np.int64], view: NDArray[np.int64],
               front: float) -> NDArray[np.bool_]:
        size = 1.0 + self.view_size[view] + self.point_size[track]
        with np.errstate(invalid="ignore"):
            out: NDArray[np.bool_] = self.pinhole[view] & np.isfinite(depth) & (
                depth * front <= 1e-12 * size)
        return out
