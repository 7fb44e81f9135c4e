"""L2 refinement of points with fixed cameras: vectorized Levenberg-Marquardt per point.

Minimizes each track's sum of squared reprojection errors through the full camera model,
starting from the symmedian point. :func:`refine_packed` takes analytic Jacobians of the
camera models written out in :mod:`lcfact.geometry.camera_models` (``PACKED``);
:func:`refine_points` takes central differences of any vectorized projection, so every
camera model pycolmap knows is handled. Both start with Gauss-Newton steps (``DAMPING_START``);
:func:`refine_packed` takes them in inverse depth of each point's first view
(:func:`in_inverse_depth`), :func:`refine_points` in x, y, z. A step is accepted per point
only if it lowers that point's cost, so no point ends worse than it started.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lcfact.geometry.camera_models import (
    DIVISION,
    EUCM,
    FISHEYE,
    FISHEYE624,
    FOV,
    FULL_OPENCV,
    LINEAR,
    OPENCV,
    PINHOLE,
    RADIAL,
    Packed,
)
from lcfact.geometry.linalg import sorted_unique
from lcfact.types import F64

Project = Callable[[F64], F64]
"""Points (T, 3) -> predicted pixels (M, 2) of every observation."""

DAMPING_START = 1e-9
"""Levenberg-Marquardt damping of a point's first step (relative to the diagonal of J^T J):
Gauss-Newton steps, damped only enough to stay bounded where J^T J is singular. From the
symmedian point these usually land at once: classic LM's 1e-3 start shrinks every step
along a narrow baseline's depth and costs most points two or three more projections."""
DAMPING_FAILED = 1e-3
"""The least damping after a step that raised the cost (classic LM's start); each further
failure multiplies it by 10, each kept step divides it by 10."""


@dataclass(frozen=True)
class Refinement:
    """Result of :func:`refine_points`.

    Attributes
    ----------
    xyz : ndarray, shape (T, 3)
    cost_start, cost : ndarray, shape (T,)
        Sum of squared errors per track before and after.
    converged : ndarray of bool, shape (T,)
    iterations : int
        Iterations run (the batch stops when every point has converged).
    """

    xyz: F64
    cost_start: F64
    cost: F64
    converged: NDArray[np.bool_]
    iterations: int


def refine_points(
    project: Project,
    observed: F64,
    track: NDArray[np.int64],
    xyz: F64,
    *,
    max_iterations: int = 50,
    rtol: float = 1e-10,
) -> Refinement:
    """Levenberg-Marquardt on every point at once (3 unknowns per track).

    Parameters
    ----------
    project : callable
        ``project(xyz) -> (M, 2)`` predicted pixels of all observations.
    observed : ndarray, shape (M, 2)
    track : ndarray of int, shape (M,)
    xyz : ndarray, shape (T, 3)
        Start points; NaN rows are left alone.
    max_iterations : int
    rtol : float
        A point has converged when a step changes its cost by less than ``rtol`` relative,
        or moves it by less than ``rtol`` of its distance from the origin (plus 1e-300).

    Returns
    -------
    Refinement
    """
    t_count = len(xyz)
    live = np.isfinite(xyz).all(axis=1)
    x = xyz.copy()

    def cost_of(points: F64) -> tuple[F64, F64]:
        r = project(points) - observed
        c = np.bincount(track, weights=np.einsum("ij,ij->i", r, r),
                        minlength=t_count).astype(np.float64)
        return r, c

    r, cost = cost_of(x)
    cost_start = cost.copy()
    lam = np.full(t_count, DAMPING_START)
    converged = ~live
    accepted = np.ones(t_count, dtype=bool)  # the point's last step was kept
    iterations = 0
    for iterations in range(1, max_iterations + 1):
        active = ~converged
        if not active.any():
            iterations -= 1
            break
        h = 1e-6 * np.maximum(1.0, np.abs(x).max(axis=1))
        jac = np.empty((len(track), 2, 3))
        for k in range(3):
            step = np.zeros_like(x)
            step[:, k] = h
            jac[:, :, k] = (project(x + step) - project(x - step)) / (2 * h[track, None])
        jtj = np.einsum("mai,maj->mij", jac, jac).reshape(-1, 9)
        jtr = np.einsum("mai,ma->mi", jac, r)
        hess = np.stack([np.bincount(track, jtj[:, i], t_count) for i in range(9)], 1)
        grad = np.stack([np.bincount(track, jtr[:, i], t_count) for i in range(3)], 1)
        hess = hess.reshape(-1, 3, 3)
        diag = np.einsum("nii->ni", hess)
        damped = hess + (lam[:, None] * np.maximum(diag, 1e-12 * diag.max(axis=1,
                                                   keepdims=True)))[:, :, None] * np.eye(3)
        good = active & np.isfinite(damped).all(axis=(1, 2))
        delta = np.zeros_like(x)
        if good.any():
            delta[good] = -np.linalg.solve(damped[good], grad[good][:, :, None])[:, :, 0]
        # at the optimum without moving: the step's predicted decrease is below rtol of the
        # cost after a kept step (predicted_decrease)
        upper = hess[:, [0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]].T.astype(np.float64)
        early = good & accepted & (predicted_decrease(tuple(upper), tuple(grad.T), delta.T)
                                   <= rtol * np.maximum(cost, 1e-300))
        converged |= early
        good &= ~early
        cand = np.where(good[:, None], x + delta, x)
        r_new, cost_new = cost_of(cand)
        better = good & (cost_new < cost)
        small = np.linalg.norm(delta, axis=1) <= rtol * (np.linalg.norm(x, axis=1) + 1e-300)
        flat = np.abs(cost - cost_new) <= rtol * np.maximum(cost, 1e-300)
        x[better] = cand[better]
        obs_better = better[track]
        r[obs_better] = r_new[obs_better]
        lam = np.where(better, lam * 0.1, np.maximum(lam * 10.0, DAMPING_FAILED))
        accepted = np.where(good, better, accepted)
        # a step that moves the cost by less than rtol, kept or not, ends at the optimum
        converged |= active & (small | flat | (~better & (lam > 1e12)))
        cost = np.where(better, cost_new, cost)
    return Refinement(x, cost_start, cost, np.asarray(converged & live), iterations)


def predicted_decrease(h: tuple[F64, ...], g: tuple[F64, ...], e: tuple[F64, ...] | F64,
                       ) -> F64:
    """How much the Gauss-Newton model says a step ``e`` lowers a point's cost ``sum r^2``:
    ``-(2 g.e + e.H.e)``, with ``g = J^T r`` and ``H = J^T J`` (the upper triangle ``h00 h01
    h02 h11 h12 h22``), each entry an array over points. Near the optimum, after a kept step
    (small damping), it equals the actual decrease to second order: where it is below
    ``rtol`` of the cost, the step would be ``flat`` and the point stops without the step's
    projection (the compiled kernel has the same rule)."""
    h00, h01, h02, h11, h12, h22 = h
    g0, g1, g2 = g
    e0, e1, e2 = e
    quad = (h00 * e0 * e0 + h11 * e1 * e1 + h22 * e2 * e2
            + 2.0 * (h01 * e0 * e1 + h02 * e0 * e2 + h12 * e1 * e2))
    out: F64 = -(2.0 * (g0 * e0 + g1 * e1 + g2 * e2) + quad)
    return out


def in_inverse_depth(x: tuple[F64, ...], e: tuple[F64, ...], row: tuple[F64, ...],
                     ) -> F64:
    """The factor that maps a step ``e`` from ``x`` into inverse depth of a reference view
    (``1 / k``, ``k = 1 - dz / z``: ``z`` the view's depth of ``x``, ``dz`` that of ``e``,
    from its third row ``row`` = (r0, r1, r2, r3)), or 1 where ``k`` is not positive or not
    finite (the step would pass through infinity). In the view's coordinates
    ``(u/z, v/z, 1/z)`` the step's linear change maps back to the same line through ``x``,
    ``x + e / k``: for an undamped Gauss-Newton step, the Gauss-Newton step taken in those
    coordinates (a damped one is damped in ``x``, then mapped). The projections of a point
    seen along a narrow baseline are nearly linear there, so the steps land: 2.0-2.1
    iterations per point on the corpus (``refine-rate-2026-12-17-b.md``; 3.6-5.9 with
    straight steps). A parallel view's row is (0, 0, 0, w): k = 1. The compiled kernel takes
    the same step."""
    x0, x1, x2 = x
    e0, e1, e2 = e
    r0, r1, r2, r3 = row
    with np.errstate(divide="ignore", invalid="ignore"):
        k = 1.0 - (r0 * e0 + r1 * e1 + r2 * e2) / (r0 * x0 + r1 * x1 + r2 * x2 + r3)
        out: F64 = np.where((k > 0.0) & (k < np.inf), 1.0 / k, 1.0)
    return out


def project_packed(models: Packed, view: NDArray[np.int64], x: F64, *,
                   jacobian: bool = True) -> tuple[F64, F64 | None, F64]:
    """Pixels of world points through packed camera models, and their analytic Jacobians.

    COLMAP's formulas (``src/colmap/sensor/models.h``), the same as the compiled kernel's
    (:mod:`lcfact.kernels.numba_camera_models`): one rational radial-tangential form covers
    SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV and FULL_OPENCV (their missing
    coefficients are zeros, and terms whose coefficients are zero in every view are skipped),
    THIN_PRISM_FISHEYE's equidistant fisheye covers it, OPENCV_FISHEYE and the fisheyes with
    fewer coefficients; FOV, RAD_TAN_THIN_PRISM_FISHEYE, (SIMPLE_)DIVISION and EUCM have a
    function each; linear views are ``x ~ P X``. As pycolmap's ``img_from_cam`` without its
    cheirality check, points behind the camera are projected too, and points with camera-frame
    ``|z|`` below machine epsilon give NaN (except through DIVISION, which projects them).

    Parameters
    ----------
    models : Packed
    view : ndarray of int, shape (M,)
    x : ndarray, shape (M, 3)
        The point of each observation.
    jacobian : bool
        Also return d pixel / d x.

    Returns
    -------
    pixel : ndarray, shape (M, 2)
    jacobian : ndarray, shape (M, 2, 3), or None
    depth : ndarray, shape (M,)
        The third row of ``transform`` applied to ``x``: the camera-frame z of COLMAP views.
    """
    t = models.transform
    m = [t[:, k][view] for k in range(12)]  # contiguous per-entry gathers
    x0, x1, x2 = x[:, 0], x[:, 1], x[:, 2]
    c0 = m[0] * x0 + m[1] * x1 + m[2] * x2 + m[3]
    c1 = m[4] * x0 + m[5] * x1 + m[6] * x2 + m[7]
    c2 = m[8] * x0 + m[9] * x1 + m[10] * x2 + m[11]
    codes = sorted_unique(models.code)
    code = models.code[view] if len(codes) > 1 else None
    with np.errstate(divide="ignore", invalid="ignore"):
        iz = 1.0 / c2
    # pycolmap refuses |z| < eps (the division model excepted): NaN, not a huge pixel
    refused = np.isin(codes, (LINEAR, DIVISION), invert=True)
    if refused.any():
        near = np.abs(c2) < EPS
        if code is not None:
            near &= np.isin(code, codes[refused])
        iz[near] = np.nan
    with np.errstate(invalid="ignore"):  # 0 * inf: a point on the axis, z = 0
        u, v = c0 * iz, c1 * iz
    # d(ud, vd)/d(u, v): the identity for linear views
    derivatives = [np.ones_like(u), np.zeros_like(u), np.zeros_like(u), np.ones_like(u)] \
        if jacobian else []
    out_x, out_y = u, v
    if not (len(codes) == 1 and codes[0] == LINEAR):
        q = models.intrinsics
        ud, vd = u.copy(), v.copy()
        for kind in codes:
            if kind == LINEAR:
                continue
            at = slice(None) if code is None else np.flatnonzero(code == kind)
            vw = view[at]
            coeff = q[:, 4:][models.code == kind]
            used = np.flatnonzero((coeff != 0).any(axis=0)) + 4
            k = {int(i): q[:, i][vw] for i in used}
            part = FAMILIES[int(kind)](k, u[at], v[at], c2[at], jacobian)
            for arr, val in zip([ud, vd, *derivatives], part[:2 + len(derivatives)],
                                strict=True):
                arr[at] = val
        if code is None:
            fx, fy, cx, cy = (q[:, i][view] for i in range(4))
        else:
            lin = code == LINEAR
            fx, fy, cx, cy = (np.where(lin, e, q[:, i][view])
                              for i, e in enumerate((1.0, 1.0, 0.0, 0.0)))
        out_x, out_y = fx * ud + cx, fy * vd + cy
        if jacobian:
            a, b, c, d = derivatives
            derivatives = [fx * a, fx * b, fy * c, fy * d]
    pixel = np.stack([out_x, out_y], axis=1)
    if not jacobian:
        return pixel, None, c2
    a, b, c, d = derivatives
    # chain through u = c0 / c2, v = c1 / c2 and c = M X + t
    r0, r1, r2 = a * iz, b * iz, -(a * u + b * v) * iz
    s0, s1, s2 = c * iz, d * iz, -(c * u + d * v) * iz
    jac = np.empty((len(view), 2, 3))
    for j in range(3):
        jac[:, 0, j] = r0 * m[j] + r1 * m[4 + j] + r2 * m[8 + j]
        jac[:, 1, j] = s0 * m[j] + s1 * m[4 + j] + s2 * m[8 + j]
    return pixel, jac, c2


Parts = tuple[F64, F64, F64, F64, F64, F64]
"""Distorted (ud, vd) and their derivatives (dud/du, dud/dv, dvd/du, dvd/dv)."""
Family = Callable[[dict[int, F64], F64, F64, F64, bool], Parts]
"""``(k, u, v, z, jacobian) -> Parts``: ``k`` the intrinsics columns (4..15) of the family's
views that are not all zero, (u, v) = (x/z, y/z) and z the camera-frame depth of each
observation (used by the models that see behind the image plane, DIVISION and EUCM). Without
``jacobian`` a family may skip its derivatives (the identity stands in for them): the
radial-tangential and fisheye ones do, for reprojection."""
EPS = float(np.finfo(np.float64).eps)
"""COLMAP's ``std::numeric_limits<double>::epsilon()``."""


def _shaped(u: F64, *parts: F64 | float) -> Parts:
    """``parts`` broadcast to ``u``'s shape (a term may be a scalar when no view has it)."""
    ud, vd, a, b, c, d = (np.broadcast_to(p, u.shape) for p in parts)
    return ud, vd, a, b, c, d


def _radial(u: F64, v: F64, s: F64 | float, g: F64 | float,
            ) -> tuple[F64, F64, F64, F64, F64]:
    """The radial map ``s(r) (u, v)`` and its Jacobian ``s I + g (u, v) (u, v)^T``
    (``g = s'(r) / r``): (ud, vd, dud/du, dud/dv = dvd/du, dvd/dv)."""
    b = g * u * v
    return s * u, s * v, s + g * u * u, b, s + g * v * v


def _equidistant(cs: tuple[F64 | float, ...], r2: F64, jacobian: bool = True,
                 ) -> tuple[F64, F64 | float]:
    """The equidistant fisheye's radial scale ``s = theta (1 + c1 theta^2 + c2 theta^4 +
    ...) / r`` (``theta = atan(r)``) and ``g = s'(r) / r`` (0 without ``jacobian``); the
    centre, r < 1e-12, is left undistorted as COLMAP does (``FisheyeFromNormal``)."""
    r = np.sqrt(r2)
    centre = r < 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.arctan(r)
        t2 = t * t
        poly: F64 | float = 0.0
        dpoly: F64 | float = 0.0
        for i in range(len(cs), 0, -1):
            poly = t2 * (cs[i - 1] + poly)
            if jacobian:
                dpoly = t2 * ((2 * i + 1) * cs[i - 1] + dpoly)
        s = np.where(centre, 1.0, t * (1.0 + poly) / r)
        if not jacobian:
            return s, 0.0
        g = np.where(centre, 0.0, ((1.0 + dpoly) / (1.0 + r2) - s) / r2)
    return s, g


def _radial_tangential(k: dict[int, F64], u: F64, v: F64, z: F64, jacobian: bool = True,
                       ) -> Parts:
    """FULL_OPENCV's distortion (the simpler models: its terms with zero coefficients);
    ``k``: intrinsics columns 4..11 (k1 k2 p1 p2 k3 k4 k5 k6) that are not all zero."""
    r2 = u * u + v * v
    rad: F64 | float = 1.0
    drad: F64 | float = 0.0  # d rad / d(r2), times 2
    if 4 in k or 5 in k or 8 in k:
        k1, k2, k3 = (k.get(i, 0.0) for i in (4, 5, 8))
        rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        if jacobian:
            drad = 2.0 * (k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2))
    if 9 in k or 10 in k or 11 in k:
        k4, k5, k6 = (k.get(i, 0.0) for i in (9, 10, 11))
        den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
        if jacobian:
            dden = 2.0 * (k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2))
            drad = (drad * den - rad * dden) / (den * den)
        rad = rad / den
    ud, vd = u * rad, v * rad
    tangential = 6 in k or 7 in k
    p1, p2 = k.get(6, 0.0), k.get(7, 0.0)
    if tangential:
        ud = ud + 2.0 * p1 * u * v + p2 * (r2 + 2.0 * u * u)
        vd = vd + p1 * (r2 + 2.0 * v * v) + 2.0 * p2 * u * v
    if not jacobian:
        return _shaped(u, ud, vd, 1.0, 0.0, 0.0, 1.0)
    a = rad + u * u * drad
    b = u * v * drad
    c = b
    d = rad + v * v * drad
    if tangential:
        a = a + 2.0 * p1 * v + 6.0 * p2 * u
        b = b + 2.0 * p1 * u + 2.0 * p2 * v
        c = c + 2.0 * p1 * u + 2.0 * p2 * v
        d = d + 6.0 * p1 * v + 2.0 * p2 * u
    return _shaped(u, ud, vd, a, b, c, d)


def _fisheye(k: dict[int, F64], u: F64, v: F64, z: F64, jacobian: bool = True) -> Parts:
    """THIN_PRISM_FISHEYE's distortion (OPENCV_FISHEYE and the fisheyes with fewer
    coefficients: its terms with zero coefficients). ``k``: columns 4..11, ``k1 k2 p1 p2 k3
    k4 sx1 sy1``: the equidistant point (uu, vv) = atan(r) (u, v) / r gets the radial
    k1..k4 (powers of theta^2 = uu^2 + vv^2), OpenCV's tangential p1 p2 and the thin prism
    sx1 theta^2, sy1 theta^2 (COLMAP's ``ThinPrismFisheyeCameraModel::Distortion``)."""
    r2 = u * u + v * v
    cs = tuple(k.get(i, 0.0) for i in (4, 5, 8, 9))
    s, g = _equidistant(cs, r2, jacobian)
    ud, vd, a, b, d = _radial(u, v, s, g) if jacobian else (s * u, s * v, 1.0, 0.0, 1.0)
    c: F64 | float = b
    if any(i in k for i in (6, 7, 10, 11)):
        p1, p2, sx, sy = (k.get(i, 0.0) for i in (6, 7, 10, 11))
        e, h = _equidistant((), r2, jacobian)
        if jacobian:
            uu, vv, ea, eb, ed = _radial(u, v, e, h)  # (uu, vv) and d(uu, vv)/d(u, v)
        else:
            uu, vv = e * u, e * v
        t2 = uu * uu + vv * vv
        ud = ud + 2.0 * p1 * uu * vv + p2 * (t2 + 2.0 * uu * uu) + sx * t2
        vd = vd + 2.0 * p2 * uu * vv + p1 * (t2 + 2.0 * vv * vv) + sy * t2
        if not jacobian:
            return _shaped(u, ud, vd, a, b, c, d)
        # d(tangential + prism)/d(uu, vv), then through d(uu, vv)/d(u, v)
        ta = 2.0 * p1 * vv + 6.0 * p2 * uu + 2.0 * sx * uu
        tb = 2.0 * p1 * uu + 2.0 * p2 * vv + 2.0 * sx * vv
        tc = 2.0 * p2 * vv + 2.0 * p1 * uu + 2.0 * sy * uu
        td = 2.0 * p2 * uu + 6.0 * p1 * vv + 2.0 * sy * vv
        a, b = a + ta * ea + tb * eb, b + ta * eb + tb * ed
        c, d = c + tc * ea + td * eb, d + tc * eb + td * ed
    return _shaped(u, ud, vd, a, b, c, d)


def _fisheye624(k: dict[int, F64], u: F64, v: F64, z: F64, jacobian: bool = True) -> Parts:
    """RAD_TAN_THIN_PRISM_FISHEYE's distortion (``k``: columns 4..15, ``k0..k5 p0 p1 s0..s3``):
    the equidistant fisheye with radial k0..k5 gives (x, y); then tangential ``2 p1 x y + p0
    (r^2 + 2 x^2)``, ``2 p0 x y + p1 (r^2 + 2 y^2)`` and thin prism ``s0 r^2 + s1 r^4``,
    ``s2 r^2 + s3 r^4`` of (x, y), r^2 = x^2 + y^2 (COLMAP's
    ``RadTanThinPrismFisheyeModel::Distortion``)."""
    r2 = u * u + v * v
    s, g = _equidistant(tuple(k.get(i, 0.0) for i in range(4, 10)), r2)
    x, y, a, b, d = _radial(u, v, s, g)
    if not any(i in k for i in range(10, 16)):
        return _shaped(u, x, y, a, b, b, d)
    p0, p1, s0, s1, s2, s3 = (k.get(i, 0.0) for i in range(10, 16))
    q2 = x * x + y * y
    xd = x + 2.0 * p1 * x * y + p0 * (q2 + 2.0 * x * x) + q2 * (s0 + s1 * q2)
    yd = y + 2.0 * p0 * x * y + p1 * (q2 + 2.0 * y * y) + q2 * (s2 + s3 * q2)
    sx, sy = 2.0 * (s0 + 2.0 * s1 * q2), 2.0 * (s2 + 2.0 * s3 * q2)
    ca = 1.0 + 2.0 * p1 * y + 6.0 * p0 * x + sx * x
    cb = 2.0 * p1 * x + 2.0 * p0 * y + sx * y
    cc = 2.0 * p0 * y + 2.0 * p1 * x + sy * x
    cd = 1.0 + 2.0 * p0 * x + 6.0 * p1 * y + sy * y
    return _shaped(u, xd, yd, ca * a + cb * b, ca * b + cb * d, cc * a + cd * b,
                   cc * b + cd * d)


def _fov(k: dict[int, F64], u: F64, v: F64, z: F64, jacobian: bool = True) -> Parts:
    """FOV's distortion ``(u, v) atan(2 r tan(omega / 2)) / (r omega)`` (``k``: omega in
    column 4), with COLMAP's second-order Taylor factors where omega^2 < 1e-4 or else
    r^2 < 1e-4 (``FOVCameraModel::Distortion``), each differentiated as it is."""
    om = k.get(4, 0.0)
    r2 = u * u + v * v
    om2 = om * om
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.tan(om / 2.0)
        r = np.sqrt(r2)
        atn = np.arctan(r * 2.0 * tau)
        f = np.where(om2 < 1e-4, (om2 * r2) / 3.0 - om2 / 12.0 + 1.0, np.where(
            r2 < 1e-4, (-2.0 * tau * (4.0 * r2 * tau * tau - 3.0)) / (3.0 * om),
            atn / (r * om)))
        fp = np.where(om2 < 1e-4, om2 / 3.0, np.where(  # d f / d(r^2)
            r2 < 1e-4, -8.0 * tau ** 3 / (3.0 * om),
            (2.0 * tau * r / (1.0 + 4.0 * r2 * tau * tau) - atn) / (2.0 * r2 * r * om)))
    ud, vd, a, b, d = _radial(u, v, f, 2.0 * fp)
    return _shaped(u, ud, vd, a, b, b, d)


def _division(k: dict[int, F64], u: F64, v: F64, z: F64, jacobian: bool = True) -> Parts:
    """Fitzgibbon's division model (``k`` in column 4) as COLMAP projects it: the camera
    point ``X`` goes to ``2 (x, y) / (z + sqrt(z^2 - 4 k (x^2 + y^2)))``, i.e. ``2 (u, v) /
    (1 + sign(z) sqrt(1 - 4 k r^2))``, also behind the camera (``DivisionCameraModel::
    ImgFromCam``). NaN where the root is imaginary (COLMAP), zero (where the Jacobian is
    infinite) or the denominator zero."""
    kk = k.get(4, 0.0)
    r2 = u * u + v * v
    sign = np.where(z < 0, -1.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.sqrt(1.0 - 4.0 * kk * r2)
        den = 1.0 + sign * root
        f = np.where((root > 0) & (den != 0), 2.0 / den, np.nan)
        fp = 4.0 * kk * sign / (den * den * root)  # d f / d(r^2)
    ud, vd, a, b, d = _radial(u, v, f, 2.0 * fp)
    return _shaped(u, ud, vd, a, b, b, d)


def _eucm(k: dict[int, F64], u: F64, v: F64, z: F64, jacobian: bool = True) -> Parts:
    """The enhanced unified camera model (``k``: alpha, beta in columns 4, 5) as COLMAP
    projects it: ``(x, y) / (alpha rho + (1 - alpha) z)``, ``rho = sqrt(beta (x^2 + y^2) +
    z^2)``, i.e. ``(u, v) / (alpha sign(z) sqrt(beta r^2 + 1) + 1 - alpha)``, also behind
    the camera (``EUCMCameraModel::ImgFromCam``). NaN where the denominator is below machine
    epsilon or rho^2 < 0 (COLMAP), or rho = 0 (where the Jacobian is infinite)."""
    alpha, beta = k.get(4, 0.0), k.get(5, 0.0)
    r2 = u * u + v * v
    sign = np.where(z < 0, -1.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.sqrt(beta * r2 + 1.0)
        den = alpha * sign * root + 1.0 - alpha
        f = np.where((root > 0) & (z * den >= EPS), 1.0 / den, np.nan)
        fp = -alpha * sign * beta / (2.0 * root * den * den)  # d f / d(r^2)
    ud, vd, a, b, d = _radial(u, v, f, 2.0 * fp)
    return _shaped(u, ud, vd, a, b, b, d)


FAMILIES: dict[int, Family] = {
    PINHOLE: _radial_tangential, RADIAL: _radial_tangential, OPENCV: _radial_tangential,
    FULL_OPENCV: _radial_tangential, FISHEYE: _fisheye, FISHEYE624: _fisheye624, FOV: _fov,
    DIVISION: _division, EUCM: _eucm}
"""The distortion function of each code but LINEAR."""


CLOSED_FORM = (FOV, DIVISION, EUCM)
"""Codes whose undistortion COLMAP writes in closed form (``CamFromImg``); the others are
inverted by Newton's method (:func:`undistort_packed`)."""


def undistort_packed(models: Packed, view: NDArray[np.int64], xy: F64) -> F64:
    """Observed pixels -> pixels of each view's K alone, inverting the distortion as COLMAP
    does (Newton with the exact Jacobian and a trust region ``max(0.1 |x|, 0.1)``), to
    roundoff (``|step|^2 < 1e-20``, at most 100 steps): the compiled kernel's undistortion,
    vectorized over the observations not yet converged.

    Parameters
    ----------
    models : Packed
        Without :data:`CLOSED_FORM` codes (those go through pycolmap).
    view : ndarray of int, shape (M,)
    xy : ndarray, shape (M, 2)

    Returns
    -------
    ndarray, shape (M, 2)
        NaN rows where the Jacobian is singular or not finite.
    """
    q = models.intrinsics
    fx, fy, cx, cy = (q[:, i][view] for i in range(4))
    u0 = (xy[:, 0] - cx) / fx
    v0 = (xy[:, 1] - cy) / fy
    u, w = u0.copy(), v0.copy()
    code = models.code[view]
    for kind in sorted_unique(models.code):
        if kind in (LINEAR, PINHOLE):
            continue
        if kind in CLOSED_FORM:
            raise ValueError("closed-form camera models are undistorted through pycolmap")
        coeff = q[:, 4:][models.code == kind]
        used = np.flatnonzero((coeff != 0).any(axis=0)) + 4
        live = np.flatnonzero(code == kind)
        for _ in range(100):
            if not len(live):
                break
            k = {int(i): q[:, i][view[live]] for i in used}
            ul, wl = u[live], w[live]
            ud, vd, j00, j01, j10, j11 = FAMILIES[int(kind)](k, ul, wl, np.ones_like(ul),
                                                             True)
            f0, f1 = ud - u0[live], vd - v0[live]
            det = j00 * j11 - j01 * j10
            bad = (det == 0) | ~np.isfinite(det)
            with np.errstate(divide="ignore", invalid="ignore"):
                s0 = (j11 * f0 - j01 * f1) / det
                s1 = (j00 * f1 - j10 * f0) / det
            norm = np.sqrt(s0 * s0 + s1 * s1)
            radius = np.maximum(0.1 * np.sqrt(ul * ul + wl * wl), 0.1)
            with np.errstate(divide="ignore", invalid="ignore"):
                scale = np.where(norm > radius, radius / norm, 1.0)
            s0, s1 = s0 * scale, s1 * scale
            u[live], w[live] = ul - s0, wl - s1
            u[live[bad]] = w[live[bad]] = np.nan
            live = live[~bad & ~(s0 * s0 + s1 * s1 < 1e-20)]
    return np.stack([fx * u + cx, fy * w + cy], axis=1)


def refine_packed(models: Packed, offsets: NDArray[np.int64], view: NDArray[np.int64],
                  observed: F64, start: F64, *, max_iterations: int = 50,
                  rtol: float = 1e-10, done: Callable[[int], None] | None = None,
                  ) -> Refinement:
    """Levenberg-Marquardt on every point at once with analytic Jacobians
    (:func:`project_packed`), each step taken in inverse depth of the point's first view
    (:func:`in_inverse_depth`): the compiled kernel's algorithm and step control, vectorized
    over the observations of the points still moving.

    Parameters
    ----------
    models : Packed
    offsets : ndarray of int, shape (T + 1,)
        Track t's observations are ``offsets[t]:offsets[t + 1]`` of ``view`` and ``observed``.
    view : ndarray of int, shape (M,)
    observed : ndarray, shape (M, 2)
    start : ndarray, shape (T, 3)
        NaN rows are left alone.
    max_iterations, rtol
        As :func:`refine_points`.
    done : callable, optional
        Called with the number of points that stop moving, as they do (progress).
    """
    t_count = len(start)
    sizes = np.diff(offsets)
    # each point steps in inverse depth of its first view (in_inverse_depth)
    reference = view[np.minimum(offsets[:-1], len(view) - 1)] if len(view) else \
        np.zeros(t_count, dtype=np.int64)
    x = start.copy()
    live = np.isfinite(x).all(axis=1)
    # the moving points (act), their observations (obs) and each one's point (tr, 0..n-1);
    # residuals and Jacobians at the current points, kept from the step that made them
    act = np.flatnonzero(live)
    if done is not None:
        done(t_count - len(act))  # the points that never move (no start)
    obs = np.arange(int(sizes[act].sum())) + np.repeat(
        offsets[act] - (np.cumsum(sizes[act]) - sizes[act]), sizes[act])
    tr = np.repeat(np.arange(len(act)), sizes[act])
    p, jac, _ = project_packed(models, view[obs], x[act][tr])
    assert jac is not None
    r = p - observed[obs]
    c = np.zeros(t_count)
    c[act] = np.bincount(tr, r[:, 0] * r[:, 0] + r[:, 1] * r[:, 1], minlength=len(act))
    cost_start = c.copy()
    lam = np.full(t_count, DAMPING_START)
    converged = np.zeros(t_count, dtype=bool)
    accepted = np.ones(t_count, dtype=bool)  # the point's last step was kept
    iterations = 0
    while iterations < max_iterations and len(act):
        iterations += 1
        n = len(act)
        j0, j1, j2 = jac[:, :, 0], jac[:, :, 1], jac[:, :, 2]

        def total(w: F64, tr: NDArray[np.int64] = tr, n: int = n) -> F64:
            out: F64 = np.bincount(tr, w, minlength=n).astype(np.float64)
            return out

        def dot(e: F64, f: F64) -> F64:
            out: F64 = e[:, 0] * f[:, 0] + e[:, 1] * f[:, 1]
            return out

        h00, h01, h02 = total(dot(j0, j0)), total(dot(j0, j1)), total(dot(j0, j2))
        h11, h12, h22 = total(dot(j1, j1)), total(dot(j1, j2)), total(dot(j2, j2))
        g0, g1, g2 = total(dot(j0, r)), total(dot(j1, r)), total(dot(j2, r))
        la = lam[act]
        floor = 1e-12 * np.maximum(np.maximum(h00, h11), h22)
        d00 = h00 + la * np.maximum(h00, floor)
        d11 = h11 + la * np.maximum(h11, floor)
        d22 = h22 + la * np.maximum(h22, floor)
        c00, c01, c02 = d11 * d22 - h12 * h12, h02 * h12 - h01 * d22, h01 * h12 - h02 * d11
        c11, c12, c22 = d00 * d22 - h02 * h02, h01 * h02 - d00 * h12, d00 * d11 - h01 * h01
        det = d00 * c00 + h01 * c01 + h02 * c02
        solvable = (det != 0) & np.isfinite(det)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / np.where(solvable, det, 1.0)
            e = -np.stack([c00 * g0 + c01 * g1 + c02 * g2, c01 * g0 + c11 * g1 + c12 * g2,
                           c02 * g0 + c12 * g1 + c22 * g2], axis=1) * inv[:, None]
        e[~solvable] = 0.0
        # at the optimum without projecting again: the step's predicted decrease is below rtol
        # of the cost after a kept step (predicted_decrease)
        early = solvable & accepted[act] & (
            predicted_decrease((h00, h01, h02, h11, h12, h22), (g0, g1, g2), e.T)
            <= rtol * np.maximum(c[act], 1e-300))
        if early.any():
            converged[act[early]] = True
            if done is not None:
                done(int(early.sum()))
            keep, kept_obs = ~early, ~early[tr]
            act, obs, r, jac, e = act[keep], obs[kept_obs], r[kept_obs], jac[kept_obs], e[keep]
            la, solvable = la[keep], solvable[keep]
            tr = (np.cumsum(keep) - 1)[tr[kept_obs]]
            n = len(act)
            if not n:
                break
        xa = x[act]
        rows = models.transform[reference[act]][:, 8:]
        e = e * in_inverse_depth(tuple(xa.T), tuple(e.T), tuple(rows.T))[:, None]
        cand = xa + e
        p, jac_new, _ = project_packed(models, view[obs], cand[tr])
        assert jac_new is not None
        r_new = p - observed[obs]
        new = np.bincount(tr, r_new[:, 0] * r_new[:, 0] + r_new[:, 1] * r_new[:, 1],
                          minlength=n).astype(np.float64)
        old = c[act]
        small = np.linalg.norm(e, axis=1) <= rtol * (np.linalg.norm(xa, axis=1) + 1e-300)
        flat = np.abs(old - new) <= rtol * np.maximum(old, 1e-300)
        better = solvable & (new < old)
        x[act[better]] = cand[better]
        c[act[better]] = new[better]
        la = np.where(better, la * 0.1, np.maximum(la * 10.0, DAMPING_FAILED))
        lam[act] = la
        accepted[act] = better
        stop = small | flat | (~better & (la > 1e12))
        converged[act] = stop & solvable
        moved = better[tr]
        r[moved], jac[moved] = r_new[moved], jac_new[moved]
        keep = ~(stop | ~solvable)
        if done is not None:
            done(int((~keep).sum()))
        if not keep.all():  # compact to the points still moving
            kept_obs = keep[tr]
            act, obs, r, jac = act[keep], obs[kept_obs], r[kept_obs], jac[kept_obs]
            tr = (np.cumsum(keep) - 1)[tr[kept_obs]]
    if done is not None and len(act):
        done(len(act))  # the iterations ran out
    return Refinement(x, cost_start, c, np.asarray(converged & live), iterations)
