"""The compiled twin (numba) of :func:`lcfact.geometry.factorize.factorize` for pinhole cameras.

The same formulas as the numpy path (classification, direct construction, closed-form
composition, residual), one camera per loop iteration, on all cores. Cameras that are not
pinhole are left to the numpy path. Compiled ahead of its use (:mod:`lcfact.kernels.native`):
only :mod:`lcfact.kernels.factorize` calls it, when :mod:`lcfact.kernels.dispatch` says it
pays.
"""

from __future__ import annotations

import math

import numpy as np

from lcfact.kernels.native import helper, kernel
from lcfact.types import F64

OUT_NAMES = ("f", "sigma", "tau", "u", "v", "alpha", "x_s", "y_s", "z_s", "r", "theta", "c",
             "d", "u_s", "v_s", "scale", "residual", "in_front", "status")
"""Columns of the kernel's output; ``status``: 0 pinhole ok, 1 refused (minus mirror),
2 not a pinhole camera (left to the numpy path)."""


@helper()
def _hyp(a: float, b: float) -> float:
    m = max(abs(a), abs(b))
    if m == 0.0:
        return 0.0
    return m * math.sqrt((a / m) ** 2 + (b / m) ** 2)


@kernel("f8[:,:] b1 b1 f8 f8[:,:]! f8[:,:]!")
def _kernel(start: int, stop: int, p: F64, plus: bool, negative: bool, tol: float,  # noqa: C901
            out: F64, scaled: F64) -> None:
    """Factor every pinhole camera of ``p`` (N, 12) into ``out`` (columns OUT_NAMES, N);
    ``scaled`` (N, 12): room for each camera divided by its largest entry."""
    for i in range(start, stop):
        out[18, i] = 2.0
        finite = True
        big = 0.0
        for k in range(12):
            if not math.isfinite(p[i, k]):
                finite = False
            big = max(big, abs(p[i, k]))
        if not finite or big == 0.0:
            continue
        # divide by the largest entry, exactly as the numpy path does
        x = scaled[i]
        for k in range(12):
            x[k] = p[i, k] / big
            if abs(x[k]) < 1e-150:  # as lcfact.geometry.factorize.FLUSH
                x[k] = 0.0
        # ---- classification (as _classify_soa): Gram estimate of sigma1 sigma2
        g00 = x[0] * x[0] + x[1] * x[1] + x[2] * x[2] + x[3] * x[3]
        g11 = x[4] * x[4] + x[5] * x[5] + x[6] * x[6] + x[7] * x[7]
        g22 = x[8] * x[8] + x[9] * x[9] + x[10] * x[10] + x[11] * x[11]
        g01 = x[0] * x[4] + x[1] * x[5] + x[2] * x[6] + x[3] * x[7]
        g02 = x[0] * x[8] + x[1] * x[9] + x[2] * x[10] + x[3] * x[11]
        g12 = x[4] * x[8] + x[5] * x[9] + x[6] * x[10] + x[7] * x[11]
        norm_p = math.sqrt(g00 + g11 + g22)
        if norm_p == 0.0:
            continue
        c0x, c0y, c0z = x[0], x[4], x[8]
        c1x, c1y, c1z = x[1], x[5], x[9]
        c2x, c2y, c2z = x[2], x[6], x[10]
        a0 = (c1y * c2z - c1z * c2y, c1z * c2x - c1x * c2z, c1x * c2y - c1y * c2x)
        a1 = (c2y * c0z - c2z * c0y, c2z * c0x - c2x * c0z, c2x * c0y - c2y * c0x)
        a2 = (c0y * c1z - c0z * c1y, c0z * c1x - c0x * c1z, c0x * c1y - c0y * c1x)
        det = a0[0] * c0x + a0[1] * c0y + a0[2] * c0z
        p4 = (x[3], x[7], x[11])
        c_sq = det * det
        for a in (a0, a1, a2):
            v = a[0] * p4[0] + a[1] * p4[1] + a[2] * p4[2]
            c_sq += v * v
        pa, pb = g00 * g11, g01 * g01
        pc, pd = g00 * g22, g02 * g02
        pe, pf = g11 * g22, g12 * g12
        sq2 = (pa - pb) + (pc - pd) + (pe - pf)
        sine2 = min((pa - pb) / pa if pa > 0 else 0.0, (pc - pd) / pc if pc > 0 else 0.0,
                    (pe - pf) / pe if pe > 0 else 0.0)
        rcond_p = math.sqrt(c_sq / sq2) / norm_p if sq2 > 0 else 0.0
        if not (sine2 > 1e-6) or not (rcond_p > 1e-6):
            continue  # suspicious: the numpy path computes the exact minors
        if not rcond_p > tol:
            continue
        norm_m = math.sqrt(sum_sq9(x))
        adj_sq = 0.0
        for a in (a0, a1, a2):
            adj_sq += a[0] * a[0] + a[1] * a[1] + a[2] * a[2]
        rcond_m = abs(det) / (math.sqrt(adj_sq) * norm_m)
        if not rcond_m > 1e-6:  # rank-2 edge (lcfact.geometry.factorize.EDGE_SWITCH): numpy path
            continue
        # ---- direct construction (as _pinhole_params)
        norm3 = math.sqrt(x[8] * x[8] + x[9] * x[9] + x[10] * x[10])
        key = x[10] if x[10] != 0 else (x[9] if x[9] != 0 else x[8])
        s = -1.0 if key < 0 else 1.0
        kk = s / norm3
        mn = (x[0] * kk, x[1] * kk, x[2] * kk, x[4] * kk, x[5] * kk, x[6] * kk)
        nx, ny, nz = x[8] * kk, x[9] * kk, x[10] * kk
        b0, b1, b2 = -x[3], -x[7], -x[11]
        sx = (a0[0] * b0 + a0[1] * b1 + a0[2] * b2) / det
        sy = (a1[0] * b0 + a1[1] * b1 + a1[2] * b2) / det
        sz = (a2[0] * b0 + a2[1] * b1 + a2[2] * b2) / det
        r0 = b0 - (x[0] * sx + x[1] * sy + x[2] * sz)
        r1 = b1 - (x[4] * sx + x[5] * sy + x[6] * sz)
        r2 = b2 - (x[8] * sx + x[9] * sy + x[10] * sz)
        sx += (a0[0] * r0 + a0[1] * r1 + a0[2] * r2) / det
        sy += (a1[0] * r0 + a1[1] * r1 + a1[2] * r2) / det
        sz += (a2[0] * r0 + a2[1] * r1 + a2[2] * r2) / det
        r = _hyp(nx, ny)
        theta = math.atan2(ny, nx) if r != 0 else 0.0
        ct, st = (nx / r, ny / r) if r != 0 else (1.0, 0.0)
        q = _q(r, ct, st, nz, plus)
        sg = -1.0 if plus else 1.0
        n20 = sg * (mn[0] * q[0] + mn[1] * q[3] + mn[2] * q[6])
        n21 = sg * (mn[0] * q[1] + mn[1] * q[4] + mn[2] * q[7])
        u = sg * (mn[0] * q[2] + mn[1] * q[5] + mn[2] * q[8])
        n22 = sg * (mn[3] * q[0] + mn[4] * q[3] + mn[5] * q[6])
        n23 = sg * (mn[3] * q[1] + mn[4] * q[4] + mn[5] * q[7])
        vv = sg * (mn[3] * q[2] + mn[4] * q[5] + mn[5] * q[8])
        if not plus:
            n20, n21, n22, n23 = -n20, -n21, -n22, -n23
        f = _hyp(n22, n23)
        if negative:
            f = -f
        sin_a, cos_a = -n22 / f, n23 / f
        sigma = (n20 * cos_a + n21 * sin_a) / f
        tau = (-n20 * sin_a + n21 * cos_a) / f
        alpha = math.atan2(sin_a, cos_a)
        scale = -s * norm3 * f * big
        # ---- compose from the parameters (as _compose_soa, full=False) and the residual
        ct2, st2 = math.cos(theta), math.sin(theta)
        q = _q(r, ct2, st2, nz, plus)
        qnx, qny = r * ct2, r * st2
        ca, sa = math.cos(alpha), math.sin(alpha)
        a11, a12, a21, a22 = sigma * ca - tau * sa, sigma * sa + tau * ca, -sa, ca
        d = f - (qnx * sx + qny * sy + nz * sz)
        sc = -s * norm3 * f  # the scale of the normalized camera x
        nf0, nf1, nf2 = qnx / f, qny / f, nz / f
        num = 0.0
        for ii in range(3):
            if ii == 0:
                m0 = a11 * q[0] + a12 * q[3] - u * nf0
                m1 = a11 * q[1] + a12 * q[4] - u * nf1
                m2 = a11 * q[2] + a12 * q[5] - u * nf2
            elif ii == 1:
                m0 = a21 * q[0] + a22 * q[3] - vv * nf0
                m1 = a21 * q[1] + a22 * q[4] - vv * nf1
                m2 = a21 * q[2] + a22 * q[5] - vv * nf2
            else:
                m0, m1, m2 = -nf0, -nf1, -nf2
            m3 = -(m0 * sx + m1 * sy + m2 * sz)
            e0, e1 = x[4 * ii] - sc * m0, x[4 * ii + 1] - sc * m1
            e2, e3 = x[4 * ii + 2] - sc * m2, x[4 * ii + 3] - sc * m3
            num += e0 * e0 + e1 * e1 + e2 * e2 + e3 * e3
        den = g00 + g11 + g22
        if plus:
            kd = d / (1.0 + nz)
            t0, t1 = -qnx * kd, -qny * kd
        else:
            kd = 0.0 if d == 0 else d * (1.0 + nz) / r
            t0, t1 = -ct2 * kd, -st2 * kd
        vals = (f, sigma, tau, u, vv, alpha, sx, sy, sz, r, theta, nz, d,
                q[0] * sx + q[1] * sy + q[2] * sz + t0, q[3] * sx + q[4] * sy + q[5] * sz + t1,
                scale, math.sqrt(num / den))
        for k in range(17):
            out[k, i] = vals[k]
        det_sign = (1.0 if det > 0 else (-1.0 if det < 0 else 0.0)) * s
        out[17, i] = 1.0 if f * det_sign < 0 else 0.0
        out[18, i] = 1.0 if (not plus and r == 0 and d != 0) else 0.0


@helper()
def sum_sq9(x: F64) -> float:
    t = 0.0
    for k in (0, 1, 2, 4, 5, 6, 8, 9, 10):
        t += x[k] * x[k]
    return t


@helper()
def _q(r: float, ct: float, st: float, c: float, plus: bool) -> tuple[float, ...]:
    """The reflection block Q (row-major), as lcfact.geometry.factorize._reflection."""
    nx, ny = r * ct, r * st
    if plus:
        a = 1.0 / (1.0 + c)
        q12 = -nx * ny * a
        return (1 - nx * nx * a, q12, -nx, q12, 1 - ny * ny * a, -ny, -nx, -ny, -c)
    b = 1.0 + c
    q12 = -b * ct * st
    return (1 - b * ct * ct, q12, nx, q12, 1 - b * st * st, ny, nx, ny, c)


def pinhole_factors(p: F64, plus: bool, negative: bool, tol: float) -> F64:
    """Run the kernel on a (N, 3, 4) stack; returns (len(OUT_NAMES), N), NaN where unset."""
    out = np.full((len(OUT_NAMES), len(p)), np.nan)
    p = np.ascontiguousarray(p, dtype=np.float64).reshape(-1, 12)
    _kernel(len(p), p, plus, negative, tol, out, np.empty_like(p))
    return out
