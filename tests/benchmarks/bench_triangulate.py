"""Triangulation throughput on a synthetic COLMAP model, lcfact vs anchors in one run.

    python tests/benchmarks/bench_triangulate.py [--observations 1000000] [--subset 20000]

Contenders, all on the same model (SIMPLE_RADIAL camera, 0.5 px noise):

* lcfact's symmedian kernel: projection lines from the LC factors + symmedian points, all
  tracks at once;
* ``pycolmap.triangulate_multi_view_point`` called per track (on the first ``--subset``
  tracks; rates are per observation, so subsets compare fairly);
* ``cv2.triangulatePoints`` on the first two views of every track (batched per view pair);
* a straightforward per-track numpy loop (``np.linalg.solve`` of the 3x3 normal equations).

End to end: ``lcfact triangulate MODEL --json`` as a process vs a process that only reads the
model with ``pycolmap.Reconstruction`` (best of ``--repeat``), and both in-process.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import pycolmap

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import anchor_rates, best_of  # noqa: E402
from synth import write_model  # noqa: E402

from lcfact import read_scene  # noqa: E402
from lcfact.geometry.rays import view_geometry  # noqa: E402
from lcfact.kernels.factorize import factorize  # noqa: E402
from lcfact.kernels.observations import undistorted  # noqa: E402
from lcfact.kernels.symmedian import triangulate_observations  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--observations", type=int, default=1_000_000)
    ap.add_argument("--subset", type=int, default=20_000, help="tracks for per-track loops")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--model", default=None, help="use this model instead of a synthetic one")
    args = ap.parse_args()
    tmp = tempfile.TemporaryDirectory()
    path = Path(args.model) if args.model else write_model(Path(tmp.name) / "model",
                                                           args.observations)
    scene = read_scene(str(path))
    fact = factorize(scene.cameras)
    m = scene.num_observations
    xy = undistorted(scene, scene.obs_view, scene.obs_xy)
    geom = view_geometry(fact)

    def kernel() -> None:
        triangulate_observations(geom, scene.obs_track, scene.obs_view, xy, scene.num_tracks)

    rows: list[tuple[str, int, float]] = [("lcfact symmedian kernel (all tracks)", m,
                                           best_of(kernel, args.repeat))]

    sub = min(args.subset, scene.num_tracks)
    for name, (n, t) in anchor_rates(scene, geom, xy, args.subset, args.repeat).items():
        rows.append((name, n, t))

    print(f"model: {path} ({m} observations, {scene.num_tracks} tracks, "
          f"{len(scene.cameras)} images); per-track loops on {sub} tracks")
    base_rate = rows[0][1] / rows[0][2]
    print(f"{'contender':48s} {'obs':>9s} {'seconds':>9s} {'obs/s':>11s} {'lcfact x':>9s}")
    for name, n, t in rows:
        print(f"{name:48s} {n:9d} {t:9.4f} {n / t:11.3e} {base_rate / (n / t):8.1f}x")

    cli = [sys.executable, "-m", "lcfact", "triangulate", str(path), "--json"]
    read = [sys.executable, "-c", f"import pycolmap; pycolmap.Reconstruction({str(path)!r})"]
    t_cli = best_of(lambda: subprocess.run(cli, check=True, stdout=subprocess.DEVNULL),
                 args.repeat)
    t_read = best_of(lambda: subprocess.run(read, check=True), args.repeat)
    t_read_in = best_of(lambda: pycolmap.Reconstruction(str(path)), args.repeat)
    print(f"end to end: `lcfact triangulate --json` process {t_cli:.3f} s; pycolmap read "
          f"process {t_read:.3f} s -> ratio {t_cli / t_read:.2f}; pycolmap read in-process "
          f"{t_read_in:.3f} s")


if __name__ == "__main__":
    main()
