"""The one array-backed type every reader returns."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lcfact.types import F64, I64


@dataclass(frozen=True)
class CameraModel:
    """A COLMAP camera model of one view, kept to undistort and reproject observations.

    Attributes
    ----------
    model : str
        COLMAP model name, e.g. ``"SIMPLE_RADIAL"``.
    width, height : int
        Image size in pixels.
    params : tuple of float
        The model's parameters in COLMAP order.
    camera_id : int
        COLMAP camera id.
    """

    model: str
    width: int
    height: int
    params: tuple[float, ...]
    camera_id: int


@dataclass(frozen=True)
class Source:
    """Where a scene was read from; each format that can be written back subclasses it.

    Attributes
    ----------
    path : Path
        The folder or file read.
    """

    path: Path


@dataclass(frozen=True)
class Groups:
    """Observations grouped CSR-style (by track or by view).

    Attributes
    ----------
    order : ndarray of int, shape (M,), or None
        The permutation that sorts the observations by group (stable); None where they are
        sorted already (every reader writes them grouped by track).
    offsets : ndarray of int, shape (G + 1,)
        Group g is ``order[offsets[g]:offsets[g + 1]]`` (or that range itself).
    """

    order: I64 | None
    offsets: I64

    @classmethod
    def of(cls, key: I64, count: int) -> Groups:
        """Group the entries of ``key`` (values in 0..count-1)."""
        order = None if is_sorted(key) else np.argsort(key, kind="stable")
        sorted_key = key if order is None else key[order]
        return cls(order, np.searchsorted(sorted_key, np.arange(count + 1)))

    def sort(self, a: NDArray[Any]) -> NDArray[Any]:
        """``a`` (M, ...) in group order."""
        return a if self.order is None else a[self.order]

    def members(self, g: int) -> I64:
        """The observations of group ``g`` (indices into the scene's arrays)."""
        a, b = int(self.offsets[g]), int(self.offsets[g + 1])
        out: I64 = np.arange(a, b) if self.order is None else self.order[a:b]
        return out

    @property
    def sizes(self) -> I64:
        """Observations per group, shape (G,)."""
        out: I64 = np.diff(self.offsets)
        return out


def is_sorted(a: I64, block: int = 1 << 20) -> bool:
    """Whether ``a`` is non-decreasing, checked in blocks (no full-size temporaries)."""
    return all(bool((np.diff(a[k:k + block + 1]) >= 0).all()) for k in range(0, len(a), block))


@dataclass(frozen=True)
class Scene:
    """Cameras, tracks and original points of a multi-view data set.

    Attributes
    ----------
    cameras : ndarray, shape (N, 3, 4)
        Camera matrices, in the input's order.
    names : tuple of str
        One name per camera.
    format : str
        Reader that produced the scene (one of ``conventions.INPUT_FORMATS``).
    path : str
        The input as given.
    obs_track, obs_view : ndarray of int, shape (M,)
        For each observation, its track (index into ``points``) and its view (camera index).
    obs_xy : ndarray, shape (M, 2)
        Observed pixel coordinates: in the input's pixel frame for the formats read natively
        (never shifted), in COLMAP's for the converted ones (docs/conventions.md §9, §11).
    points : ndarray, shape (T, 3), optional
        The input's own 3D points, one per track (NaN rows where a track has none).
    point_ids : ndarray of int, shape (T,)
        Track ids as in the input (COLMAP point3D ids; VGG row numbers).
    point_errors : ndarray, shape (T,), optional
        COLMAP's stored per-point mean reprojection error (``ERROR``).
    camera_models : tuple of CameraModel, optional
        One per camera, for inputs with intrinsics and distortion (COLMAP and the converted
        formats).
    cam_from_world : ndarray, shape (N, 3, 4), optional
        ``[R | t]`` of each view, with ``cameras = K @ cam_from_world`` (COLMAP and the
        converted formats).
    source : Source, optional
        Where the scene was read from, as a writer of the input's format needs it back
        (a COLMAP model's folder, encoding, rig and frame files, colours).
    """

    cameras: F64
    names: tuple[str, ...]
    format: str
    path: str
    obs_track: I64 = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    obs_view: I64 = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    obs_xy: F64 = field(default_factory=lambda: np.zeros((0, 2)))
    points: F64 | None = None
    point_ids: I64 = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    point_errors: F64 | None = None
    camera_models: tuple[CameraModel, ...] | None = None
    cam_from_world: F64 | None = None
    source: Source | None = None

    @property
    def num_tracks(self) -> int:
        """Number of tracks T."""
        return len(self.point_ids)

    @property
    def num_observations(self) -> int:
        """Number of observations M."""
        return len(self.obs_track)

    @cached_property
    def by_track(self) -> Groups:
        """The observations grouped by track (computed once, on first use)."""
        return Groups.of(self.obs_track, self.num_tracks)

    @cached_property
    def cameras_of_views(self) -> tuple[I64, I64]:
        """The COLMAP cameras the views use: the first view of each camera (C,), in order
        of camera id, and each view's camera index 0..C-1 (V,) (computed once)."""
        if self.camera_models is None:
            n = len(self.cameras)
            return np.arange(n), np.arange(n)
        ids = np.array([cm.camera_id for cm in self.camera_models], dtype=np.int64)
        _, first, index = np.unique(ids, return_index=True, return_inverse=True)
        return first.astype(np.int64), index.astype(np.int64).ravel()

    @cached_property
    def by_view(self) -> Groups:
        """The observations grouped by view (computed once, on first use)."""
        return Groups.of(self.obs_view, len(self.cameras))
