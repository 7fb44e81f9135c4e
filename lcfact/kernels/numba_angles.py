"""The compiled twin (numba) of :func:`lcfact.geometry.angles.triangulation_angles`: each
track's unit rays, then the smallest ``|cos|`` over its pairs, one track per loop iteration
on all cores, without the numpy path's pair arrays.

Compiled ahead of its use (:mod:`lcfact.kernels.native`): only :mod:`lcfact.kernels.angles`
calls it, when it pays.
"""

from __future__ import annotations

import math

import numpy as np

from lcfact.geometry.symmedian import track_chunks
from lcfact.kernels.native import kernel
from lcfact.types import F64


@kernel("i8[:] i8[:] f8[:,:] f8[:,:] f8[:,:] b1[:] f8[:,:]! f8[:]!", extra=1)
def _kernel(start: int, stop: int, offsets: np.ndarray, view: np.ndarray, xyz: F64,
            centre: F64, direction: F64, pinhole: np.ndarray, ray: F64, out: F64) -> None:
    for t in range(start, stop):
        a, b = offsets[t], offsets[t + 1]
        x0, x1, x2 = xyz[t, 0], xyz[t, 1], xyz[t, 2]
        if b - a < 2 or not (math.isfinite(x0) and math.isfinite(x1) and math.isfinite(x2)):
            continue
        for o in range(a, b):  # unit rays, as geometry.angles._unit_rays
            v = view[o]
            if pinhole[v]:
                wx, wy, wz = x0 - centre[v, 0], x1 - centre[v, 1], x2 - centre[v, 2]
            else:
                wx, wy, wz = direction[v, 0], direction[v, 1], direction[v, 2]
            norm = math.sqrt(wx * wx + wy * wy + wz * wz)
            inv = 1.0 / norm if norm != 0 else 1.0
            ray[o, 0], ray[o, 1], ray[o, 2] = wx * inv, wy * inv, wz * inv
            ray[o, 3] = 1.0 if norm == 0 else 0.0
        smallest = math.nan  # np.fmin's reduction: NaN only if every pair is NaN
        for i in range(a, b):
            for j in range(i + 1, b):
                if ray[i, 3] != 0 or ray[j, 3] != 0:  # a ray without length: angle 0
                    c = 1.0
                else:
                    c = abs(ray[i, 0] * ray[j, 0] + ray[i, 1] * ray[j, 1]
                            + ray[i, 2] * ray[j, 2])
                    if c > 1.0:
                        c = 1.0
                if math.isnan(smallest) or c < smallest:
                    smallest = c
        out[t] = math.acos(smallest) if not math.isnan(smallest) else math.nan


CHUNK_OBS = 1 << 20
"""Observations per call: bounds the unit rays held at once (32 bytes each)."""


def triangulation_angles(offsets: np.ndarray, view: np.ndarray, xyz: F64, centre: F64,
                         direction: F64, pinhole: np.ndarray) -> F64:
    """Largest triangulation angle of every track (T,), NaN where there is none; the
    arguments as :func:`lcfact.geometry.angles.triangulation_angles` takes them, with
    ``pinhole`` (V,) the views with a centre."""
    out = np.full(len(offsets) - 1, np.nan)
    view, xyz = np.ascontiguousarray(view), np.ascontiguousarray(xyz)
    for t0, t1 in track_chunks(offsets, len(view), CHUNK_OBS):
        o0, o1 = int(offsets[t0]), int(offsets[t1])
        _kernel(t1 - t0, offsets[t0:t1 + 1] - o0, view[o0:o1], xyz[t0:t1], centre, direction,
                pinhole, np.empty((o1 - o0, 4)), out[t0:t1])
    return out
