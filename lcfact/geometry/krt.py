"""Conventional ``P = scale * K [R | t]`` of pinhole cameras: from LC factors and by RQ.

References
----------
docs/conventions.md §5 (closed form from the LC parameters, sign conventions of the RQ route);
paper (4.1)-(4.3) (RQ through QR of the reversed transpose).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from lcfact.conventions import Mirror
from lcfact.geometry.factorize import reflection_matrix
from lcfact.geometry.linalg import det3
from lcfact.types import F64

_IR = np.array([[0.0, 0, 1], [0, 1, 0], [1, 0, 0]])


@dataclass(frozen=True)
class KRt:
    """``P = scale * K @ [R | t]`` for N pinhole cameras.

    Attributes
    ----------
    K : ndarray, shape (N, 3, 3)
        Upper triangular, positive diagonal, ``K[2, 2] = 1``.
    R : ndarray, shape (N, 3, 3)
        Rotation, ``det R = +1``.
    t : ndarray, shape (N, 3)
    centre : ndarray, shape (N, 3)
        ``-R^T t``.
    scale : ndarray, shape (N,)
    """

    K: F64
    R: F64
    t: F64
    centre: F64
    scale: F64


def from_lc(values: Mapping[str, F64], scale_lc: F64, mirror: Mirror | str) -> KRt:
    """KRt of pinhole cameras from their LC parameters (docs/conventions.md §5).

    Parameters
    ----------
    values : mapping of str to ndarray, shape (N,)
        Pinhole parameters and ``c``.
    scale_lc : ndarray, shape (N,)
        The LC scale (``P = scale_lc * three2two @ C``).
    mirror : Mirror or str

    Notes
    -----
    ``Pn = lam K R [I | -S]`` with ``K = [[|f sigma|, |f| tau, u], [0, |f|, v], [0, 0, 1]]``,
    ``lam = sign det Mn`` and ``R = (-sign sigma) diag(+-sign(f sigma), +-sign f, 1)
    diag(R_alpha, 1) Q`` (+ for the plus mirror, - for minus).
    """
    mirror = Mirror(mirror)
    f, sig, tau = values["f"], values["sigma"], values["tau"]
    n = len(f)
    k = np.zeros((n, 3, 3))
    k[:, 0, 0] = np.abs(f * sig)
    k[:, 0, 1] = np.abs(f) * tau
    k[:, 0, 2] = values["u"]
    k[:, 1, 1] = np.abs(f)
    k[:, 1, 2] = values["v"]
    k[:, 2, 2] = 1.0
    r, theta, c = values["r"], values["theta"], values["c"]
    q = reflection_matrix(r, theta, c, mirror)
    ca, sa = np.cos(values["alpha"]), np.sin(values["alpha"])
    rot_a = np.zeros((n, 3, 3))
    rot_a[:, 0, 0], rot_a[:, 0, 1], rot_a[:, 1, 0], rot_a[:, 1, 1] = ca, sa, -sa, ca
    rot_a[:, 2, 2] = 1.0
    sgn = 1.0 if mirror is Mirror.PLUS else -1.0
    diag = np.zeros((n, 3, 3))
    diag[:, 0, 0] = sgn * np.sign(f * sig)
    diag[:, 1, 1] = sgn * np.sign(f)
    diag[:, 2, 2] = 1.0
    rot = -np.sign(sig)[:, None, None] * (diag @ rot_a @ q)
    centre = np.stack([values["x_s"], values["y_s"], values["z_s"]], axis=-1)
    t = -np.einsum("nij,nj->ni", rot, centre)
    # P = scale_lc * three2two @ C = -scale_lc / f * Pn (docs/conventions.md §2.1),
    # Pn = lam K [R | t],
    # lam = sign det Mn = +-sign sigma (sigma = +-det Mn / f^2, docs/conventions.md §2.3)
    lam = sgn * np.sign(sig)
    return KRt(k, rot, t, centre, -scale_lc / f * lam)


def by_rq(cameras: F64) -> KRt:
    """KRt of pinhole cameras by RQ of the left 3x3 block, vectorized.

    The paper's (4.1)-(4.3): QR of ``Ir M^T Ir`` (batched), reversed back; then the sign fix
    of docs/conventions.md §5: ``D = diag(sign diag K)``, ``K <- K D / (K D)_33``, ``R <- D R``, and
    ``R, scale <- -R, -scale`` if ``det R < 0``.

    Parameters
    ----------
    cameras : ndarray, shape (N, 3, 4)
    """
    m = cameras[:, :, :3]
    q_, r_ = np.linalg.qr(_IR @ np.swapaxes(m, 1, 2) @ _IR)
    k = _IR @ np.swapaxes(r_, 1, 2) @ _IR
    rot = _IR @ np.swapaxes(q_, 1, 2) @ _IR
    d = np.sign(np.diagonal(k, axis1=1, axis2=2))
    d = np.where(d == 0, 1.0, d)
    kd = k * d[:, None, :]
    scale = kd[:, 2, 2].copy()
    k = kd / scale[:, None, None]
    rot = d[:, :, None] * rot
    flip = np.where(det3(rot) < 0, -1.0, 1.0)
    rot = rot * flip[:, None, None]
    scale = scale * flip
    # t from the fourth column: P[:, 3] = scale * K t
    t = np.linalg.solve(k, cameras[:, :, 3:] / scale[:, None, None])[:, :, 0]
    centre = -np.einsum("nji,nj->ni", rot, t)
    return KRt(k, rot, t, centre, scale)
