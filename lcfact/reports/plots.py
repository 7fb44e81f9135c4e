"""Figures (matplotlib, an optional extra: ``pip install 'lcfact[plot]'``; headless backend).

* :func:`plot_residuals` -- reprojection errors of a triangulation: histogram (log counts),
  per-image mean and p90, error against track length.
* :func:`plot_cameras` -- a 3D view of the LC geometry: centres and image planes of pinhole
  cameras (on the side given by the sign of f), projection directions and image planes of
  affine and general ones, and the input's 3D points.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lcfact.errors import UsageError
from lcfact.geometry.factorize import Factorization, class_counts
from lcfact.geometry.rays import view_geometry
from lcfact.io.jsonio import write_atomic
from lcfact.kernels.triangulate import Triangulation, track_mean
from lcfact.reports.triangulation import error_sets
from lcfact.scene import Scene

FORMATS = (".png", ".svg", ".pdf")
DPI = 100


def _pyplot() -> Any:
    try:
        import matplotlib
    except ImportError:
        raise UsageError("--plot needs matplotlib: pip install 'lcfact[plot]'") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def check(path: str | Path) -> None:
    """Fail early (before any work) if ``path`` cannot be plotted: extension, matplotlib."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise UsageError(f"{path}: --plot writes {', '.join(FORMATS)} files, not "
                         f"'{suffix or '(no extension)'}'")
    _pyplot()


def _save(fig: Any, path: str | Path) -> None:
    suffix = Path(path).suffix.lower()
    write_atomic(path, lambda p: fig.savefig(p, format=suffix[1:], dpi=DPI))


def plot_residuals(scene: Scene, triangulation: Triangulation, path: str | Path) -> None:
    """Write the reprojection-error figure (12 x 4 in) of a triangulation to ``path``.

    Every observation counts, those of skipped tracks too (the report's statistics count the
    observations of triangulated tracks only).
    """
    plt = _pyplot()
    sets = dict(error_sets(triangulation).items())
    colours = {"original": "0.35", "symmedian": "tab:blue", "refined": "tab:orange"}
    fig, axes = plt.subplots(1, 3, figsize=(12, 4), constrained_layout=True)
    finite = np.concatenate([e[np.isfinite(e)] for e in sets.values()])
    top = float(np.percentile(finite, 99.9)) if len(finite) else 1.0
    bins = np.linspace(0, max(top, 1e-9), 60)
    ax = axes[0]
    for name, e in sets.items():
        ax.hist(np.clip(e[np.isfinite(e)], 0, top), bins=bins, histtype="step", lw=1.5,
                color=colours[name], label=f"{name} (mean {np.nanmean(e):.3g})")
    ax.set_yscale("log")
    ax.set(title="reprojection error per observation", xlabel="error (px)",
           ylabel="observations (log)")
    ax.legend(fontsize=8)
    ax = axes[1]
    views = np.arange(len(scene.cameras))
    groups = _by_view(scene)
    for name, e in sets.items():
        with warnings.catch_warnings():  # a view without finite errors gets NaN, quietly
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.array([np.nanmean(e[g]) if len(g) else np.nan for g in groups])
            p90 = np.array([np.nanpercentile(e[g], 90) if len(g) else np.nan for g in groups])
        ax.plot(views, mean, "o-", ms=3, color=colours[name], label=f"{name} mean")
        ax.plot(views, p90, "--", color=colours[name], lw=1, label=f"{name} p90")
    ax.set(title="per image", xlabel="image index", ylabel="error (px)")
    ax.legend(fontsize=7, ncol=2)
    ax = axes[2]
    length = scene.by_track.sizes
    for name, e in sets.items():
        per_track = track_mean(scene.obs_track, e, scene.num_tracks)
        ls = np.unique(length[length > 0])
        med = [np.nanmedian(per_track[length == n]) for n in ls]
        ax.plot(ls, med, "o-", ms=3, color=colours[name], label=f"{name} median")
    ax.set(title="track mean error vs track length", xlabel="views in the track",
           ylabel="error (px)")
    ax.legend(fontsize=8)
    fig.suptitle(f"lcfact triangulate {scene.path}")
    _save(fig, path)
    plt.close(fig)


def _by_view(scene: Scene) -> list[NDArray[np.int64]]:
    """The observations of each view (the scene's grouping, not a scan per view)."""
    return [scene.by_view.members(v) for v in range(len(scene.cameras))]


def _frame(scene: Scene, v: int, obs: NDArray[np.int64] | None,
           ) -> tuple[float, float, float, float]:
    """Pixel rectangle of view ``v``: the image size if known, else the box of its
    observations ``obs``."""
    if scene.camera_models is not None:
        cm = scene.camera_models[v]
        return 0.0, 0.0, float(cm.width), float(cm.height)
    xy = scene.obs_xy[obs] if obs is not None else scene.obs_xy[:0]
    if len(xy):
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])
    return -1.0, -1.0, 1.0, 1.0


def plot_cameras(scene: Scene, factorization: Factorization, path: str | Path) -> None:
    """Write a 3D figure (8 x 8 in) of every camera's LC geometry to ``path``."""
    plt = _pyplot()
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    geometry = view_geometry(factorization)
    fig = plt.figure(figsize=(8, 8), constrained_layout=True)
    ax = fig.add_subplot(projection="3d")
    points = scene.points[np.isfinite(scene.points).all(axis=1)] if scene.points is not None \
        else np.zeros((0, 3))
    if len(points) > 20_000:
        points = points[np.random.default_rng(0).choice(len(points), 20_000, replace=False)]
    centres = geometry.centre[geometry.pinhole]
    # every centre, and the points without their 1 % outliers at either end
    parts = [np.percentile(points, [1, 99], axis=0)] if len(points) else []
    parts += [centres] if len(centres) else []
    box = np.concatenate(parts) if parts else np.zeros((2, 3))
    lo, hi = box.min(axis=0), box.max(axis=0)
    mid, half = (lo + hi) / 2, max(float(np.max(hi - lo)) / 2 * 1.05, 1e-9)
    size = 0.1 * half  # glyph size
    if len(points):
        ax.scatter(*points.T, s=1, c="0.3", alpha=0.5, label=f"{len(points)} points")
    plane_colour = {True: "tab:green", False: "tab:red"}
    groups = _by_view(scene) if scene.camera_models is None else None
    for v in range(len(scene.cameras)):
        if not geometry.valid[v]:
            continue
        x0, y0, x1, y1 = _frame(scene, v, groups[v] if groups is not None else None)
        corners_px = np.array([[x0, y0, 1], [x1, y0, 1], [x1, y1, 1], [x0, y1, 1.0]])
        h = corners_px @ geometry.two2three[v].T
        corners = h[:, :3] / h[:, 3:]
        if geometry.pinhole[v]:
            s = geometry.centre[v]
            # the image plane shrunk towards the centre; its side shows the sign of f
            d = corners - s
            far = np.linalg.norm(d, axis=1).max()
            quad = s + d * (size / far)
            front = bool(factorization.in_front[v] == 1)
            for c in quad:
                ax.plot(*np.stack([s, c]).T, color=plane_colour[front], lw=0.6)
            ax.scatter(*s, color="k", s=6)
        else:
            n = geometry.direction[v]
            # the image plane n.X = 0 is drawn, in its orientation, at the rim along n,
            # with the projection direction pointing at the scene
            base = mid + 0.85 * half * n
            c = corners - corners.mean(axis=0)
            quad = base + c * (size / max(np.linalg.norm(c, axis=1).max(), 1e-300))
            ax.quiver(*base, *(-2 * size * n), color="tab:purple", lw=1)
        face = plane_colour[bool(factorization.in_front[v] == 1)] if geometry.pinhole[v] \
            else "tab:purple"
        ax.add_collection3d(Poly3DCollection([quad], alpha=0.25, facecolor=face))
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set(xlabel="x", ylabel="y", zlabel="z")
    kinds = ", ".join(f"{n} {k}" for k, n in class_counts(factorization.kind).items() if n)
    ax.set_title(f"LC geometry of {scene.path} ({kinds})\npinhole: centre and frustum to the "
                 "image plane, green ahead of the centre (f sign(det M) < 0), red behind\n"
                 "parallel: image-plane orientation and projection direction (purple)",
                 fontsize=9)
    if len(points):
        ax.legend(loc="upper right", fontsize=8)
    _save(fig, path)
    plt.close(fig)

