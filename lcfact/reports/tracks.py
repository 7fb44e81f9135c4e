"""``--points FILE``: one row per point (and its track), as JSON lines or CSV."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from lcfact.geometry.symmedian import STATUSES
from lcfact.io.jsonio import write_text_atomic
from lcfact.kernels.filtering import Filtered
from lcfact.kernels.robust import Consensus
from lcfact.kernels.triangulate import Triangulation, track_mean
from lcfact.scene import Scene

COLUMNS = ("point", "status", "lines", "observations", "error_px", "angle_deg", "outliers",
           "outlier_elements", "written")
"""The columns, in order: the input's point id, the status, the projection lines used, the
observations triangulated (inliers with ``--robust``), the final point's mean reprojection
error over them (COLMAP's ERROR; empty/null without a point), its largest triangulation
angle, the number of outliers ``--robust`` removed (0 without it) and which they are: their
0-based positions in the track as the input lists it (a COLMAP point's TRACK[] element
index; in CSV separated by ``;``), and whether ``--output`` writes the point (false for the
points without consensus and those the filter options delete; with the filter options,
``error_px`` and ``observations`` are those of what is written)."""
FORMER_COLUMNS = ("track", "status", "views", *COLUMNS[3:])
"""The columns as ``--tracks FILE``, the former name of ``--points FILE``, wrote them (and
still writes them, for the scripts that read them)."""


def write_tracks(path: str | Path, scene: Scene, triangulation: Triangulation, whole: Scene,
                 consensus: Consensus | None, filtered: Filtered | None = None,
                 former: bool = False) -> None:
    """Write the per-point rows of a triangulation to ``path`` (atomically).

    Parameters
    ----------
    scene : Scene
        The triangulated scene (the inliers with ``--robust``).
    whole : Scene
        The input's scene (before the outliers were removed).
    consensus : Consensus, optional
        ``--robust``'s inliers.
    filtered : Filtered, optional
        What the filter options keep of ``scene``'s points.
    former : bool
        Name the columns as ``--tracks`` did (:data:`FORMER_COLUMNS`).
    """
    t = scene.num_tracks
    error = track_mean(scene.obs_track, triangulation.final_error, t)
    obs = scene.by_track.sizes
    written = np.ones(t, dtype=bool)
    if consensus is not None:
        written &= ~consensus.no_consensus
    if filtered is not None:
        written &= filtered.keep_point
        error = np.where(filtered.keep_point, filtered.error, error)
        obs = np.bincount(scene.obs_track, filtered.keep_observation, minlength=t).astype(
            np.int64)
    outliers = (np.bincount(whole.obs_track, ~consensus.inlier, minlength=t)
                if consensus is not None else np.zeros(t)).astype(np.int64)
    elements: list[list[int]] = [[] for _ in range(t)]
    if consensus is not None and consensus.outliers:
        groups = whole.by_track
        order = np.arange(whole.num_observations) if groups.order is None else groups.order
        local = np.empty(whole.num_observations, dtype=np.int64)
        local[order] = np.arange(whole.num_observations) - np.repeat(groups.offsets[:-1],
                                                                     groups.sizes)
        bad = np.flatnonzero(~consensus.inlier)
        bad = bad[np.lexsort((local[bad], whole.obs_track[bad]))]
        for track, k in zip(whole.obs_track[bad].tolist(), local[bad].tolist(), strict=True):
            elements[track].append(k)
    angle = np.degrees(triangulation.angle)
    status = np.asarray(STATUSES)[triangulation.code]
    columns = [scene.point_ids.tolist(), status.tolist(), triangulation.views.tolist(),
               obs.tolist(), _floats(error), _floats(angle), outliers.tolist(), elements,
               written.tolist()]
    rows = zip(*columns, strict=True)
    names = FORMER_COLUMNS if former else COLUMNS
    if str(path).endswith(".csv"):
        text = ",".join(names) + "\n" + "".join(
            ",".join(_cell(v) for v in row) + "\n" for row in rows)
    else:
        text = "".join(json.dumps(dict(zip(names, row, strict=True))) + "\n" for row in rows)
    write_text_atomic(path, text)


def _cell(v: object) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list):
        return ";".join(map(str, v))
    return str(v)


def _floats(x: np.ndarray) -> list[float | None]:
    """Values as Python floats, None where not finite (JSON null, an empty CSV cell)."""
    return [v if np.isfinite(v) else None for v in x.tolist()]
