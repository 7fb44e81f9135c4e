"""COLMAP models built from a scene alone (how a converted input is written as COLMAP), and
models with tracks removed (what ``lcfact filter`` writes)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from lcfact.errors import LcfactError
from lcfact.geometry import camera_models
from lcfact.geometry.rotations import quaternion_from_rotation
from lcfact.io.colmap.parse import ColmapModel, ColmapSource
from lcfact.io.colmap.stream import index_of
from lcfact.io.converted import ConvertedSource
from lcfact.scene import Scene
from lcfact.types import F64


def model_of(scene: Scene) -> ColmapModel:
    """The whole COLMAP model a scene stands for: a COLMAP input's own (every keypoint, rigs
    and frames), or the model built from a converted input's scene."""
    if isinstance(scene.source, ColmapSource):
        return scene.source.model()
    if isinstance(scene.source, ConvertedSource):
        return model_from_scene(scene, scene.source.point_rgb)
    raise LcfactError(f"{scene.path}: a {scene.format} input has no COLMAP model (camera "
                      "models and poses)")


def model_from_scene(scene: Scene, point_rgb: np.ndarray | None = None) -> ColmapModel:
    """The COLMAP model of ``scene``: its camera models, poses, observations and points.

    Image ids are 1..N in the scene's order; each image's keypoints are its observations,
    in the scene's order (each keypoint belongs to one track); point ids are the scene's.

    Parameters
    ----------
    scene : Scene
        With ``camera_models`` and ``cam_from_world`` (N, 3, 4) in COLMAP's conventions, as
        every converting reader gives.
    point_rgb : ndarray of uint8, shape (T, 3), optional

    Raises
    ------
    LcfactError
        For a scene without camera models or poses (a camera list, VGG).
    """
    if scene.camera_models is None or scene.cam_from_world is None:
        raise LcfactError(f"{scene.path}: no camera models and poses to write a COLMAP model")
    n, t = len(scene.cameras), scene.num_tracks
    first, _ = scene.cameras_of_views
    cams = [scene.camera_models[int(i)] for i in first]
    image_id = np.arange(1, n + 1, dtype=np.int64)
    by_view, by_track = scene.by_view, scene.by_track
    order = np.arange(scene.num_observations) if by_view.order is None else by_view.order
    # keypoint index of each observation within its image
    p2d_idx = np.empty(scene.num_observations, dtype=np.int64)
    p2d_idx[order] = np.arange(scene.num_observations) - np.repeat(by_view.offsets[:-1],
                                                                   by_view.sizes)
    track_obs = np.arange(scene.num_observations) if by_track.order is None else by_track.order
    rgb = np.zeros((t, 3), np.uint8) if point_rgb is None else np.asarray(point_rgb, np.uint8)
    xyz: F64 = (np.full((t, 3), np.nan) if scene.points is None else scene.points)
    return ColmapModel(
        camera_id=np.array([c.camera_id for c in cams], dtype=np.int64),
        camera_model=np.array([_model_id(c.model) for c in cams], dtype=np.int64),
        camera_width=np.array([c.width for c in cams], dtype=np.int64),
        camera_height=np.array([c.height for c in cams], dtype=np.int64),
        camera_params=tuple(np.array(c.params, dtype=np.float64) for c in cams),
        image_id=image_id,
        image_camera_id=np.array([c.camera_id for c in scene.camera_models], dtype=np.int64),
        image_qvec=quaternion_from_rotation(scene.cam_from_world[:, :, :3]),
        image_tvec=np.ascontiguousarray(scene.cam_from_world[:, :, 3]),
        image_name=scene.names,
        p2d_offsets=by_view.offsets.astype(np.int64),
        p2d_xy=np.ascontiguousarray(scene.obs_xy[order]),
        p2d_point_id=scene.point_ids[scene.obs_track[order]],
        point_id=scene.point_ids,
        point_xyz=xyz,
        point_rgb=rgb,
        point_error=np.zeros(t),
        track_offsets=by_track.offsets.astype(np.int64),
        track_image_id=image_id[scene.obs_view[track_obs]],
        track_p2d_idx=p2d_idx[track_obs],
        passthrough={},
        binary=True,
    )


def _model_id(name: str) -> int:
    info = camera_models.model_by_name(name)
    assert info is not None, name  # readers only name COLMAP's models
    return info.model_id


def filtered_model(model: ColmapModel, keep_element: NDArray[np.bool_],
                   keep_point: NDArray[np.bool_]) -> ColmapModel:
    """``model`` without the track elements and points not kept, consistently: the keypoint of
    every removed element (so every keypoint of a deleted point) is unlinked (point3D id -1,
    the keypoint itself stays); cameras, images, poses, keypoints, rigs and frames are kept.

    Parameters
    ----------
    model : ColmapModel
    keep_element : ndarray of bool, shape (L,)
        Track elements kept, in the model's order (False for every element of a point not
        kept).
    keep_point : ndarray of bool, shape (T,)
    """
    t = len(model.point_id)
    point_of_element = np.repeat(np.arange(t), np.diff(model.track_offsets))
    if (keep_element & ~keep_point[point_of_element]).any():
        raise ValueError("a kept track element belongs to a deleted point")
    image = index_of(model.image_id, model.track_image_id)
    keypoint = model.p2d_offsets[image] + model.track_p2d_idx
    p2d_point_id = model.p2d_point_id.copy()
    p2d_point_id[keypoint[~keep_element]] = -1
    lengths = np.bincount(point_of_element, keep_element, minlength=t).astype(np.int64)
    return replace(
        model,
        p2d_point_id=p2d_point_id,
        point_id=model.point_id[keep_point],
        point_xyz=model.point_xyz[keep_point],
        point_rgb=model.point_rgb[keep_point],
        point_error=model.point_error[keep_point],
        track_offsets=np.concatenate([[0], np.cumsum(lengths[keep_point])]).astype(np.int64),
        track_image_id=model.track_image_id[keep_element],
        track_p2d_idx=model.track_p2d_idx[keep_element],
    )


def scene_order(model: ColmapModel, scene: Scene) -> tuple[NDArray[np.int64],
                                                         NDArray[np.int64]]:
    """Where ``model``'s points and track elements are in ``scene``.

    ``scene`` was read from ``model`` (or ``model`` built from it): the same points, each
    track's observations in the same order; the point order may differ (a binary file
    streamed in file order, a model sorted by id).

    Returns
    -------
    track : ndarray of int, shape (T,)
        The scene track of each model point.
    observation : ndarray of int, shape (L,)
        The scene observation of each model track element.

    Raises
    ------
    LcfactError
        Where the two do not hold the same tracks.
    """
    lengths = np.diff(model.track_offsets)
    groups = scene.by_track
    same = len(scene.point_ids) == len(model.point_id)
    track = np.arange(len(model.point_id))
    if same and not np.array_equal(scene.point_ids, model.point_id):
        by_id = np.argsort(scene.point_ids, kind="stable")
        track = by_id[np.minimum(np.searchsorted(scene.point_ids[by_id], model.point_id),
                                 len(by_id) - 1)]
        same = bool(np.array_equal(scene.point_ids[track], model.point_id))
    if not same or not np.array_equal(groups.sizes[track], lengths):
        raise LcfactError(f"{scene.path}: the model's tracks are not the scene's")
    starts = groups.offsets[track]
    first = np.cumsum(lengths) - lengths
    pos = np.arange(int(lengths.sum()), dtype=np.int64) + np.repeat(starts - first, lengths)
    observation: NDArray[np.int64] = pos if groups.order is None else groups.order[pos]
    return track, observation


def kept_model(model: ColmapModel, scene: Scene, keep_observation: NDArray[np.bool_],
               keep_point: NDArray[np.bool_]) -> tuple[ColmapModel, NDArray[np.int64]]:
    """``model`` with only the scene's observations and points kept (:func:`filtered_model`).

    Parameters
    ----------
    model : ColmapModel
        The model ``scene`` was read from or built from (:func:`model_of`).
    scene : Scene
    keep_observation : ndarray of bool, shape (M,)
        In the scene's order; the observations of points not kept are dropped too.
    keep_point : ndarray of bool, shape (T,)

    Returns
    -------
    model : ColmapModel
    track : ndarray of int, shape (T',)
        The scene track of each point of the returned model.
    """
    track, observation = scene_order(model, scene)
    keep = keep_point[track]
    out = filtered_model(model, keep_observation[observation] & keep[
        np.repeat(np.arange(len(track)), np.diff(model.track_offsets))], keep)
    return out, track[keep]
