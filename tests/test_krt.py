"""KRt from the LC factors against scipy's RQ, the paper's QR route and pycolmap."""

from __future__ import annotations

import numpy as np
import pycolmap
import pytest
import scipy.linalg
from conftest import COLMAP_MODELS, EPS, FIXTURES, HOUSE, ULPS, pinhole_cameras, row_condition

from lcfact import read_scene
from lcfact.geometry.krt import by_rq, from_lc
from lcfact.kernels.factorize import factorize

MODES = [("plus", "negative"), ("plus", "positive"), ("minus", "negative"),
         ("minus", "positive")]


def scipy_krt(p: np.ndarray):
    """scipy.linalg.rq with the signs of docs/conventions.md §5 (positive diagonal, det R = 1)."""
    k, r = scipy.linalg.rq(p[:, :3])
    d = np.diag(np.sign(np.diag(k)))
    k, r = k @ d, d @ r
    scale = k[2, 2]
    k = k / scale
    if np.linalg.det(r) < 0:
        r, scale = -r, -scale
    return k, r, scale


@pytest.mark.parametrize("mirror,f_sign", MODES)
def test_lc_krt_equals_scipy_rq(rng, mirror, f_sign):
    p, *_ = pinhole_cameras(rng, 2000)
    fact = factorize(p, mirror=mirror, f_sign=f_sign)
    lc = from_lc(fact.values, fact.scale, mirror)
    tol = ULPS * EPS * row_condition(p)  # two backward-stable routes: roundoff times kappa
    for i in range(len(p)):
        k, r, scale = scipy_krt(p[i])
        assert np.linalg.norm(lc.K[i] - k) / np.linalg.norm(k) <= tol[i]
        assert np.abs(lc.R[i] - r).max() <= tol[i]
        assert lc.scale[i] == pytest.approx(scale, rel=tol[i])
    assert np.allclose(np.linalg.det(lc.R), 1.0, atol=1e-12)
    rebuilt = lc.scale[:, None, None] * (lc.K @ np.concatenate([lc.R, lc.t[:, :, None]], 2))
    assert (np.linalg.norm(rebuilt - p, axis=(1, 2)) / np.linalg.norm(p, axis=(1, 2))
            <= 1e-12).all()


def test_vectorized_rq_equals_scipy(rng):
    p, *_ = pinhole_cameras(rng, 500)
    rq = by_rq(p)
    tol = ULPS * EPS * row_condition(p)  # numpy's QR and LAPACK's RQ: roundoff times kappa
    for i in range(len(p)):
        k, r, scale = scipy_krt(p[i])
        np.testing.assert_allclose(rq.K[i], k, rtol=0, atol=tol[i] * np.abs(k).max())
        np.testing.assert_allclose(rq.R[i], r, rtol=0, atol=tol[i])


@pytest.mark.parametrize("path", COLMAP_MODELS, ids=lambda p: str(p.relative_to(FIXTURES)))
def test_lc_krt_equals_pycolmap(path):
    scene = read_scene(str(path))
    fact = factorize(scene.cameras)
    lc = from_lc(fact.values, fact.scale, fact.mirror)
    rec = pycolmap.Reconstruction(str(path))
    for view, iid in enumerate(sorted(rec.reg_image_ids())):
        im = rec.images[iid]
        k = im.camera.calibration_matrix()
        np.testing.assert_allclose(lc.K[view], k, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(lc.R[view], im.cam_from_world().rotation.matrix(),
                                   atol=1e-12)
        np.testing.assert_allclose(lc.centre[view], im.projection_center(), rtol=1e-10,
                                   atol=1e-10)
        assert lc.scale[view] == pytest.approx(1.0, rel=1e-12)


def test_house_krt_reconstructs():
    scene = read_scene(str(HOUSE))
    fact = factorize(scene.cameras)
    lc = from_lc(fact.values, fact.scale, fact.mirror)
    rebuilt = lc.scale[:, None, None] * (lc.K @ np.concatenate([lc.R, lc.t[:, :, None]], 2))
    np.testing.assert_allclose(rebuilt, scene.cameras, rtol=0, atol=1e-12 * np.abs(
        scene.cameras).max())
