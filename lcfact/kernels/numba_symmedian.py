"""The compiled twin (numba) of :func:`lcfact.geometry.symmedian.symmedian_chunks`: rays from
two2three, normal sums, 3x3 solve, one track per loop iteration on all cores.

Needs observations grouped by track (``first_obs`` gives each track's range). Compiled ahead
of its use (:mod:`lcfact.kernels.native`): only :mod:`lcfact.kernels.symmedian` calls it,
when it pays.
"""

from __future__ import annotations

import math

import numpy as np

from lcfact.kernels.native import helper, kernel
from lcfact.types import F64


@helper()
def _eig_extremes(a11: float, a12: float, a13: float, a22: float, a23: float,
                  a33: float) -> tuple[float, float]:
    q = (a11 + a22 + a33) / 3.0
    p1 = a12 * a12 + a13 * a13 + a23 * a23
    b11, b22, b33 = a11 - q, a22 - q, a33 - q
    p = math.sqrt((b11 * b11 + b22 * b22 + b33 * b33 + 2.0 * p1) / 6.0)
    if p > 0:
        det_b = (b11 * (b22 * b33 - a23 * a23) - a12 * (a12 * b33 - a23 * a13)
                 + a13 * (a12 * a23 - b22 * a13))
        r = min(1.0, max(-1.0, det_b / (2.0 * p ** 3)))
    else:
        r = 0.0
    phi = math.acos(r) / 3.0
    return q + 2.0 * p * math.cos(phi), q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)


@kernel("i8[:] i8[:] f8[:,:] f8[:,:] f8[:,:] f8[:,:] b1[:] f8 f8[:,:]! i8[:]! f8[:]!", extra=1)
def _kernel(start: int, stop: int, first_obs: np.ndarray, view: np.ndarray, xy: F64,
            two: F64, centre: F64, direction: F64, pinhole: np.ndarray, max_cond: float,
            xyz: F64, views: np.ndarray, cond: F64) -> None:
    for t in range(start, stop):
        n = 0
        s1 = s2 = s3 = s4 = s5 = s6 = b0 = b1 = b2 = 0.0
        for o in range(first_obs[t], first_obs[t + 1]):
            v = view[o]
            xo, yo = xy[o, 0], xy[o, 1]
            h0 = two[v, 0] * xo + two[v, 1] * yo + two[v, 2]
            h1 = two[v, 3] * xo + two[v, 4] * yo + two[v, 5]
            h2 = two[v, 6] * xo + two[v, 7] * yo + two[v, 8]
            h3 = two[v, 9] * xo + two[v, 10] * yo + two[v, 11]
            inv = 1.0 / h3
            px, py, pz = h0 * inv, h1 * inv, h2 * inv
            if pinhole[v]:
                wx, wy, wz = centre[v, 0] - px, centre[v, 1] - py, centre[v, 2] - pz
            else:
                wx, wy, wz = direction[v, 0], direction[v, 1], direction[v, 2]
            norm = 1.0 / math.sqrt(wx * wx + wy * wy + wz * wz)
            wx, wy, wz = wx * norm, wy * norm, wz * norm
            if not (math.isfinite(px) and math.isfinite(wx) and math.isfinite(py)
                    and math.isfinite(pz) and math.isfinite(wy) and math.isfinite(wz)):
                continue
            n += 1
            wp = wx * px + wy * py + wz * pz
            s1 += wx * wx
            s2 += wx * wy
            s3 += wx * wz
            s4 += wy * wy
            s5 += wy * wz
            s6 += wz * wz
            b0 += px - wx * wp
            b1 += py - wy * wp
            b2 += pz - wz * wp
        views[t] = n
        fn = float(n)
        a11, a12, a13, a22, a23, a33 = fn - s1, -s2, -s3, fn - s4, -s5, fn - s6
        c11, c12, c13 = a22 * a33 - a23 * a23, a13 * a23 - a12 * a33, a12 * a23 - a13 * a22
        c22, c23, c33 = a11 * a33 - a13 * a13, a12 * a13 - a11 * a23, a11 * a22 - a12 * a12
        det = a11 * c11 + a12 * c12 + a13 * c13
        # cond <= trace * (sum of principal 2x2 minors) / det for a PSD matrix
        c = (a11 + a22 + a33) * (c11 + c22 + c33) / det if det > 0 else math.inf
        if not c <= max_cond:
            big, small = _eig_extremes(a11, a12, a13, a22, a23, a33)
            c = big / small if small > 0 else math.inf
        cond[t] = c
        if n < 2 or not c <= max_cond:
            continue
        inv_det = 1.0 / det
        x0 = (c11 * b0 + c12 * b1 + c13 * b2) * inv_det
        x1 = (c12 * b0 + c22 * b1 + c23 * b2) * inv_det
        x2 = (c13 * b0 + c23 * b1 + c33 * b2) * inv_det
        r0 = b0 - (a11 * x0 + a12 * x1 + a13 * x2)
        r1 = b1 - (a12 * x0 + a22 * x1 + a23 * x2)
        r2 = b2 - (a13 * x0 + a23 * x1 + a33 * x2)
        xyz[t, 0] = x0 + (c11 * r0 + c12 * r1 + c13 * r2) * inv_det
        xyz[t, 1] = x1 + (c12 * r0 + c22 * r1 + c23 * r2) * inv_det
        xyz[t, 2] = x2 + (c13 * r0 + c23 * r1 + c33 * r2) * inv_det


def symmedian_tracks(first_obs: np.ndarray, view: np.ndarray, xy: F64, two: F64,
                     centre: F64, direction: F64, pinhole: np.ndarray, max_cond: float,
                     ) -> tuple[F64, np.ndarray, F64]:
    """Points (T, 3; NaN if not solvable), line counts (T,) and condition numbers (T,)."""
    t = len(first_obs) - 1
    xyz = np.full((t, 3), np.nan)
    views = np.zeros(t, dtype=np.int64)
    cond = np.full(t, np.inf)
    _kernel(t, first_obs, view, xy, two.reshape(-1, 12), np.nan_to_num(centre),
            np.nan_to_num(direction), pinhole, max_cond, xyz, views, cond)
    return xyz, views, cond
