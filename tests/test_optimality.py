"""Refined points are per-point L2 optima, checked independently: scipy's ``least_squares``,
started at lcfact's refined point and projecting through pycolmap's own camera model (or the
3x4 matrix for linear cameras), lowers no point's cost by more than 1e-6 relative, for the
numpy and for the compiled refinement."""

from __future__ import annotations

import sys

import numpy as np
import pycolmap
import pytest
import scipy.optimize
from conftest import BARTOSZEK, DINO, HEXGP_BIN, HOUSE, ROOT

import lcfact
from lcfact.kernels import dispatch

SAMPLE = 150
"""Points checked per model (a seeded sample), each a small least-squares problem."""


def _residuals(scene, track: int):
    """The residual function of one track's point, written with pycolmap / numpy only."""
    members = scene.by_track.members(track)
    views, observed = scene.obs_view[members], scene.obs_xy[members]
    if scene.camera_models is None:
        cams = scene.cameras[views]

        def linear(x: np.ndarray) -> np.ndarray:
            h = cams @ np.append(x, 1.0)
            return (h[:, :2] / h[:, 2:3] - observed).ravel()

        return linear
    cameras = []
    for v in views:
        cm = scene.camera_models[v]
        cam = pycolmap.Camera.create_from_model_name(cm.camera_id, cm.model, 1.0, cm.width,
                                                     cm.height)
        cam.params = list(cm.params)
        cameras.append((cam, scene.cam_from_world[v]))

    def colmap(x: np.ndarray) -> np.ndarray:
        out = []
        for (cam, rt), xy in zip(cameras, observed, strict=True):
            xc = rt[:, :3] @ x + rt[:, 3]
            out.append(np.asarray(cam.img_from_cam(xc[None], check_cheirality=False))[0] - xy)
        return np.concatenate(out)

    return colmap


def _models():
    sys.path.insert(0, str(ROOT / "tests" / "benchmarks"))
    from synth import write_model

    return write_model


@pytest.mark.parametrize("jit", [False, True], ids=["numpy", "compiled"])
@pytest.mark.parametrize("source", ["house", "dino", "bartoszek", "hexgp", "OPENCV_FISHEYE",
                                    "FULL_OPENCV"])
def test_refined_points_are_l2_optima(source, jit, tmp_path):
    if jit and not dispatch.usable():
        pytest.skip("the compiled kernels do not load here")
    paths = {"house": HOUSE, "dino": DINO, "bartoszek": BARTOSZEK, "hexgp": HEXGP_BIN}
    path = paths.get(source) or _models()(tmp_path / "m", 20_000, source)
    scene = lcfact.read(str(path))
    factors = lcfact.factorize(scene.cameras)
    refined = lcfact.triangulate(scene, factors, refine=True, jit=jit).refined
    assert refined is not None
    live = np.flatnonzero(np.isfinite(refined.xyz).all(axis=1) & (scene.by_track.sizes >= 2))
    sample = np.random.default_rng(0).choice(live, min(SAMPLE, len(live)), replace=False)
    worst = 0.0
    for t in sample:
        fun = _residuals(scene, int(t))
        start = refined.xyz[t]
        ours = 0.5 * float(fun(start) @ fun(start))
        best = scipy.optimize.least_squares(fun, start, method="lm", xtol=1e-15, ftol=1e-15,
                                            gtol=1e-15)
        gain = (ours - best.cost) / max(ours, 1e-300)
        worst = max(worst, gain)
        assert gain <= 1e-6, (int(t), ours, best.cost)
    assert worst <= 1e-6
