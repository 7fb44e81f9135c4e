"""Triangulation angles of every track: the compiled kernel where it pays, numpy elsewhere."""

from __future__ import annotations

import numpy as np

from lcfact.geometry import angles
from lcfact.kernels import dispatch
from lcfact.types import F64, I64


def triangulation_angles(xyz: F64, offsets: I64, view: I64, centre: F64, direction: F64, *,
                         jit: bool | None = None) -> F64:
    """Largest triangulation angle of every track (radians, in [0, pi/2]), shape (T,).

    As :func:`lcfact.geometry.angles.triangulation_angles` (the same arguments); ``jit``:
    use the compiled kernel (:mod:`lcfact.kernels.numba_angles`), default where it pays
    (:mod:`lcfact.kernels.dispatch`). Both give the same angles within roundoff.
    """
    if not dispatch.use_compiled("angles", len(view), jit):
        return angles.triangulation_angles(xyz, offsets, view, centre, direction)
    from lcfact.kernels import numba_angles

    pinhole = np.asarray(np.isfinite(centre).all(axis=1))
    return numba_angles.triangulation_angles(offsets, view, xyz, centre, direction, pinhole)
