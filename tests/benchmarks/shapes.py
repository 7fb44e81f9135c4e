"""Whole-process times of ``lcfact triangulate`` against a process that only reads the model
with pycolmap, on models of the shapes real reconstructions have.

    .venv/bin/python tests/benchmarks/shapes.py [--runs 3] [--observations 500000] MODEL...

Without MODEL, it writes the synthetic shapes into ``$TMPDIR/lcfact-shapes`` (one camera per
image with SIMPLE_RADIAL, OPENCV, OPENCV_FISHEYE and FULL_OPENCV; one shared OPENCV camera)
and times those. Runs are paired (lcfact, then pycolmap, alternating) and the ratio is taken
pair by pair, so that a drift of the machine's speed cancels; medians are printed. The log
states the date, machine, command and versions, to be committed under
``tests/benchmarks/results/``.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from importlib.metadata import version
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from synth import write_model  # noqa: E402

SHAPES = [("SIMPLE_RADIAL", True), ("OPENCV", True), ("OPENCV_FISHEYE", True),
          ("FULL_OPENCV", True), ("OPENCV", False)]
READ = "import sys, pycolmap; pycolmap.Reconstruction(sys.argv[1])"


def wall(command: list[str], env: dict[str, str] | None = None) -> float:
    """Seconds one whole process takes (its output thrown away)."""
    start = time.perf_counter()
    subprocess.run(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                   check=False)
    return time.perf_counter() - start


def paired(model: Path, extra: list[str], runs: int, env: dict[str, str],
           ) -> tuple[float, float, float]:
    """Medians of lcfact's time, pycolmap's time and their ratio, over ``runs`` pairs."""
    lcfact = [sys.executable, "-m", "lcfact", "triangulate", str(model), "--json", *extra]
    read = [sys.executable, "-c", READ, str(model)]
    wall(lcfact, env), wall(read, env)  # warm the file cache and the kernel cache
    a, b = [], []
    for _ in range(runs):
        a.append(wall(lcfact, env))
        b.append(wall(read, env))
    return (statistics.median(a), statistics.median(b),
            statistics.median(x / y for x, y in zip(a, b, strict=True)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="*", type=Path)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--observations", type=int, default=500_000)
    args = parser.parse_args()
    models = args.models
    if not models:
        root = Path(tempfile.gettempdir()) / "lcfact-shapes"
        for name, per_image in SHAPES:
            out = root / f"{name.lower()}-{'per-image' if per_image else 'shared'}-" \
                         f"{args.observations}"
            if not (out / "points3D.bin").is_file():
                write_model(out, args.observations, name, per_image=per_image)
            models.append(out)
    print(header())
    print("| model | lcfact | pycolmap read | ratio | --refine | ratio | no numba | ratio "
          "| --refine, no numba | ratio |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    plain_env = dict(os.environ)
    no_jit = {**os.environ, "LCFACT_NO_JIT": "1"}
    for model in models:
        cells = [model.name]
        for env, extra in ((plain_env, []), (plain_env, ["--refine"]), (no_jit, []),
                           (no_jit, ["--refine"])):
            a, b, r = paired(model, extra, args.runs, env)
            cells += [f"{a:.2f} s"] if len(cells) > 1 else [f"{a:.2f} s", f"{b:.2f} s"]
            cells.append(f"{r:.2f}x")
        print("| " + " | ".join(cells) + " |", flush=True)


def header() -> str:
    """The log's first lines: date, machine, versions, and the command."""
    return (f"# {datetime.date.today()} | {platform.machine()} {platform.processor() or ''} | "
            f"{os.cpu_count()} cores | python {platform.python_version()} | "
            + " ".join(f"{p} {version(p)}" for p in ("lcfact", "numpy", "pycolmap", "numba")
                       if _installed(p))
            + f"\n# {' '.join(sys.argv)}")


def _installed(name: str) -> bool:
    try:
        version(name)
    except Exception:
        return False
    return True


if __name__ == "__main__":
    main()
