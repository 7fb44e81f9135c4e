"""``lcfact triangulate --robust --refine`` against the same job done with pycolmap in one
Python process: read the model, then for each track gather its observations and call
``pycolmap.estimate_triangulation`` (LO-RANSAC, reprojection error, 8 px).

    .venv/bin/python tests/benchmarks/robust.py [--runs 3] [--observations 50000] [MODEL...]

Each model (without MODEL: synthetic ones written by ``synth.py``, one SIMPLE_RADIAL and one
OPENCV camera per image) gets 5 % of its observations moved by 15-100 px
(:func:`outliers.corrupt`); both processes run on the corrupted copy, paired and
alternating, and the log gives the medians, their ratio and each method's precision and
recall of the moved observations. The log states the date, machine, command and versions,
to be committed under ``tests/benchmarks/results/``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from outliers import corrupt  # noqa: E402
from shapes import header, wall  # noqa: E402
from synth import write_model  # noqa: E402

THRESHOLD = 8.0


def pycolmap_job(model: str, found: str | None = None) -> None:
    """The pycolmap way: every track through ``estimate_triangulation``; with ``found``, the
    outliers (point id, track element index) are written there as JSON."""
    import numpy as np
    import pycolmap

    rec = pycolmap.Reconstruction(model)
    options = pycolmap.EstimateTriangulationOptions()
    options.residual_type = pycolmap.TriangulationResidualType.REPROJECTION_ERROR
    options.ransac.max_error = THRESHOLD
    poses = {i: im.cam_from_world() for i, im in rec.images.items()}
    cameras = {i: rec.cameras[im.camera_id] for i, im in rec.images.items()}
    outliers = []
    for pid, point in rec.points3D.items():
        elements = point.track.elements
        xy = np.array([rec.images[e.image_id].points2D[e.point2D_idx].xy for e in elements])
        result = pycolmap.estimate_triangulation(
            xy, [poses[e.image_id] for e in elements], [cameras[e.image_id] for e in elements],
            options)
        inliers = (np.ones(len(elements), dtype=bool) if result is None
                   else np.asarray(result["inliers"], dtype=bool))
        outliers += [(int(pid), int(k)) for k in np.flatnonzero(~inliers)]
    if found is not None:
        Path(found).write_text(json.dumps(outliers))


def lcfact_outliers(model: Path, tracks: Path) -> set[tuple[int, int]]:
    import subprocess

    subprocess.run([sys.executable, "-m", "lcfact", "triangulate", str(model), "--robust",
                    "--refine", "--max-reproj-error", str(THRESHOLD), "--json", "--tracks",
                    str(tracks)], check=True, stdout=subprocess.DEVNULL)
    return {(row["track"], k) for row in map(json.loads, tracks.read_text().splitlines())
            for k in row["outlier_elements"]}


def quality(found: set[tuple[int, int]], moved: set[tuple[int, int]]) -> str:
    hits = len(found & moved)
    return f"{hits / max(len(found), 1):.3f} / {hits / len(moved):.3f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="*", type=Path)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--observations", type=int, default=50_000)
    parser.add_argument("--pycolmap-job", metavar="MODEL", help=argparse.SUPPRESS)
    parser.add_argument("--found", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.pycolmap_job:
        pycolmap_job(args.pycolmap_job, args.found)
        return
    root = Path(tempfile.mkdtemp(prefix="lcfact-robust-"))
    models = args.models
    if not models:
        for name in ("SIMPLE_RADIAL", "OPENCV"):
            out = root / f"{name.lower()}-per-image-{args.observations}"
            write_model(out, args.observations, name, per_image=True)
            models.append(out)
    print(header())
    print("| model | observations | lcfact --robust --refine | pycolmap estimate_triangulation "
          "| ratio | lcfact precision / recall | pycolmap precision / recall |")
    print("|---|---|---|---|---|---|---|")
    for i, model in enumerate(models):
        bad = root / f"{model.name}-outliers"
        moved = corrupt(model, bad, seed=i)
        lcfact = [sys.executable, "-m", "lcfact", "triangulate", str(bad), "--robust",
                  "--refine", "--max-reproj-error", str(THRESHOLD), "--json"]
        job = [sys.executable, str(Path(__file__).resolve()), "--pycolmap-job", str(bad)]
        wall(lcfact), wall(job)  # warm the file and kernel caches
        a, b = [], []
        for _ in range(args.runs):
            a.append(wall(lcfact))
            b.append(wall(job))
        found_py = root / "found.json"
        pycolmap_job(str(bad), str(found_py))
        py = {tuple(x) for x in json.loads(found_py.read_text())}
        mine = lcfact_outliers(bad, root / "tracks.jsonl")
        import pycolmap

        n = pycolmap.Reconstruction(str(bad)).compute_num_observations()
        ratio = statistics.median(x / y for x, y in zip(a, b, strict=True))
        print(f"| {model.name} | {n} | {statistics.median(a):.2f} s | "
              f"{statistics.median(b):.2f} s | {ratio:.2f}x | {quality(mine, moved)} | "
              f"{quality(py, moved)} |", flush=True)


if __name__ == "__main__":
    main()
