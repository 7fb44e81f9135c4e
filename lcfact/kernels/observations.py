"""Observations through the full camera model: undistortion and reprojection.

Views with a COLMAP camera model are handled through that model (pycolmap, vectorized per
camera); other views are linear: ``x ~ P X``. Coordinates are never shifted: every pixel is in
its input's own frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lcfact.types import F64
from lcfact.geometry.linalg import det3
from lcfact.scene import Scene


def _model_groups(
    scene: Scene, view: NDArray[np.int64]
) -> list[tuple[int, NDArray[np.bool_] | slice]]:
    """(first view of a COLMAP camera, selection of the observations of its views).

    A scene with one camera (the common case) gets ``slice(None)``: no mask copies.
    """
    assert scene.camera_models is not None
    cam_of_view = np.array([cm.camera_id for cm in scene.camera_models])
    uniq = np.unique(cam_of_view)
    if len(uniq) == 1:
        return [(0, slice(None))]
    cams = cam_of_view[view]
    return [(int(np.argmax(cam_of_view == cid)), cams == cid) for cid in uniq]


def has_distortion(scene: Scene) -> bool:
    """Whether any view's camera model is more than its linear K."""
    from lcfact.geometry import camera_models

    if scene.camera_models is None:
        return False
    for cm in scene.camera_models:
        info = camera_models.model_by_name(cm.model)
        if info is None or not info.linear:
            return True
    return False


def undistorted(scene: Scene, view: NDArray[np.int64], xy: F64) -> F64:
    """Observed pixels -> pixels of each view's linear camera (``scene.cameras``).

    Parameters
    ----------
    scene : Scene
    view : ndarray of int, shape (M,)
    xy : ndarray, shape (M, 2)

    Returns
    -------
    ndarray, shape (M, 2)
        NaN rows where the camera model cannot be inverted.
    """
    if not has_distortion(scene):
        return xy
    if _compiled_projection_pays(scene, len(view)):
        from lcfact.kernels import camera_models as _jit_refine

        models = _jit_refine.view_models(scene)
        assert models is not None
        return _jit_refine.undistort_observations(view, xy, models)
    from lcfact.geometry import camera_models

    assert scene.camera_models is not None
    out = np.empty_like(xy)
    for a in range(0, len(view), BLOCK):
        b = min(a + BLOCK, len(view))
        part = out[a:b]
        for first, mask in _model_groups(scene, view[a:b]):
            part[mask] = camera_models.undistort(scene.camera_models[first], xy[a:b][mask])
    return out


BLOCK = 1 << 20
"""Observations per block of :func:`reproject`: bounds its temporaries."""


def reproject(
    scene: Scene,
    xyz: F64,
    track: NDArray[np.int64],
    view: NDArray[np.int64],
) -> tuple[F64, F64]:
    """Project the points of the tracks into their observations' views.

    Parameters
    ----------
    scene : Scene
    xyz : ndarray, shape (T, 3)
    track, view : ndarray of int, shape (M,)

    Returns
    -------
    predicted : ndarray, shape (M, 2)
        Pixels in the observations' frame (NaN for NaN points).
    depth : ndarray, shape (M,)
        Signed depth in world units: the camera-frame z for COLMAP views,
        ``w sign(det M) / ||m3||`` for other views (H&Z 6.2.3; 0 for parallel projections,
        where it is undefined).
    """
    pred = np.empty((len(track), 2))
    depth = np.empty(len(track))
    for a in range(0, len(track), BLOCK):
        b = min(a + BLOCK, len(track))
        pred[a:b], depth[a:b] = _reproject_block(scene, xyz, track[a:b], view[a:b])
    return pred, depth


@dataclass(frozen=True)
class Cheirality:
    """The test for a point at or behind its observation's (pinhole) camera.

    At or behind: ``depth * front <= 1e-12 (1 + view_size[v] + point_size[t])``, with the
    signed depth of :func:`reproject` (the sizes bound the point's distance).

    Attributes
    ----------
    front : float or None
        +1 or -1: the sign of depth in front; None: the sign held by the majority of the
        pinhole observations (inputs without an oriented camera model: H&Z's oriented depth
        flips only when the whole reconstruction is mirrored).
    pinhole : ndarray of bool, shape (V,)
        Views with a centre (the test applies only to them).
    view_size : ndarray, shape (V,)
    point_size : ndarray, shape (T,)
    """

    front: float | None
    pinhole: NDArray[np.bool_]
    view_size: F64
    point_size: F64

    def behind(self, depth: F64, track: NDArray[np.int64], view: NDArray[np.int64],
               front: float) -> NDArray[np.bool_]:
        size = 1.0 + self.view_size[view] + self.point_size[track]
        with np.errstate(invalid="ignore"):
            out: NDArray[np.bool_] = self.pinhole[view] & np.isfinite(depth) & (
                depth * front <= 1e-12 * size)
        return out


def reprojection_errors(
    scene: Scene,
    xyz: F64,
    observed: F64,
    *,
    cheirality: Cheirality | None = None,
) -> tuple[F64, NDArray[np.bool_] | None]:
    """Reprojection error of every observation, without storing predicted pixels or depths.

    Parameters
    ----------
    scene : Scene
        Its ``obs_track``, ``obs_view`` and views are used.
    xyz : ndarray, shape (T, 3)
    observed : ndarray, shape (M, 2)
    cheirality : Cheirality, optional
        Also flag the observations whose point is at or behind the camera.

    Returns
    -------
    error : ndarray, shape (M,)
        As :func:`errors` of :func:`reproject`'s prediction.
    behind : ndarray of bool, shape (M,), or None
    """
    track, view = scene.obs_track, scene.obs_view
    m = len(track)
    if (scene.cam_from_world is not None and _compiled_projection_pays(scene, m)
            and (cheirality is None or cheirality.front is not None)):
        from lcfact.kernels import camera_models as _jit_refine

        models = _jit_refine.view_models(scene)
        assert models is not None
        return _jit_refine.reprojection_errors(track, view, xyz, observed, models, cheirality)
    err = np.empty(m)
    behind = np.empty(m, dtype=bool) if cheirality is not None else None
    depth = np.empty(m) if cheirality is not None and cheirality.front is None else None
    for a in range(0, m, BLOCK):
        b = min(a + BLOCK, m)
        pred, d = _reproject_block(scene, xyz, track[a:b], view[a:b])
        err[a:b] = errors(pred, observed[a:b])
        if depth is not None:
            depth[a:b] = d
        elif behind is not None and cheirality is not None and cheirality.front is not None:
            behind[a:b] = cheirality.behind(d, track[a:b], view[a:b], cheirality.front)
    if depth is not None and behind is not None and cheirality is not None:
        ok = np.isfinite(depth) & cheirality.pinhole[view]
        front = -1.0 if np.sign(depth[ok]).sum() < 0 else 1.0
        for a in range(0, m, BLOCK):
            b = min(a + BLOCK, m)
            behind[a:b] = cheirality.behind(depth[a:b], track[a:b], view[a:b], front)
    return err, behind


JIT_MIN_OBSERVATIONS = 200_000


def _compiled_projection_pays(scene: Scene, m: int) -> bool:
    """COLMAP views whose models :mod:`lcfact.kernels.camera_models` writes out, in a large batch."""
    from lcfact.kernels import factorize as _jit
    from lcfact.kernels import camera_models as _jit_refine

    return _jit.worth(m, JIT_MIN_OBSERVATIONS) and _jit_refine.view_models(scene) is not None


def _reproject_block(
    scene: Scene, xyz: F64, track: NDArray[np.int64], view: NDArray[np.int64]
) -> tuple[F64, F64]:
    x = xyz[track]
    if scene.cam_from_world is not None and scene.camera_models is not None:
        from lcfact.geometry import camera_models

        xc = _affine_apply(scene.cam_from_world, view, x)
        pred = np.empty((len(track), 2))
        for first, mask in _model_groups(scene, view):
            pred[mask] = camera_models.project(scene.camera_models[first], xc[mask])
        depth: F64 = xc[:, 2]
        return pred, depth
    h = _affine_apply(scene.cameras, view, x)
    with np.errstate(divide="ignore", invalid="ignore"):
        pred = h[:, :2] / h[:, 2:3]
    m = scene.cameras[:, :, :3]
    norm3 = np.linalg.norm(m[:, 2], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        unit = np.where(norm3 > 0, np.sign(det3(m)) / norm3, 0.0)
    depth = h[:, 2] * unit[view]
    return pred, depth


def _affine_apply(mats: F64, view: NDArray[np.int64], x: F64) -> F64:
    """``mats[view] @ (x, 1)`` per observation by per-entry gathers; mats (V,3,4), x (M,3)."""
    t = mats.reshape(-1, 12)
    return np.stack([t[:, 4 * i][view] * x[:, 0] + t[:, 4 * i + 1][view] * x[:, 1]
                     + t[:, 4 * i + 2][view] * x[:, 2] + t[:, 4 * i + 3][view]
                     for i in range(3)], axis=1)


def errors(predicted: F64, observed: F64) -> F64:
    """Euclidean reprojection error per observation in pixels; shape (M,)."""
    dx = predicted[:, 0] - observed[:, 0]
    dy = predicted[:, 1] - observed[:, 1]
    with np.errstate(over="ignore"):
        out: F64 = np.sqrt(dx * dx + dy * dy)  # 10x faster than np.hypot ...
    bad = ~np.isfinite(out) & np.isfinite(dx) & np.isfinite(dy)
    if bad.any():  # ... which is exact where the squares overflow (absurd coordinates)
        out[bad] = np.hypot(dx[bad], dy[bad])
    return out
