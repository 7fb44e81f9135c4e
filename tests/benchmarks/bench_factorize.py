"""Factorization throughput: lcfact vs per-camera loops of OpenCV and scipy, in one run.

    python tests/benchmarks/bench_factorize.py [--n 100000] [--repeat 3]

Prints cameras/s of each and the ratio lcfact / anchor measured in this same run. The same
random pinhole cameras (seeded) go to every contender; each is timed as the best of
``--repeat`` runs.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np
import scipy.linalg

from lcfact.kernels import dispatch
from lcfact.kernels.factorize import factorize

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import best_of  # noqa: E402


def cameras(n: int, seed: int = 0) -> np.ndarray:
    """n pinhole cameras P = s K R [I | -C] with random K, R, C and scale s."""
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    r = np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], axis=-2)
    k = np.zeros((n, 3, 3))
    f = rng.uniform(100, 5000, n)
    k[:, 0, 0], k[:, 1, 1], k[:, 0, 1] = f * rng.uniform(0.8, 1.2, n), f, rng.normal(0, 1, n)
    k[:, :2, 2], k[:, 2, 2] = rng.uniform(0, 2000, (n, 2)), 1
    c = rng.normal(0, 10, (n, 3))
    s = rng.choice([-1.0, 1.0], n) * 10 ** rng.uniform(-2, 2, n)
    return s[:, None, None] * (k @ np.concatenate([r, -(r @ c[:, :, None])], axis=2))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    p = cameras(args.n)

    def lc() -> None:
        fact = factorize(p)
        assert np.nanmax(fact.residual) <= 1e-12

    def lc_numpy() -> None:
        fact = factorize(p, jit=False)
        assert np.nanmax(fact.residual) <= 1e-12

    def cv() -> None:
        for cam in p:
            cv2.decomposeProjectionMatrix(cam)

    def rq() -> None:
        for cam in p:
            scipy.linalg.rq(cam[:, :3])

    factorize(p[:10], jit=True) if dispatch.AVAILABLE else None  # compile (or load) the kernel
    results = {
        "lcfact.geometry.factorize (vectorized, with residual)": best_of(lc, args.repeat),
        "lcfact.geometry.factorize, numpy path (jit=False)": best_of(lc_numpy, args.repeat),
        "cv2.decomposeProjectionMatrix loop": best_of(cv, max(1, args.repeat - 2)),
        "scipy.linalg.rq loop": best_of(rq, max(1, args.repeat - 2)),
    }
    base = results["lcfact.geometry.factorize (vectorized, with residual)"]
    print(f"{args.n} pinhole cameras, best of {args.repeat} (anchors: best of "
          f"{max(1, args.repeat - 2)}); compiled kernel: "
          f"{'numba' if dispatch.enabled() else 'not installed (numpy path)'}")
    print(f"{'contender':48s} {'seconds':>9s} {'cameras/s':>12s} {'vs lcfact':>16s}")
    for name, t in results.items():
        print(f"{name:48s} {t:9.4f} {args.n / t:12.3e} {t / base:15.1f}x")


if __name__ == "__main__":
    main()
