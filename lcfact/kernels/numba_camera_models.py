"""The compiled camera models: undistortion, reprojection errors and per-track
Levenberg-Marquardt refinement with analytic Jacobians.

The same formulas, algorithm and step control as :func:`lcfact.geometry.refine.refine_packed`
(its numpy twin; :func:`lcfact.geometry.refine.refine_points`, with numeric Jacobians through
pycolmap, is the reference in the tests), for the camera models whose projection is written
out (``camera_models.PACKED``): a linear camera ``x ~ P X`` (VGG, camera lists), and every
COLMAP model with a focal length: SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV,
FULL_OPENCV, the equidistant fisheyes (THIN_PRISM_FISHEYE, OPENCV_FISHEYE,
SIMPLE_RADIAL_FISHEYE, RADIAL_FISHEYE, SIMPLE_FISHEYE, FISHEYE, RAD_TAN_THIN_PRISM_FISHEYE),
FOV, SIMPLE_DIVISION, DIVISION and EUCM.
"""

from __future__ import annotations

import math

import numpy as np

from lcfact.geometry.camera_models import (
    DIVISION,
    EUCM,
    FISHEYE,
    FISHEYE624,
    FOV,
    FULL_OPENCV,
    LINEAR,
    PINHOLE,
    Packed,
)
from lcfact.geometry.cheirality import Cheirality
from lcfact.geometry.refine import DAMPING_FAILED, DAMPING_START
from lcfact.kernels.native import helper, kernel
from lcfact.types import F64

EPS = 2.220446049250313e-16
"""COLMAP's ``std::numeric_limits<double>::epsilon()``."""
NAN6 = (math.nan, math.nan, math.nan, math.nan, math.nan, math.nan)


@helper(inline=True)
def _equidistant(r2: float, c1: float, c2: float, c3: float, c4: float, c5: float,
                 c6: float) -> tuple[float, float, float, float]:
    """The equidistant fisheye's radial scales (as :func:`lcfact.geometry.refine._equidistant`):
    ``s = theta (1 + c1 theta^2 + ... + c6 theta^12) / r``, ``g = s'(r) / r``, and the same
    of the bare ``theta / r``; the centre, r < 1e-12, is left undistorted."""
    r = math.sqrt(r2)
    if r < 1e-12:
        return 1.0, 0.0, 1.0, 0.0
    t = math.atan(r)
    t2 = t * t
    poly = t2 * (c1 + t2 * (c2 + t2 * (c3 + t2 * (c4 + t2 * (c5 + t2 * c6)))))
    dpoly = t2 * (3.0 * c1 + t2 * (5.0 * c2 + t2 * (7.0 * c3 + t2 * (9.0 * c4 + t2 * (
        11.0 * c5 + t2 * 13.0 * c6)))))
    e = t / r
    s = e * (1.0 + poly)
    return s, ((1.0 + dpoly) / (1.0 + r2) - s) / r2, e, (1.0 / (1.0 + r2) - e) / r2


@helper(inline=True)
def _distort(code: int, q: F64, u: float, v: float, z: float,
             ) -> tuple[float, float, float, float, float, float]:
    """Distorted normalized coordinates and their Jacobian, COLMAP's formulas for each model
    (``src/colmap/sensor/models.h``; the numpy twins in :mod:`lcfact.geometry.refine`):
    ``(ud, vd, dud/du, dud/dv, dvd/du, dvd/dv)``; ``z``: the camera-frame depth, whose sign
    DIVISION and EUCM use."""
    r2 = u * u + v * v
    if code == FISHEYE:  # THIN_PRISM_FISHEYE: k1 k2 p1 p2 k3 k4 sx1 sy1
        s, g, e, h = _equidistant(r2, q[4], q[5], q[8], q[9], 0.0, 0.0)
        ud, vd = s * u, s * v
        a, b, c, d = s + g * u * u, g * u * v, g * u * v, s + g * v * v
        p1, p2, sx, sy = q[6], q[7], q[10], q[11]
        if p1 != 0.0 or p2 != 0.0 or sx != 0.0 or sy != 0.0:
            uu, vv = e * u, e * v
            ea, eb, ed = e + h * u * u, h * u * v, e + h * v * v
            t2 = uu * uu + vv * vv
            ud += 2.0 * p1 * uu * vv + p2 * (t2 + 2.0 * uu * uu) + sx * t2
            vd += 2.0 * p2 * uu * vv + p1 * (t2 + 2.0 * vv * vv) + sy * t2
            ta = 2.0 * p1 * vv + 6.0 * p2 * uu + 2.0 * sx * uu
            tb = 2.0 * p1 * uu + 2.0 * p2 * vv + 2.0 * sx * vv
            tc = 2.0 * p2 * vv + 2.0 * p1 * uu + 2.0 * sy * uu
            td = 2.0 * p2 * uu + 6.0 * p1 * vv + 2.0 * sy * vv
            a, b = a + ta * ea + tb * eb, b + ta * eb + tb * ed
            c, d = c + tc * ea + td * eb, d + tc * eb + td * ed
        return ud, vd, a, b, c, d
    if code == FISHEYE624:  # k0..k5 p0 p1 s0..s3
        s, g, _, _ = _equidistant(r2, q[4], q[5], q[6], q[7], q[8], q[9])
        x, y = s * u, s * v
        a, b, d = s + g * u * u, g * u * v, s + g * v * v
        p0, p1, s0, s1, s2, s3 = q[10], q[11], q[12], q[13], q[14], q[15]
        q2 = x * x + y * y
        xd = x + 2.0 * p1 * x * y + p0 * (q2 + 2.0 * x * x) + q2 * (s0 + s1 * q2)
        yd = y + 2.0 * p0 * x * y + p1 * (q2 + 2.0 * y * y) + q2 * (s2 + s3 * q2)
        sx, sy = 2.0 * (s0 + 2.0 * s1 * q2), 2.0 * (s2 + 2.0 * s3 * q2)
        ca = 1.0 + 2.0 * p1 * y + 6.0 * p0 * x + sx * x
        cb = 2.0 * p1 * x + 2.0 * p0 * y + sx * y
        cc = 2.0 * p0 * y + 2.0 * p1 * x + sy * x
        cd = 1.0 + 2.0 * p0 * x + 6.0 * p1 * y + sy * y
        return xd, yd, ca * a + cb * b, ca * b + cb * d, cc * a + cd * b, cc * b + cd * d
    if code in (FOV, DIVISION, EUCM):  # radial: f(r^2) (u, v)
        if code == FOV:
            om = q[4]
            om2 = om * om
            if om2 < 1e-4:
                f = (om2 * r2) / 3.0 - om2 / 12.0 + 1.0
                fp = om2 / 3.0
            elif r2 < 1e-4:
                tau = math.tan(om / 2.0)
                f = (-2.0 * tau * (4.0 * r2 * tau * tau - 3.0)) / (3.0 * om)
                fp = -8.0 * tau ** 3 / (3.0 * om)
            else:
                tau = math.tan(om / 2.0)
                r = math.sqrt(r2)
                atn = math.atan(r * 2.0 * tau)
                f = atn / (r * om)
                fp = (2.0 * tau * r / (1.0 + 4.0 * r2 * tau * tau) - atn) / (2.0 * r2 * r * om)
        elif code == DIVISION:
            sign = -1.0 if z < 0 else 1.0
            qq = 1.0 - 4.0 * q[4] * r2
            if qq <= 0.0:
                return NAN6
            root = math.sqrt(qq)
            den = 1.0 + sign * root
            if den == 0.0:
                return NAN6
            f = 2.0 / den
            fp = 4.0 * q[4] * sign / (den * den * root)
        else:
            alpha, beta = q[4], q[5]
            sign = -1.0 if z < 0 else 1.0
            rr = beta * r2 + 1.0
            if rr <= 0.0:
                return NAN6
            root = math.sqrt(rr)
            den = alpha * sign * root + 1.0 - alpha
            if z * den < EPS:
                return NAN6
            f = 1.0 / den
            fp = -alpha * sign * beta / (2.0 * root * den * den)
        g = 2.0 * fp
        return f * u, f * v, f + g * u * u, g * u * v, g * u * v, f + g * v * v
    k1, k2, p1, p2 = q[4], q[5], q[6], q[7]
    rad = 1.0 + k1 * r2 + k2 * r2 * r2
    drad = 2.0 * k1 + 4.0 * k2 * r2  # d rad / d u = drad * u
    if code == FULL_OPENCV:  # rad = (1 + k1 r2 + k2 r4 + k3 r6) / (1 + k4 r2 + k5 r4 + k6 r6)
        k3, k4, k5, k6 = q[8], q[9], q[10], q[11]
        num = rad + k3 * r2 * r2 * r2
        den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
        dnum = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
        dden = k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2)
        rad = num / den
        drad = 2.0 * (dnum * den - num * dden) / (den * den)
    ud = u * rad + 2.0 * p1 * u * v + p2 * (r2 + 2.0 * u * u)
    vd = v * rad + p1 * (r2 + 2.0 * v * v) + 2.0 * p2 * u * v
    du_u = rad + u * drad * u + 2.0 * p1 * v + 6.0 * p2 * u
    du_v = u * drad * v + 2.0 * p1 * u + 2.0 * p2 * v
    dv_u = v * drad * u + 2.0 * p1 * u + 2.0 * p2 * v
    dv_v = rad + v * drad * v + 6.0 * p1 * v + 2.0 * p2 * u
    return ud, vd, du_u, du_v, dv_u, dv_v


@helper(inline=True)
def _lift(code: int, q: F64, u0: float, v0: float) -> tuple[float, float]:
    """COLMAP's closed-form ``CamFromImg`` of FOV, DIVISION and EUCM on normalized
    coordinates (NaN where it fails); FOV's Taylor branches are not the exact inverses of
    its projection's, so Newton would not give pycolmap's answer there."""
    r2 = u0 * u0 + v0 * v0
    if code == FOV:  # FOVCameraModel::Undistortion
        om = q[4]
        om2 = om * om
        if om2 < 1e-4:
            f = (om2 * r2) / 3.0 - om2 / 12.0 + 1.0
        elif r2 < 1e-4:
            f = (om * (om * om * r2 + 3.0)) / (6.0 * math.tan(om / 2.0))
        else:
            r = math.sqrt(r2)
            f = math.tan(r * om) / (r * 2.0 * math.tan(om / 2.0))
        return u0 * f, v0 * f
    if code == DIVISION:
        den = 1.0 + q[4] * r2
        if den == 0.0:
            return math.nan, math.nan
        return u0 / den, v0 / den
    alpha, beta = q[4], q[5]  # EUCM
    gamma = 1.0 - alpha
    radicand = 1.0 - (alpha - gamma) * beta * r2
    if radicand < 0.0:
        return math.nan, math.nan
    den = alpha * math.sqrt(radicand) + gamma
    if den < EPS:
        return math.nan, math.nan
    helper = (1.0 - alpha * alpha * beta * r2) / den
    if helper < EPS:
        return math.nan, math.nan
    return u0 / helper, v0 / helper


@kernel("i8[:] i8[:] f8[:,:] f8[:,:] f8[:,:]!")
def _undistort_kernel(start: int, stop: int, view: np.ndarray, code: np.ndarray, intr: F64,
                      xy: F64, out: F64) -> None:
    """Observed pixels -> pixels of K alone: closed forms where COLMAP has them
    (:func:`_lift`), else inverting the distortion as COLMAP does (Newton, exact Jacobian,
    trust region max(0.1 |x|, 0.1)), to roundoff: |step|^2 < 1e-20."""
    for o in range(start, stop):
        v = view[o]
        q = intr[v]
        u0 = (xy[o, 0] - q[2]) / q[0]
        v0 = (xy[o, 1] - q[3]) / q[1]
        u, w = u0, v0
        if code[v] in (FOV, DIVISION, EUCM):
            u, w = _lift(code[v], q, u0, v0)
        elif code[v] != PINHOLE:
            for _ in range(100):
                ud, vd, j00, j01, j10, j11 = _distort(code[v], q, u, w, 1.0)
                f0, f1 = ud - u0, vd - v0
                det = j00 * j11 - j01 * j10
                if det == 0 or not math.isfinite(det):
                    u = w = math.nan
                    break
                s0 = (j11 * f0 - j01 * f1) / det
                s1 = (j00 * f1 - j10 * f0) / det
                norm = math.sqrt(s0 * s0 + s1 * s1)
                radius = max(0.1 * math.sqrt(u * u + w * w), 0.1)
                if norm > radius:
                    s0, s1 = s0 * radius / norm, s1 * radius / norm
                u, w = u - s0, w - s1
                if s0 * s0 + s1 * s1 < 1e-20:  # to roundoff (COLMAP stops at 1e-10)
                    break
        out[o, 0] = q[0] * u + q[2]
        out[o, 1] = q[1] * w + q[3]


@helper(inline=True)
def _project(code: int, q: F64, m: F64, x0: float, x1: float, x2: float,
             ) -> tuple[float, float, float, float, float, float, float, float]:
    """Pixel (px, py) of a world point and its 2x3 Jacobian (row-major)."""
    c0 = m[0] * x0 + m[1] * x1 + m[2] * x2 + m[3]
    c1 = m[4] * x0 + m[5] * x1 + m[6] * x2 + m[7]
    c2 = m[8] * x0 + m[9] * x1 + m[10] * x2 + m[11]
    if code != LINEAR and (abs(c2) < EPS if code != DIVISION else c2 == 0.0):
        return math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan
    iz = 1.0 / c2
    u, v = c0 * iz, c1 * iz
    # d(u, v)/d(c): [[iz, 0, -u iz], [0, iz, -v iz]]
    if code == LINEAR:
        du_u, du_v, dv_u, dv_v = 1.0, 0.0, 0.0, 1.0
        px, py = u, v
    else:
        ud, vd, du_u, du_v, dv_u, dv_v = _distort(code, q, u, v, c2)
        px, py = q[0] * ud + q[2], q[1] * vd + q[3]
        du_u, du_v, dv_u, dv_v = q[0] * du_u, q[0] * du_v, q[1] * dv_u, q[1] * dv_v
    # chain: d(px,py)/d(u,v) @ d(u,v)/d(c) @ d(c)/d(X) with d(c)/d(X) = m[:, :3]
    a0, a1, a2 = du_u * iz, du_v * iz, -(du_u * u + du_v * v) * iz
    b0, b1, b2 = dv_u * iz, dv_v * iz, -(dv_u * u + dv_v * v) * iz
    j0 = a0 * m[0] + a1 * m[4] + a2 * m[8]
    j1 = a0 * m[1] + a1 * m[5] + a2 * m[9]
    j2 = a0 * m[2] + a1 * m[6] + a2 * m[10]
    j3 = b0 * m[0] + b1 * m[4] + b2 * m[8]
    j4 = b0 * m[1] + b1 * m[5] + b2 * m[9]
    j5 = b0 * m[2] + b1 * m[6] + b2 * m[10]
    return px, py, j0, j1, j2, j3, j4, j5


@helper(inline=True)
def _normal_equations(first: int, last: int, view: np.ndarray, ox: F64, oy: F64,
                      code: np.ndarray, intr: F64, mats: F64, x0: float, x1: float, x2: float,
                      ) -> tuple[float, float, float, float, float, float, float, float, float,
                                 float]:
    """A track's cost (sum of squared pixel residuals) at a point, and there J^T J (upper
    triangle h00 h01 h02 h11 h12 h22) and J^T r (g0 g1 g2): one projection per observation."""
    s = h00 = h01 = h02 = h11 = h12 = h22 = g0 = g1 = g2 = 0.0
    for o in range(first, last):
        v = view[o]
        px, py, j0, j1, j2, j3, j4, j5 = _project(code[v], intr[v], mats[v], x0, x1, x2)
        r0, r1 = px - ox[o], py - oy[o]
        s += (px - ox[o]) ** 2 + (py - oy[o]) ** 2
        h00 += j0 * j0 + j3 * j3
        h01 += j0 * j1 + j3 * j4
        h02 += j0 * j2 + j3 * j5
        h11 += j1 * j1 + j4 * j4
        h12 += j1 * j2 + j4 * j5
        h22 += j2 * j2 + j5 * j5
        g0 += j0 * r0 + j3 * r1
        g1 += j1 * r0 + j4 * r1
        g2 += j2 * r0 + j5 * r1
    return s, h00, h01, h02, h11, h12, h22, g0, g1, g2


@kernel("i8[:] i8[:] f8[:] f8[:] i8[:] f8[:,:] f8[:,:] f8[:,:] i8 f8 f8[:,:]! f8[:]! f8[:]! "
        "b1[:]! i8[:]!", extra=1, grain=128)  # 128 tracks: ~0.1 ms, 5 thread hand-offs
def _kernel(t0: int, t1: int, first_obs: np.ndarray, view: np.ndarray, ox: F64, oy: F64,
            code: np.ndarray, intr: F64, mats: F64, start: F64, max_iterations: int,
            rtol: float, xyz: F64, cost_start: F64, cost_out: F64, converged: np.ndarray,
            used: np.ndarray) -> None:
    """The steps of :func:`lcfact.geometry.refine.refine_packed`, one track per iteration.
    Each trial point is projected once, for its cost and its normal equations together: a
    kept step's are the next iteration's (the numpy twin projects again for them, with the
    same numbers), a rejected step's are dropped."""
    for t in range(t0, t1):
        a, b = first_obs[t], first_obs[t + 1]
        x0, x1, x2 = start[t, 0], start[t, 1], start[t, 2]
        xyz[t, 0], xyz[t, 1], xyz[t, 2] = x0, x1, x2
        if not (math.isfinite(x0) and math.isfinite(x1) and math.isfinite(x2)) or a == b:
            continue
        ref = mats[view[a]]
        cost, h00, h01, h02, h11, h12, h22, g0, g1, g2 = _normal_equations(
            a, b, view, ox, oy, code, intr, mats, x0, x1, x2)
        cost_start[t] = cost
        lam = DAMPING_START
        done = False
        accepted = True  # the last step was kept
        it = 0
        while it < max_iterations and not done:
            it += 1
            floor = 1e-12 * max(h00, h11, h22)
            d00 = h00 + lam * max(h00, floor)
            d11 = h11 + lam * max(h11, floor)
            d22 = h22 + lam * max(h22, floor)
            c00, c01, c02 = d11 * d22 - h12 * h12, h02 * h12 - h01 * d22, h01 * h12 - h02 * d11
            c11, c12, c22 = d00 * d22 - h02 * h02, h01 * h02 - d00 * h12, d00 * d11 - h01 * h01
            det = d00 * c00 + h01 * c01 + h02 * c02
            if not (det != 0 and math.isfinite(det)):
                break
            e0 = -(c00 * g0 + c01 * g1 + c02 * g2) / det
            e1 = -(c01 * g0 + c11 * g1 + c12 * g2) / det
            e2 = -(c02 * g0 + c12 * g1 + c22 * g2) / det
            # geometry.refine.predicted_decrease: below rtol of the cost after a kept step,
            # the point is at its optimum without projecting again
            pred = -(2.0 * (g0 * e0 + g1 * e1 + g2 * e2)
                     + h00 * e0 * e0 + h11 * e1 * e1 + h22 * e2 * e2
                     + 2.0 * (h01 * e0 * e1 + h02 * e0 * e2 + h12 * e1 * e2))
            if accepted and pred <= rtol * max(cost, 1e-300):
                done = True
                break
            # geometry.refine.in_inverse_depth: the step in inverse depth of the first view
            k = 1.0 - (ref[8] * e0 + ref[9] * e1 + ref[10] * e2) / (
                ref[8] * x0 + ref[9] * x1 + ref[10] * x2 + ref[11])
            if k > 0.0 and k < math.inf:
                e0, e1, e2 = e0 / k, e1 / k, e2 / k
            n0, n1, n2 = x0 + e0, x1 + e1, x2 + e2
            new, k00, k01, k02, k11, k12, k22, f0, f1, f2 = _normal_equations(
                a, b, view, ox, oy, code, intr, mats, n0, n1, n2)
            small = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2) <= rtol * (
                math.sqrt(x0 * x0 + x1 * x1 + x2 * x2) + 1e-300)
            flat = abs(cost - new) <= rtol * max(cost, 1e-300)
            accepted = new < cost
            if accepted:
                x0, x1, x2, cost = n0, n1, n2, new
                h00, h01, h02, h11, h12, h22, g0, g1, g2 = k00, k01, k02, k11, k12, k22, f0, \
                    f1, f2
                lam *= 0.1
                done = small or flat
            else:
                lam = max(lam * 10.0, DAMPING_FAILED)
                done = small or flat or lam > 1e12
        xyz[t, 0], xyz[t, 1], xyz[t, 2] = x0, x1, x2
        cost_out[t] = cost
        converged[t] = done
        used[t] = it


@kernel("i8[:] i8[:] i8[:] f8[:,:] f8[:,:] f8[:,:] f8[:,:] f8[:]! b1 f8 b1[:] f8[:] f8[:] "
        "b1[:]!")
def _error_kernel(start: int, stop: int, track: np.ndarray, view: np.ndarray,
                  code: np.ndarray, intr: F64, mats: F64, xyz: F64, observed: F64, err: F64,
                  test: bool, front: float, pinhole: np.ndarray, view_size: F64,
                  point_size: F64, behind: np.ndarray) -> None:
    """Reprojection error per observation (as :func:`lcfact.kernels.observations.errors`) and, if
    ``test``, the at-or-behind flag of :class:`lcfact.kernels.observations.Cheirality`."""
    for o in range(start, stop):
        v = view[o]
        t = track[o]
        x0, x1, x2 = xyz[t, 0], xyz[t, 1], xyz[t, 2]
        m = mats[v]
        px, py, _, _, _, _, _, _ = _project(code[v], intr[v], m, x0, x1, x2)
        dx, dy = px - observed[o, 0], py - observed[o, 1]
        e = math.sqrt(dx * dx + dy * dy)
        if not math.isfinite(e) and math.isfinite(dx) and math.isfinite(dy):
            e = math.hypot(dx, dy)  # the squares overflowed
        err[o] = e
        if test:
            depth = m[8] * x0 + m[9] * x1 + m[10] * x2 + m[11]
            size = 1.0 + view_size[v] + point_size[t]
            behind[o] = pinhole[v] and math.isfinite(depth) and depth * front <= 1e-12 * size


def undistort_observations(view: np.ndarray, xy: F64, models: Packed,
                           ) -> F64:
    """Pixels of each view's K (distortion removed), shape (M, 2)."""
    out = np.empty_like(xy)
    code, intr, _ = models
    _undistort_kernel(len(view), view, code, intr, xy, out)
    return out


def reprojection_errors(track: np.ndarray, view: np.ndarray, xyz: F64, observed: F64,
                        models: Packed, cheirality: Cheirality | None,
                        ) -> tuple[F64, np.ndarray | None]:
    """Errors (M,) in pixels and, with a ``cheirality`` whose front is known, the
    at-or-behind flags (M,)."""
    m = len(track)
    err = np.empty(m)
    code, intr, mats = models
    test = cheirality is not None
    behind = np.empty(m if test else 0, dtype=np.bool_)
    none = np.zeros(0)
    _error_kernel(
        m, track, view, code, intr, mats, xyz, observed, err, test,
        float(cheirality.front or 1.0) if cheirality else 1.0,
        cheirality.pinhole if cheirality else np.zeros(0, dtype=np.bool_),
        cheirality.view_size if cheirality else none,
        cheirality.point_size if cheirality else none, behind)
    return err, (behind if test else None)


def refine_tracks(first_obs: np.ndarray, view: np.ndarray, observed: F64, start: F64,
                  models: Packed, max_iterations: int, rtol: float,
                  ) -> tuple[F64, F64, F64, np.ndarray, int]:
    """Refined points, start and final costs, converged flags, and iterations run."""
    t = len(first_obs) - 1
    xyz = np.empty((t, 3))
    cost_start = np.zeros(t)
    cost = np.zeros(t)
    converged = np.zeros(t, dtype=np.bool_)
    used = np.zeros(t, dtype=np.int64)
    code, intr, mats = models
    _kernel(t, first_obs, view, observed[:, 0], observed[:, 1], code, intr, mats, start,
            max_iterations, rtol, xyz, cost_start, cost, converged, used)
    return xyz, cost_start, cost, converged, int(used.max(initial=0))
