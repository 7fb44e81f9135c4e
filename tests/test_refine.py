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
from lcfact.geometry.refine import (
    in_inverse_depth,
    project_packed,
    refine_packed,
    refine_points,
)
from lcfact.kernels import dispatch
from lcfact.kernels.factorize import factorize
from lcfact.kernels.observations import reproject
from lcfact.kernels.triangulate import triangulate

sys.path.insert(0, str(ROOT / "tests" / "benchmarks"))
from synth import write_model  # noqa: E402

MODELS = ["SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV", "OPENCV_FISHEYE",
          "FULL_OPENCV", "SIMPLE_RADIAL_FISHEYE", "RADIAL_FISHEYE", "SIMPLE_FISHEYE", "FISHEYE",
          "FOV", "THIN_PRISM_FISHEYE", "RAD_TAN_THIN_PRISM_FISHEYE", "SIMPLE_DIVISION", "DIVISION",
          "EUCM"]
SEEN_BEHIND = ("SIMPLE_DIVISION", "DIVISION", "EUCM")
"""Models whose projection of a point behind the camera is not its mirror image's."""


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
    pixel, jac, _ = project_packed(packed, scene.obs_view, x)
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


def directions(rng, n: int = 4000) -> np.ndarray:
    """Camera-frame points (n * 3 + 4, 3): out to 85 degrees off the axis, near the axis
    (1e-9..0.1 rad: r -> 0), behind the camera (95..175 degrees), and at |z| < eps."""
    ang = np.concatenate([rng.uniform(0, np.radians(85), n), 10 ** rng.uniform(-9, -1, n),
                          rng.uniform(np.radians(95), np.radians(175), n)])
    az = rng.uniform(0, 2 * np.pi, len(ang))
    d = np.stack([np.sin(ang) * np.cos(az), np.sin(ang) * np.sin(az), np.cos(ang)], axis=1)
    d *= rng.uniform(0.5, 50, (len(ang), 1))
    return np.concatenate([d, [[0, 0, 1.0], [0.1, 0.2, 1e-17], [0.1, 0.2, -1e-17],
                               [0.1, 0.2, 3e-16]]])


def in_camera_frame(scene) -> Packed:
    """The scene's packed models with every view at the world frame ([I | 0])."""
    packed = pack(scene)
    assert packed is not None
    eye = np.tile(np.eye(3, 4).ravel(), (len(packed.code), 1))
    return Packed(packed.code, packed.intrinsics, eye)


@pytest.mark.parametrize("model", MODELS)
def test_projection_equals_pycolmap_centre_wide_and_behind(model, rng):
    """pycolmap's ``img_from_cam`` (no cheirality check), with and without the Jacobian, to
    1e-9 px within 10^3 px of the principal point (the image), to 1e-12 relative beyond
    (behind the camera the division model's ``z + sqrt(...)`` cancels in pycolmap's formula
    as in ours); NaN exactly where it gives NaN; the Jacobian equals central differences
    there too."""
    from lcfact.kernels import pycolmap

    scene = synthetic(model, 500)
    packed = in_camera_frame(scene)
    x = directions(rng)
    view = np.zeros(len(x), dtype=np.int64)
    pixel, jac, depth = project_packed(packed, view, x)
    # without the Jacobian, the same pixels bit for bit, and the depth either way
    alone, none, depth_alone = project_packed(packed, view, x, jacobian=False)
    assert none is None
    np.testing.assert_array_equal(alone, pixel)
    np.testing.assert_array_equal(depth, x[:, 2])
    np.testing.assert_array_equal(depth_alone, x[:, 2])
    ref = pycolmap.project(scene.camera_models[0], x)
    np.testing.assert_array_equal(np.isnan(pixel), np.isnan(ref))
    ok = ~np.isnan(ref).any(axis=1)
    assert ok[:8000].all() and (model in SEEN_BEHIND or ok[8000:12001].all())
    err = np.abs(pixel - ref)[ok].max(axis=1)
    size = np.abs(ref[ok] - packed.intrinsics[0, 2:4]).max(axis=1)
    assert (err <= np.maximum(1e-9, 1e-12 * size)).all(), err.max()
    # central differences, away from |z| ~ 0 and from FOV's switch of formula at r^2 = 1e-4
    r2 = (x[:, 0] ** 2 + x[:, 1] ** 2) / x[:, 2] ** 2
    keep = ok & (np.abs(x[:, 2]) > 1e-3 * np.linalg.norm(x, axis=1)) & (
        np.abs(r2 - 1e-4) > 1e-5)
    x, jac = x[keep], jac[keep]
    h = 1e-6 * np.linalg.norm(x, axis=1)
    scale = np.abs(jac).max(axis=(1, 2))[:, None]
    for k in range(3):
        step = np.zeros_like(x)
        step[:, k] = h
        numeric = (project_packed(packed, view[keep], x + step, jacobian=False)[0]
                   - project_packed(packed, view[keep], x - step, jacobian=False)[0]) / (
            2 * h[:, None])
        assert (np.abs(jac[:, :, k] - numeric) <= 1e-5 * (np.abs(numeric) + scale)).all()


def test_mixed_models_project_as_each_alone():
    """Views with different models in one scene: each observation as its own model gives."""
    scenes = [synthetic(m, 1500) for m in ("OPENCV", "OPENCV_FISHEYE", "FULL_OPENCV",
                                           "SIMPLE_RADIAL", "FOV", "THIN_PRISM_FISHEYE",
                                           "RAD_TAN_THIN_PRISM_FISHEYE", "DIVISION", "EUCM")]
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


@pytest.mark.parametrize("model", [m for m in MODELS if m not in
                                   ("FOV", "SIMPLE_DIVISION", "DIVISION", "EUCM")])
def test_numpy_undistortion_equals_pycolmap(model):
    """The numpy Newton inversion (the compiled kernel's, vectorized) against pycolmap's
    cam_from_img, which stops at a step of 1e-5 (lcfact runs to roundoff)."""
    from lcfact.geometry.refine import undistort_packed
    from lcfact.kernels import pycolmap as pc

    scene = synthetic(model, 4000)
    packed = pack(scene)
    assert packed is not None
    got = undistort_packed(packed, scene.obs_view, scene.obs_xy)
    for v in range(len(scene.cameras)):
        at = scene.obs_view == v
        ref = pc.undistort(scene.camera_models[v], scene.obs_xy[at])
        np.testing.assert_allclose(got[at], ref, atol=5e-8, rtol=0)


def test_a_run_without_numba_imports_no_pycolmap():
    """The numpy path projects and undistorts the written-out models itself."""
    import subprocess

    code = ("import sys; from lcfact.cli import main; "
            "sys.argv = ['lcfact', 'triangulate', sys.argv[1], '--refine', '--json']; "
            "import contextlib, io\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    try:\n        main()\n    except SystemExit:\n        pass\n"
            "print('pycolmap' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code, str(ROOT / "fixtures" / "colmap-bartoszek")],
                         capture_output=True, text=True, check=True,
                         env={**__import__("os").environ, "LCFACT_NO_JIT": "1"})
    assert out.stdout.strip().splitlines()[-1] == "False"


def test_a_step_in_inverse_depth_is_straight_there(rng):
    """``x + e / k`` has the inverse-depth coordinates ``(u/z, v/z, 1/z)`` of ``x`` plus
    their linear change along ``e`` (the Gauss-Newton step taken in those coordinates);
    where that change passes through infinity (k <= 0), and for a parallel view, the step
    stays straight."""
    n = 2000
    view = rng.normal(size=(n, 3, 4))
    x, e = rng.normal(size=(n, 3)), 0.3 * rng.normal(size=(n, 3))
    c = np.einsum("nij,nj->ni", view[:, :, :3], x) + view[:, :, 3]
    dc = np.einsum("nij,nj->ni", view[:, :, :3], e)
    keep = np.abs(c[:, 2]) > 0.3
    view, x, e, c, dc = view[keep], x[keep], e[keep], c[keep], dc[keep]
    factor = in_inverse_depth(tuple(x.T), tuple(e.T), tuple(view[:, 2].T))
    z, dz = c[:, 2], dc[:, 2]
    linear = np.stack([c[:, 0] / z + dc[:, 0] / z - c[:, 0] * dz / z**2,
                       c[:, 1] / z + dc[:, 1] / z - c[:, 1] * dz / z**2, 1 / z - dz / z**2], 1)
    moved = np.einsum("nij,nj->ni", view[:, :, :3], x + factor[:, None] * e) + view[:, :, 3]
    ahead = 1 - dz / z > 0
    assert ahead.sum() > 500 and (~ahead).sum() > 20
    got = moved[:, :2] / moved[:, 2:], 1 / moved[:, 2]
    np.testing.assert_allclose(np.column_stack(got)[ahead], linear[ahead], rtol=1e-9,
                               atol=1e-9 * np.abs(linear[ahead]).max())
    np.testing.assert_array_equal(factor[~ahead], 1.0)
    parallel = (np.zeros(len(x)), np.zeros(len(x)), np.zeros(len(x)), np.ones(len(x)))
    np.testing.assert_array_equal(in_inverse_depth(tuple(x.T), tuple(e.T), parallel), 1.0)


@pytest.mark.parametrize("model", ["OPENCV", "OPENCV_FISHEYE"])
@pytest.mark.parametrize("compiled", [False, True])
def test_narrow_baselines_converge_in_one_step(model, compiled, tmp_path):
    """1000 images 0.36 degrees apart on the ring, each point seen by 2-8 consecutive ones:
    from the symmedian point the first Gauss-Newton step in inverse depth lands, the second
    confirms it, and every point converges within 3 iterations (straight steps took 4, and
    more from classic LM's damping of 1e-3)."""
    if compiled and not dispatch.usable():
        pytest.skip("the compiled kernels do not load here")
    scene = read_scene(str(write_model(tmp_path / "m", 20000, model, per_image=True,
                                       images=1000)))
    packed = pack(scene)
    assert packed is not None
    start = triangulate(scene, factorize(scene.cameras), jit=False).xyz
    g = scene.by_track
    view, xy = g.sort(scene.obs_view), g.sort(scene.obs_xy)
    if compiled:
        from lcfact.kernels import numba_camera_models

        xyz, cost_start, cost, converged, iterations = numba_camera_models.refine_tracks(
            g.offsets, view, xy, start, packed, 50, 1e-10)
    else:
        r = refine_packed(packed, g.offsets, view, xy, start)
        cost_start, cost, converged, iterations = r.cost_start, r.cost, r.converged, r.iterations
    assert converged.all() and (cost <= cost_start).all()
    assert iterations <= 3


def test_both_paths_step_straight_where_inverse_depth_passes_infinity(tmp_path):
    """Points started at a tenth of their depth along their first view's ray: there most
    first Gauss-Newton steps more than double that depth (k = 1 - dz/z <= 0), so they are taken
    straight (in inverse depth it would pass through infinity and land behind the view).
    One iteration on each path gives ``start + e`` for those points, the compiled kernel's
    within roundoff of numpy's."""
    if not dispatch.usable():
        pytest.skip("the compiled kernels do not load here")
    from lcfact.kernels import numba_camera_models

    scene = read_scene(str(write_model(tmp_path / "m", 4000, "OPENCV", per_image=True,
                                       images=100)))
    packed = pack(scene)
    assert packed is not None
    g = scene.by_track
    view, xy = g.sort(scene.obs_view), g.sort(scene.obs_xy)
    pose = packed.transform[view[g.offsets[:-1]]].reshape(-1, 3, 4)
    centre = -np.einsum("nji,nj->ni", pose[:, :, :3], pose[:, :, 3])
    start = centre + 0.1 * (triangulate(scene, factorize(scene.cameras), jit=False).xyz - centre)

    track = np.repeat(np.arange(len(start)), np.diff(g.offsets))
    p, jac, _ = project_packed(packed, view, start[track])
    assert jac is not None
    r = p - xy
    h = np.zeros((len(start), 3, 3))
    np.add.at(h, track, np.einsum("mki,mkj->mij", jac, jac))
    grad = np.zeros((len(start), 3))
    np.add.at(grad, track, np.einsum("mki,mk->mi", jac, r))
    e = -np.linalg.solve(h, grad[..., None])[..., 0]  # Gauss-Newton (damping 1e-9 aside)
    row = pose[:, 2]
    k = 1 - np.einsum("ni,ni->n", row[:, :3], e) / (
        np.einsum("ni,ni->n", row[:, :3], start) + row[:, 3])
    through = k <= 0
    assert through.sum() > 100 and (~through).sum() > 0
    np.testing.assert_array_equal(
        in_inverse_depth(tuple(start.T), tuple(e.T), tuple(row.T))[through], 1.0)

    numpy_step = refine_packed(packed, g.offsets, view, xy, start, max_iterations=1).xyz
    compiled_step = numba_camera_models.refine_tracks(g.offsets, view, xy, start, packed, 1,
                                                      1e-10)[0]
    scale = np.abs(e[through]).max()
    np.testing.assert_allclose(numpy_step[through], (start + e)[through], rtol=0,
                               atol=1e-6 * scale)
    # each point to roundoff of its own step (1/k magnifies the step's rounding)
    step = np.linalg.norm(numpy_step - start, axis=1)
    assert (np.abs(compiled_step - numpy_step).max(axis=1) <= 1e-9 * step + 1e-12 * scale).all()
