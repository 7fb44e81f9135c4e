"""Shared fixtures: paths of the real data and seeded synthetic cameras."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
FIXTURES = ROOT / "fixtures"
HOUSE = FIXTURES / "vgg-house"
DINO = FIXTURES / "vgg-rotdino-affine"
BARTOSZEK = FIXTURES / "colmap-bartoszek" / "sparse" / "0"
BARTOSZEK_PINHOLE = FIXTURES / "colmap-bartoszek" / "dense" / "0" / "sparse"
HEXGP_BIN = FIXTURES / "colmap-hexgp" / "colmap_sparse" / "0"
HEXGP_TXT = FIXTURES / "colmap-hexgp" / "colmap_text"
COLMAP_MODELS = [BARTOSZEK, BARTOSZEK_PINHOLE, HEXGP_BIN, HEXGP_TXT]


def random_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    """Uniform rotations, shape (n, 3, 3), built by scipy (independent of lcfact's own
    quaternion code, which the tests check)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(rng.normal(size=(n, 4))).as_matrix()


def random_intrinsics(rng: np.random.Generator, n: int) -> np.ndarray:
    """K with f 10..5000 px, aspect 0.5..2, skew up to 0.2 f, principal point +-1000."""
    k = np.zeros((n, 3, 3))
    f = rng.uniform(10, 5000, n)
    k[:, 0, 0] = f * rng.uniform(0.5, 2, n)
    k[:, 1, 1] = f
    k[:, 0, 1] = f * rng.uniform(-0.2, 0.2, n)
    k[:, :2, 2] = rng.uniform(-1000, 1000, (n, 2))
    k[:, 2, 2] = 1
    return k


def random_scales(rng: np.random.Generator, n: int) -> np.ndarray:
    """+-10^U(-3, 3): negative and extreme scales."""
    return rng.choice([-1.0, 1.0], n) * 10 ** rng.uniform(-3, 3, n)


def pinhole_cameras(rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
    """(P, K, R, C, scale) with P = scale K R [I | -C]."""
    k = random_intrinsics(rng, n)
    r = random_rotations(rng, n)
    c = rng.normal(0, 10, (n, 3))
    far = rng.random(n) < 0.2
    c[far] *= 100
    s = random_scales(rng, n)
    p = s[:, None, None] * (k @ np.concatenate([r, -(r @ c[:, :, None])], axis=2))
    return p, k, r, c, s


def affine_cameras(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random affine cameras [[A, t], [0 0 0 w]] with random nonzero w."""
    p = rng.normal(size=(n, 3, 4)) * 100
    p[:, 2, :3] = 0
    p[:, 2, 3] = random_scales(rng, n)
    return p


def general_cameras(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random rank-2-left-block cameras G @ A (G a random 3x3 with a non-zero third row)."""
    a = affine_cameras(rng, n)
    g = rng.normal(size=(n, 3, 3))
    return g @ a


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)
