"""Refinement's time per observation, in process, on each model given: the compiled kernels
(``jit=True``) and numpy (``jit=False``).

    .venv/bin/python tests/benchmarks/refine_rate.py [--runs 3] MODEL...

For each model it times ``triangulate(scene, factors)`` and then the same with
``refine=True`` (the refinement, its reprojection and what it adds to the result), and
prints the median over ``--runs`` of the difference per observation: what ``--refine`` costs
a run, without the process's start-up and reading, whose noise swamps it in whole-process
timings at small sizes (``shapes.py``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from shapes import header  # noqa: E402

import lcfact  # noqa: E402
from lcfact.kernels import native  # noqa: E402
from lcfact.kernels.factorize import factorize  # noqa: E402
from lcfact.kernels.triangulate import triangulate  # noqa: E402


def rate(scene: lcfact.Scene, factors: object, jit: bool, runs: int) -> float:
    """Median seconds per observation that refining adds to a triangulation."""
    added = []
    for _ in range(runs):
        t0 = time.perf_counter()
        triangulate(scene, factors, jit=jit)
        t1 = time.perf_counter()
        triangulate(scene, factors, refine=True, jit=jit)
        added.append((time.perf_counter() - t1) - (t1 - t0))
    return statistics.median(added) / scene.num_observations


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="+", type=Path)
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()
    native.library()  # loaded (or compiled) before timing
    print(header())
    print("| model | observations | refine us/obs, compiled | refine us/obs, numpy |")
    print("|---|---|---|---|")
    for model in args.models:
        scene = lcfact.read(str(model))
        factors = factorize(scene.cameras)
        compiled, numpy = (1e6 * rate(scene, factors, jit, args.runs) for jit in (True, False))
        print(f"| {model.name} | {scene.num_observations} | {compiled:.3f} | {numpy:.2f} |",
              flush=True)


if __name__ == "__main__":
    main()
