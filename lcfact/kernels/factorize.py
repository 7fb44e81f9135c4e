"""LC factorization with the compiled pinhole kernel where it pays, numpy elsewhere."""

from __future__ import annotations

import numpy as np

from lcfact.conventions import FSign, Mirror
from lcfact.geometry.factorize import (
    RANK_TOL,
    REFUSED,
    VALUE_NAMES,
    Factorization,
    as_camera_stack,
    factorize_stack,
)
from lcfact.kernels import dispatch
from lcfact.types import F64


def factorize(
    cameras: F64,
    *,
    mirror: Mirror | str = Mirror.PLUS,
    f_sign: FSign | str = FSign.NEGATIVE,
    jit: bool | None = None,
) -> Factorization:
    """LC-factorize a stack of linear cameras.

    Parameters
    ----------
    cameras : array_like, shape (3, 4) or (..., 3, 4)
        Camera matrices; leading dimensions are flattened to N.
    mirror : Mirror or {"plus", "minus"}
        ``plus`` (default) is defined for every camera. ``minus`` is refused, per camera, for
        pinhole cameras whose image plane is parallel to xoy (r = 0) and not through the origin.
    f_sign : FSign or {"negative", "positive"}
        Sign of the oriented focal length of pinhole cameras.
    jit : bool, optional
        Use the compiled pinhole kernel (numba). Default: when numba is
        installed, ``LCFACT_NO_JIT`` is not 1 and the batch pays for the kernel (see
        :mod:`lcfact.kernels.dispatch`). The numpy path gives the same numbers within
        roundoff.

    Returns
    -------
    Factorization
        Per-camera class, parameters, scale and round-trip residual. Invalid cameras carry a
        reason instead of parameters; nothing is raised for them.

    References
    ----------
    (2.3), (2.4), (2.11), (2.18); docs/conventions.md §2-§4.
    """
    mirror, f_sign = Mirror(mirror), FSign(f_sign)
    p = as_camera_stack(cameras)
    if not dispatch.use_compiled("factorize", len(p), jit):
        return factorize_stack(p, mirror, f_sign)
    from lcfact.kernels import numba_factorize

    out = numba_factorize.pinhole_factors(p, mirror is Mirror.PLUS, f_sign is FSign.NEGATIVE,
                                          RANK_TOL)
    cols = dict(zip(numba_factorize.OUT_NAMES, out, strict=False))
    status = cols["status"]
    n = len(p)
    ok = status == 0
    bad = np.flatnonzero(~ok)
    kind = np.full(n, "pinhole", dtype="<U7")
    kind[status == 2] = "invalid"
    values = {}
    for name in VALUE_NAMES + ("scale", "residual"):
        if name in cols:
            values[name] = cols[name]  # a row of ``out``, which we own
            values[name][bad] = np.nan
        else:
            values[name] = np.full(n, np.nan)
    errors: list[str | None] = [None] * n
    for i in np.flatnonzero(status == 1):
        errors[i] = REFUSED
    perm = np.full(n, -1, dtype=np.int64)
    scale, residual = values.pop("scale"), values.pop("residual")
    in_front = np.where(ok, cols["in_front"], -1).astype(np.int8)
    rest = np.flatnonzero(status == 2)
    if len(rest):
        sub = factorize_stack(p[rest], mirror, f_sign)
        kind[rest] = sub.kind
        for name in VALUE_NAMES:
            values[name][rest] = sub.values[name]
        perm[rest], scale[rest], residual[rest] = sub.perm, sub.scale, sub.residual
        in_front[rest] = sub.in_front
        for j, i in enumerate(rest):
            errors[i] = sub.error[j]
    return Factorization(kind=kind, values=values, perm=perm, scale=scale, residual=residual,
                         in_front=in_front, error=tuple(errors), mirror=mirror, f_sign=f_sign)


