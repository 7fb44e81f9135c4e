"""L2 refinement of points with fixed cameras: vectorized Levenberg-Marquardt per point.

Minimizes each track's sum of squared reprojection errors through the full camera model,
starting from the symmedian point. The Jacobian is taken by central differences of the same
vectorized projection, so every camera model pycolmap knows is handled. A step is accepted
per point only if it lowers that point's cost, so no point ends worse than it started.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lcfact.types import F64

Project = Callable[[F64], F64]
"""Points (T, 3) -> predicted pixels (M, 2) of every observation."""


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
    rtol: float = 1e-12,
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
    lam = np.full(t_count, 1e-3)
    converged = ~live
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
        cand = np.where(good[:, None], x + delta, x)
        r_new, cost_new = cost_of(cand)
        better = good & (cost_new < cost)
        small = np.linalg.norm(delta, axis=1) <= rtol * (np.linalg.norm(x, axis=1) + 1e-300)
        flat = np.abs(cost - cost_new) <= rtol * np.maximum(cost, 1e-300)
        x[better] = cand[better]
        obs_better = better[track]
        r[obs_better] = r_new[obs_better]
        lam = np.where(better, lam * 0.1, lam * 10.0)
        converged |= active & ((better & (small | flat)) | (~better & (small | (lam > 1e12))))
        cost = np.where(better, cost_new, cost)
    return Refinement(x, cost_start, cost, np.asarray(converged & live), iterations)
