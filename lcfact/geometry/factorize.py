"""LC factorization of linear cameras, vectorized over stacks of 3x4 matrices.

Every camera is written ``P = scale * three2two @ C`` with ``C`` a 4x4 central (pinhole) or
parallel (affine, general rank-2) projection and ``three2two`` the product of the paper's left
2D factors. The construction is the direct one of docs/conventions.md §3 (no Kruppa
candidate search): an orthogonal transformation of the left 3x3 block followed by a 2x2 RQ in
closed form.

Internally every matrix entry is a contiguous (N,) array ("component-major"), so a batch of
cameras costs a few hundred vectorized passes and no per-camera LAPACK call.

Conventions (docs/conventions.md §2, echoed in every JSON header): the normal is oriented to
``n_z >= 0`` (tie-break ``n_y > 0``, then ``n_x > 0``); ``theta = 0`` when ``r = 0``; the
mirror plane is ``pi + xoy`` unless asked otherwise; ``f < 0`` unless asked otherwise; angles
in radians.

References
----------
Lu & Chen, "A New Way to Factorize Linear Cameras", eqs. (2.3), (2.4), (2.11), (2.18), (3.7),
(3.8); docs/conventions.md §2-§4, §7.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lcfact.conventions import FSign, Mirror
from lcfact.geometry.linalg import on_threads
from lcfact.types import F64

__all__ = [
    "DERIVED_NAMES",
    "KINDS",
    "PARAM_NAMES",
    "RANK_TOL",
    "Composition",
    "FSign",
    "Factorization",
    "Mirror",
    "as_camera_stack",
    "classify",
    "compose",
    "derived",
    "factorize",
    "rebuild",
]

KINDS = ("pinhole", "affine", "general", "invalid")
"""Camera classes: rank M = 3; M's third row zero; rank M = 2 otherwise; rank P < 3."""


def class_counts(kind: NDArray[np.str_], ok: NDArray[np.bool_] | None = None) -> dict[str, int]:
    """How many cameras of each class in :data:`KINDS`, plus ``refused`` (cameras of a class
    whose factors were refused) where ``ok`` is given; ``kind``, ``ok`` shape (N,)."""
    out = {k: int(np.sum(kind == k)) for k in KINDS}
    if ok is not None:
        out["refused"] = int(np.sum((kind != "invalid") & ~ok))
    return out


PARAM_NAMES: Mapping[str, tuple[str, ...]] = {
    "pinhole": ("f", "sigma", "tau", "u", "v", "alpha", "x_s", "y_s", "z_s", "r", "theta"),
    "affine": ("u", "v", "sigma", "tau", "rho", "alpha", "theta", "r"),
    "general": (
        "u", "v", "sigma", "tau", "rho", "alpha", "theta", "r", "lambda1", "lambda2",
    ),
}
"""Continuous parameters of each class, named and ordered as in docs/conventions.md §7."""

DERIVED_NAMES: Mapping[str, tuple[str, ...]] = {
    "pinhole": ("c", "d", "u_s", "v_s"),
    "affine": ("c",),
    "general": ("c",),
}
"""Derived quantities written beside the parameters; ``c = n_z`` is needed to rebuild."""

RANK_TOL = 1e-12
"""Relative singular-value threshold for the classes.

``rank P < 3`` when ``sigma_3(P) / sigma_1(P) <= RANK_TOL``; ``rank M < 3`` likewise on the left
3x3 block; M's third row counts as zero when ``||m_3|| <= RANK_TOL * ||M||``. The ratios are
estimated in closed form from minors, to within a factor of 3 (see :func:`classify`).
"""

VALUE_NAMES = tuple(dict.fromkeys(n for k in PARAM_NAMES.values() for n in k)) + (
    "c", "d", "u_s", "v_s",
)

CHUNK = 16384
"""Cameras per block: the (N,) temporaries of a block stay in cache; blocks run on threads."""


Soa = list[F64]
"""A matrix stack as its entries, row-major, each a contiguous (N,) array."""

PERMS = np.array(
    [np.eye(3), [[1.0, 0, 0], [0, 0, 1], [0, 1, 0]], [[0.0, 0, 1], [0, 1, 0], [1, 0, 0]]]
)
"""The row permutations Pi of general cameras, by ``perm`` (docs/conventions.md §4)."""


@dataclass(frozen=True)
class Factorization:
    """LC factors of a stack of N cameras.

    Attributes
    ----------
    kind : ndarray of str, shape (N,)
        One of :data:`KINDS` per camera.
    values : mapping of str to ndarray, shape (N,)
        Every parameter and derived quantity by name; NaN where it does not apply to the
        camera's class or the camera has no factors.
    perm : ndarray of int, shape (N,)
        Row permutation of general cameras (0: I, 1: swap rows 2,3, 2: swap rows 1,3); -1 else.
    scale : ndarray, shape (N,)
        ``P = scale * three2two @ C``; NaN for cameras without factors.
    residual : ndarray, shape (N,)
        ``||P - scale * three2two @ C||_F / ||P||_F``; NaN for cameras without factors.
    in_front : ndarray of int8, shape (N,)
        Pinhole cameras: 1 if the image plane lies on the scene side of the centre, else 0;
        -1 where it does not apply (parallel projections, no factors).
    error : tuple of (str or None)
        Why a camera has no factors (invalid, or refused under the chosen mirror).
    mirror, f_sign : Mirror, FSign
        The conventions the factors were computed with.
    """

    kind: NDArray[np.str_]
    values: Mapping[str, F64]
    perm: NDArray[np.int64]
    scale: F64
    residual: F64
    in_front: NDArray[np.int8]
    error: tuple[str | None, ...]
    mirror: Mirror
    f_sign: FSign

    def __len__(self) -> int:
        return len(self.kind)

    @property
    def ok(self) -> NDArray[np.bool_]:
        """Cameras that have factors, shape (N,)."""
        return np.array([e is None for e in self.error], dtype=bool)

    def params_of(self, i: int) -> dict[str, float]:
        """The parameters of camera ``i`` by name (its class's names only)."""
        return {k: float(self.values[k][i]) for k in PARAM_NAMES[str(self.kind[i])]}


@dataclass(frozen=True)
class Composition:
    """Closed-form products of the LC factors of N cameras of one class.

    Attributes
    ----------
    camera : ndarray, shape (N, 3, 4)
        ``three2two @ C`` (multiply by the scale to get P back).
    three2two : ndarray, shape (N, 3, 4)
    two2three : ndarray, shape (N, 4, 3)
    normal : ndarray, shape (N, 3)
        Unit normal n of the image plane (the projection direction of parallel cameras).
    centre : ndarray, shape (N, 3)
        Projection centre S of pinhole cameras; NaN for parallel projections.
    """

    camera: F64
    three2two: F64
    two2three: F64
    normal: F64
    centre: F64


def as_camera_stack(cameras: F64) -> F64:
    """Validate a camera stack and return it as float64 with shape (N, 3, 4).

    Parameters
    ----------
    cameras : array_like, shape (3, 4) or (..., 3, 4)

    Raises
    ------
    ValueError
        "Expected `cameras` to have shape (3, 4) or (..., 3, 4), got ...".
    """
    p = np.asarray(cameras, dtype=np.float64)
    if p.ndim < 2 or p.shape[-2:] != (3, 4):
        raise ValueError(
            f"Expected `cameras` to have shape (3, 4) or (..., 3, 4), got {p.shape}"
        )
    return p.reshape(-1, 3, 4)


# ------------------------------------------------------------------ component-major helpers


def _soa(p: F64) -> Soa:
    """(N, r, c) -> r*c contiguous (N,) arrays, row-major."""
    return list(np.ascontiguousarray(p.reshape(len(p), -1).T))


def _aos(x: Sequence[F64], rows: int, cols: int) -> F64:
    """Inverse of :func:`_soa`: r*c arrays of shape (N,) -> (N, rows, cols)."""
    return np.stack(x, axis=1).reshape(-1, rows, cols)


def _cross(a: Sequence[F64], b: Sequence[F64]) -> tuple[F64, F64, F64]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _cols(x: Soa) -> list[tuple[F64, F64, F64]]:
    return [(x[j], x[4 + j], x[8 + j]) for j in range(4)]


@dataclass(frozen=True)
class _Aux:
    """By-products of the classification reused by the factorization (same cameras)."""

    adj: tuple[tuple[F64, F64, F64], ...]
    """Rows of adj(M): cross products of M's columns; left null vectors for rank-2 M."""
    det: F64
    """det M."""
    rcond: dict[str, F64] | None = None
    """The classification's estimates (see :func:`conditioning`)."""

    def take(self, idx: NDArray[np.int64]) -> _Aux:
        adj = tuple((row[0][idx], row[1][idx], row[2][idx]) for row in self.adj)
        return _Aux(adj, self.det[idx])


def _adjugate(x: Soa) -> _Aux:
    c = _cols(x)
    adj = (_cross(c[1], c[2]), _cross(c[2], c[0]), _cross(c[0], c[1]))
    det = adj[0][0] * c[0][0] + adj[0][1] * c[0][1] + adj[0][2] * c[0][2]
    return _Aux(adj, det)


def _centre(x: Soa, aux: _Aux) -> tuple[F64, F64, F64]:
    """Centre ``S = -M^-1 p4`` by Cramer's rule plus one step of iterative refinement.

    Cramer's rule alone is not backward stable: on an ill-conditioned M (cond ~ 3e5) it left a
    round-trip residual of 1e-12 where LU gives 4e-16; one refinement step restores that.
    """
    adj, det = aux.adj, aux.det
    b = (-x[3], -x[7], -x[11])
    s = [(a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) / det for a in adj]
    res = [b[i] - (x[4 * i] * s[0] + x[4 * i + 1] * s[1] + x[4 * i + 2] * s[2])
           for i in range(3)]
    return (
        s[0] + (adj[0][0] * res[0] + adj[0][1] * res[1] + adj[0][2] * res[2]) / det,
        s[1] + (adj[1][0] * res[0] + adj[1][1] * res[1] + adj[1][2] * res[2]) / det,
        s[2] + (adj[2][0] * res[0] + adj[2][1] * res[1] + adj[2][2] * res[2]) / det,
    )


FLUSH = 1e-150
"""Entries below this (relative to the camera's largest) are set to zero: far below double
precision, and their products would underflow into denormals and spoil cross products."""


def _flush(e: F64) -> F64:
    out: F64 = np.where(np.abs(e) < FLUSH, 0.0, e)
    return out


def _normalized_soa(p: F64) -> tuple[Soa, F64]:
    """Entries of each camera divided by its largest (1 for zero or non-finite cameras),
    flushed below :data:`FLUSH`, and that largest entry. Every LC parameter but the scale is
    invariant to it; it keeps entries near 1e300 or 1e-300 from over- or underflowing."""
    raw = _soa(p)
    big = np.abs(raw[0])
    for e in raw[1:]:
        big = np.maximum(big, np.abs(e))
    big = np.where(np.isfinite(big) & (big > 0), big, 1.0)
    return [_flush(e / big) for e in raw], big


def _orient(x: F64, y: F64, z: F64) -> F64:
    """+1/-1 per camera making the z component positive (tie-break y, then x)."""
    key = z
    if not z.all():  # only the rare n_z = 0 cameras need the tie-break
        key = np.where(z != 0, z, np.where(y != 0, y, x))
    return np.where(key < 0, -1.0, 1.0)


def _hypot(a: F64, b: F64) -> F64:
    """sqrt(a^2 + b^2) without underflow or overflow; cheaper than np.hypot."""
    m = np.maximum(np.abs(a), np.abs(b))
    s = np.where(m > 0, m, 1.0)
    out: F64 = m * np.sqrt((a / s) ** 2 + (b / s) ** 2)
    return out


def _theta(nx: F64, ny: F64) -> tuple[F64, F64]:
    """r and theta of a unit normal, with theta := 0 at r = 0 (docs/conventions.md §2.1)."""
    r = _hypot(nx, ny)  # squaring would underflow for r < 1e-154
    theta = np.arctan2(ny, nx)
    if not r.all():  # atan2(+-0, -0) would give +-pi
        theta = np.where(r == 0, 0.0, theta)
    return r, theta


def _reflection(
    r: F64, ct: F64, st: F64, c: F64, mirror: Mirror
) -> tuple[Soa, F64, F64, F64]:
    """Reflection block Q (9 entries) and the normal (nx, ny, nz) from r, cos/sin theta, c.

    ``plus``: ``Q = I - (n+e3)(n+e3)^T/(1+n_z)``, ``Q n = -e3``. ``minus``: the theta form of
    ``I - (n-e3)(n-e3)^T/(1-n_z)``, ``Q n = +e3``, which is cancellation-free and tends to
    ``I - 2 e_theta e_theta^T`` at r = 0 (docs/conventions.md §1, §2.1, §3.1).
    """
    nx, ny = r * ct, r * st
    if mirror is Mirror.PLUS:
        a = 1.0 / (1.0 + c)
        q12 = -nx * ny * a
        q = [1 - nx * nx * a, q12, -nx, q12, 1 - ny * ny * a, -ny, -nx, -ny, -c]
    else:
        b = 1.0 + c
        q12 = -b * ct * st
        q = [1 - b * ct * ct, q12, nx, q12, 1 - b * st * st, ny, nx, ny, c]
    return q, nx, ny, c


def reflection_matrix(r: F64, theta: F64, c: F64, mirror: Mirror) -> F64:
    """The mirror's reflection block Q from r, theta and ``c = n_z``; shapes (N,) -> (N, 3, 3).

    The matrix form of :func:`_reflection`, for the literal factors and KRt.

    References
    ----------
    (2.13); docs/conventions.md §3.1.
    """
    q, *_ = _reflection(r, np.cos(theta), np.sin(theta), c, mirror)
    return _aos(q, 3, 3)


def _cos_sin(r: F64, nx: F64, ny: F64) -> tuple[F64, F64]:
    """cos and sin of theta from the normal, with theta = 0 at r = 0."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ct, st = nx / r, ny / r
    if not r.all():
        ct, st = np.where(r == 0, 1.0, ct), np.where(r == 0, 0.0, st)
    return ct, st


# ----------------------------------------------------------------------------- classification


def _wedge_sq(x: Soa) -> F64:
    """Sum of squares of the 18 2x2 minors of P, exactly (no Gram cancellation)."""
    sq2 = np.zeros_like(x[0])
    for i, j in ((0, 1), (0, 2), (1, 2)):
        for k, m in ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)):
            sq2 += (x[4 * i + k] * x[4 * j + m] - x[4 * i + m] * x[4 * j + k]) ** 2
    return sq2


def _classify_soa(x: Soa) -> tuple[NDArray[np.str_], list[str | None], _Aux]:
    n = len(x[0])
    finite = np.ones(n, dtype=bool)
    for e in x:
        finite &= np.isfinite(e)
    if not finite.all():
        x = [np.where(finite, e, 0.0) for e in x]
    rows = [x[0:4], x[4:8], x[8:12]]
    g = {(i, j): sum(a * b for a, b in zip(rows[i], rows[j], strict=False)) for i in range(3)
         for j in range(i, 3)}
    norm_p = np.sqrt(g[0, 0] + g[1, 1] + g[2, 2])
    norm_m = np.sqrt(sum(x[i] * x[i] for i in (0, 1, 2, 4, 5, 6, 8, 9, 10)))
    norm_m3 = np.sqrt(x[8] * x[8] + x[9] * x[9] + x[10] * x[10])
    aux = _adjugate(x)
    p4 = (x[3], x[7], x[11])
    # ||C||^2 = sum of the four 3x3 minors squared: C = (p4 . adj rows, -det M)
    c_sq = aux.det * aux.det + sum((a[0] * p4[0] + a[1] * p4[1] + a[2] * p4[2]) ** 2
                                   for a in aux.adj)
    # sum of squared 2x2 minors from the Gram matrix; exact minors where rows are nearly
    # parallel or the estimate is small (there the Gram form would cancel)
    pairs = [(g[i, i] * g[j, j], g[i, j] * g[i, j]) for i, j in ((0, 1), (0, 2), (1, 2))]
    sq2 = sum(a - b for a, b in pairs)
    adj_sq = sum(e * e for row in aux.adj for e in row)
    with np.errstate(divide="ignore", invalid="ignore"):
        s01, s02, s12 = ((a - b) / a for a, b in pairs)
        sine2 = np.minimum(np.minimum(s01, s02), s12)
        rcond_p = np.sqrt(c_sq / sq2) / norm_p
        suspect = ~(sine2 > 1e-6) | ~(rcond_p > 1e-6)
        if suspect.any():
            idx = np.flatnonzero(suspect)
            exact = _wedge_sq([e[idx] for e in x])
            rcond_p[idx] = np.sqrt(c_sq[idx] / exact) / norm_p[idx]
        rcond_m = np.abs(aux.det) / (np.sqrt(adj_sq) * norm_m)
        m3_rel = norm_m3 / norm_m
    full_rank = finite & (norm_p > 0) & (rcond_p > RANK_TOL)
    pinhole = full_rank & (rcond_m > RANK_TOL)
    affine = full_rank & ~pinhole & (m3_rel <= RANK_TOL)
    kind = np.full(n, "invalid", dtype="<U7")
    kind[pinhole] = "pinhole"
    kind[affine] = "affine"
    kind[full_rank & ~pinhole & ~affine] = "general"
    aux = _Aux(aux.adj, aux.det, {"p": rcond_p, "m": rcond_m, "m3": m3_rel})
    reason: list[str | None] = [None] * n
    for i in np.flatnonzero(~full_rank):
        if not finite[i]:
            reason[i] = "the matrix has non-finite entries"
        elif norm_p[i] == 0:
            reason[i] = "the matrix is zero"
        else:
            reason[i] = (
                f"rank P < 3 (sigma3/sigma1 ~ {rcond_p[i]:.3g} <= {RANK_TOL:g}): "
                "not a camera"
            )
    return kind, reason, aux


EDGE_SWITCH = 1e-6
"""Pinhole cameras with sigma3/sigma1 of M below this are also factorized as general rank-2
cameras, and keep whichever factorization reproduces P better: with the centre ~1/EDGE_SWITCH
away, the pinhole parameters lose digits (the camera is, to working precision, rank-2)."""

EDGE_TOL = 1e-8
"""A class estimate within ``EDGE_TOL`` of its threshold marks a camera at a class's edge."""


def conditioning(cameras: F64) -> dict[str, F64]:
    """The classification's scale-free estimates per camera.

    Parameters
    ----------
    cameras : array_like, shape (..., 3, 4)

    Returns
    -------
    dict with ``p`` (sigma3/sigma1 of P), ``m`` (sigma3/sigma1 of M) and ``m3``
    (||m_3|| / ||M||), each shape (N,); estimates within a factor of 3, NaN for non-finite
    cameras.
    """
    x, _ = _normalized_soa(as_camera_stack(cameras))
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        _, _, aux = _classify_soa(x)
    assert aux.rcond is not None
    return aux.rcond


def edge_warnings(kind: NDArray[np.str_], cond: dict[str, F64]) -> list[list[str]]:
    """Per camera, why it sits at the numerical edge of its class (empty if it does not)."""
    out: list[list[str]] = []
    for i, k in enumerate(kind):
        w = []
        p, m, m3 = cond["p"][i], cond["m"][i], cond["m3"][i]
        if k != "invalid" and p <= EDGE_TOL:
            w.append(f"nearly rank-deficient: sigma3/sigma1 of P ~ {p:.3g}")
        if k == "pinhole" and m <= EDGE_TOL:
            w.append(f"nearly affine: sigma3/sigma1 of M ~ {m:.3g} (the centre is far and "
                     "ill-determined)")
        if k == "general" and m3 <= EDGE_TOL:
            w.append(f"nearly affine: ||m3|| ~ {m3:.3g} ||M||")
        if k == "general" and m > RANK_TOL:
            w.append(f"nearly rank-2 pinhole (sigma3/sigma1 of M ~ {m:.3g}) factorized as "
                     "general: that reproduces P better")
        out.append(w)
    return out


def classify(cameras: F64) -> tuple[NDArray[np.str_], tuple[str | None, ...]]:
    """Classify each camera as pinhole, affine, general or invalid.

    Parameters
    ----------
    cameras : array_like, shape (3, 4) or (..., 3, 4)

    Returns
    -------
    kind : ndarray of str, shape (N,)
    reason : tuple of (str or None)
        Why a camera is invalid; None for the others.

    Notes
    -----
    ``sigma_3 / sigma_1`` of P is estimated as ``||C|| / (||P^(2)|| ||P||)`` with C the four
    3x3 minors and ``P^(2)`` the eighteen 2x2 minors (Cauchy-Binet: ``||C|| = s1 s2 s3`` and
    ``||P^(2)|| ~ s1 s2``); that of M as ``|det M| / (||adj M|| ||M||)``. No Gram matrix is
    formed, so the estimate does not square the condition number. See :data:`RANK_TOL`.
    """
    x, _ = _normalized_soa(as_camera_stack(cameras))
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        kind, reason, _ = _classify_soa(x)
    return kind, tuple(reason)


# ------------------------------------------------------------------------- parameter extraction


def _pinhole_params(
    x: Soa, aux: _Aux, mirror: Mirror, f_sign: FSign
) -> tuple[dict[str, F64], F64]:
    """Direct construction (docs/conventions.md §3.1) on pinhole cameras: parameters, scale."""
    norm3 = np.sqrt(x[8] * x[8] + x[9] * x[9] + x[10] * x[10])
    s = _orient(x[8], x[9], x[10])
    k = s / norm3
    mn = [x[i] * k for i in (0, 1, 2, 4, 5, 6)]
    nx, ny, nz = x[8] * k, x[9] * k, x[10] * k
    centre = _centre(x, aux)
    r, theta = _theta(nx, ny)
    q, *_ = _reflection(r, *_cos_sin(r, nx, ny), nz, mirror)
    # N = -Mn Q (plus) or Mn Q (minus); only rows 1, 2 are needed (row 3 is (0, 0, 1)).
    sign = -1.0 if mirror is Mirror.PLUS else 1.0
    big = [
        sign * (mn[3 * i] * q[j] + mn[3 * i + 1] * q[3 + j] + mn[3 * i + 2] * q[6 + j])
        for i in (0, 1)
        for j in (0, 1, 2)
    ]
    n2: tuple[F64, ...] = (big[0], big[1], big[3], big[4])
    if mirror is Mirror.MINUS:
        n2 = tuple(-e for e in n2)
    f = _hypot(n2[2], n2[3])
    if f_sign is FSign.NEGATIVE:
        f = -f
    sin_a, cos_a = -n2[2] / f, n2[3] / f
    values = {
        "f": f,
        "sigma": (n2[0] * cos_a + n2[1] * sin_a) / f,
        "tau": (-n2[0] * sin_a + n2[1] * cos_a) / f,
        "u": big[2],
        "v": big[5],
        "alpha": np.arctan2(sin_a, cos_a),
        "x_s": centre[0],
        "y_s": centre[1],
        "z_s": centre[2],
        "r": r,
        "theta": theta,
        "c": nz,
    }
    return values, -s * norm3 * f


def _affine_params(x: Soa, mirror: Mirror) -> dict[str, F64]:
    """Direct construction (docs/conventions.md §3.2) of affine cameras with ``P[2,3] = 1``."""
    nv = _cross((x[0], x[1], x[2]), (x[4], x[5], x[6]))
    big = np.maximum(np.maximum(np.abs(nv[0]), np.abs(nv[1])), np.abs(nv[2]))
    nv = (nv[0] / big, nv[1] / big, nv[2] / big)  # no under/overflow when squaring
    k = _orient(*nv) / np.sqrt(nv[0] ** 2 + nv[1] ** 2 + nv[2] ** 2)
    nx, ny, nz = nv[0] * k, nv[1] * k, nv[2] * k
    r, theta = _theta(nx, ny)
    q, *_ = _reflection(r, *_cos_sin(r, nx, ny), nz, mirror)
    # N2 = Pn[:2, :3] @ Q[:2].T = [[sigma, rho tau], [0, rho]] R_alpha
    n2 = [
        x[4 * i] * q[3 * j] + x[4 * i + 1] * q[3 * j + 1] + x[4 * i + 2] * q[3 * j + 2]
        for i in (0, 1)
        for j in (0, 1)
    ]
    rho = np.sign(n2[0] * n2[3] - n2[1] * n2[2]) * _hypot(n2[2], n2[3])
    sin_a, cos_a = -n2[2] / rho, n2[3] / rho
    return {
        "u": x[3],
        "v": x[7],
        "sigma": n2[0] * cos_a + n2[1] * sin_a,
        "tau": (-n2[0] * sin_a + n2[1] * cos_a) / rho,
        "rho": rho,
        "alpha": np.arctan2(sin_a, cos_a),
        "theta": theta,
        "r": r,
        "c": nz,
    }


def _eliminate(p: F64) -> tuple[F64, F64, F64, F64, NDArray[np.int64]]:
    """docs/conventions.md §4 on general cameras (N,3,4): pivot and eliminate the third row.

    Returns the affine camera ``A`` (N,3,4) with ``P = w Pi inv(E) A``, then ``w``, ``lambda1``,
    ``lambda2`` and the permutation index.
    """
    x = _soa(p)
    c = _cols(x)
    # Rows of adj(M) are left null vectors of a rank-2 M; take the largest.
    rows = np.stack([np.stack(_cross(a, b), -1) for a, b in ((c[1], c[2]), (c[2], c[0]),
                                                             (c[0], c[1]))], 1)
    best = np.argmax(np.einsum("nij,nij->ni", rows, rows), axis=1)
    ell = rows[np.arange(len(p)), best]
    k = np.argmax(np.abs(ell), axis=1)
    perm = np.select([k == 2, k == 1], [0, 1], 2).astype(np.int64)
    pi = PERMS[perm]
    ell_p = np.einsum("nij,nj->ni", pi, ell)
    lam1, lam2 = ell_p[:, 0] / ell_p[:, 2], ell_p[:, 1] / ell_p[:, 2]
    a = pi @ p
    a[:, 2] += lam1[:, None] * a[:, 0] + lam2[:, None] * a[:, 1]
    w = a[:, 2, 3].copy()
    a /= w[:, None, None]
    a[:, 2] = (0.0, 0.0, 0.0, 1.0)
    size = np.abs(a).max(axis=(1, 2))[:, None, None]
    a = _flush(a / size) * size
    return a, w, lam1, lam2, perm


# ------------------------------------------------------------------------------- composition


def _compose_soa(
    kind: str, v: Mapping[str, F64], mirror: Mirror, full: bool = True
) -> tuple[Soa, Soa, Soa, dict[str, F64]]:
    """Closed-form camera (12), three2two (12) and two2three (12) entries of one class.

    With ``full=False`` only the camera is built (three2two and two2three come back empty
    for pinhole cameras). Also returns the normal and, for pinhole cameras, ``d``, ``u_s``,
    ``v_s``. See :func:`compose` for the formulas.
    """
    ct, st = np.cos(v["theta"]), np.sin(v["theta"])
    q, nx, ny, nz = _reflection(v["r"], ct, st, v["c"], mirror)
    ca, sa = np.cos(v["alpha"]), np.sin(v["alpha"])
    sig, tau, u, vv = v["sigma"], v["tau"], v["u"], v["v"]
    extra: dict[str, F64] = {"nx": nx, "ny": ny, "nz": nz}
    if kind == "pinhole":
        a11, a12, a21, a22 = sig * ca - tau * sa, sig * sa + tau * ca, -sa, ca
        f = v["f"]
        sx, sy, sz = v["x_s"], v["y_s"], v["z_s"]
        d = f - (nx * sx + ny * sy + nz * sz)
        # The principal point (u, v) is the image of S - f n, the foot of S on pi.
        ox, oy, oz = sx - f * nx, sy - f * ny, sz - f * nz
    else:
        rho = v["rho"]
        a11, a12 = sig * ca - tau * rho * sa, sig * sa + tau * rho * ca
        a21, a22 = -rho * sa, rho * ca
        zero = np.zeros_like(u)
        ox = oy = oz = zero
    # three2two = [[A Q[:2], (u, v) - A Q[:2] o], [0 0 0 1]]: no column passes through the
    # reflection's translation, which grows without bound for the minus mirror as r -> 0.
    r0 = [a11 * q[j] + a12 * q[3 + j] for j in range(3)]
    r1 = [a21 * q[j] + a22 * q[3 + j] for j in range(3)]
    zeros, ones = np.zeros_like(u), np.ones_like(u)
    t2t: Soa = []
    two: Soa = []
    if full or kind != "pinhole":  # the affine camera is three2two itself
        t2t = [
            *r0, u - (r0[0] * ox + r0[1] * oy + r0[2] * oz),
            *r1, vv - (r1[0] * ox + r1[1] * oy + r1[2] * oz),
            zeros, zeros, zeros, ones,
        ]
    if full:
        det = a11 * a22 - a12 * a21
        i11, i12, i21, i22 = a22 / det, -a12 / det, -a21 / det, a11 / det
        c1 = [q[3 * i] * i11 + q[3 * i + 1] * i21 for i in range(3)]
        c2 = [q[3 * i] * i12 + q[3 * i + 1] * i22 for i in range(3)]
        o = (ox, oy, oz)
        two = [e for i in range(3) for e in (c1[i], c2[i], o[i] - c1[i] * u - c2[i] * vv)]
        two += [zeros, zeros, ones]
    if kind != "pinhole":
        return list(t2t), t2t, two, extra
    # three2two @ C = three2two - (u, v, 1)(n, d)^T / f and P[:, 3] = -P[:, :3] S.
    nf = (nx / f, ny / f, nz / f)
    cam = [
        r0[0] - u * nf[0], r0[1] - u * nf[1], r0[2] - u * nf[2], zeros,
        r1[0] - vv * nf[0], r1[1] - vv * nf[1], r1[2] - vv * nf[2], zeros,
        -nf[0], -nf[1], -nf[2], zeros,
    ]
    for i in range(3):
        cam[4 * i + 3] = -(cam[4 * i] * sx + cam[4 * i + 1] * sy + cam[4 * i + 2] * sz)
    if mirror is Mirror.PLUS:
        k = d / (1.0 + nz)
        t = (-nx * k, -ny * k, -d)
    else:
        # u_s, v_s of the minus mirror grow without bound as r -> 0 (docs/conventions.md §2.5)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            k = np.where(d == 0, 0.0, d * (1.0 + nz) / v["r"])
        t = (-ct * k, -st * k, d)
    extra.update(
        d=d,
        u_s=q[0] * sx + q[1] * sy + q[2] * sz + t[0],
        v_s=q[3] * sx + q[4] * sy + q[5] * sz + t[1],
    )
    return cam, t2t, two, extra


def _general_left(m: F64, v: Mapping[str, F64], perm: NDArray[np.int64]) -> F64:
    """``Pi @ inv(E) @ m`` for general cameras; m (N,3,k) (docs/conventions.md §4)."""
    m = m.copy()
    m[:, 2] -= v["lambda1"][:, None] * m[:, 0] + v["lambda2"][:, None] * m[:, 1]
    out: F64 = PERMS[perm] @ m
    return out


def _general_right(two: F64, v: Mapping[str, F64], perm: NDArray[np.int64]) -> F64:
    """``two @ E @ Pi`` for general cameras; two (N,4,3)."""
    two = two.copy()
    two[:, :, 0] += two[:, :, 2] * v["lambda1"][:, None]
    two[:, :, 1] += two[:, :, 2] * v["lambda2"][:, None]
    out: F64 = two @ PERMS[perm]
    return out


def compose(
    kind: str,
    values: Mapping[str, F64],
    *,
    perm: NDArray[np.int64] | None = None,
    mirror: Mirror | str = Mirror.PLUS,
) -> Composition:
    """Closed-form ``three2two``, ``two2three`` and ``three2two @ C`` from LC parameters.

    Parameters
    ----------
    kind : {"pinhole", "affine", "general"}
    values : mapping of str to ndarray, shape (N,)
        The class's parameters (:data:`PARAM_NAMES`) and ``c`` (= n_z).
    perm : ndarray of int, shape (N,), optional
        Row permutation index, required for general cameras.
    mirror : Mirror or str

    Returns
    -------
    Composition

    Notes
    -----
    Equal to the products of the literal factors of :func:`lcfact.geometry.factors.build_factors`
    (tested). For pinhole cameras ``three2two @ (S, 1) = (u, v, 1)``, hence
    ``three2two @ C = three2two - (u, v, 1)(n, d)^T / f``; for affine cameras the parallel
    projection factor can be omitted (docs/conventions.md §1), so ``three2two @ C = three2two``.

    References
    ----------
    (2.3), (2.11), (2.18), (3.7), (3.8).
    """
    mirror = Mirror(mirror)
    if kind not in PARAM_NAMES:
        raise ValueError(f"Expected `kind` to be pinhole, affine or general, got {kind!r}")
    if kind == "general" and perm is None:
        raise ValueError("general cameras need `perm`")
    v = {k: np.atleast_1d(np.asarray(a, dtype=np.float64)) for k, a in values.items()}
    cam_s, t2t_s, two_s, extra = _compose_soa(kind, v, mirror)
    cam, t2t, two = _aos(cam_s, 3, 4), _aos(t2t_s, 3, 4), _aos(two_s, 4, 3)
    if kind == "general":
        pidx = np.asarray(perm, dtype=np.int64)
        cam, t2t = _general_left(cam, v, pidx), _general_left(t2t, v, pidx)
        two = _general_right(two, v, pidx)
    normal = np.stack([extra["nx"], extra["ny"], extra["nz"]], axis=-1)
    if kind == "pinhole":
        centre = np.stack([v["x_s"], v["y_s"], v["z_s"]], axis=-1)
    else:
        centre = np.full_like(normal, np.nan)
    return Composition(cam, t2t, two, normal, centre)


def rebuild(
    kind: str,
    values: Mapping[str, F64],
    scale: F64,
    *,
    perm: NDArray[np.int64] | None = None,
    mirror: Mirror | str = Mirror.PLUS,
) -> F64:
    """Cameras ``scale * three2two @ C`` from LC parameters; see :func:`compose`.

    Returns
    -------
    ndarray, shape (N, 3, 4)
    """
    comp = compose(kind, values, perm=perm, mirror=mirror)
    out: F64 = np.atleast_1d(np.asarray(scale, dtype=np.float64))[:, None, None] * comp.camera
    return out


def derived(
    kind: str, values: Mapping[str, F64], *, mirror: Mirror | str = Mirror.PLUS
) -> dict[str, F64]:
    """The derived quantities of N cameras of one class from their parameters.

    Parameters
    ----------
    kind : {"pinhole", "affine", "general"}
    values : mapping of str to ndarray, shape (N,)
        The class's parameters (:data:`PARAM_NAMES`) and ``c`` (= n_z).
    mirror : Mirror or str

    Returns
    -------
    dict of str to ndarray, shape (N,)
        :data:`DERIVED_NAMES` of the class: ``c``, and for pinhole cameras ``d`` (the image
        plane is ``n.x + d = 0``) and ``u_s``, ``v_s``; the same numbers :func:`factorize`
        gives.

    References
    ----------
    (2.3).
    """
    v = {k: np.atleast_1d(np.asarray(a, dtype=np.float64)) for k, a in values.items()}
    extra = _compose_soa(kind, v, Mirror(mirror), full=False)[3]
    return {"c": v["c"], **{k: extra[k] for k in DERIVED_NAMES[kind] if k != "c"}}


# ------------------------------------------------------------------------------ the driver


def _residual(x: Soa, cam: Soa, scale: F64) -> F64:
    num = sum((a - scale * b) ** 2 for a, b in zip(x, cam, strict=False))
    den = sum(a * a for a in x)
    out: F64 = np.sqrt(num / den)
    return out


REFUSED = (
    "mirror 'minus' is undefined: the image plane is parallel to xoy (r = 0) and not through "
    "the origin (d != 0); use mirror 'plus'"
)


def factorize(
    cameras: F64,
    *,
    mirror: Mirror | str = Mirror.PLUS,
    f_sign: FSign | str = FSign.NEGATIVE,
) -> Factorization:
    """LC-factorize a stack of linear cameras (3, 4) or (..., 3, 4), in numpy.

    The numpy path of :func:`lcfact.kernels.factorize.factorize`, which documents the
    parameters and the result, and adds the compiled pinhole kernel where it pays.

    References
    ----------
    (2.3), (2.4), (2.11), (2.18); docs/conventions.md §2-§4.
    """
    return factorize_stack(as_camera_stack(cameras), Mirror(mirror), FSign(f_sign))


def factorize_stack(p: F64, mirror: Mirror, f_sign: FSign) -> Factorization:
    """:func:`factorize` of an (N, 3, 4) stack: cache-sized blocks of cameras, on threads."""
    if len(p) <= CHUNK:
        return _factorize_block(p, mirror, f_sign)
    starts = range(0, len(p), CHUNK)
    parts = on_threads(lambda s: _factorize_block(p[s:s + CHUNK], mirror, f_sign), starts)
    return Factorization(
        kind=np.concatenate([f.kind for f in parts]),
        values={k: np.concatenate([f.values[k] for f in parts]) for k in parts[0].values},
        perm=np.concatenate([f.perm for f in parts]),
        scale=np.concatenate([f.scale for f in parts]),
        residual=np.concatenate([f.residual for f in parts]),
        in_front=np.concatenate([f.in_front for f in parts]),
        error=tuple(e for f in parts for e in f.error),
        mirror=mirror,
        f_sign=f_sign,
    )


def _factorize_block(p: F64, mirror: Mirror, f_sign: FSign) -> Factorization:
    """:func:`factorize` on one cache-sized block of cameras (N, 3, 4)."""
    n = len(p)
    x_all, big = _normalized_soa(p)
    kind, errors, aux_all = _classify_soa(x_all)
    values = {name: np.full(n, np.nan) for name in VALUE_NAMES}
    perm = np.full(n, -1, dtype=np.int64)
    scale = np.full(n, np.nan)
    residual = np.full(n, np.nan)
    in_front = np.full(n, -1, dtype=np.int8)
    with np.errstate(divide="ignore", invalid="ignore"):
        for name in ("pinhole", "affine", "general"):
            mask = kind == name
            if not mask.any():
                continue
            idx = np.flatnonzero(mask)
            whole = len(idx) == n
            x = x_all if whole else [e[idx] for e in x_all]
            aux = aux_all if whole else aux_all.take(idx)
            if name == "pinhole":
                vals, sc = _pinhole_params(x, aux, mirror, f_sign)
            elif name == "affine":
                sc = x[11]
                vals = _affine_params([e / sc for e in x], mirror)
            else:
                a, sc, lam1, lam2, perm[idx] = _eliminate(_flush(p[idx] / big[idx, None, None]))
                vals = _affine_params(_soa(a), mirror)
                vals.update(lambda1=lam1, lambda2=lam2)
            cam, _, _, extra = _compose_soa(name, vals, mirror, full=False)
            if name == "general":
                cam = _soa(_general_left(_aos(cam, 3, 4), vals, perm[idx]))
            res = _residual(x, cam, sc)
            ok = np.ones(len(idx), dtype=bool)
            if name == "pinhole":
                vals.update(d=extra["d"], u_s=extra["u_s"], v_s=extra["v_s"])
                # pi is on the scene side iff f * sign(det Mn) < 0 (docs/conventions.md §2.2);
                # det Mn has the sign of s * det M.
                det_sign = np.sign(aux.det) * _orient(x[8], x[9], x[10])
                front = (vals["f"] * det_sign < 0).astype(np.int8)
                if mirror is Mirror.MINUS:
                    ok = ~((vals["r"] == 0) & (vals["d"] != 0))
                    for i in idx[~ok]:
                        errors[i] = REFUSED
                in_front[idx[ok]] = front[ok]
            if len(idx) == n and ok.all():  # the common case: one class, all fine
                values.update(vals)
                scale, residual = sc * big, res
                continue
            good = idx[ok]
            for key, arr in vals.items():
                values[key][good] = arr[ok]
            scale[good] = sc[ok] * big[good]
            residual[good] = res[ok]
    assert aux_all.rcond is not None
    edge = np.flatnonzero((kind == "pinhole") & (aux_all.rcond["m"] < EDGE_SWITCH))
    if len(edge):
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            a, sc_g, lam1, lam2, perm_g = _eliminate(_flush(p[edge] / big[edge, None, None]))
            vals_g = _affine_params(_soa(a), mirror)
            vals_g.update(lambda1=lam1, lambda2=lam2)
            cam = _compose_soa("general", vals_g, mirror, full=False)[0]
            cam = _soa(_general_left(_aos(cam, 3, 4), vals_g, perm_g))
            res_g = _residual([e[edge] for e in x_all], cam, sc_g)
        # refused cameras (NaN residual) stay refused: the refusal is about the mirror
        better = np.isfinite(res_g) & np.isfinite(residual[edge]) & (res_g < residual[edge])
        if better.any():
            sel = edge[better]
            kind[sel] = "general"
            for name in values:
                values[name][sel] = vals_g[name][better] if name in vals_g else np.nan
            perm[sel], scale[sel], residual[sel] = perm_g[better], sc_g[better] * big[sel], \
                res_g[better]
            in_front[sel] = -1
            for i in sel:
                errors[i] = None
    return Factorization(
        kind=kind,
        values=values,
        perm=perm,
        scale=scale,
        residual=residual,
        in_front=in_front,
        error=tuple(errors),
        mirror=mirror,
        f_sign=f_sign,
    )
