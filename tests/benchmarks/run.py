"""The scale benchmark: synthetic COLMAP models of several sizes, lcfact vs anchors, one run;
and the corpus of real shapes.

    python tests/benchmarks/run.py [--sizes 1e5,1e6,1e7] [--cache DIR] [--subset 20000]
    python tests/benchmarks/run.py --corpus [--runs 3] [--largest 10000000]

``--corpus`` runs :func:`shapes.corpus`: paired whole-process ratios of ``lcfact triangulate``
(plain and ``--refine``, with numba and without) against a pycolmap-read process on every
model of the benchmark corpus (one camera per image with 100-2000 images; OPENCV,
FULL_OPENCV, OPENCV_FISHEYE and SIMPLE_RADIAL; binary and text; 1e4-1e7 observations; every
real fixture). Without it:

For each size (observations) a SIMPLE_RADIAL model is generated once into ``--cache``, then,
in this same process run:

* ``pycolmap.Reconstruction(path)`` read alone (in-process, and as a whole process);
* ``lcfact triangulate PATH --json`` end to end as a process (read, factorize, undistort,
  triangulate, reproject, report), with its peak RSS;
* lcfact's symmedian kernel and 3 refinement iterations, in-process, on the loaded model;
* anchors: ``pycolmap.triangulate_multi_view_point`` per track and a per-track numpy loop
  (both on the first ``--subset`` tracks; rates are per observation), and
  ``cv2.triangulatePoints`` on every track's first two views (batched per view pair).

It prints observations/s, seconds, peak RSS (and its multiple of the observation arrays,
32 bytes per observation: track, view, x, y), the ratio to each anchor, and the exponent of
time vs observations fitted over the sizes.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pycolmap

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import anchor_rates, best_of  # noqa: E402
from shapes import corpus  # noqa: E402
from synth import write_model  # noqa: E402

from lcfact import read_scene  # noqa: E402
from lcfact.geometry.rays import view_geometry  # noqa: E402
from lcfact.kernels.factorize import factorize  # noqa: E402
from lcfact.kernels.observations import undistorted  # noqa: E402
from lcfact.kernels.symmedian import triangulate_observations  # noqa: E402
from lcfact.kernels.triangulate import refine_scene  # noqa: E402

OBS_BYTES = 32


def timed_process(cmd: list[str]) -> tuple[float, float]:
    """Wall seconds and peak RSS (MiB) of a command, via GNU time when present."""
    gnu_time = shutil.which("time") or "/usr/bin/time"
    if Path(gnu_time).exists():
        with tempfile.NamedTemporaryFile("r") as f:
            t0 = time.perf_counter()
            subprocess.run([gnu_time, "-f", "%M", "-o", f.name, *cmd], check=True,
                           stdout=subprocess.DEVNULL)
            wall = time.perf_counter() - t0
            return wall, int(f.read().split()[-1]) / 1024
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0, float("nan")


def measure(path: Path, subset: int, repeat: int) -> dict[str, float]:
    out: dict[str, float] = {}
    out["read_pycolmap"] = best_of(lambda: pycolmap.Reconstruction(str(path)), repeat)
    read_cmd = [sys.executable, "-c", f"import pycolmap; pycolmap.Reconstruction({str(path)!r})"]
    out["read_pycolmap_process"] = min(timed_process(read_cmd)[0] for _ in range(repeat))
    cli = [sys.executable, "-m", "lcfact", "triangulate", str(path), "--json"]
    runs = [timed_process(cli) for _ in range(repeat)]
    out["e2e"] = min(r[0] for r in runs)
    out["rss_mib"] = max(r[1] for r in runs)
    scene = read_scene(str(path))
    m = scene.num_observations
    out["observations"] = m
    fact = factorize(scene.cameras)
    geom = view_geometry(fact)
    xy = undistorted(scene, scene.obs_view, scene.obs_xy)
    track, view = scene.obs_track, scene.obs_view
    triangulate_observations(geom, track, view, xy, scene.num_tracks)  # warm the kernel
    out["kernel"] = best_of(lambda: triangulate_observations(geom, track, view, xy,
                                                             scene.num_tracks), repeat)
    start = triangulate_observations(geom, track, view, xy, scene.num_tracks).xyz
    refine_scene(scene, start, max_iterations=1)  # warm the kernel
    out["refine3"] = best_of(lambda: refine_scene(scene, start, max_iterations=3, rtol=0.0),
                             1)
    for name, (n, t) in anchor_rates(scene, geom, xy, subset, repeat).items():
        out[{"per-track numpy loop": "numpy_rate",
             "cv2.triangulatePoints, first two views": "cv_rate"}.get(name, "colmap_rate")] = n / t
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1e5,1e6,1e7")
    ap.add_argument("--cache", default=str(Path(tempfile.gettempdir()) / "lcfact-bench"))
    ap.add_argument("--subset", type=int, default=20_000)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--corpus", action="store_true", help="time the corpus of real shapes")
    ap.add_argument("--runs", type=int, default=3, help="with --corpus: paired runs")
    ap.add_argument("--largest", type=int, default=10_000_000,
                    help="with --corpus: leave out synthetic models above this size")
    args = ap.parse_args()
    if args.corpus:
        corpus(args)
        return
    sizes = [int(float(s)) for s in args.sizes.split(",")]
    results = []
    for n in sizes:
        path = Path(args.cache) / f"obs_{n}"
        if not (path / "points3D.bin").exists():
            print(f"generating {path} ...", flush=True)
            write_model(path, n)
        results.append(measure(path, args.subset, args.repeat))
    print(f"{'observations':>12s} {'pycolmap read':>13s} {'lcfact e2e':>10s} {'ratio':>6s} "
          f"{'(process)':>9s} {'kernel obs/s':>12s} {'x colmap':>8s} {'x cv2':>6s} "
          f"{'x numpy':>7s} {'refine3 obs/s':>13s} {'peak RSS':>9s} {'x arrays':>8s}")
    for r in results:
        m = r["observations"]
        k = m / r["kernel"]
        print(f"{int(m):12d} {r['read_pycolmap']:12.3f}s {r['e2e']:9.3f}s "
              f"{r['e2e'] / r['read_pycolmap']:6.2f} {r['e2e'] / r['read_pycolmap_process']:9.2f} "
              f"{k:12.3e} {k / r['colmap_rate']:8.1f} {k / r['cv_rate']:6.1f} "
              f"{k / r['numpy_rate']:7.1f} {m / r['refine3']:13.3e} "
              f"{r['rss_mib']:7.0f}Mi {r['rss_mib'] * 2**20 / (m * OBS_BYTES):8.2f}")
    if len(results) > 1:
        logm = np.log([r["observations"] for r in results])
        for key, name in (("e2e", "lcfact end to end"), ("kernel", "symmedian kernel"),
                          ("read_pycolmap", "pycolmap read")):
            times = np.log([r[key] for r in results])
            slope = np.polyfit(logm, times, 1)[0]
            steps = ", ".join(f"{(times[k + 1] - times[k]) / (logm[k + 1] - logm[k]):.2f}"
                              for k in range(len(results) - 1))
            print(f"time ~ observations^{slope:.3f}  ({name}; between consecutive sizes: "
                  f"{steps})")


if __name__ == "__main__":
    main()
