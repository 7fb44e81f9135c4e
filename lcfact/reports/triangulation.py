"""The ``lcfact.triangulation/2`` report: counts, reprojection statistics, displacement, gates.

:func:`build_report` measures a triangulation and returns a :class:`Report`, a tree
of frozen dataclasses; :func:`evaluate_gates` checks the CI gates on it. Every part has a
``to_json()`` that gives its part of the JSON document (schema in the README); rendering for
people lives in :mod:`lcfact.reports.render`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from typing import Any, ClassVar, Generic, Literal, TypeVar

import numpy as np
from numpy.typing import NDArray

from lcfact import conventions
from lcfact.conventions import TRIANGULATION_SCHEMA, VERSION
from lcfact.geometry.factorize import Factorization, class_counts
from lcfact.geometry.linalg import on_threads
from lcfact.geometry.symmedian import DEGENERATE_COND, STATUSES
from lcfact.kernels.robust import Consensus
from lcfact.kernels.triangulate import Triangulation, track_mean
from lcfact.reports import quantiles
from lcfact.reports.conversion import Conversion
from lcfact.reports.filtering import FilterSummary
from lcfact.scene import Scene
from lcfact.types import F64
from lcfact.words import counted

SCHEMA = TRIANGULATION_SCHEMA
STORED_ERROR_TOL = 1e-6
"""COLMAP's stored per-point ERROR counts as current where it matches lcfact's to this (px),
or to the rounding of the file's numbers where they are written with fewer digits
(:func:`stored_error_tolerance`)."""
MAX_SHORT_DIGITS = 10
"""Numbers rounded to at most this many significant digits count as written short; beyond
it a double's own rounding hides the written precision, which counts as full."""

JSON = dict[str, Any]
"""A JSON object as :func:`lcfact.io.jsonio.dumps` writes it."""

PointSetName = Literal["original", "symmedian", "refined"]
"""The sets of points a report measures: the input's own, the symmedian and the refined."""

T = TypeVar("T")
U = TypeVar("U")


@dataclass(frozen=True)
class PointSets(Generic[T]):
    """One value per set of points: always the symmedian points', the others where they exist.

    Attributes
    ----------
    symmedian : T
    original : T or None
        None when the input has no 3D points (for the displacement: always None).
    refined : T or None
        None without ``--refine``.
    """

    symmedian: T
    original: T | None = None
    refined: T | None = None

    def items(self) -> Iterator[tuple[PointSetName, T]]:
        """The sets that exist, in the report's order: original, symmedian, refined."""
        if self.original is not None:
            yield "original", self.original
        yield "symmedian", self.symmedian
        if self.refined is not None:
            yield "refined", self.refined

    def map(self, f: Callable[[T], U]) -> PointSets[U]:
        """``f`` applied to the value of every set that exists."""
        return PointSets(symmedian=f(self.symmedian),
                         original=None if self.original is None else f(self.original),
                         refined=None if self.refined is None else f(self.refined))

    @property
    def final_name(self) -> PointSetName:
        """``"refined"`` if refined, else ``"symmedian"``: the points the gates check."""
        return "refined" if self.refined is not None else "symmedian"

    @property
    def final(self) -> T:
        """The refined points' value if refined, else the symmedian points'."""
        return self.refined if self.refined is not None else self.symmedian


# ----------------------------------------------------------------------------- statistics


@dataclass(frozen=True)
class ErrorStatistics:
    """Statistics of a set of reprojection errors (pixels); None throughout when ``n`` is 0.

    Attributes
    ----------
    mean, rms, median, p90, p99, max : float or None
    n : int
        Errors counted (the finite ones of the selected observations).
    """

    mean: float | None
    rms: float | None
    median: float | None
    p90: float | None
    p99: float | None
    max: float | None
    n: int

    def to_json(self) -> JSON:
        return {"mean": self.mean, "rms": self.rms, "median": self.median, "p90": self.p90,
                "p99": self.p99, "max": self.max, "n": self.n}


def error_statistics(e: F64, where: NDArray[np.bool_] | None = None) -> ErrorStatistics:
    """mean, rms, median, p90, p99, max and n of the finite entries of ``e`` (pixels).

    ``where`` (same shape) restricts them further. Exact, in bounded memory
    (:func:`lcfact.reports.quantiles.summary`).
    """
    s = quantiles.summary(e, where)
    if s is None:
        return ErrorStatistics(None, None, None, None, None, None, 0)
    return ErrorStatistics(mean=float(s["mean"]), rms=float(s["rms"]), median=float(s["p50"]),
                           p90=float(s["p90"]), p99=float(s["p99"]), max=float(s["max"]),
                           n=int(s["n"]))


def track_rms(track: NDArray[np.int64], e: F64, num_tracks: int) -> F64:
    """RMS error per track."""
    return np.sqrt(track_mean(track, e * e, num_tracks))


def error_sets(triangulation: Triangulation) -> PointSets[F64]:
    """The reprojection errors (M,) of each set of points of a triangulation."""
    return PointSets(symmedian=triangulation.error, original=triangulation.original_error,
                     refined=triangulation.refined_error)


# ----------------------------------------------------------------------------- the parts


@dataclass(frozen=True)
class TriangulationConventions:
    """The ``conventions`` header: what the numbers of the report mean.

    Attributes
    ----------
    pixel_origin : str
        The input format's pixel convention.
    degenerate_cond : float
        Condition number above which a track's projection lines count as parallel.
    error, front : str
        What an error is, and which side of a camera is its front.
    """

    pixel_origin: str
    degenerate_cond: float = DEGENERATE_COND
    error: str = ("Euclidean distance in pixels between each observed pixel and the point's "
                  "projection through the full camera model")
    front: str = ("camera-frame z > 0 (COLMAP); otherwise the side of each camera's principal "
                  "plane holding the majority of its points")

    def to_json(self) -> JSON:
        return {"pixel_origin": self.pixel_origin, "error": self.error,
                "degenerate_cond": self.degenerate_cond, "front": self.front}


@dataclass(frozen=True)
class ClassCounts:
    """Images by the LC class of their 3x4 projection, and (once factorized) those refused
    their factors (``refused`` None: not factorized, as ``info`` counts them)."""

    pinhole: int
    affine: int
    general: int
    invalid: int
    refused: int | None = None

    def items(self) -> tuple[tuple[str, int], ...]:
        """(class, count) in the documents' order."""
        out = (("pinhole", self.pinhole), ("affine", self.affine), ("general", self.general),
               ("invalid", self.invalid))
        return out if self.refused is None else (*out, ("refused", self.refused))

    def to_json(self) -> JSON:
        return dict(self.items())


@dataclass(frozen=True)
class StatusCounts:
    """Points by status (:data:`lcfact.geometry.symmedian.STATUSES`)."""

    ok: int
    too_few_views: int
    degenerate: int
    behind_camera: int
    no_consensus: int = 0
    robust: bool = False

    def items(self) -> tuple[tuple[str, int], ...]:
        """(status, count) in the order of ``STATUSES``; ``no_consensus`` with ``--robust``."""
        out = (("ok", self.ok), ("too_few_views", self.too_few_views),
               ("degenerate", self.degenerate), ("behind_camera", self.behind_camera))
        return out + ((("no_consensus", self.no_consensus),) if self.robust else ())

    def to_json(self) -> JSON:
        return dict(self.items())


ANGLE_LIMITS_DEG = (1.5, 5.0)
"""The angles (degrees) below which the report counts the share of points."""


@dataclass(frozen=True)
class AngleSummary:
    """Largest triangulation angles of the triangulated points (degrees).

    Attributes
    ----------
    points : int
        Triangulated points with an angle.
    median, p10 : float or None
    below : tuple of (float, float)
        (limit in degrees, share of the points below it) for :data:`ANGLE_LIMITS_DEG`.
    """

    points: int
    median: float | None
    p10: float | None
    below: tuple[tuple[float, float], ...]

    @classmethod
    def of(cls, angle_deg: F64) -> AngleSummary:
        a = angle_deg[np.isfinite(angle_deg)]
        if not len(a):
            return cls(0, None, None, tuple((lim, 0.0) for lim in ANGLE_LIMITS_DEG))
        median, p10 = quantiles.quantiles(a, (0.5, 0.1))
        return cls(len(a), float(median), float(p10),
                   tuple((lim, float(np.mean(a < lim))) for lim in ANGLE_LIMITS_DEG))

    def to_json(self) -> JSON:
        return {"definition": "largest angle between two rays of the track at its final "
                "point (COLMAP's CalculateTriangulationAngle), degrees",
                "points": self.points, "median_deg": self.median, "p10_deg": self.p10,
                **{f"share_below_{lim:g}_deg": share for lim, share in self.below}}


@dataclass(frozen=True)
class RobustSummary:
    """``--robust``: the inlier threshold and the outliers found, in total and per image.

    Attributes
    ----------
    threshold : float
        Pixels.
    observations, outliers, no_consensus : int
        Observations in, outliers removed, points without consensus.
    per_image : tuple of (int, str, int, int)
        (index, name, observations, outliers) of every image.
    """

    threshold: float
    observations: int
    outliers: int
    no_consensus: int
    per_image: tuple[tuple[int, str, int, int], ...]

    @classmethod
    def of(cls, scene: Scene, consensus: Consensus) -> RobustSummary:
        """``scene``: the whole input (before its outliers were removed)."""
        n = len(scene.cameras)
        obs = np.bincount(scene.obs_view, minlength=n)
        out = np.bincount(scene.obs_view, ~consensus.inlier, minlength=n)
        return cls(consensus.threshold, scene.num_observations, consensus.outliers,
                   int(consensus.no_consensus.sum()),
                   tuple((v, scene.names[v], int(obs[v]), int(out[v])) for v in range(n)))

    def to_json(self) -> JSON:
        return {"max_reproj_error_px": self.threshold, "observations": self.observations,
                "outliers": self.outliers, "inliers": self.observations - self.outliers,
                "no_consensus_points": self.no_consensus,
                "per_image": [{"index": i, "name": name, "observations": o, "outliers": k}
                              for i, name, o, k in self.per_image]}


@dataclass(frozen=True)
class Counts:
    """What was read and what triangulated.

    Attributes
    ----------
    classes : ClassCounts
    cameras : int
        The COLMAP cameras (intrinsics) the images use; one per image for the formats
        without intrinsics.
    images, points, observations : int
    observations_without_ray : int
        Observations in images without factors, or whose undistortion failed.
    triangulated, skipped : int
        Points re-triangulated (``ok``, ``behind_camera``) and not.
    status : StatusCounts
    """

    classes: ClassCounts
    cameras: int
    images: int
    points: int
    observations: int
    observations_without_ray: int
    triangulated: int
    skipped: int
    status: StatusCounts

    def to_json(self) -> JSON:
        return {"cameras": self.cameras, "classes": self.classes.to_json(),
                "images": self.images, "points": self.points,
                "observations": self.observations,
                "observations_without_ray": self.observations_without_ray,
                "triangulated": self.triangulated, "skipped": self.skipped,
                "status": self.status.to_json()}


@dataclass(frozen=True)
class SetReprojection:
    """The reprojection errors of one set of points.

    Attributes
    ----------
    statistics : ErrorStatistics
        Over the observations of triangulated points.
    colmap_mean : float or None
        COLMAP's convention: the mean over points of each point's mean track error.
    """

    statistics: ErrorStatistics
    colmap_mean: float | None


@dataclass(frozen=True)
class StoredErrorCurrency:
    """Whether COLMAP's stored per-point errors are those of its points, as lcfact measures.

    Attributes
    ----------
    points : int
        Points with both a stored and a measured error.
    current : int
        Those whose stored error is within ``tolerance_px`` of the measured one.
    tolerance_px : float
    max_abs_diff : float or None
    """

    points: int
    current: int
    tolerance_px: float
    max_abs_diff: float | None
    digits: int | None = None
    mean: float | None = None

    def to_json(self) -> JSON:
        return {"points": self.points, "current": self.current,
                "tolerance_px": self.tolerance_px, "digits": self.digits,
                "max_abs_diff": self.max_abs_diff, "mean": self.mean}

    def sentence(self) -> str:
        """The currency in words, for the human tables."""
        digits = ("" if self.digits is None
                  else f", as the file's {self.digits} significant digits allow")
        return (f"{self.current} of {self.points} current (within {self.tolerance_px:.3g} px"
                f"{digits}; max difference {_format(self.max_abs_diff, '.3g')} px)")


def _format(x: float | None, spec: str) -> str:
    return "-" if x is None else format(x, spec)


STORED_ERROR_CAP = 0.05
"""The largest tolerance a file's short numbers earn (px): 6 significant digits of a 2000 px
image give 0.02."""


def significant_digits(x: F64) -> int | None:
    """The fewest significant digits (at most :data:`MAX_SHORT_DIGITS`) to which every
    finite non-zero entry of ``x`` is a rounded decimal, or None (full precision).

    A text model written with ``%.6g`` gives 6; a binary model, or one written with 17
    digits, gives None.
    """
    a = np.abs(x[np.isfinite(x) & (x != 0)])
    if not len(a):
        return None
    # the fewest digits a sample needs first: full-precision numbers (binary models) are
    # told apart on it, and the whole array is checked from that count up only
    lowest = _digits(a[:: max(1, len(a) // 4096)], 1)
    return None if lowest is None else _digits(a, lowest)


def _digits(a: F64, lowest: int) -> int | None:
    exponent = np.floor(np.log10(a))
    for digits in range(lowest, MAX_SHORT_DIGITS + 1):
        scaled = a * 10.0 ** (digits - 1 - exponent)
        if (np.abs(scaled - np.rint(scaled)) <= 1e-13 * 10.0 ** digits).all():
            return digits
    return None


def stored_error_tolerance(scene: Scene) -> tuple[float, int | None]:
    """How far a current stored ``ERROR`` may be from lcfact's recomputation (px), and the
    significant digits of the stored errors (None: full precision).

    A text model whose numbers are rounded to k significant digits moves every keypoint,
    point and pose at the k-th digit, so a point's error by up to about 10^(1-k) times the
    image size: that, or :data:`STORED_ERROR_TOL` if larger, is the tolerance (at most
    :data:`STORED_ERROR_CAP`). The digits are those of the points' coordinates, never of the
    errors themselves (COLMAP's -1 for "no error", or errors rounded in a binary file, would
    make any error current).
    """
    if scene.points is None:
        return STORED_ERROR_TOL, None
    xyz = scene.points[np.isfinite(scene.points).all(axis=1)].ravel()
    digits = significant_digits(xyz) if len(xyz) else None
    if digits is None:
        return STORED_ERROR_TOL, None
    size = max((max(c.width, c.height) for c in scene.camera_models or ()), default=0)
    return min(STORED_ERROR_CAP, max(STORED_ERROR_TOL, 10.0 ** (1 - digits) * size)), digits


def stored_error_currency(scene: Scene, original_error: F64 | None
                          ) -> StoredErrorCurrency | None:
    """Whether the stored per-point errors are those lcfact measures for the input's own
    points (``original_error``: their error per observation); None without stored errors."""
    if scene.point_errors is None or original_error is None or not scene.num_tracks:
        return None
    mine = track_mean(scene.obs_track, original_error, scene.num_tracks,
                      scene.by_track.sizes)
    diff = np.abs(mine - scene.point_errors)
    tolerance, digits = stored_error_tolerance(scene)
    stored = scene.point_errors[scene.point_errors != -1]  # COLMAP's "no error"
    return StoredErrorCurrency(
        points=int(np.isfinite(diff).sum()), current=int((diff <= tolerance).sum()),
        tolerance_px=tolerance, max_abs_diff=_nanmax(diff), digits=digits,
        mean=float(stored.mean()) if len(stored) else None)


@dataclass(frozen=True)
class Reprojection:
    """Reprojection errors of every set of points.

    Attributes
    ----------
    sets : PointSets of SetReprojection
    stored_error : StoredErrorCurrency or None
        COLMAP inputs with stored per-point errors only.
    """

    sets: PointSets[SetReprojection]
    stored_error: StoredErrorCurrency | None = None

    OBSERVATIONS: ClassVar[str] = "observations of triangulated points (ok, behind_camera)"
    COLMAP_DEFINITION: ClassVar[str] = ("mean over points of each point's mean track error "
                                        "(COLMAP's mean_reprojection_error)")

    def to_json(self) -> JSON:
        out: JSON = {name: s.statistics.to_json() for name, s in self.sets.items()}
        out["observations"] = self.OBSERVATIONS
        out["colmap_convention"] = {"definition": self.COLMAP_DEFINITION,
                                    **{name: s.colmap_mean for name, s in self.sets.items()}}
        if self.stored_error is not None:
            out["colmap_stored_error"] = self.stored_error.to_json()
        return out


@dataclass(frozen=True)
class RelativeDisplacement:
    """Displacements as fractions of the scene extent (None when the extent is 0)."""

    median: float | None
    p90: float | None
    max: float | None

    def to_json(self) -> JSON:
        return {"median": self.median, "p90": self.p90, "max": self.max}


@dataclass(frozen=True)
class PointDisplacement:
    """How far one set of points moved from the input's own points.

    Attributes
    ----------
    points : int
        Points compared: triangulated, with finite input coordinates. With none, every other
        attribute is None (and the JSON says null).
    median, p90, max : float or None
    relative : RelativeDisplacement or None
    """

    points: int
    median: float | None = None
    p90: float | None = None
    max: float | None = None
    relative: RelativeDisplacement | None = None

    def to_json(self) -> JSON | None:
        if not self.points or self.relative is None:
            return None
        return {"median": self.median, "p90": self.p90, "max": self.max,
                "relative": self.relative.to_json()}


@dataclass(frozen=True)
class Displacement:
    """Distances of the new points from the input's own points.

    Attributes
    ----------
    extent : float
        Diagonal of the input points' bounding box.
    symmedian : PointDisplacement
    refined : PointDisplacement or None
        None without ``--refine``.
    """

    extent: float
    symmedian: PointDisplacement
    refined: PointDisplacement | None = None

    EXTENT_DEFINITION: ClassVar[str] = "diagonal of the original points' bounding box"

    def items(self) -> Iterator[tuple[PointSetName, PointDisplacement]]:
        """The measured sets: symmedian, refined."""
        yield "symmedian", self.symmedian
        if self.refined is not None:
            yield "refined", self.refined

    def to_json(self) -> JSON:
        return {"extent": self.extent, "extent_definition": self.EXTENT_DEFINITION,
                **{name: d.to_json() for name, d in self.items()}}


@dataclass(frozen=True)
class NotWorseThanOriginal:
    """Refined points whose track RMS error is not above their input point's.

    Attributes
    ----------
    points : int
    of : int
        Refined points with an input point to compare.
    fraction : float or None
    """

    points: int
    of: int
    fraction: float | None

    DEFINITION: ClassVar[str] = "track RMS error <= the original point's + 1e-9 px"

    def to_json(self) -> JSON:
        return {"points": self.points, "of": self.of, "fraction": self.fraction,
                "definition": self.DEFINITION}


@dataclass(frozen=True)
class RefinementSummary:
    """How the Levenberg-Marquardt refinement went.

    Attributes
    ----------
    iterations : int
    points : int
        Triangulated points with a finite cost.
    converged, improved, worse_than_start : int
    not_worse_than_original : NotWorseThanOriginal or None
        Inputs with 3D points only.
    """

    iterations: int
    points: int
    converged: int
    improved: int
    worse_than_start: int
    not_worse_than_original: NotWorseThanOriginal | None = None

    METHOD: ClassVar[str] = "Levenberg-Marquardt per point, cameras fixed, full camera model"

    def to_json(self) -> JSON:
        out: JSON = {"method": self.METHOD, "iterations": self.iterations,
                     "points": self.points, "converged": self.converged,
                     "improved": self.improved, "worse_than_start": self.worse_than_start}
        if self.not_worse_than_original is not None:
            out["not_worse_than_original"] = self.not_worse_than_original.to_json()
        return out


@dataclass(frozen=True)
class Problem:
    """A point whose status is not ``ok``, and why.

    Attributes
    ----------
    point : int
        The point's id in the input.
    status : str
        One of :data:`lcfact.geometry.symmedian.STATUSES` other than ``ok``.
    lines : int
        The projection lines of its track.
    reason : str
    """

    point: int
    status: str
    lines: int
    reason: str

    def to_json(self) -> JSON:
        return {"point": self.point, "status": self.status, "lines": self.lines,
                "reason": self.reason}


@dataclass(frozen=True)
class ImageRow:
    """One image's observations and their errors.

    Attributes
    ----------
    index : int
    name : str
    observations : int
        All of the image's observations.
    errors : PointSets of ErrorStatistics
        Over those of triangulated points.
    median_angle : float or None
        Median over the image's triangulated points of their largest triangulation angle
        (degrees).
    """

    index: int
    name: str
    observations: int
    errors: PointSets[ErrorStatistics]
    median_angle: float | None

    def to_json(self) -> JSON:
        return {"index": self.index, "name": self.name, "observations": self.observations,
                **{k: s.to_json() for k, s in self.errors.items()},
                "median_angle_deg": self.median_angle}


@dataclass(frozen=True)
class WorstPoint:
    """A point among those with the largest final RMS error (or the smallest angle).

    Attributes
    ----------
    point : int
        The point's id in the input.
    lines : int
        The projection lines of its track.
    status : str
    rms : PointSets of float
        The RMS error (px) over its track for each set of points; NaN where there is none.
    angle : float
        Largest triangulation angle of its final point (degrees; NaN without one).
    """

    point: int
    lines: int
    status: str
    rms: PointSets[float]
    angle: float

    def to_json(self) -> JSON:
        return {"point": self.point, "lines": self.lines, "status": self.status,
                **{f"{k}_rms": v for k, v in self.rms.items()}, "angle_deg": self.angle}


# ----------------------------------------------------------------------------- gates


GateName = Literal["max_mean_error", "max_rms_error", "fail_if_worse"]


@dataclass(frozen=True)
class Gates:
    """CI gates (None = not set), checked on the final points (refined if refined).

    Thresholds are pixels, finite and >= 0 (the CLI refuses others before any work).
    """

    max_mean_error: float | None = None
    max_rms_error: float | None = None
    fail_if_worse: float | None = None


GATE_FLAGS: dict[GateName, str] = {"max_mean_error": "--max-mean-error",
                                   "max_rms_error": "--max-rms-error",
                                   "fail_if_worse": "--fail-if-worse"}


@dataclass(frozen=True)
class GateResult:
    """A gate that was set, and how it went.

    Attributes
    ----------
    name : str
        ``max_mean_error``, ``max_rms_error`` or ``fail_if_worse``.
    flag : str
        Its command-line option.
    threshold : float
        Pixels.
    value : float or None
        What was compared with the threshold; None when there was nothing to measure.
    reason : str or None
        Why the gate failed; None when it passed.
    """

    name: GateName
    flag: str
    threshold: float
    value: float | None
    reason: str | None

    @property
    def passed(self) -> bool:
        return self.reason is None

    def to_json(self) -> JSON:
        return {"name": self.name, "flag": self.flag, "threshold": self.threshold,
                "value": self.value, "passed": self.passed, "reason": self.reason}


# ----------------------------------------------------------------------------- the report


@dataclass(frozen=True)
class Report:
    """The ``lcfact.triangulation/2`` report of a triangulation.

    Attributes
    ----------
    path, format : str
        The input.
    conventions : TriangulationConventions
    counts : Counts
    reprojection : Reprojection
    displacement : Displacement or None
        Inputs with 3D points only.
    problems : tuple of Problem
    refinement : RefinementSummary or None
        With ``--refine`` only.
    per_image : tuple of ImageRow or None
        With ``--per-image`` only.
    worst : tuple of WorstPoint or None
        With ``--worst N`` only.
    gates : tuple of GateResult
        The gates that were set, once evaluated (:func:`evaluate_gates`,
        :meth:`with_gates`); empty by default.
    conversion : Conversion or None
        The variant, notes and unreconstructed images of a converted format.
    angles : AngleSummary or None
    robust : RobustSummary or None
        With ``--robust`` only; the other sections then describe the inliers.
    filter : FilterSummary or None
        With the point-filter options only: what they removed from the points written.
    worst_by : str
        What ``worst`` ranks: ``"error"`` (largest final RMS first) or ``"angle"`` (smallest
        angle first).
    """

    path: str
    format: str
    conventions: TriangulationConventions
    counts: Counts
    reprojection: Reprojection
    displacement: Displacement | None
    problems: tuple[Problem, ...]
    refinement: RefinementSummary | None = None
    per_image: tuple[ImageRow, ...] | None = None
    worst: tuple[WorstPoint, ...] | None = None
    gates: tuple[GateResult, ...] = ()
    conversion: Conversion | None = None
    angles: AngleSummary | None = None
    robust: RobustSummary | None = None
    filter: FilterSummary | None = None
    worst_by: str = "error"

    SCHEMA: ClassVar[str] = SCHEMA

    def with_gates(self, gates: tuple[GateResult, ...]) -> Report:
        """The same report with its gates' results."""
        return replace(self, gates=gates)

    def to_json(self) -> JSON:
        """The JSON document (see the README for the schema)."""
        out: JSON = {
            "schema": self.SCHEMA,
            "lcfact_version": VERSION,
            "input": {"path": self.path, "format": self.format,
                      **({} if self.conversion is None else self.conversion.input_json())},
            "conventions": self.conventions.to_json(),
            "counts": self.counts.to_json(),
            "reprojection": self.reprojection.to_json(),
            "displacement": None if self.displacement is None else self.displacement.to_json(),
            "problems": [p.to_json() for p in self.problems],
        }
        if self.angles is not None:
            out["triangulation_angles"] = self.angles.to_json()
        if self.robust is not None:
            out["robust"] = self.robust.to_json()
        if self.filter is not None:
            out["filter"] = self.filter.to_json()
        if self.refinement is not None:
            out["refinement"] = self.refinement.to_json()
        if self.per_image is not None:
            out["per_image"] = [row.to_json() for row in self.per_image]
        if self.worst is not None:
            out["worst"] = [row.to_json() for row in self.worst]
            out["worst_by"] = self.worst_by
        out["gates"] = [g.to_json() for g in self.gates]
        return out


def evaluate_gates(report: Report, gates: Gates,
                   original_error: F64 | None = None) -> tuple[GateResult, ...]:
    """Every gate that is set, in a fixed order: max mean, max RMS, fail if worse.

    ``value`` is the final points' mean or RMS error (px), or for ``fail_if_worse`` the final
    mean minus the input points' mean over the same observations; ``reason`` says why a gate
    failed (None when it passed). A gate fails when there is nothing to measure: no
    triangulated observation, or (``fail_if_worse``) an input without 3D points.
    ``original_error`` (M,): the input points' errors, whose mean over all observations is
    quoted when nothing was triangulated.
    """
    sets = report.reprojection.sets
    name = sets.final_name
    final = sets.final.statistics
    counts = report.counts
    nothing = (f"no triangulated observations ({counts.triangulated} of "
               f"{counted(counts.points, 'point')} triangulated; status "
               + ", ".join(f"{k} {v}" for k, v in counts.status.items() if v) + ")")
    out = []
    measures: tuple[tuple[GateName, float | None, float | None, str], ...] = (
        ("max_mean_error", gates.max_mean_error, final.mean, "mean"),
        ("max_rms_error", gates.max_rms_error, final.rms, "RMS"),
    )
    for key, limit, value, label in measures:
        if limit is None:
            continue
        flag = GATE_FLAGS[key]
        if value is None:
            reason: str | None = f"{flag} {limit:g}: {nothing}"
        elif value > limit:
            reason = (f"{name} {label} reprojection error {value:.6g} px > {flag} "
                      f"{limit:g} px")
        else:
            reason = None
        out.append(GateResult(key, flag, limit, value, reason))
    if gates.fail_if_worse is not None:
        limit = gates.fail_if_worse
        original = sets.original.statistics if sets.original is not None else None
        difference = None
        if original is None:
            reason = "--fail-if-worse needs the input's own 3D points, and it has none"
        elif final.mean is None or original.mean is None:
            original_all = _nanmean(original_error) if original_error is not None else None
            quoted = "" if original_all is None else \
                f" (the input's points: mean {original_all:.6g} px over their observations)"
            reason = f"--fail-if-worse {limit:g}: {nothing}{quoted}"
        else:
            difference = final.mean - original.mean
            reason = None if difference <= limit else (
                f"{name} mean reprojection error {final.mean:.6g} px exceeds the original "
                f"points' {original.mean:.6g} px by more than {limit:g} px")
        out.append(GateResult("fail_if_worse", GATE_FLAGS["fail_if_worse"], limit, difference,
                              reason))
    return tuple(out)


def build_report(
    scene: Scene,
    factors: Factorization,
    triangulation: Triangulation,
    *,
    per_image: bool = False,
    worst: int = 0,
    worst_by: str = "error",
    conversion: Conversion | None = None,
    robust: RobustSummary | None = None,
) -> Report:
    """The triangulation report of ``scene``; its gates: :func:`evaluate_gates`.

    Parameters
    ----------
    scene : Scene
    factors : Factorization
        ``factorize(scene.cameras)``.
    triangulation : Triangulation
        ``triangulate(scene, factors, ...)``.
    per_image : bool
        Add a row per image.
    worst : int
        Add the ``worst`` points: with the largest final RMS error, or (``worst_by="angle"``)
        with the smallest triangulation angle.
    worst_by : {"error", "angle"}
    robust : RobustSummary, optional
        ``--robust``: ``scene`` holds the inliers, this the outliers found.
    conversion : Conversion, optional
        What converting the input did (``Conversion.of(scene.source)`` where the scene still
        has its source; the default reads it from ``scene.source``).
    """
    conversion = conversion or Conversion.of(scene.source)
    track = scene.obs_track
    code = triangulation.code
    triangulated = (code == STATUSES.index("ok")) | (code == STATUSES.index("behind_camera"))
    angle_deg = np.where(triangulated, np.degrees(triangulation.angle), np.nan)
    observed = triangulated[track]
    sets = error_sets(triangulation)
    per_track = scene.by_track.sizes

    def reprojection_of(e: F64) -> SetReprojection:
        colmap = _nanmean(track_mean(track, e, scene.num_tracks, per_track)[triangulated])
        return SetReprojection(error_statistics(e, observed), colmap)

    # the parts that pass over every observation or point, on every core (numpy's loops
    # release the GIL): each set's errors, the stored errors, displacement, refinement
    parts: list[Callable[[], Any]] = [
        lambda: stored_error_currency(scene, triangulation.original_error),
        lambda: _displacement(scene, triangulation, triangulated),
        lambda: (_refinement(scene, triangulation, triangulated)
                 if triangulation.refined is not None else None),
        *(lambda e=e: reprojection_of(e) for _, e in sets.items())]
    stored_error, displacement, refinement, *of_sets = on_threads(lambda part: part(), parts)
    done = dict(zip((name for name, _ in sets.items()), of_sets, strict=True))
    reprojection = PointSets(done["symmedian"], done.get("original"), done.get("refined"))
    return Report(
        path=scene.path,
        format=scene.format,
        conventions=TriangulationConventions(conventions.PIXEL_ORIGIN[scene.format]),
        counts=_counts(scene, factors, triangulation, triangulated, robust is not None),
        reprojection=Reprojection(reprojection, stored_error),
        displacement=displacement,
        problems=_problems(scene, triangulation),
        refinement=refinement,
        per_image=_per_image(scene, sets, observed, angle_deg) if per_image else None,
        worst=_worst(scene, triangulation, sets, worst, worst_by) if worst else None,
        conversion=conversion,
        angles=AngleSummary.of(angle_deg),
        robust=robust,
        worst_by=worst_by,
    )


def _counts(scene: Scene, factors: Factorization, triangulation: Triangulation,
            triangulated: NDArray[np.bool_], robust: bool) -> Counts:
    per_status = np.bincount(triangulation.code, minlength=len(STATUSES))

    def of_status(s: str) -> int:
        return int(per_status[STATUSES.index(s)])

    cameras = (len({c.camera_id for c in scene.camera_models})
               if scene.camera_models is not None else len(scene.cameras))
    return Counts(
        classes=ClassCounts(**class_counts(factors.kind, factors.ok)),
        cameras=cameras,
        images=len(scene.cameras),
        points=scene.num_tracks,
        observations=scene.num_observations,
        observations_without_ray=triangulation.rayless,
        triangulated=int(triangulated.sum()),
        skipped=int((~triangulated).sum()),
        status=StatusCounts(ok=of_status("ok"), too_few_views=of_status("too_few_views"),
                            degenerate=of_status("degenerate"),
                            behind_camera=of_status("behind_camera"),
                            no_consensus=of_status("no_consensus"), robust=robust),
    )


def _problems(scene: Scene, triangulation: Triangulation) -> tuple[Problem, ...]:
    """Every point whose status is not ``ok``, with the reason."""
    bad = np.flatnonzero(triangulation.code != STATUSES.index("ok"))
    behind_views: dict[int, list[str]] = {}
    for o in np.flatnonzero(triangulation.behind):
        behind_views.setdefault(int(scene.obs_track[o]), []).append(
            scene.names[int(scene.obs_view[o])])
    out = []
    for t in bad:
        status = STATUSES[triangulation.code[t]]
        views = int(triangulation.views[t])
        if status == "no_consensus":
            reason = "fewer than 2 observations agree on a point within --max-reproj-error"
        elif status == "too_few_views":
            reason = f"{views} projection line(s); 2 are needed"
        elif status == "degenerate" and triangulation.zero_baseline[t]:
            reason = "zero baseline: every image of the track has the same centre"
        elif status == "degenerate":
            reason = ("projection lines nearly parallel: condition number "
                      f"{triangulation.cond[t]:.3g} > {DEGENERATE_COND:g}")
        else:
            names = behind_views.get(int(t), [])
            reason = f"at or behind image(s) {', '.join(names)}"
        out.append(Problem(int(scene.point_ids[t]), status, views, reason))
    return tuple(out)


def _nanmean(x: F64) -> float | None:
    x = x[np.isfinite(x)]
    return float(x.mean()) if len(x) else None


def _nanmax(x: F64) -> float | None:
    x = x[np.isfinite(x)]
    return float(x.max()) if len(x) else None


def _displacement(scene: Scene, triangulation: Triangulation,
                  triangulated: NDArray[np.bool_]) -> Displacement | None:
    if scene.points is None:
        return None
    points = scene.points
    finite: NDArray[np.bool_] = np.asarray(np.isfinite(points).all(axis=1))
    have = triangulated & finite
    extent = 0.0
    if finite.any():
        kept = points if finite.all() else points[finite]
        # column by column: numpy's axis-0 reductions of (T, 3) are 8x slower
        extent = float(np.linalg.norm([np.ptp(kept[:, c]) for c in range(3)]))

    def relative(v: float) -> float | None:
        return float(v / extent) if extent > 0 else None

    def of(xyz: F64) -> PointDisplacement:
        d = _distances(xyz, points, have)
        if not len(d):
            return PointDisplacement(0)
        top = float(d.max())
        median, p90 = quantiles.quantiles(d, (0.5, 0.9))
        return PointDisplacement(len(d), median, p90, top, RelativeDisplacement(
            relative(median), relative(p90), relative(top)))

    refined = triangulation.refined
    return Displacement(extent, of(triangulation.xyz),
                        of(refined.xyz) if refined is not None else None)


def _distances(a: F64, b: F64, rows: NDArray[np.bool_], block: int = 1 << 16) -> F64:
    """``|a[rows] - b[rows]|`` per selected row, in blocks (no (T, 3) temporaries)."""
    out = np.empty(int(rows.sum()))
    at = 0
    for k in range(0, len(rows), block):
        r = rows[k:k + block]
        diff = a[k:k + block][r] - b[k:k + block][r]
        d = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        out[at:at + len(d)] = d
        at += len(d)
    return out


def _refinement(scene: Scene, triangulation: Triangulation,
                triangulated: NDArray[np.bool_]) -> RefinementSummary:
    refined = triangulation.refined
    assert refined is not None and triangulation.refined_error is not None
    live = triangulated & np.isfinite(refined.cost)
    not_worse = None
    if triangulation.original_error is not None:
        t = scene.num_tracks
        rms_new = track_rms(scene.obs_track, triangulation.refined_error, t)
        rms_old = track_rms(scene.obs_track, triangulation.original_error, t)
        compared = live & np.isfinite(rms_old)
        count = int((compared & (rms_new <= rms_old + 1e-9)).sum())
        not_worse = NotWorseThanOriginal(
            points=count, of=int(compared.sum()),
            fraction=float(count / compared.sum()) if compared.any() else None)
    return RefinementSummary(
        iterations=refined.iterations,
        points=int(live.sum()),
        converged=int((refined.converged & live).sum()),
        improved=int((live & (refined.cost < refined.cost_start)).sum()),
        worse_than_start=int((live & (refined.cost > refined.cost_start)).sum()),
        not_worse_than_original=not_worse,
    )


def _per_image(scene: Scene, sets: PointSets[F64], observed: NDArray[np.bool_],
               angle_deg: F64) -> tuple[ImageRow, ...]:
    def row(v: int) -> ImageRow:
        selected = scene.by_view.members(v)
        angles = angle_deg[scene.obs_track[selected]]
        angles = angles[np.isfinite(angles)]
        return ImageRow(v, scene.names[v], len(selected),
                        sets.map(lambda e: error_statistics(e[selected], observed[selected])),
                        quantiles.quantiles(angles, (0.5,))[0] if len(angles) else None)

    return tuple(row(v) for v in range(len(scene.cameras)))


def _worst(scene: Scene, triangulation: Triangulation, sets: PointSets[F64], n: int,
           by: str) -> tuple[WorstPoint, ...]:
    t = scene.num_tracks
    rms = sets.map(lambda e: track_rms(scene.obs_track, e, t))
    angle = np.degrees(triangulation.angle)
    if by == "angle":  # smallest first; points without an angle last
        key = np.where(np.isfinite(angle), angle, np.inf)
    else:
        final = rms.final
        key = -np.where(np.isfinite(final), final, -np.inf)
    idx = np.argsort(key, kind="stable")[:n]

    def row(i: int) -> WorstPoint:
        return WorstPoint(int(scene.point_ids[i]), int(triangulation.views[i]),
                          STATUSES[triangulation.code[i]], rms.map(lambda v: float(v[i])),
                          float(angle[i]))

    return tuple(row(int(i)) for i in idx)
