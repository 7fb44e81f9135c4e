"""Re-triangulate every track of a scene: rays from the LC factors, symmedian points, and
optionally an L2 refinement; reprojection errors through the full camera model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lcfact.geometry.angles import view_rays
from lcfact.geometry.cheirality import Cheirality
from lcfact.geometry.factorize import Factorization
from lcfact.geometry.linalg import on_threads, per_core
from lcfact.geometry.rays import view_geometry
from lcfact.geometry.refine import Refinement, refine_packed, refine_points
from lcfact.geometry.symmedian import STATUSES, track_chunks
from lcfact.kernels import dispatch, preload
from lcfact.kernels.angles import triangulation_angles
from lcfact.kernels.observations import (
    BLOCK,
    has_distortion,
    packed_models,
    reproject,
    reprojection_errors,
    undistorted,
)
from lcfact.kernels.symmedian import triangulate_observations
from lcfact.progress import Quiet, Step
from lcfact.scene import Groups, Scene
from lcfact.types import F64

REFINE_CHUNK = 1 << 16
"""Points refined at once (numpy or compiled): bounds the temporaries; each chunk's points
are counted as done."""


@dataclass(frozen=True)
class Triangulation:
    """Re-triangulated tracks of a scene.

    Attributes
    ----------
    xyz : ndarray, shape (T, 3)
        Symmedian points; NaN where the status is ``too_few_views`` or ``degenerate``.
    code : ndarray of uint8, shape (T,)
        Status of each track as an index into :data:`lcfact.geometry.symmedian.STATUSES` (see
        :attr:`status`).
    views : ndarray of int, shape (T,)
        Projection lines per track (observations in factorized views).
    cond : ndarray, shape (T,)
    error : ndarray, shape (M,)
        Reprojection error of the symmedian point per observation (px); NaN if untriangulated.
    original_error : ndarray, shape (M,), optional
        Same for the input's own points.
    refined : Refinement, optional
    refined_error : ndarray, shape (M,), optional
    rayless : int
        Observations without a projection line (view without factors, undistortion failed).
    behind : ndarray of bool, shape (M,)
        Observations whose symmedian point is at or behind their (pinhole) camera.
    zero_baseline : ndarray of bool, shape (T,)
        Tracks seen only from one centre (all views pinhole, centres within 1e-9): no depth.
    angle : ndarray, shape (T,)
        Largest triangulation angle of the final point (radians,
        :func:`lcfact.geometry.angles.triangulation_angles`); NaN where there is none.
    """

    xyz: F64
    code: NDArray[np.uint8]
    views: NDArray[np.int64]
    cond: F64
    error: F64
    original_error: F64 | None
    refined: Refinement | None
    refined_error: F64 | None
    rayless: int
    behind: NDArray[np.bool_]
    zero_baseline: NDArray[np.bool_]
    angle: F64

    @property
    def status(self) -> NDArray[np.str_]:
        """Status of each track, one of :data:`lcfact.geometry.symmedian.STATUSES`, shape (T,)."""
        out: NDArray[np.str_] = np.asarray(STATUSES)[self.code]
        return out

    @property
    def final_xyz(self) -> F64:
        """Refined points if refined, else the symmedian points."""
        return self.refined.xyz if self.refined is not None else self.xyz

    @property
    def final_error(self) -> F64:
        return self.refined_error if self.refined_error is not None else self.error


def triangulate(
    scene: Scene,
    factors: Factorization,
    *,
    refine: bool = False,
    step: Step | None = None,
    jit: bool | None = None,
) -> Triangulation:
    """Re-triangulate every track of ``scene`` with the LC factors ``factors`` of its cameras.

    Parameters
    ----------
    scene : Scene
    factors : Factorization
        ``factorize(scene.cameras)``.
    refine : bool
        Also run the L2 refinement (:func:`lcfact.geometry.refine.refine_points`).
    step : Step, optional
        Told each step as it starts, with the number of its items (observations to
        triangulate, points to refine), and each item done.
    jit : bool, optional
        Use the compiled kernels (numba) where they apply; default: where they pay.
    """
    say: Step = step or Quiet()
    track, view, observed = scene.obs_track, scene.obs_view, scene.obs_xy
    if jit is None:
        # where the steps' kernels together pay for loading the library, it loads now, and
        # each step's kernel then pays for itself
        preload.now(_compiled_work(scene, refine))
    say("undistorting and triangulating symmedian points (observations)", len(track))
    geometry = view_geometry(factors)

    def pixels(a: int, b: int) -> F64:  # asked chunk by chunk: the observations done
        out = undistorted(scene, view[a:b], observed[a:b], jit=jit)
        say.advance(b - a)
        return out

    points = triangulate_observations(
        geometry, track, view, pixels,
        scene.num_tracks, by_track=scene.by_track, jit=jit)  # undistorted pixels: a chunk at a time
    rayless = int(scene.num_observations - points.views.sum())
    passes = 1 + (scene.points is not None)  # the symmedian points, the input's own
    say("reprojecting (observations)", passes * len(track))
    # COLMAP views: in front is camera-frame z > 0; other inputs: the majority's side
    front = 1.0 if scene.cam_from_world is not None else None
    cheirality = Cheirality(
        front, geometry.pinhole, np.nan_to_num(np.linalg.norm(geometry.centre, axis=1)),
        np.nan_to_num(np.linalg.norm(points.xyz, axis=1)))
    err, behind_obs = reprojection_errors(scene, points.xyz, observed, cheirality=cheirality,
                                          jit=jit)
    assert behind_obs is not None
    say.advance(len(track))
    behind = np.bincount(track[behind_obs], minlength=scene.num_tracks) > 0
    zero = _zero_baseline(scene.by_track, view, geometry.centre) & (points.views >= 2)
    points.xyz[zero] = np.nan
    code = np.zeros(scene.num_tracks, dtype=np.uint8)
    code[behind] = STATUSES.index("behind_camera")
    untriangulated = ~np.isfinite(points.xyz).all(axis=1)
    code[untriangulated & (points.views >= 2)] = STATUSES.index("degenerate")
    code[points.views < 2] = STATUSES.index("too_few_views")
    original_error = None
    if scene.points is not None:
        original_error = reprojection_errors(scene, scene.points, observed, jit=jit)[0]
        say.advance(len(track))
    refined = refined_error = None
    if refine:
        say("refining (L2, points)", scene.num_tracks)
        refined = refine_scene(scene, points.xyz, jit=jit, step=say)
        refined_error = reprojection_errors(scene, refined.xyz, observed, jit=jit)[0]
    say("measuring triangulation angles")
    centre, direction = view_rays(scene.cam_from_world, geometry)
    final = refined.xyz if refined is not None else points.xyz
    angle = triangulation_angles(final, scene.by_track.offsets, scene.by_track.sort(view),
                                 centre, direction, jit=jit)
    return Triangulation(points.xyz, code, points.views, points.cond, err, original_error, refined,
                         refined_error, rayless, behind_obs, zero, angle)


def _compiled_work(scene: Scene, refine: bool) -> dict[str, int]:
    """The work of :func:`triangulate` on ``scene`` that compiled kernels can do."""
    return compiled_work(scene.num_observations, refine=refine,
                         points=scene.points is not None,
                         camera_models=packed_models(scene) is not None,
                         distortion=has_distortion(scene))


def compiled_work(observations: int, *, refine: bool, points: bool = True,
                  camera_models: bool = True, distortion: bool = True) -> dict[str, int]:
    """The work of :func:`triangulate` that compiled kernels can do (``{work: items}``, as
    :data:`lcfact.kernels.dispatch.GAIN_US` counts it) for ``observations``: with the
    input's own ``points`` (a second reprojection), every view's ``camera_models`` written
    out (the compiled undistortion, reprojection and refinement), ``distortion``. The
    defaults are a COLMAP model's, for an estimate before reading it."""
    m = observations
    work = {"symmedian": m, "angles": m}
    if camera_models:
        work["camera_models"] = (1 + points + refine + distortion) * m
        if refine:
            work["refine"] = m
    return work


def output_points(scene: Scene, triangulation: Triangulation) -> tuple[F64, F64]:
    """The points an output carries, and COLMAP's per-point ``ERROR`` for them.

    Triangulated tracks get their final point (refined if refined) and its mean
    reprojection error over the track; the others keep the input's own point and stored
    error (NaN where the input has none).

    Returns
    -------
    xyz : ndarray, shape (T, 3)
    error : ndarray, shape (T,)
    """
    xyz = triangulation.final_xyz
    done = np.asarray(np.isfinite(xyz).all(axis=1))
    if scene.points is not None:
        xyz = np.where(done[:, None], xyz, scene.points)
    error = track_mean(scene.obs_track, triangulation.final_error, scene.num_tracks)
    stored = scene.point_errors if scene.point_errors is not None else np.nan
    return xyz, np.where(done, error, stored)


def track_mean(track: NDArray[np.int64], e: F64, num_tracks: int,
               counts: NDArray[np.int64] | None = None) -> F64:
    """Mean of ``e`` (M,) per track, shape (T,) (NaN for tracks without observations).

    ``counts``: ``np.bincount(track, minlength=num_tracks)``, if already known.
    """
    if counts is None:
        counts = np.bincount(track, minlength=num_tracks)
    with np.errstate(invalid="ignore", divide="ignore"):
        out: F64 = np.bincount(track, e, num_tracks) / counts
    return out


REFINE_ITERATIONS = 50
REFINE_RTOL = 1e-10
"""A point has converged when a step, kept or not, changes its cost (or its position) by
less than this, relative. On the corpus this leaves costs within 1e-8 relative of those at
1e-13 (tests/test_optimality.py: scipy lowers no point's cost by more than 1e-6 relative),
with about half the projections of 1e-12 without the stop on a failed step."""


def refine_scene(scene: Scene, start: F64, *, max_iterations: int = REFINE_ITERATIONS,
                 rtol: float = REFINE_RTOL, jit: bool | None = None,
                 step: Step | None = None) -> Refinement:
    """L2 refinement of every track's point (T, 3), cameras fixed.

    For the camera models written out (``camera_models.PACKED``), analytic Jacobians: the
    compiled kernel (:mod:`lcfact.kernels.numba_camera_models`) where it pays, else
    :func:`lcfact.geometry.refine.refine_packed` (numpy); for the others
    :func:`lcfact.geometry.refine.refine_points` (numeric Jacobians through pycolmap). All
    use the same per-point step control. ``step.advance`` counts the points done.
    """
    say: Step = step or Quiet()
    track, view, observed = scene.obs_track, scene.obs_view, scene.obs_xy
    packed = packed_models(scene)
    if packed is None:
        return refine_points(lambda x: reproject(scene, x, track, view)[0], observed, track,
                             start, max_iterations=max_iterations, rtol=rtol)
    groups = scene.by_track
    compiled = dispatch.use_compiled("refine", len(track), jit)
    if compiled:
        from lcfact.kernels import numba_camera_models
    t = scene.num_tracks
    xyz, c0, c1 = np.empty((t, 3)), np.empty(t), np.empty(t)
    conv = np.empty(t, dtype=bool)
    sorted_view, sorted_xy = groups.sort(view), groups.sort(observed)

    # chunks of points: each point's problem is its own, so the temporaries stay bounded
    # (and in cache on the numpy path), and each chunk is counted as it is done
    def chunk(bounds: tuple[int, int]) -> int:  # fills its own rows; its iterations
        a, b = bounds
        o0, o1 = int(groups.offsets[a]), int(groups.offsets[b])
        offsets = groups.offsets[a:b + 1] - o0
        if compiled:
            xyz[a:b], c0[a:b], c1[a:b], conv[a:b], used = numba_camera_models.refine_tracks(
                offsets, sorted_view[o0:o1], sorted_xy[o0:o1], start[a:b], packed,
                max_iterations, rtol)
            say.advance(b - a)
            return int(used)
        part = refine_packed(packed, offsets, sorted_view[o0:o1], sorted_xy[o0:o1],
                             start[a:b], max_iterations=max_iterations, rtol=rtol,
                             done=say.advance)
        xyz[a:b], c0[a:b], c1[a:b] = part.xyz, part.cost_start, part.cost
        conv[a:b] = part.converged
        return part.iterations

    if compiled:  # the kernel runs on every core itself
        used = [chunk((a, min(a + REFINE_CHUNK, t))) for a in range(0, t, REFINE_CHUNK)]
    else:  # numpy releases the GIL in its loops: a chunk per core, at least 4096 points
        size = per_core(t, 4096, REFINE_CHUNK)
        used = on_threads(chunk, [(a, min(a + size, t)) for a in range(0, t, size)])
    its = max(used, default=0)
    return Refinement(xyz, c0, c1, np.asarray(conv & np.isfinite(start).all(axis=1)), its)


def _zero_baseline(by_track: Groups, view: NDArray[np.int64], centre: F64,
                   ) -> NDArray[np.bool_]:
    """Tracks whose lines all start from one centre (centres equal after rounding to 1e-9
    of the largest centre's norm).

    Views are grouped by centre first (few views), so the per-observation work is one
    min/max of an integer label per track, in blocks of whole tracks. Tracks with a parallel
    view never qualify.
    """
    finite = np.asarray(np.isfinite(centre).all(axis=1))
    c = np.where(finite[:, None], centre, 0.0)
    unit = 1e-9 * max(1.0, float(np.linalg.norm(c, axis=1).max(initial=0.0)))
    _, label = np.unique(np.round(c / unit), axis=0, return_inverse=True)
    label = np.where(finite, label.ravel(), -1 - np.arange(len(centre)))
    view = by_track.sort(view)
    first = by_track.offsets
    num_tracks = len(first) - 1
    out = np.zeros(num_tracks, dtype=bool)
    for t0, t1 in track_chunks(first, len(view), BLOCK):
        o0 = int(first[t0])
        seen = np.flatnonzero(np.diff(first[t0:t1 + 1]) > 0)
        if not len(seen):
            continue
        lab = label[view[o0:int(first[t1])]]
        starts = first[t0 + seen] - o0
        lo, hi = np.minimum.reduceat(lab, starts), np.maximum.reduceat(lab, starts)
        out[t0 + seen] = (lo == hi) & (lo >= 0)
    return out
