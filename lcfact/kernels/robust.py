"""Outlier-aware symmedian points: the largest consistent set of each track's observations.

An observation is an inlier of a point when its reprojection error through the full camera
model is at most the threshold (and, for posed views, the point is in front: camera-frame
z >= machine epsilon, as COLMAP's models project). For every track, hypotheses are the
symmedian points of pairs of its projection lines (every pair when there are at most
:data:`MAX_PAIRS`, else :data:`MAX_PAIRS` pairs drawn with a fixed seed); the hypothesis with
the most inliers (then the smallest truncated squared error, MSAC) wins; its inliers are then
re-solved with their symmedian point and re-selected until the set no longer changes
(:data:`ITERATIONS` at most). A track left with fewer than 2 inliers has no consensus.
Everything runs over flat arrays of all tracks' hypotheses at once. docs/conventions.md §12.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from lcfact.geometry.factorize import Factorization
from lcfact.geometry.rays import ViewGeometry, rays, view_geometry
from lcfact.geometry.symmedian import STATUSES, symmedian_points
from lcfact.kernels.filtering import MIN_DEPTH
from lcfact.kernels.observations import reproject, undistorted
from lcfact.kernels.triangulate import Triangulation, triangulate
from lcfact.progress import Quiet, Step
from lcfact.scene import Scene
from lcfact.types import F64, I64

MAX_PAIRS = 21
"""Hypotheses per track: every pair up to 7 observations, else this many random pairs (with
a third of the observations outliers, all of 21 pairs hold one at odds below 1e-5)."""

ITERATIONS = 5
"""Re-solve and re-select rounds after the best hypothesis."""

EVAL_BLOCK = 1 << 21
"""(hypothesis, observation) evaluations at once: bounds the temporaries."""

SEED = 0
"""The sampling's seed: the same input gives the same result."""


@dataclass(frozen=True)
class Consensus:
    """The inliers of every track.

    Attributes
    ----------
    inlier : ndarray of bool, shape (M,)
        In the scene's observation order.
    no_consensus : ndarray of bool, shape (T,)
        Tracks with at least 2 observations but fewer than 2 inliers.
    threshold : float
        Pixels.
    """

    inlier: NDArray[np.bool_]
    no_consensus: NDArray[np.bool_]
    threshold: float

    @property
    def outliers(self) -> int:
        return int((~self.inlier).sum())


def subset(scene: Scene, keep: NDArray[np.bool_]) -> Scene:
    """``scene`` with only the observations ``keep`` (M,): same views, tracks and points."""
    return replace(scene, obs_track=scene.obs_track[keep], obs_view=scene.obs_view[keep],
                   obs_xy=scene.obs_xy[keep])


def _pairs(starts: I64, sizes: I64, rng: np.random.Generator) -> tuple[I64, I64, I64]:
    """Hypothesis pairs (positions i, j, and the group of each) of groups at ``starts``."""
    n_pairs = sizes * (sizes - 1) // 2
    short = (n_pairs >= 1) & (n_pairs <= MAX_PAIRS)
    # every pair of the short groups: local (a, b) from the pair's rank within its group
    s_groups = np.flatnonzero(short)
    count = n_pairs[s_groups]
    g = np.repeat(s_groups, count)
    rank = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
    # rank -> (a, b), a < b, ordering pairs by b then a: rank = b (b - 1) / 2 + a
    b = np.floor((1 + np.sqrt(1 + 8 * rank)) / 2).astype(np.int64)
    b = np.where(b * (b - 1) // 2 > rank, b - 1, b)
    b = np.where((b + 1) * b // 2 <= rank, b + 1, b)
    a = rank - b * (b - 1) // 2
    # random pairs of the long groups
    l_groups = np.flatnonzero(n_pairs > MAX_PAIRS)
    la = rng.integers(0, sizes[l_groups][:, None], (len(l_groups), MAX_PAIRS))
    lb = rng.integers(0, sizes[l_groups][:, None] - 1, (len(l_groups), MAX_PAIRS))
    lb = lb + (lb >= la)
    lg = np.repeat(l_groups, MAX_PAIRS)
    groups = np.concatenate([g, lg])
    i = np.concatenate([a, la.ravel()]) + starts[groups]
    j = np.concatenate([b, lb.ravel()]) + starts[groups]
    return i, j, groups


def consensus(scene: Scene, geometry: ViewGeometry, threshold: float, *,
              jit: bool | None = None) -> Consensus:
    """The largest consistent set of observations of every track (see the module docstring).

    Parameters
    ----------
    scene : Scene
    geometry : ViewGeometry
        Of the scene's LC factors.
    threshold : float
        Inlier threshold (pixels, through the full camera model).
    jit : bool, optional
        Compiled undistortion where it applies (default: where it pays).
    """
    groups = scene.by_track
    order = np.arange(scene.num_observations) if groups.order is None else groups.order
    track = np.repeat(np.arange(scene.num_tracks), groups.sizes)
    view, observed = scene.obs_view[order], scene.obs_xy[order]
    point, direction = rays(geometry, view, undistorted(scene, view, observed, jit=jit))
    sizes, starts = groups.sizes, groups.offsets[:-1]
    posed = scene.cam_from_world is not None
    with np.errstate(over="ignore"):  # a huge threshold squares to inf
        tau2 = float(np.float64(threshold) * threshold)

    def errors(xyz: F64, of: I64, obs: I64) -> F64:
        """Squared error of point ``of`` in observation ``obs`` (inf: behind, unprojectable)."""
        pred, depth = reproject(scene, xyz, of, view[obs])
        d = pred - observed[obs]
        with np.errstate(over="ignore", invalid="ignore"):
            e = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]
        bad = ~np.isfinite(e) | (~(depth >= MIN_DEPTH) if posed else False)
        return np.where(bad, np.inf, e)

    # hypotheses: symmedian points of pairs of lines
    i, j, hyp_track = _pairs(starts, sizes, np.random.default_rng(SEED))
    h = len(i)
    both = np.stack([i, j], axis=1).ravel()
    hyp = symmedian_points(np.repeat(np.arange(h), 2), point[both], direction[both], h).xyz
    # score every hypothesis on every observation of its track, in blocks of hypotheses
    count = np.zeros(h, dtype=np.int64)
    score = np.zeros(h)
    evals = sizes[hyp_track]
    cum = np.concatenate([[0], np.cumsum(evals)])
    a = 0
    while a < h:
        b = int(np.searchsorted(cum, cum[a] + EVAL_BLOCK, side="right")) - 1
        b = min(max(b, a + 1), h)
        n = evals[a:b]
        of = np.repeat(np.arange(a, b), n)
        obs = np.arange(int(n.sum())) + np.repeat(starts[hyp_track[a:b]] - (cum[a:b] - cum[a]),
                                                  n)
        e = errors(hyp, of, obs)
        count[a:b] = np.bincount(of - a, e <= tau2, minlength=b - a)
        score[a:b] = np.bincount(of - a, np.minimum(e, tau2), minlength=b - a)
        a = b
    # the best hypothesis of each track: most inliers, then the smallest MSAC score
    best = np.full(scene.num_tracks, -1, dtype=np.int64)
    if h:
        rank = np.lexsort((score, -count, hyp_track))
        first = np.concatenate([[True], np.diff(hyp_track[rank]) != 0])
        best[hyp_track[rank][first]] = rank[first]
    xyz = np.full((scene.num_tracks, 3), np.nan)
    xyz[best >= 0] = hyp[best[best >= 0]]
    all_obs = np.arange(len(track))
    inlier = errors(xyz, track, all_obs) <= tau2
    count_in = np.bincount(track, inlier, minlength=scene.num_tracks)
    for _ in range(ITERATIONS):  # local optimization: re-solve on the inliers, re-select
        solved = symmedian_points(track[inlier], point[inlier], direction[inlier],
                                  scene.num_tracks).xyz
        ok: NDArray[np.bool_] = np.asarray(np.isfinite(solved).all(axis=1))
        again = errors(np.where(ok[:, None], solved, xyz), track, all_obs) <= tau2
        count_again = np.bincount(track, again, minlength=scene.num_tracks)
        # the re-selected set replaces the set unless it would leave fewer than 2 (a set may
        # shrink: an outlier within the threshold of the hypothesis falls out of the
        # re-solved point's)
        take = ok & ((count_again >= 2) | (count_in < 2))
        again = np.where(take[track], again, inlier)
        if np.array_equal(again, inlier):
            break
        xyz = np.where(take[:, None], solved, xyz)
        inlier, count_in = again, np.where(take, count_again, count_in)
    n_in = np.bincount(track, inlier, minlength=scene.num_tracks)
    no_consensus = (sizes >= 2) & (n_in < 2)
    inlier &= ~no_consensus[track]
    inlier |= (sizes < 2)[track]  # nothing to test: a lone observation stays (too_few_views)
    out = np.empty(len(order), dtype=bool)
    out[order] = inlier
    return Consensus(out, no_consensus, threshold)


def robust_triangulate(scene: Scene, factors: Factorization, threshold: float, *,
                       refine: bool = False, step: Step | None = None,
                       jit: bool | None = None) -> tuple[Scene, Triangulation, Consensus]:
    """Find each track's inliers, then triangulate (and refine) the inliers only.

    Returns
    -------
    kept : Scene
        ``scene`` with its inlier observations only.
    triangulation : Triangulation
        Of ``kept``; tracks without consensus have the status ``no_consensus``.
    consensus : Consensus
    """
    say: Step = step or Quiet()
    say("finding each track's inliers")
    found = consensus(scene, view_geometry(factors), threshold, jit=jit)
    kept = subset(scene, found.inlier)
    triangulation = triangulate(kept, factors, refine=refine, step=step, jit=jit)
    code = triangulation.code.copy()
    code[found.no_consensus] = STATUSES.index("no_consensus")
    return kept, replace(triangulation, code=code), found
