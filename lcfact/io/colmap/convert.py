"""A COLMAP model built from a scene alone: how a converted input is written as COLMAP."""

from __future__ import annotations

import numpy as np

from lcfact.errors import LcfactError
from lcfact.geometry import camera_models
from lcfact.geometry.rotations import quaternion_from_rotation
from lcfact.io.colmap.parse import ColmapModel
from lcfact.scene import Scene
from lcfact.types import F64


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
