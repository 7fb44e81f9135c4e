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


# ------------------------------------------------------------ comparing two numerical paths
#
# The compiled (numba) and numpy paths, and numpy itself on two CPUs, evaluate the same
# formulas, but not with the same last bits: numpy picks SIMD kernels for its transcendental
# functions at run time (arctan2, sin, cos within a few ulp of each other), numba compiles its
# own for the host CPU. Basic arithmetic (+ - * / sqrt) is correctly rounded everywhere, so
# discrete outputs decided from it (class, refusal, side, permutation) are compared exactly;
# every float is compared within ``ULPS`` units of roundoff times the condition number of the
# camera (or track) times the size of the terms it is computed from. A quantity computed by
# cancellation (d = f - n.S) gets the size of what cancelled, not its own.

EPS = float(np.finfo(np.float64).eps)
ULPS = 64
"""Units of roundoff allowed, per unit of condition and size: a few ulp in each
transcendental, the factor-3 slack of the condition estimates and the few operations an error
passes through. A bug of relative size 1e-8 stays 1e4 times above it at condition 1e3."""


def assert_within(got, ref, tol, what: str = "", period: float | None = None) -> None:
    """``|got - ref| <= tol`` entrywise (tol broadcast); NaN and inf must match exactly.

    With ``period`` (angles: 2 pi) the difference is taken modulo it (-pi and pi are the same
    angle). The message names the worst entry and its ratio to the tolerance.
    """
    got, ref = np.asarray(got, dtype=np.float64), np.asarray(ref, dtype=np.float64)
    tol = np.broadcast_to(np.asarray(tol, dtype=np.float64), ref.shape)
    assert got.shape == ref.shape, (what, got.shape, ref.shape)
    diff = np.abs(got - ref)
    if period is not None:
        diff = np.minimum(diff, period - np.mod(diff, period))
    same = (got == ref) | (np.isnan(got) & np.isnan(ref))
    with np.errstate(invalid="ignore"):
        bad = ~same & ~(diff <= tol)
    if bad.any():
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(bad, diff / tol, -np.inf)
        i = np.unravel_index(int(np.nanargmax(np.where(np.isnan(ratio), np.inf, ratio))),
                             ref.shape)
        raise AssertionError(
            f"{what}: {int(bad.sum())} of {ref.size} entries differ beyond their tolerance; "
            f"worst at {tuple(int(j) for j in i)}: {got[i]!r} vs {ref[i]!r}, "
            f"|diff| {diff[i]:.3g} = {ratio[i]:.3g} x tolerance {tol[i]:.3g}")


def row_condition(cameras) -> np.ndarray:
    """Per camera, sigma1/sigma3 (pinhole) or sigma1/sigma2 (rank-2 M) of the left 3x3 block
    M with its nonzero rows scaled to unit length.

    Unlike sigma1/sigma3 of M itself (``conditioning(P)["m"]``, ~1/f for a camera in pixels),
    this does not change when the image axes are rescaled: it measures how nearly parallel
    the planes of P's rows are, which is what the centre and the normal depend on (it bounds
    Skeel's condition number ``|| |M^-1| |M| ||``, which governs relative roundoff in P).
    """
    m = np.asarray(cameras, dtype=np.float64).reshape(-1, 3, 4)[:, :, :3]
    norm = np.linalg.norm(m, axis=2, keepdims=True)
    s = np.linalg.svd(m / np.where(norm > 0, norm, 1.0), compute_uv=False)
    full = s[:, 2] > 1e-12 * s[:, 0]
    with np.errstate(divide="ignore"):
        return np.where(full, s[:, 0] / s[:, 2], s[:, 0] / s[:, 1])


def factor_tolerances(fact, cameras, ulps: float = ULPS) -> dict[str, np.ndarray]:
    """Per camera, the absolute tolerance of every parameter, ``scale`` and ``residual`` of
    ``fact`` (the reference factorization of ``cameras``) against another path's.

    ``e = ulps * eps * kappa`` with kappa from :func:`row_condition`. Then, per quantity,
    ``e`` times the size of the terms it is made of, following the formulas of
    :mod:`lcfact.geometry.factorize`:

    - lengths of the image plane (f, u, v; sigma, rho for parallel cameras): e * L with
      L = |f| (1 + |sigma| + |tau|) + |u| + |v| (the size of K), or |sigma| + |rho| (1 + |tau|)
      + |u| + |v|; ratios and angles of the 2D affinity (tau, alpha; pinhole sigma):
      e * L / |f| (or / |rho|);
    - the unit normal (r, c): e; theta = atan2(n_y, n_x): e / r;
    - the centre S: e * |S| per coordinate;
    - d = f - n.S: e * (L + 4 |S|) (the size of what cancels, not |d|);
    - u_s, v_s = (Q S)_xy + t with t = -(n_x, n_y) d / (1 + n_z) (plus mirror):
      e * (L + 12 |S| + 2 |d|); the minus mirror's t = -(cos, sin) theta d (1 + n_z) / r
      grows as 1/r, and so does its tolerance;
    - lambda1, lambda2 (|lambda| <= 1, from M's null vector): e * (1 + |lambda1| + |lambda2|);
    - scale: e * |scale|; residual (relative, ~1e-16): e.

    Cameras without factors get tolerance 0 (their values are NaN in both paths).
    """
    kappa = row_condition(cameras)
    n = len(fact)
    tol = {k: np.zeros(n) for k in [*fact.values, "scale", "residual"]}
    for kind in ("pinhole", "affine", "general"):
        idx = np.flatnonzero(fact.ok & (fact.kind == kind))
        if not len(idx):
            continue
        a = {k: np.abs(v[idx]) for k, v in fact.values.items()}
        r = a["r"]
        e = ulps * EPS * kappa[idx]
        t: dict[str, np.ndarray] = {}
        if kind == "pinhole":
            size = a["f"] * (1 + a["sigma"] + a["tau"]) + a["u"] + a["v"]
            centre = np.sqrt(a["x_s"] ** 2 + a["y_s"] ** 2 + a["z_s"] ** 2)
            t.update(f=e * size, u=e * size, v=e * size, sigma=e * size / a["f"],
                     tau=e * size / a["f"], alpha=e * size / a["f"], x_s=e * centre,
                     y_s=e * centre, z_s=e * centre, d=e * (size + 4 * centre))
            us = e * (size + 12 * centre + 2 * a["d"])
            if fact.mirror.value == "minus":
                with np.errstate(divide="ignore", invalid="ignore"):
                    us = us * (1 + 6 / r) + 4 * e * a["d"] / r**2
            t.update(u_s=us, v_s=us)
        else:
            size = a["sigma"] + a["rho"] * (1 + a["tau"]) + a["u"] + a["v"]
            t.update(u=e * size, v=e * size, sigma=e * size, rho=e * size,
                     tau=e * size / a["rho"], alpha=e * size / a["rho"])
            if kind == "general":
                lam = e * (1 + a["lambda1"] + a["lambda2"])
                t.update(lambda1=lam, lambda2=lam)
        with np.errstate(divide="ignore"):
            t.update(r=e, c=e, theta=np.where(r > 0, e / r, e))
        t.update(scale=e * np.abs(fact.scale[idx]), residual=e)
        for k, v in t.items():
            tol[k][idx] = v
    return tol


ANGLES = ("alpha", "theta")


def assert_factorizations_close(got, ref, cameras, ulps: float = ULPS) -> None:
    """Two factorizations of ``cameras`` by different paths: the same classes, refusals,
    sides and permutations, and numbers within :func:`factor_tolerances` of ``ref``."""
    np.testing.assert_array_equal(got.kind, ref.kind)
    assert got.error == ref.error
    np.testing.assert_array_equal(got.in_front, ref.in_front)
    np.testing.assert_array_equal(got.perm, ref.perm)
    assert set(got.values) == set(ref.values)
    tol = factor_tolerances(ref, cameras, ulps)
    for k in ref.values:
        assert_within(got.values[k], ref.values[k], tol[k], k,
                      period=2 * np.pi if k in ANGLES else None)
    assert_within(got.scale, ref.scale, tol["scale"], "scale")
    assert_within(got.residual, ref.residual, tol["residual"], "residual")


def symmedian_tolerance(geom, track, view, xy, ref, ulps: float = ULPS) -> np.ndarray:
    """Per track, the absolute tolerance of its symmedian point ``ref.xyz`` against another
    path's: ``ulps * eps * cond * (|X| + max |X_i|)`` with cond the normal matrix's condition
    number and X_i the lines' points (the right-hand side is a sum of them)."""
    from lcfact.geometry.rays import rays

    x, _ = rays(geom, view, xy)
    size = np.linalg.norm(x, axis=1)
    keep = np.isfinite(size)
    reach = np.zeros(len(ref.xyz))
    np.maximum.at(reach, track[keep], size[keep])
    with np.errstate(invalid="ignore"):
        return ulps * EPS * ref.cond * (np.linalg.norm(ref.xyz, axis=1) + reach)


def assert_symmedians_close(got, ref, tol, ulps: float = ULPS) -> None:
    """Two symmedian results: the same line counts; points within ``tol`` (per track, see
    :func:`symmedian_tolerance`); condition numbers within ``ulps * eps * cond`` relative
    (the smallest eigenvalue moves by eps times the largest)."""
    np.testing.assert_array_equal(got.views, ref.views)
    assert_within(got.xyz, ref.xyz, tol[:, None], "xyz")
    with np.errstate(invalid="ignore"):
        assert_within(got.cond, ref.cond, ulps * EPS * ref.cond**2, "cond")


class StepRecorder:
    """A progress (``lcfact.progress.Step``) that records each step as ``[name, total,
    counted]``."""

    def __init__(self) -> None:
        self.steps: list[list] = []

    def __call__(self, name: str, total: int | None = None, unit: str = "") -> None:
        self.steps.append([name, total, 0])

    def advance(self, n: int = 1) -> None:
        self.steps[-1][2] += n

    def note(self, text: str) -> None:
        """Notes are not recorded."""
