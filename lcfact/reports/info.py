"""``lcfact info``: what an input holds, without factorizing or triangulating it.

What ``colmap model_analyzer`` prints (cameras, rigs, frames, registered frames, images,
registered images, points, observations, mean track length, mean observations per image,
mean reprojection error), and more: the cameras with and without images, the LC classes of
the images' projections, the track-length and observations-per-image histograms, and whether
the stored per-point errors are current. :func:`build_info` gives an :class:`Info`,
:func:`models_info` the :class:`ModelsInfo` of a folder holding several COLMAP models; both are
frozen, with a ``to_json()`` giving the ``lcfact.info/2`` document. Rendering for people lives
in :mod:`lcfact.reports.render`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from lcfact.conventions import INFO_SCHEMA, MODELS_INFO_SCHEMA, VERSION
from lcfact.geometry.factorize import class_counts, classify
from lcfact.reports.conversion import Conversion
from lcfact.reports.triangulation import (
    ClassCounts,
    StoredErrorCurrency,
    stored_error_currency,
)
from lcfact.scene import Scene

SCHEMA = INFO_SCHEMA

JSON = dict[str, Any]

OBSERVATION_BINS = (0, 1, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000, 20000, 50000)
"""Lower edges of the observations-per-image histogram's bins (the last is open)."""


@dataclass(frozen=True)
class TrackLength:
    """How many points have a track of ``length`` observations."""

    length: int
    points: int

    def to_json(self) -> JSON:
        return {"length": self.length, "points": self.points}


@dataclass(frozen=True)
class ObservationBin:
    """How many images have from ``low`` to ``high`` observations (``high`` None: open)."""

    low: int
    high: int | None
    images: int

    def label(self) -> str:
        if self.high == self.low:
            return str(self.low)
        return f"{self.low}+" if self.high is None else f"{self.low}-{self.high}"

    def to_json(self) -> JSON:
        return {"min": self.low, "max": self.high, "images": self.images}


@dataclass(frozen=True)
class CameraUse:
    """A COLMAP camera (intrinsics) and how many images use it."""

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
class RigsFrames:
    """COLMAP's rigs and frames: from the ``rigs``/``frames`` files, or COLMAP's default
    without them (one rig per camera, one frame per image)."""

    rigs: int
    frames: int
    registered_frames: int


@dataclass(frozen=True)
class Info:
    """What one input holds.

    Attributes
    ----------
    path, format : str
        The input.
    cameras : int
        COLMAP cameras (intrinsics), used by an image or not; for the formats without
        intrinsics (VGG, camera lists, factors), one per image.
    cameras_with_images : int
    rigs_frames : RigsFrames or None
        COLMAP and converted inputs.
    images, registered_images : int
        Every image the input names, and those with a camera and pose.
    classes : ClassCounts
        The registered images by the LC class of their 3x4 projection.
    points, observations : int
        3D points (each with its track) and their observations.
    point_coordinates : bool
        Whether the input stores its points' coordinates (a VGG set may have tracks only).
    track_lengths : tuple of TrackLength
        Only the lengths some point's track has, shortest first.
    observations_per_image : tuple of ObservationBin
        The registered images by their observations, in the bins of
        :data:`OBSERVATION_BINS` that hold some image.
    mean_track_length, mean_observations_per_image : float
        Observations per point, and per registered image (0 without any, as pycolmap).
    stored_error : StoredErrorCurrency or None
        COLMAP's stored per-point errors (``ERROR``), their mean (COLMAP's mean
        reprojection error) and whether they are current.
    camera_uses : tuple of CameraUse
        COLMAP and converted inputs: every camera, by id.
    rig_frame_files : tuple of str
        The COLMAP rig and frame files kept as they are.
    conversion : Conversion or None
        The variant, notes and unreconstructed images of a converted format.
    """

    path: str
    format: str
    cameras: int
    cameras_with_images: int
    rigs_frames: RigsFrames | None
    images: int
    registered_images: int
    classes: ClassCounts
    points: int
    observations: int
    point_coordinates: bool
    track_lengths: tuple[TrackLength, ...]
    observations_per_image: tuple[ObservationBin, ...]
    mean_track_length: float
    mean_observations_per_image: float
    stored_error: StoredErrorCurrency | None
    camera_uses: tuple[CameraUse, ...]
    rig_frame_files: tuple[str, ...]
    conversion: Conversion | None = None

    SCHEMA: ClassVar[str] = SCHEMA

    @property
    def mean_reprojection_error(self) -> float | None:
        """COLMAP's: the mean of the stored per-point errors (0 for a COLMAP model without
        points, as pycolmap's ``compute_mean_reprojection_error``; None without them)."""
        if self.stored_error is None:
            return 0.0 if self.format == "colmap" and not self.points else None
        return self.stored_error.mean

    def to_json(self) -> JSON:
        """The ``lcfact.info/2`` document."""
        conversion = {} if self.conversion is None else self.conversion.input_json()
        rf = self.rigs_frames
        return {
            "schema": self.SCHEMA,
            "lcfact_version": VERSION,
            "input": {"path": self.path, "format": self.format, **conversion},
            "cameras": self.cameras,
            "cameras_with_images": self.cameras_with_images,
            "cameras_without_images": self.cameras - self.cameras_with_images,
            "rigs": None if rf is None else rf.rigs,
            "frames": None if rf is None else rf.frames,
            "registered_frames": None if rf is None else rf.registered_frames,
            "images": self.images,
            "registered_images": self.registered_images,
            "classes": self.classes.to_json(),
            "points": self.points,
            "point_coordinates": self.point_coordinates,
            "observations": self.observations,
            "mean_track_length": self.mean_track_length,
            "mean_observations_per_image": self.mean_observations_per_image,
            "mean_reprojection_error": self.mean_reprojection_error,
            "stored_error": None if self.stored_error is None else self.stored_error.to_json(),
            "track_lengths": [e.to_json() for e in self.track_lengths],
            "observations_per_image": [b.to_json() for b in self.observations_per_image],
            "camera_models": [m.to_json() for m in self.camera_uses],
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

    SCHEMA: ClassVar[str] = MODELS_INFO_SCHEMA

    def to_json(self) -> JSON:
        return {"schema": self.SCHEMA, "lcfact_version": VERSION,
                "input": {"path": self.path, "format": "colmap"},
                "models": [m.to_json() for m in self.models]}


def _record_count(name: str, data: bytes) -> int:
    """Records in a rigs/frames file (checked whole when the model was read)."""
    from lcfact.io.colmap.parse import rig_frame_rows

    return len(rig_frame_rows(Path(name), data))


def _cameras(scene: Scene) -> list[tuple[int, str, int, int, tuple[float, ...]]]:
    """Every camera of the input (id, model, width, height, params), by id: a COLMAP
    model's cameras file lists cameras no image uses, too."""
    from lcfact.geometry import camera_models
    from lcfact.io.colmap.parse import ColmapSource, _read_cameras_bin

    source = scene.source
    if isinstance(source, ColmapSource):
        if source.parsed is not None:
            m = source.parsed
            rows = [(int(m.camera_id[i]), int(m.camera_model[i]), int(m.camera_width[i]),
                     int(m.camera_height[i]), m.camera_params[i]) for i in range(len(m.camera_id))]
        else:  # a streamed binary model: its cameras file alone
            rows = [c[:5] for c in _read_cameras_bin(source.path / "cameras.bin")]
        out = []
        for cid, model_id, width, height, params in rows:
            info = camera_models.model_by_id(model_id)
            assert info is not None  # checked when reading
            out.append((cid, info.name, width, height, tuple(float(p) for p in params)))
        return sorted(out)
    first = {c.camera_id: c for c in reversed(scene.camera_models or ())}
    return [(k, first[k].model, first[k].width, first[k].height, tuple(first[k].params))
            for k in sorted(first)]


def _observation_bins(per_image: np.ndarray) -> tuple[ObservationBin, ...]:
    edges = np.asarray(OBSERVATION_BINS)
    counts = np.bincount(np.searchsorted(edges, per_image, side="right") - 1,
                         minlength=len(edges))
    out = []
    for k, n in enumerate(counts):
        if n:
            high = int(edges[k + 1]) - 1 if k + 1 < len(edges) else None
            out.append(ObservationBin(int(edges[k]), high, int(n)))
    return tuple(out)


def build_info(scene: Scene) -> Info:
    """Everything :class:`Info` holds, from a scene as its reader gave it.

    The stored errors' currency reprojects the input's own points through the full camera
    model (one pass over the observations, as ``triangulate`` does for its ``original``).
    """
    kind, _ = classify(scene.cameras)
    lengths = scene.by_track.sizes
    histogram = np.bincount(lengths) if len(lengths) else np.zeros(0, dtype=np.int64)
    registered = len(scene.cameras)
    per_image = np.bincount(scene.obs_view, minlength=registered)
    conversion = Conversion.of(scene.source)
    cameras: tuple[CameraUse, ...] = ()
    rigs_frames = None
    if scene.camera_models is not None:
        used = np.unique([c.camera_id for c in scene.camera_models], return_counts=True)
        images_of = dict(zip(used[0].tolist(), used[1].tolist(), strict=True))
        cameras = tuple(CameraUse(cid, model, w, h, params, images_of.get(cid, 0))
                        for cid, model, w, h, params in _cameras(scene))
    extra: dict[str, bytes] = getattr(scene.source, "passthrough", None) or {}
    if scene.camera_models is not None:
        counts = {name.split(".")[0]: _record_count(name, data) for name, data in extra.items()}
        frames = counts.get("frames", registered)
        rigs_frames = RigsFrames(counts.get("rigs", len(cameras)), frames, frames)
    stored = None
    if scene.point_errors is not None and scene.points is not None:
        from lcfact.kernels.observations import reprojection_errors

        original = reprojection_errors(scene, scene.points, scene.obs_xy)[0]
        stored = stored_error_currency(scene, original)
    unreconstructed = 0 if conversion is None else len(conversion.unreconstructed)
    return Info(
        path=scene.path,
        format=scene.format,
        cameras=len(cameras) if scene.camera_models is not None else registered,
        cameras_with_images=(sum(1 for c in cameras if c.images)
                             if scene.camera_models is not None else registered),
        rigs_frames=rigs_frames,
        images=registered + unreconstructed,
        registered_images=registered,
        classes=ClassCounts(**class_counts(kind)),
        points=scene.num_tracks,
        observations=scene.num_observations,
        point_coordinates=scene.points is not None,
        track_lengths=tuple(TrackLength(n, int(c)) for n, c in enumerate(histogram) if c),
        observations_per_image=_observation_bins(per_image) if registered else (),
        # no points, no images: 0, as pycolmap's compute_mean_track_length and
        # compute_mean_observations_per_reg_image
        mean_track_length=float(lengths.mean()) if len(lengths) else 0.0,
        mean_observations_per_image=(scene.num_observations / registered if registered
                                     else 0.0),
        stored_error=stored,
        camera_uses=cameras,
        rig_frame_files=tuple(sorted(extra)),
        conversion=conversion,
    )


def models_info(path: str, models: Sequence[Info | UnreadableModel]) -> ModelsInfo:
    """The info of the folder ``path`` holding several COLMAP models."""
    return ModelsInfo(path, tuple(models))
