"""The paper's LC factor matrices, literally: one (N, k, k) stack per numbered factor.

This is the chain of (2.3), (2.11) and (2.18) as printed (with the corrections of
docs/conventions.md §1), used by ``--matrices`` and by the tests that check it against the
closed forms of :mod:`lcfact.geometry.factorize`. Nothing in a hot path uses it.

References
----------
(2.3), (2.11), (2.12), (2.13), (2.18), (3.7), (3.8); docs/conventions.md §3, §4.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from lcfact.conventions import Mirror
from lcfact.geometry.factorize import PERMS, reflection_matrix
from lcfact.types import F64


def _stack33(rows: list[list[F64 | float]], n: int) -> F64:
    """Build an (n, 3, 3) or (n, 4, 4) stack from nested rows of scalars or (n,) arrays."""
    return np.stack(
        [np.stack([np.broadcast_to(np.asarray(e, dtype=np.float64), (n,)) for e in row], -1)
         for row in rows],
        axis=-2,
    )


def _normal(r: F64, theta: F64, c: F64) -> F64:
    """Unit normal ``(r cos theta, r sin theta, c)``; shapes (N,) -> (N,3)."""
    return np.stack([r * np.cos(theta), r * np.sin(theta), c], axis=-1)


def _translation(u: F64, v: F64) -> F64:
    n = len(u)
    return _stack33([[1, 0, u], [0, 1, v], [0, 0, 1]], n)


def _rotation(alpha: F64, inverse: bool = False) -> F64:
    """The paper's rotation factor [[cos, sin], [-sin, cos]] (a rotation by -alpha)."""
    ca, sa = np.cos(alpha), np.sin(alpha)
    if inverse:
        sa = -sa
    return _stack33([[ca, sa, 0], [-sa, ca, 0], [0, 0, 1]], len(alpha))


def _reflection4(q: F64, t: F64) -> F64:
    """4x4 reflection [[Q, t], [0, 1]]; q (N,3,3), t (N,3) -> (N,4,4)."""
    n = len(q)
    out = np.zeros((n, 4, 4))
    out[:, :3, :3] = q
    out[:, :3, 3] = t
    out[:, 3, 3] = 1.0
    return out


def _reflection_parts(
    v: Mapping[str, F64], mirror: Mirror, d: F64 | None
) -> tuple[F64, F64, F64]:
    """Normal n (N,3), reflection block Q (N,3,3) and translation t (N,3) of the mirror."""
    r, theta, c = v["r"], v["theta"], v["c"]
    nrm = _normal(r, theta, c)
    n = len(c)
    q = reflection_matrix(r, theta, c, mirror)
    if d is None:
        return nrm, q, np.zeros((n, 3))
    if mirror is Mirror.PLUS:
        k = d / (1.0 + c)
        t = -np.stack([nrm[:, 0] * k, nrm[:, 1] * k, d], axis=-1)
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            k = np.where(d == 0, 0.0, d * (1.0 + c) / r)
        t = -np.stack([np.cos(theta) * k, np.sin(theta) * k, -d], axis=-1)
    return nrm, q, t


_CUT = np.array([[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 1]])
_AUG = _CUT.T.copy()


def _pinhole_factors(v: Mapping[str, F64], mirror: Mirror) -> dict[str, F64]:
    """Factors (2.3) of pinhole cameras from their parameters; arrays of shape (N,).

    Returns a dict with the numbered factors, ``central`` (4x4), ``three2two`` (3x4),
    ``two2three`` (4x3), and the derived ``d``, ``u_s``, ``v_s``.
    """
    n = len(v["f"])
    f = v["f"]
    s = np.stack([v["x_s"], v["y_s"], v["z_s"]], axis=-1)
    d = f - np.einsum("ij,ij->i", _normal(v["r"], v["theta"], v["c"]), s)
    nrm, q, t = _reflection_parts(v, mirror, d)
    refl = _reflection4(q, t)
    s_star = np.einsum("nij,nj->ni", q, s) + t
    u_s, v_s = s_star[:, 0], s_star[:, 1]
    central = np.eye(4) - np.concatenate([s, np.ones((n, 1))], 1)[:, :, None] * (
        np.concatenate([nrm, d[:, None]], 1) / f[:, None]
    )[:, None, :]
    f4 = _translation(-u_s, -v_s)
    f5 = _rotation(v["alpha"])
    f6 = _stack33([[v["sigma"], 0, 0], [0, 1, 0], [0, 0, 1]], n)
    f7 = _stack33([[1, v["tau"], 0], [0, 1, 0], [0, 0, 1]], n)
    f8 = _translation(v["u"], v["v"])
    left = f8 @ f7 @ f6 @ f5 @ f4
    inv_left = (
        _translation(u_s, v_s)
        @ _rotation(v["alpha"], inverse=True)
        @ _stack33([[1 / v["sigma"], 0, 0], [0, 1, 0], [0, 0, 1]], n)
        @ _stack33([[1, -v["tau"], 0], [0, 1, 0], [0, 0, 1]], n)
        @ _translation(-v["u"], -v["v"])
    )
    return {
        "1_central_projection": central,
        "2_reflection": refl,
        "3_cutting": np.broadcast_to(_CUT, (n, 3, 4)),
        "4_translation": f4,
        "5_rotation": f5,
        "6_scaling": f6,
        "7_shearing": f7,
        "8_translation": f8,
        "central": central,
        "three2two": left @ refl[:, [0, 1, 3], :],
        "two2three": refl @ _AUG @ inv_left,
        "d": d,
        "u_s": u_s,
        "v_s": v_s,
    }


def _affine_factors(v: Mapping[str, F64], mirror: Mirror) -> dict[str, F64]:
    """Factors (2.11) of affine cameras from their parameters; arrays of shape (N,)."""
    n = len(v["u"])
    nrm, q, _ = _reflection_parts(v, mirror, None)
    refl = _reflection4(q, np.zeros((n, 3)))
    parallel = np.zeros((n, 4, 4))
    parallel[:, :3, :3] = np.eye(3) - nrm[:, :, None] * nrm[:, None, :]
    parallel[:, 3, 3] = 1.0
    f3 = _rotation(v["alpha"])
    f4 = _stack33([[v["sigma"], 0, 0], [0, v["rho"], 0], [0, 0, 1]], n)
    f5 = _stack33([[1, v["tau"], 0], [0, 1, 0], [0, 0, 1]], n)
    f6 = _translation(v["u"], v["v"])
    left = f6 @ f5 @ f4 @ f3
    inv_left = (
        _rotation(v["alpha"], inverse=True)
        @ _stack33([[1 / v["sigma"], 0, 0], [0, 1 / v["rho"], 0], [0, 0, 1]], n)
        @ _stack33([[1, -v["tau"], 0], [0, 1, 0], [0, 0, 1]], n)
        @ _translation(-v["u"], -v["v"])
    )
    return {
        "0_parallel_projection": parallel,
        "1_reflection": refl,
        "2_cutting": np.broadcast_to(_CUT, (n, 3, 4)),
        "3_rotation": f3,
        "4_scaling": f4,
        "5_shearing": f5,
        "6_translation": f6,
        "central": parallel,
        "three2two": left @ refl[:, [0, 1, 3], :],
        "two2three": refl @ _AUG @ inv_left,
    }


def _general_factors(
    v: Mapping[str, F64], perm: NDArray[np.int64], mirror: Mirror
) -> dict[str, F64]:
    """Factors of general rank-2 cameras: ``P = w * Pi @ inv(E) @ A`` (docs/conventions.md §4)."""
    out = _affine_factors(v, mirror)
    n = len(perm)
    e = _stack33([[1, 0, 0], [0, 1, 0], [v["lambda1"], v["lambda2"], 1]], n)
    e_inv = _stack33([[1, 0, 0], [0, 1, 0], [-v["lambda1"], -v["lambda2"], 1]], n)
    pi = PERMS[perm]
    out["E"] = e
    out["Pi"] = pi
    out["three2two"] = pi @ e_inv @ out["three2two"]
    out["two2three"] = out["two2three"] @ e @ pi
    return out


def build_factors(
    kind: str,
    values: Mapping[str, F64],
    *,
    perm: NDArray[np.int64] | None = None,
    mirror: Mirror | str = Mirror.PLUS,
) -> dict[str, F64]:
    """Every factor matrix of a batch of cameras of one class, from their parameters.

    This is the literal chain of the paper, for ``--matrices`` and for the tests that check
    it against the closed form of :func:`compose`.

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
    dict of str to ndarray
        The numbered factors as in the paper, ``central`` (4x4), ``three2two`` (N,3,4) and
        ``two2three`` (N,4,3), with ``three2two @ two2three = I``.
    """
    mirror = Mirror(mirror)
    if kind == "pinhole":
        return _pinhole_factors(values, mirror)
    if kind == "affine":
        return _affine_factors(values, mirror)
    if kind == "general":
        if perm is None:
            raise ValueError("general cameras need `perm`")
        return _general_factors(values, np.asarray(perm, dtype=np.int64), mirror)
    raise ValueError(f"Expected `kind` to be pinhole, affine or general, got {kind!r}")


