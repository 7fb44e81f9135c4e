"""COLMAP's point filtering on a scene's points, vectorized over observations and tracks.

The rules and their order are those of COLMAP's ``ObservationManager`` (``src/colmap/sfm/
observation_manager.cc``): ``FilterAllPoints3D(max_reproj_error, min_tri_angle)``, that is
``FilterPoints3DWithLargeReprojectionError`` then ``FilterPoints3DWithSmallTriangulationAngle``,
then ``FilterPoints3DWithShortTracks(min_track_length)``. docs/conventions.md §12.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lcfact.kernels.angles import triangulation_angles
from lcfact.kernels.observations import BLOCK, reproject
from lcfact.scene import Scene
from lcfact.types import F64, I64

MIN_DEPTH = float(np.finfo(np.float64).eps)
"""COLMAP's camera models project nothing with camera-frame z below this (``ImgFromCam``)."""


@dataclass(frozen=True)
class Thresholds:
    """The three rules' thresholds (COLMAP's ``point_filtering`` defaults)."""

    max_reproj_error: float = 4.0
    min_tri_angle: float = 1.5
    min_track_length: int = 2


@dataclass(frozen=True)
class Filtered:
    """What the rules keep of a scene's tracks.

    Attributes
    ----------
    keep_observation : ndarray of bool, shape (M,)
        Observations kept (in kept points).
    keep_point : ndarray of bool, shape (T,)
    error : ndarray, shape (T,)
        Each kept point's mean reprojection error over its kept observations (COLMAP's
        ``error_sum / track.Length()``); NaN for deleted points.
    angle : ndarray, shape (T,)
        Largest triangulation angle (radians) over the observations that passed the error
        rule; NaN for points deleted before the angle rule.
    removed_observations_error : int
        Observations unlinked by the error rule, their points surviving it (negative depth
        included: COLMAP's error is then infinite).
    removed_observations_depth : int
        Of these, those at negative depth (camera-frame z < machine epsilon).
    deleted_points_error, deleted_points_angle, deleted_points_short : int
        Points deleted by each rule: the error rule (fewer than 2 observations would be left,
        or a track shorter than 2), the angle rule, the track-length rule.
    deleted_observations : int
        Observations of deleted points.
    """

    keep_observation: NDArray[np.bool_]
    keep_point: NDArray[np.bool_]
    error: F64
    angle: F64
    removed_observations_error: int
    removed_observations_depth: int
    deleted_points_error: int
    deleted_points_angle: int
    deleted_points_short: int
    deleted_observations: int


def squared_errors(scene: Scene, xyz: F64) -> tuple[F64, NDArray[np.bool_]]:
    """Squared reprojection error of every observation through its camera model, as COLMAP's
    ``CalculateSquaredReprojectionError``, and whether the point is at negative depth.

    Returns
    -------
    squared : ndarray, shape (M,)
        ``inf`` where COLMAP's is ``DBL_MAX``: the model projects nothing (z < eps) or the
        point is not finite.
    behind : ndarray of bool, shape (M,)
    """
    m = scene.num_observations
    squared = np.empty(m)
    behind = np.zeros(m, dtype=bool)
    for a in range(0, m, BLOCK):
        b = min(a + BLOCK, m)
        pred, depth = reproject(scene, xyz, scene.obs_track[a:b], scene.obs_view[a:b])
        d = pred - scene.obs_xy[a:b]
        with np.errstate(over="ignore", invalid="ignore"):
            s = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]
        if scene.cam_from_world is not None:
            behind[a:b] = ~(depth >= MIN_DEPTH)
        squared[a:b] = np.where(np.isfinite(s) & ~behind[a:b], s, np.inf)
    return squared, behind


def filter_points(scene: Scene, xyz: F64, thresholds: Thresholds, centre: F64,
                  direction: F64) -> Filtered:
    """Apply COLMAP's three rules to the tracks of ``scene`` with points ``xyz``.

    Parameters
    ----------
    scene : Scene
    xyz : ndarray, shape (T, 3)
        The points filtered (the input's own, or re-triangulated ones).
    thresholds : Thresholds
        Pixels, degrees, observations.
    centre, direction : ndarray, shape (V, 3)
        Each view's projection centre (NaN rows for parallel views) and each parallel view's
        projection direction (:func:`lcfact.geometry.angles.view_rays`).
    """
    t = scene.num_tracks
    track = scene.obs_track
    squared, behind = squared_errors(scene, xyz)
    # rule 1, FilterPoints3DWithLargeReprojectionError: `squared_error > max_squared_error`
    # filters an observation (DBL_MAX, here inf, always does); a point keeping fewer than 2
    # observations is deleted whole
    with np.errstate(over="ignore"):  # a huge threshold squares to inf, as in C++
        max_squared = np.float64(thresholds.max_reproj_error) * thresholds.max_reproj_error
    bad = ~(squared <= max_squared)
    length = scene.by_track.sizes
    n_bad = np.bincount(track, bad, minlength=t).astype(np.int64)
    # a track without observations is no COLMAP point (--robust empties those without
    # consensus): not kept, and not counted by any rule
    empty = length == 0
    delete1 = ~empty & ((length < 2) | (n_bad >= length - 1))
    keep = ~bad & ~delete1[track]
    with np.errstate(invalid="ignore"):
        good_error = np.where(keep, np.sqrt(np.where(keep, squared, 0.0)), 0.0)
    kept_length = np.bincount(track, keep, minlength=t).astype(np.int64)
    # rule 2, FilterPoints3DWithSmallTriangulationAngle: over the observations left, keep a
    # point if some pair's angle >= min_tri_angle (degrees -> radians as COLMAP's DegToRad)
    angle = _kept_angles(scene, xyz, keep, kept_length, centre, direction)
    min_rad = thresholds.min_tri_angle * np.pi / 180.0
    alive = ~delete1 & ~empty
    delete2 = alive & ~(angle >= min_rad)
    # rule 3, FilterPoints3DWithShortTracks: `track.Length() < min_track_length`
    delete3 = alive & ~delete2 & (kept_length < thresholds.min_track_length)
    keep_point = alive & ~delete2 & ~delete3
    keep &= keep_point[track]
    with np.errstate(invalid="ignore", divide="ignore"):
        error = np.where(keep_point, np.bincount(track, good_error, minlength=t) / kept_length,
                         np.nan)
    removed = bad & alive[track]
    return Filtered(
        keep_observation=keep,
        keep_point=keep_point,
        error=error,
        angle=np.where(alive, angle, np.nan),
        removed_observations_error=int(removed.sum()),
        removed_observations_depth=int((removed & behind).sum()),
        deleted_points_error=int(delete1.sum()),
        deleted_points_angle=int(delete2.sum()),
        deleted_points_short=int(delete3.sum()),
        deleted_observations=int((~keep).sum() - removed.sum()),
    )


def _kept_angles(scene: Scene, xyz: F64, keep: NDArray[np.bool_], kept_length: I64,
                 centre: F64, direction: F64) -> F64:
    """Largest triangulation angle of each track over its observations ``keep`` (M,), of
    which track t has ``kept_length[t]``."""
    groups = scene.by_track
    view = groups.sort(scene.obs_view)[groups.sort(keep)]
    offsets = np.concatenate([[0], np.cumsum(kept_length)]).astype(np.int64)
    return triangulation_angles(xyz, offsets, view, centre, direction)
