"""Rotations as unit quaternions (w, x, y, z) and back, batched; Hamilton convention, as COLMAP."""

from __future__ import annotations

import numpy as np

from lcfact.types import F64


def rotation_from_quaternion(q: F64) -> F64:
    """Rotation matrices of quaternions, each normalized first (a non-unit quaternion, as
    VisualSfM writes, stands for the same rotation).

    Parameters
    ----------
    q : ndarray, shape (N, 4)
        (w, x, y, z), not necessarily of unit length, never zero.

    Returns
    -------
    ndarray, shape (N, 3, 3)
    """
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def quaternion_from_rotation(r: F64) -> F64:
    """Unit quaternions of rotation matrices, with w >= 0 (Shepperd's method: from the
    largest of the four squared components, so no component is taken from a small one).

    Parameters
    ----------
    r : ndarray, shape (N, 3, 3)
        Rotation matrices (orthonormal, det +1).

    Returns
    -------
    ndarray, shape (N, 4)
        (w, x, y, z), unit length, w >= 0.
    """
    r = np.asarray(r, dtype=np.float64)
    t = np.trace(r, axis1=1, axis2=2)
    d0, d1, d2 = r[:, 0, 0], r[:, 1, 1], r[:, 2, 2]
    # 4 w^2, 4 x^2, 4 y^2, 4 z^2
    sq = np.stack([1 + t, 1 + d0 - d1 - d2, 1 - d0 + d1 - d2, 1 - d0 - d1 + d2], axis=1)
    k = np.argmax(sq, axis=1)
    s = np.sqrt(np.maximum(sq[np.arange(len(r)), k], 0.0))  # 2 |q_k|
    a21, a12 = r[:, 2, 1], r[:, 1, 2]
    a02, a20 = r[:, 0, 2], r[:, 2, 0]
    a10, a01 = r[:, 1, 0], r[:, 0, 1]
    # rows: the four components from each pivot (4 q_k q_j = the off-diagonal sums/differences)
    cand = np.stack([
        np.stack([s * s, a21 - a12, a02 - a20, a10 - a01], 1),
        np.stack([a21 - a12, s * s, a01 + a10, a02 + a20], 1),
        np.stack([a02 - a20, a01 + a10, s * s, a12 + a21], 1),
        np.stack([a10 - a01, a02 + a20, a12 + a21, s * s], 1),
    ], 1)[np.arange(len(r)), k]
    q = cand / (2 * np.where(s > 0, s, 1.0))[:, None]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    out: F64 = np.where(q[:, :1] < 0, -q, q)
    return out


def rotation_errors(r: F64) -> tuple[F64, F64]:
    """(max |R R^T - I| (N,), det R (N,)) of (N, 3, 3) matrices."""
    dev = np.abs(r @ np.swapaxes(r, 1, 2) - np.eye(3)).max(axis=(1, 2))
    return dev, np.linalg.det(r)
