"""Whole-process times of ``lcfact triangulate`` against a process that only reads the model
with pycolmap, on models of the shapes real reconstructions have.

    .venv/bin/python tests/benchmarks/shapes.py [--runs 3] [--observations 500000] MODEL...
    .venv/bin/python tests/benchmarks/shapes.py --corpus [--runs 3] [--largest 10000000]

Without MODEL, it writes the synthetic shapes into ``$TMPDIR/lcfact-shapes`` (one camera per
image with SIMPLE_RADIAL, OPENCV, OPENCV_FISHEYE and FULL_OPENCV; one shared OPENCV camera)
and times those. ``--corpus`` times the benchmark corpus instead (:data:`CORPUS`: one camera
per image with 100-2000 images, the four distortion models, binary and text, 1e4 up to
``--largest`` observations, and every real fixture of the repository). Runs are paired
(lcfact, then pycolmap, alternating) and the ratio is taken pair by pair, so that a drift of
the machine's speed cancels; medians are printed, for plain and ``--refine``, with numba and
with ``LCFACT_NO_JIT=1``, and refinement's time per observation (its run minus the plain
run, over the observations). The log states the date, machine, command and versions, to be
committed under ``tests/benchmarks/results/``.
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
CORPUS = [  # (model, one camera per image, observations, images, text)
    ("SIMPLE_RADIAL", True, 10_000, 100, False),
    ("OPENCV", True, 100_000, 500, False),
    ("FULL_OPENCV", True, 100_000, 2000, False),
    ("OPENCV_FISHEYE", True, 300_000, 1000, False),
    ("OPENCV", True, 100_000, 500, True),
    ("SIMPLE_RADIAL", True, 1_000_000, 1000, True),
    ("OPENCV", False, 1_000_000, 200, False),
    ("OPENCV", True, 2_000_000, 2000, False),
    ("SIMPLE_RADIAL", True, 10_000_000, 2000, False),
]
"""The synthetic part of the benchmark corpus (``--largest`` drops the bigger ones)."""
FIXTURES = ["colmap-bartoszek/sparse/0", "colmap-bartoszek/dense/0/sparse",
            "colmap-hexgp/colmap_sparse/0", "colmap-hexgp/colmap_text", "vgg-house",
            "vgg-rotdino-affine", "bundler-kermit", "nvm-frames3",
            "openmvg-turntable5/point_cloud.json"]
"""Every real fixture with tracks (paths under ``fixtures/``)."""
READ = "import sys, pycolmap; pycolmap.Reconstruction(sys.argv[1])"
READ_BYTES = ("import sys, numpy, pathlib; p = pathlib.Path(sys.argv[1]); "
              "[f.read_bytes() for f in (p.rglob('*') if p.is_dir() else [p]) if f.is_file()]")
"""pycolmap reads COLMAP models only: for the other fixtures the anchor is a process that
imports numpy and reads the input's bytes."""


def wall(command: list[str], env: dict[str, str] | None = None) -> float:
    """Seconds one whole process takes (its output thrown away)."""
    start = time.perf_counter()
    subprocess.run(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                   check=False)
    return time.perf_counter() - start


def paired(model: Path, extra: list[str], runs: int, env: dict[str, str],
           anchor: str = READ) -> tuple[float, float, float]:
    """Medians of lcfact's time, the anchor's time and their ratio, over ``runs`` pairs."""
    lcfact = [sys.executable, "-m", "lcfact", "triangulate", str(model), "--json", *extra]
    read = [sys.executable, "-c", anchor, str(model)]
    wall(lcfact, env), wall(read, env)  # warm the file cache and the kernel cache
    a, b = [], []
    for _ in range(runs):
        a.append(wall(lcfact, env))
        b.append(wall(read, env))
    return (statistics.median(a), statistics.median(b),
            statistics.median(x / y for x, y in zip(a, b, strict=True)))


def corpus_models(root: Path, largest: int) -> list[Path]:
    """The corpus's synthetic models (written once into ``root``) and the real fixtures."""
    import pycolmap

    out = []
    for model, per_image, n, images, text in CORPUS:
        if n > largest:
            continue
        name = f"{model.lower()}-{'per-image' if per_image else 'shared'}-{images}-{n}"
        binary = root / name
        if not (binary / "points3D.bin").is_file():
            write_model(binary, n, model, per_image=per_image, images=images)
        if text:
            path = root / f"{name}-text"
            if not (path / "points3D.txt").is_file():
                path.mkdir(parents=True, exist_ok=True)
                pycolmap.Reconstruction(str(binary)).write_text(str(path))
            binary = path
        out.append(binary)
    fixtures = HERE.parent.parent / "fixtures"
    return out + [fixtures / f for f in FIXTURES]


def observations(model: Path) -> int:
    """The observations of a model, as lcfact reads them."""
    from lcfact import read_scene

    return read_scene(str(model)).num_observations


def corpus(args: argparse.Namespace) -> None:
    """Time every model of the corpus; see the module docstring."""
    root = Path(tempfile.gettempdir()) / "lcfact-corpus"
    print(header())
    print("| model | observations | lcfact | anchor | ratio | --refine | ratio | refine us/obs "
          "| no numba | ratio | --refine, no numba | ratio | refine us/obs, no numba |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    no_jit = {**os.environ, "LCFACT_NO_JIT": "1"}
    for model in corpus_models(root, args.largest):
        colmap = (model / "points3D.bin").is_file() or (model / "points3D.txt").is_file() \
            or (model / "0").is_dir()
        anchor = READ if colmap else READ_BYTES
        n = observations(model)
        fixtures = HERE.parent.parent / "fixtures"
        cells = [str(model.relative_to(root) if root in model.parents
                     else model.relative_to(fixtures))
                 + ("" if colmap else " (anchor: reading the bytes)"), str(n)]
        for env in (dict(os.environ), no_jit):
            a, b, r = paired(model, [], args.runs, env, anchor)
            ar, _, rr = paired(model, ["--refine"], args.runs, env, anchor)
            if len(cells) == 2:
                cells += [f"{a:.2f} s", f"{b:.2f} s"]
            else:
                cells += [f"{a:.2f} s"]
            cells += [f"{r:.2f}x", f"{ar:.2f} s", f"{rr:.2f}x",
                      f"{1e6 * max(ar - a, 0.0) / max(n, 1):.2f}"]
        print("| " + " | ".join(cells) + " |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="*", type=Path)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--observations", type=int, default=500_000)
    parser.add_argument("--corpus", action="store_true", help="time the benchmark corpus")
    parser.add_argument("--largest", type=int, default=10_000_000,
                        help="with --corpus: leave out synthetic models above this size")
    args = parser.parse_args()
    if args.corpus:
        corpus(args)
        return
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
    """The log's first lines: date, machine, versions, the command, and how lcfact's
    bytecode was had.

    lcfact's bytecode is compiled first (:func:`compile_bytecode`): Python writes it on an
    install's first run, unless ``PYTHONDONTWRITEBYTECODE`` is set (as on the benchmark
    machine), and without it every process compiles lcfact's source again (~0.15 s), a cost
    no user's second run has. The installed packages (numpy, pycolmap) have theirs from pip.
    """
    compiled = compile_bytecode()
    return (f"# {datetime.date.today()} | {platform.machine()} {platform.processor() or ''} | "
            f"{os.cpu_count()} cores | python {platform.python_version()} | "
            + " ".join(f"{p} {version(p)}" for p in ("lcfact", "numpy", "pycolmap", "numba",
                                                     "scipy") if _installed(p))
            + f"\n# {sys.executable} {' '.join(sys.argv)}"
            + f"\n# lcfact's bytecode compiled before timing ({compiled}; "
            f"PYTHONDONTWRITEBYTECODE={os.environ.get('PYTHONDONTWRITEBYTECODE', '')!r})")


def compile_bytecode() -> str:
    """Compile lcfact's modules to ``__pycache__`` as a first run writes them; says where."""
    import compileall

    import lcfact

    package = Path(lcfact.__file__).parent
    compileall.compile_dir(str(package), quiet=1)
    return str(package)


def _installed(name: str) -> bool:
    try:
        version(name)
    except Exception:
        return False
    return True


if __name__ == "__main__":
    main()
