"""``lcfact info``: what an input holds, without factorizing or triangulating it.

:func:`build_info` gives an :class:`Info`, :func:`models_info` the :class:`ModelsInfo` of a
folder holding several COLMAP models; both are frozen, with a ``to_json()`` giving the
``lcfact.info/1`` document. Rendering for people lives in :mod:`lcfact.reports.render`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from lcfact.conventions import INFO_SCHEMA, VERSION
from lcfact.geometry.factorize import class_counts, classify
from lcfact.reports.conversion import Conversion
from lcfact.scene import CameraModel, Scene

SCHEMA = INFO_SCHEMA

JSON = dict[str, Any]


@dataclass(frozen=True)
class CameraClasses:
    """Cameras in total and by class."""

    total: int
    pinhole: int
    affine: int
    general: int
    invalid: int

    def items(self) -> tuple[tuple[str, int], ...]:
        """(class, count) by class, without the total."""
        return (("pinhole", self.pinhole), ("affine", self.affine), ("general", self.general),
                ("invalid", self.invalid))

    def to_json(self) -> JSON:
        return {"total": self.total, **dict(self.items())}


@dataclass(frozen=True)
class TrackLength:
    """How many tracks have ``views`` views."""

    views: int
    tracks: int

    def to_json(self) -> JSON:
        return {"views": self.views, "tracks": self.tracks}


@dataclass(frozen=True)
class CameraModelUse:
    """A COLMAP camera and how many images use it."""

    camera_id: int
    model: str
    width: int
    height: int
    params: tuple[float, ...]
    images: int

    def to_json(self) -> JSON:
        return {"camera_id": self.camera_id, "model": self.model, "width": self.width,
                "height": self.height, "params": list(self.params), "images": self.images}


@dataclass(frozen=True)
class Info:
    """What one input holds.

    Attributes
    ----------
    path, format : str
        The input.
    cameras : CameraClasses
    images, tracks, observations : int
    points : bool
        Whether the input has 3D points of its own.
    track_lengths : tuple of TrackLength
        Only the lengths some track has, shortest first.
    mean_track_length : float or None
        None without tracks.
    camera_models : tuple of CameraModelUse
        COLMAP inputs only, by camera id.
    rig_frame_files : tuple of str
        The COLMAP rig and frame files kept as they are.
    conversion : Conversion or None
        The variant, notes and unreconstructed images of a converted format.
    """

    path: str
    format: str
    cameras: CameraClasses
    images: int
    tracks: int
    observations: int
    points: bool
    track_lengths: tuple[TrackLength, ...]
    mean_track_length: float | None
    camera_models: tuple[CameraModelUse, ...]
    rig_frame_files: tuple[str, ...]
    conversion: Conversion | None = None

    SCHEMA: ClassVar[str] = SCHEMA

    def to_json(self) -> JSON:
        """The ``lcfact.info/1`` document."""
        conversion = {} if self.conversion is None else self.conversion.input_json()
        return {
            "schema": self.SCHEMA,
            "lcfact_version": VERSION,
            "input": {"path": self.path, "format": self.format, **conversion},
            "cameras": self.cameras.to_json(),
            "images": self.images,
            "tracks": self.tracks,
            "observations": self.observations,
            "points": self.points,
            "track_lengths": [e.to_json() for e in self.track_lengths],
            "mean_track_length": self.mean_track_length,
            "camera_models": [m.to_json() for m in self.camera_models],
            "rig_frame_files": list(self.rig_frame_files),
        }


@dataclass(frozen=True)
class UnreadableModel:
    """One of several models that cannot be read: its folder and the reader's error."""

    path: str
    error: str

    def to_json(self) -> JSON:
        return {"input": {"path": self.path, "format": "colmap"}, "error": self.error}


@dataclass(frozen=True)
class ModelsInfo:
    """The info of a folder holding several COLMAP models: one :class:`Info` per model, or
    an :class:`UnreadableModel` for a damaged or incomplete one."""

    path: str
    models: tuple[Info | UnreadableModel, ...]

    SCHEMA: ClassVar[str] = SCHEMA

    def to_json(self) -> JSON:
        return {"schema": self.SCHEMA, "lcfact_version": VERSION,
                "input": {"path": self.path, "format": "colmap"},
                "models": [m.to_json() for m in self.models]}


def build_info(scene: Scene) -> Info:
    """Format, camera classes, images, tracks, observations, track lengths, camera models."""
    kind, _ = classify(scene.cameras)
    lengths = scene.by_track.sizes
    histogram = np.bincount(lengths) if len(lengths) else np.zeros(0, dtype=np.int64)
    models: tuple[CameraModelUse, ...] = ()
    if scene.camera_models is not None:
        images: dict[int, int] = {}
        first: dict[int, CameraModel] = {}
        for camera in scene.camera_models:
            first.setdefault(camera.camera_id, camera)
            images[camera.camera_id] = images.get(camera.camera_id, 0) + 1
        models = tuple(CameraModelUse(k, first[k].model, first[k].width, first[k].height,
                                      tuple(first[k].params), images[k])
                       for k in sorted(first))
    extra = getattr(scene.source, "passthrough", None)

    return Info(
        path=scene.path,
        format=scene.format,
        cameras=CameraClasses(total=len(scene.cameras), **class_counts(kind)),
        images=len(scene.cameras),
        tracks=scene.num_tracks,
        observations=scene.num_observations,
        points=scene.points is not None,
        track_lengths=tuple(TrackLength(n, int(c)) for n, c in enumerate(histogram) if c),
        mean_track_length=float(lengths.mean()) if len(lengths) else None,
        camera_models=models,
        rig_frame_files=tuple(sorted(extra)) if extra else (),
        conversion=Conversion.of(scene.source),
    )


def models_info(path: str, models: Sequence[Info | UnreadableModel]) -> ModelsInfo:
    """The info of the folder ``path`` holding several COLMAP models."""
    return ModelsInfo(path, tuple(models))
