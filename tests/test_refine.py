"""The numpy refinement with analytic Jacobians: its projection equals pycolmap's, its
Jacobian central differences, and its refined points the numeric-Jacobian path's."""

from __future__ import annotations

import sys
import tempfile

import numpy as np
import pytest
from conftest import ROOT

from lcfact import read_scene
from lcfact.geometry.camera_models import Packed, pack
from lcfact.geometry.refine import project_packed, refine_packed, refine_points
from lcfact.kernels.factorize import factorize
from lcfact.kernels.observations import reproject
from lcfact.kernels.triangulate import triangulate

sys.path.insert(0, str(ROOT / "tests" / "benchmarks"))
from synth import write_model  # noqa: E402

MODELS = ["SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV", "OPENCV_FISHEYE",
          "FULL_OPENCV", "SIMPLE_RADIAL_FISHEYE", "RADIAL_FISHEYE", "SIMPLE_FISHEYE", "FISHEYE"]


def synthetic(model: str, n: int = 3000):
    with tempfile.TemporaryDirectory() as tmp:
        return read_scene(str(write_model(f"{tmp}/m", n, model, per_image=True)))


@pytest.mark.parametrize("model", MODELS)
def test_projection_equals_pycolmap_and_jacobian_differences(model):
    scene = synthetic(model)
    packed = pack(scene)
    assert packed is not None
    tri = triangulate(scene, factorize(scene.cameras), jit=False)
    x = tri.xyz[scene.obs_track]
    pixel, jac = project_packed(packed, scene.obs_view, x)
    ref = reproject(scene, tri.xyz, scene.obs_track, scene.obs_view)[0]  # through pycolmap
    assert np.abs(pixel - ref).max() < 1e-9
    h = 1e-6 * np.maximum(1.0, np.abs(x).max(axis=1))
    for k in range(3):
        step = np.zeros_like(x)
        step[:, k] = h
        numeric = (project_packed(packed, scene.obs_view, x + step, jacobian=False)[0]
                   - project_packed(packed, scene.obs_view, x - step, jacobian=False)[0]) / (
            2 * h[:, None])
        assert jac is not None
        np.testing.assert_allclose(jac[:, :, k], numeric, rtol=1e-5,
                                   atol=1e-6 * np.abs(jac).max())


def test_mixed_models_project_as_each_alone():
    """Views with different models in one scene: each observation as its own model gives."""
    scenes = [synthetic(m, 1500) for m in ("OPENCV", "OPENCV_FISHEYE", "FULL_OPENCV",
                                           "SIMPLE_RADIAL")]
    parts = [pack(s) for s in scenes]
    assert all(p is not None for p in parts)
    packed = Packed(*(np.concatenate([getattr(p, f) for p in parts]) for f in Packed._fields))
    offsets = np.cumsum([0] + [len(s.cameras) for s in scenes])
    views, xs, refs = [], [], []
    for s, p, o in zip(scenes, parts, offsets, strict=False):
        x = s.points[s.obs_track]
        views.append(s.obs_view + o)
        xs.append(x)
        refs.append(project_packed(p, s.obs_view, x)[0])
    got = project_packed(packed, np.concatenate(views), np.concatenate(xs))[0]
    np.testing.assert_array_equal(got, np.concatenate(refs))


@pytest.mark.parametrize("model", MODELS)
def test_refined_points_equal_the_numeric_path(model):
    scene = synthetic(model)
    packed = pack(scene)
    assert packed is not None
    start = triangulate(scene, factorize(scene.cameras), jit=False).xyz
    g = scene.by_track
    a = refine_packed(packed, g.offsets, g.sort(scene.obs_view), g.sort(scene.obs_xy), start)
    b = refine_points(lambda x: reproject(scene, x, scene.obs_track, scene.obs_view)[0],
                      scene.obs_xy, scene.obs_track, start)
    np.testing.assert_allclose(a.cost, b.cost, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(a.xyz, b.xyz, rtol=1e-6, atol=1e-8)
    assert (a.cost <= a.cost_start).all() and a.converged.all()
