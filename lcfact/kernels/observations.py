"""Observations through the full camera model: undistortion and reprojection.

Views with a COLMAP camera model are handled through that model: compiled
(:mod:`lcfact.kernels.numba_camera_models`) where :mod:`lcfact.kernels.dispatch` says it
pays; else, below the size from which pycolmap's C++ pays for importing it, in numpy
(:func:`lcfact.geometry.refine.project_packed`,
:func:`~lcfact.geometry.refine.undistort_packed`: the same formulas, so a small run imports
no pycolmap); else, and for the models whose undistortion COLMAP writes in closed form,
through pycolmap (:mod:`lcfact.kernels.pycolmap`, vectorized per camera); other views are
linear: ``x ~ P X``. Coordinates are never shifted: every pixel is in its input's own
frame.
"""

from __future__ import annotations

import weakref

import numpy as np
from numpy.typing import NDArray

from lcfact.geometry import camera_models
from lcfact.geometry.cheirality import Cheirality
from lcfact.geometry.linalg import on_threads, per_core
from lcfact.geometry.projection import affine_apply, errors, project_linear
from lcfact.geometry.refine import CLOSED_FORM, project_packed, undistort_packed
from lcfact.kernels import dispatch
from lcfact.scene import Scene
from lcfact.types import F64


def _model_groups(
    scene: Scene, view: NDArray[np.int64]
) -> list[tuple[int, NDArray[np.int64] | slice]]:
    """(first view of a COLMAP camera, the observations of its views), for every camera the
    observations ``view`` (M,) use; one stable sort, O(M log M + C), no mask per camera.

    A scene with one camera (the common case) gets ``slice(None)``: no copies.
    """
    first, camera_of_view = scene.cameras_of_views
    if len(first) == 1:
        return [(0, slice(None))]
    cameras = camera_of_view[view]
    order = np.argsort(cameras, kind="stable")
    bounds = np.searchsorted(cameras[order], np.arange(len(first) + 1))
    return [(int(first[c]), order[bounds[c]:bounds[c + 1]]) for c in range(len(first))
            if bounds[c + 1] > bounds[c]]


def has_distortion(scene: Scene) -> bool:
    """Whether any view's camera model is more than its linear K."""
    if scene.camera_models is None:
        return False
    for cm in scene.camera_models:
        info = camera_models.model_by_name(cm.model)
        if info is None or not info.linear:
            return True
    return False


_last: tuple[weakref.ref[Scene], camera_models.Packed | None] | None = None


def packed_models(scene: Scene) -> camera_models.Packed | None:
    """``camera_models.pack(scene)``, packed once per scene (the last scene's is kept, by a
    weak reference: the chunked passes ask for it many times)."""
    global _last
    if _last is not None and _last[0]() is scene:
        return _last[1]
    packed = camera_models.pack(scene)
    _last = (weakref.ref(scene), packed)
    return packed


def _numpy_models(scene: Scene) -> camera_models.Packed | None:
    """The packed models where numpy projects and undistorts them (every view's model
    written out, none of the closed-form inverses, and too few observations for pycolmap's
    faster C++ to pay for importing it); None: pycolmap does."""
    if scene.camera_models is None or scene.cam_from_world is None or \
            dispatch.pycolmap_pays(scene.num_observations):
        return None
    packed = packed_models(scene)
    if packed is None or np.isin(packed.code, CLOSED_FORM).any():
        return None
    return packed


def undistorted(scene: Scene, view: NDArray[np.int64], xy: F64, *, jit: bool | None = None,
                ) -> F64:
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
    packed = _compiled_models(scene, len(view), jit)
    if packed is not None:
        from lcfact.kernels import numba_camera_models

        return numba_camera_models.undistort_observations(view, xy, packed)
    numpy_models = _numpy_models(scene)
    if numpy_models is not None:
        return undistort_packed(numpy_models, view, xy)
    from lcfact.kernels import pycolmap

    assert scene.camera_models is not None
    out = np.empty_like(xy)
    for a in range(0, len(view), BLOCK):
        b = min(a + BLOCK, len(view))
        part = out[a:b]
        for first, mask in _model_groups(scene, view[a:b]):
            part[mask] = pycolmap.undistort(scene.camera_models[first], xy[a:b][mask])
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


def reprojection_errors(
    scene: Scene,
    xyz: F64,
    observed: F64,
    *,
    cheirality: Cheirality | None = None,
    jit: bool | None = None,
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
    packed = _compiled_models(scene, m, jit) if scene.cam_from_world is not None and (
        cheirality is None or cheirality.front is not None) else None
    if packed is not None:
        from lcfact.kernels import numba_camera_models

        return numba_camera_models.reprojection_errors(track, view, xyz, observed, packed,
                                                       cheirality)
    err = np.empty(m)
    behind = np.empty(m, dtype=bool) if cheirality is not None else None
    depth = np.empty(m) if cheirality is not None and cheirality.front is None else None

    def block(bounds: tuple[int, int]) -> None:  # each block fills its own slices
        a, b = bounds
        pred, d = _reproject_block(scene, xyz, track[a:b], view[a:b])
        err[a:b] = errors(pred, observed[a:b])
        if depth is not None:
            depth[a:b] = d
        elif behind is not None and cheirality is not None and cheirality.front is not None:
            behind[a:b] = cheirality.behind(d, track[a:b], view[a:b], cheirality.front)

    # a block per core, of at least 65536 observations (no more than BLOCK)
    size = per_core(m, 1 << 16, BLOCK)
    on_threads(block, [(a, min(a + size, m)) for a in range(0, m, size)])
    if depth is not None and behind is not None and cheirality is not None:
        ok = np.isfinite(depth) & cheirality.pinhole[view]
        front = -1.0 if np.sign(depth[ok]).sum() < 0 else 1.0
        for a in range(0, m, BLOCK):
            b = min(a + BLOCK, m)
            behind[a:b] = cheirality.behind(depth[a:b], track[a:b], view[a:b], front)
    return err, behind


def _compiled_models(scene: Scene, m: int, jit: bool | None = None,
                     ) -> camera_models.Packed | None:
    """The packed camera models where ``m`` observations go to the compiled kernels: the
    work pays and every view's model is written out there."""
    if not dispatch.use_compiled("camera_models", m, jit):
        return None
    return packed_models(scene)


def _reproject_block(
    scene: Scene, xyz: F64, track: NDArray[np.int64], view: NDArray[np.int64]
) -> tuple[F64, F64]:
    x = xyz[track]
    numpy_models = _numpy_models(scene)
    if numpy_models is not None:
        assert scene.cam_from_world is not None
        pred, _, z = project_packed(numpy_models, view, x, jacobian=False)
        return pred, z
    if scene.cam_from_world is not None and scene.camera_models is not None:
        from lcfact.kernels import pycolmap

        xc = affine_apply(scene.cam_from_world, view, x)
        pred = np.empty((len(track), 2))
        for first, mask in _model_groups(scene, view):
            pred[mask] = pycolmap.project(scene.camera_models[first], xc[mask])
        depth: F64 = xc[:, 2]
        return pred, depth
    return project_linear(scene.cameras, view, x)
