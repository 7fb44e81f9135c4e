"""The compiled kernels (numba) and the numpy paths give the same results, to roundoff.

Not bit for bit: the two paths (and numpy on two CPUs) round transcendental functions
differently; see ``assert_within`` and its neighbours in conftest.py for the tolerances.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import (
    affine_cameras,
    assert_factorizations_close,
    assert_symmedians_close,
    general_cameras,
    pinhole_cameras,
    symmedian_tolerance,
)

from lcfact.geometry.factorize import PARAM_NAMES, rebuild
from lcfact.kernels import dispatch, native
from lcfact.kernels.factorize import factorize

pytestmark = pytest.mark.skipif(not dispatch.AVAILABLE, reason="numba is not installed")

ROUND_TRIP = 1e-12
"""The project's standard: the product of the LC factors gives P back to this, relative."""


def batch(rng) -> np.ndarray:
    p, *_ = pinhole_cameras(rng, 50_000)
    specials = np.array([
        [[800.0, 0, 320, 10], [0, 800, 240, 20], [0, 0, 1, 5]],      # r = 0 (minus: refused)
        [[800.0, 0, 320, 10], [0, 0, 800, 20], [0, 1, 0, 5]],        # r = 1
        [[1.0, 0, 0, 0], [0, 1, 0, 0], [1, 1, 0, 0]],                # invalid
        [[800.0, 0, 320, 10], [0, 800, 240, 20], [0, 0, -1, 5]],     # n = -e3
    ])
    return np.concatenate([p[:100], specials, affine_cameras(rng, 50), general_cameras(rng, 50),
                           p[100:]])


def round_trip_error(fact, cams: np.ndarray) -> np.ndarray:
    ok = fact.ok & (fact.kind == "pinhole")
    vals = {k: fact.values[k][ok] for k in PARAM_NAMES["pinhole"] + ("c",)}
    back = rebuild("pinhole", vals, fact.scale[ok], mirror=fact.mirror)
    return np.linalg.norm(back - cams[ok], axis=(1, 2)) / np.linalg.norm(cams[ok], axis=(1, 2))


@pytest.mark.parametrize("mirror", ["plus", "minus"])
@pytest.mark.parametrize("f_sign", ["negative", "positive"])
def test_jit_equals_numpy(rng, mirror, f_sign):
    cams = batch(rng)
    a = factorize(cams, mirror=mirror, f_sign=f_sign, jit=True)
    b = factorize(cams, mirror=mirror, f_sign=f_sign, jit=False)
    assert_factorizations_close(a, b, cams)
    assert round_trip_error(a, cams).max() <= ROUND_TRIP
    assert round_trip_error(b, cams).max() <= ROUND_TRIP


def altered(fact, name: str, how):
    """``fact`` with ``how`` applied to one quantity (a parameter or ``scale``)."""
    from lcfact.geometry.factorize import Factorization

    values, scale = dict(fact.values), fact.scale
    if name == "scale":
        scale = how(scale)
    else:
        values[name] = how(values[name])
    return Factorization(fact.kind, values, fact.perm, scale, fact.residual, fact.in_front,
                         fact.error, fact.mirror, fact.f_sign)


def test_comparison_catches_bugs(rng):
    """The tolerances of test_jit_equals_numpy pass ulp-level noise in the transcendentals and
    fail a sign error or a perturbation of 1e-8 in any single quantity."""
    from lcfact.geometry.factorize import _compose_soa

    cams = batch(rng)[:5000]
    for mirror in ("plus", "minus"):
        ref = factorize(cams, mirror=mirror, jit=False)
        # what another CPU does: 4 ulp in every angle, and d, u_s, v_s recomposed from them
        noisy = ref
        for k in ("alpha", "theta"):
            noisy = altered(noisy, k, lambda x: x + 4 * np.spacing(x) * rng.choice([-1, 1],
                                                                                 len(x)))
        pin = ref.ok & (ref.kind == "pinhole")
        vals = {k: noisy.values[k][pin] for k in PARAM_NAMES["pinhole"] + ("c",)}
        extra = _compose_soa("pinhole", vals, ref.mirror, full=False)[3]
        for k in ("d", "u_s", "v_s"):
            noisy = altered(noisy, k, np.copy)
            noisy.values[k][pin] = extra[k]
        assert_factorizations_close(noisy, ref, cams)
        # ... which a fixed relative 1e-14 (the old test) would not pass: d cancels
        d, d_ref = noisy.values["d"][pin], ref.values["d"][pin]
        assert np.max(np.abs(d - d_ref) / np.abs(d_ref)) > 1e-14
        for name in [*ref.values, "scale"]:
            before = ref.scale if name == "scale" else ref.values[name]
            for how in (lambda x: x * (1 + 1e-8), lambda x: -x):
                bad = altered(ref, name, how)
                after = bad.scale if name == "scale" else bad.values[name]
                assert not np.array_equal(after, before, equal_nan=True), name
                with pytest.raises(AssertionError, match=f"^{name}: "):
                    assert_factorizations_close(bad, ref, cams)


def test_default_uses_numpy_for_small_batches(monkeypatch, rng):
    from lcfact.kernels import numba_factorize

    calls = []
    monkeypatch.setattr(numba_factorize, "pinhole_factors", lambda *a: calls.append(1))
    p, *_ = pinhole_cameras(rng, 10)
    factorize(p)
    assert calls == []
    gain = dispatch.GAIN_US["factorize"] * 1e-6  # seconds saved per camera
    minimum = int(dispatch.WARM_SECONDS / gain) + 1  # pays once the library is loaded
    native.library()
    assert dispatch.pays("factorize", minimum)
    monkeypatch.setenv("LCFACT_NO_JIT", "1")
    p, *_ = pinhole_cameras(rng, minimum)
    factorize(p)
    assert calls == []
    monkeypatch.delenv("LCFACT_NO_JIT")
    monkeypatch.setattr(native, "_library", None)  # as in a process that has not loaded it
    assert not dispatch.use_compiled("factorize", minimum)  # cold: not worth loading
    cold = dispatch.load_seconds(1)
    assert cold >= dispatch.COLD_SECONDS
    assert not dispatch.use_compiled("factorize", int(cold / gain) - 1)
    assert dispatch.use_compiled("factorize", int(cold / gain) + 1)


def test_steps_together_pay_for_loading_the_kernels(monkeypatch):
    """A run's steps are weighed together: each alone too small to load the compiled
    kernels for, all of them enough; once they are loaded, each step pays for its own kernel
    only."""
    monkeypatch.setattr(native, "_library", None)
    work = {k: int(0.6 * dispatch.load_seconds(4) / (dispatch.GAIN_US[k] * 1e-6 * 4))
            for k in ("symmedian", "angles", "camera_models", "refine")}
    assert not any(dispatch.pays(k, n) for k, n in work.items())
    assert not dispatch.worth_loading({k: n // 2 for k, n in work.items()})
    assert dispatch.worth_loading({k: 2 * n for k, n in work.items()})


def test_symmedian_kernel_equals_numpy(rng):
    import sys

    sys.path.insert(0, str(__import__("conftest").ROOT / "tests"))
    from test_triangulate import SETUPS, synthetic

    from lcfact.geometry.rays import view_geometry
    from lcfact.geometry.symmedian import Symmedian
    from lcfact.kernels.symmedian import triangulate_observations

    scene = synthetic(rng, SETUPS["mixed"], tracks=3000)
    xy = scene.obs_xy + rng.normal(0, 0.5, scene.obs_xy.shape)
    xy[5] = np.nan  # an observation without a ray
    geom = view_geometry(factorize(scene.cameras))
    args = (geom, scene.obs_track, scene.obs_view, xy, scene.num_tracks + 1)  # + empty track
    a = triangulate_observations(*args, jit=True)
    b = triangulate_observations(*args, jit=False)
    tol = symmedian_tolerance(geom, scene.obs_track, scene.obs_view, xy, b)
    assert_symmedians_close(a, b, tol)
    # still a sharp test: a relative error of 1e-8 or a sign error in the points fails it
    assert np.nanmedian(tol / np.linalg.norm(b.xyz, axis=1)) < 1e-9
    for bad in (b.xyz * (1 + 1e-8), -b.xyz):
        with pytest.raises(AssertionError):
            assert_symmedians_close(Symmedian(bad, b.views, b.cond), b, tol)
    assert np.isnan(a.xyz[-1]).all()


def test_angles_kernel_equals_numpy(rng, monkeypatch):
    """Triangulation angles, compiled and numpy: pinhole and parallel views, a view with
    neither, a ray of zero length, tracks of 0, 1 and many observations, NaN points; the
    kernel in chunks of whole tracks."""
    from lcfact.geometry.angles import triangulation_angles as numpy_angles
    from lcfact.kernels import numba_angles
    from lcfact.kernels.angles import triangulation_angles

    monkeypatch.setattr(numba_angles, "CHUNK_OBS", 1000)  # about 20 chunks

    sizes = rng.integers(0, 9, 5000)
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    views = 40
    view = rng.integers(0, views, int(offsets[-1]))
    centre = rng.normal(size=(views, 3))
    direction = np.full((views, 3), np.nan)
    centre[:6] = np.nan  # parallel views, one without a direction
    direction[:5] = rng.normal(size=(5, 3))
    xyz = 10 * rng.normal(size=(len(sizes), 3))
    xyz[::13] = np.nan
    t = int(np.flatnonzero((sizes > 2) & (np.arange(len(sizes)) % 13 != 0))[0])
    view[offsets[t]:offsets[t + 1]] = [20] + [21] * (sizes[t] - 1)
    xyz[t] = centre[20]  # a ray of zero length (angle 0 with every other), two equal rays
    a = triangulation_angles(xyz, offsets, view, centre, direction, jit=True)
    b = numpy_angles(xyz, offsets, view, centre, direction)
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    assert a[t] < 1e-7 and np.isnan(a[sizes < 2]).all()  # equal rays: 0 to roundoff
    assert np.isfinite(a[(sizes >= 2) & ~np.isnan(xyz[:, 0])]).mean() > 0.8
    # a sharp comparison: the second largest angle instead of the largest fails it
    assert np.nanmax(np.abs(a - b)) < 1e-12 < np.nanmax(np.abs(a - 0.99 * b))


@pytest.mark.parametrize("model", ["SIMPLE_RADIAL", "RADIAL", "OPENCV", "PINHOLE",
                                   "OPENCV_FISHEYE", "FULL_OPENCV", "SIMPLE_RADIAL_FISHEYE",
                                   "RADIAL_FISHEYE", "SIMPLE_FISHEYE", "FISHEYE", "FOV",
                                   "THIN_PRISM_FISHEYE", "RAD_TAN_THIN_PRISM_FISHEYE",
                                   "SIMPLE_DIVISION", "DIVISION", "EUCM"])
def test_refine_kernel_equals_numeric_path(model):
    import sys
    import tempfile

    from conftest import ROOT

    sys.path.insert(0, str(ROOT / "tests" / "benchmarks"))
    from synth import write_model

    from lcfact import read_scene
    from lcfact.kernels.triangulate import triangulate

    with tempfile.TemporaryDirectory() as tmp:
        scene = read_scene(str(write_model(f"{tmp}/m", 3000, model)))
    fact = factorize(scene.cameras)
    a = triangulate(scene, fact, refine=True, jit=True).refined
    b = triangulate(scene, fact, refine=True, jit=False).refined
    np.testing.assert_allclose(a.cost, b.cost, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(a.xyz, b.xyz, rtol=1e-6, atol=1e-8)
    assert (a.cost <= a.cost_start).all() and a.converged.all()


@pytest.mark.parametrize("path", ["vgg-house", "colmap-bartoszek"])
def test_refine_kernel_on_fixtures(path):
    from conftest import FIXTURES

    from lcfact import read_scene
    from lcfact.kernels.triangulate import triangulate

    scene = read_scene(str(FIXTURES / path))
    fact = factorize(scene.cameras)
    a = triangulate(scene, fact, refine=True, jit=True).refined
    b = triangulate(scene, fact, refine=True, jit=False).refined
    np.testing.assert_allclose(a.cost, b.cost, rtol=1e-7, atol=1e-12)
    assert (a.cost <= a.cost_start).all()


@pytest.mark.parametrize("model", ["SIMPLE_RADIAL", "OPENCV", "OPENCV_FISHEYE", "FULL_OPENCV",
                                   "SIMPLE_RADIAL_FISHEYE", "RADIAL_FISHEYE", "SIMPLE_FISHEYE",
                                   "FISHEYE", "FOV", "THIN_PRISM_FISHEYE",
                                   "RAD_TAN_THIN_PRISM_FISHEYE", "SIMPLE_DIVISION", "DIVISION",
                                   "EUCM"])
def test_compiled_projection_equals_pycolmap(model, monkeypatch):
    import sys
    import tempfile

    from conftest import ROOT

    sys.path.insert(0, str(ROOT / "tests" / "benchmarks"))
    from synth import write_model

    import lcfact.kernels.observations as obs
    from lcfact import read_scene
    from lcfact.geometry.camera_models import pack

    with tempfile.TemporaryDirectory() as tmp:
        scene = read_scene(str(write_model(f"{tmp}/m", 5000, model)))
    observed = scene.obs_xy.copy()
    observed[::7] += 1e200  # squares overflow: exact errors all the same
    xyz = scene.points.copy()
    xyz[::5] = -xyz[::5] * 30  # some points behind their cameras
    n_views = len(scene.cameras)
    test = obs.Cheirality(1.0, np.ones(n_views, dtype=bool), np.full(n_views, 2.0),
                          np.linalg.norm(xyz, axis=1))
    monkeypatch.setattr(obs, "_compiled_models", lambda s, m, jit=None: None)
    ref_err, ref_behind = obs.reprojection_errors(scene, xyz, observed, cheirality=test)
    pred, depth = obs.reproject(scene, xyz, scene.obs_track, scene.obs_view)
    np.testing.assert_array_equal(obs.errors(pred, observed), ref_err)
    size = 3.0 + np.linalg.norm(xyz, axis=1)[scene.obs_track]
    np.testing.assert_array_equal(ref_behind, depth <= 1e-12 * size)
    assert 0 < ref_behind.sum() < len(ref_behind)
    monkeypatch.setattr(obs, "_compiled_models", lambda s, m, jit=None: pack(s))
    err, behind = obs.reprojection_errors(scene, xyz, observed, cheirality=test)
    np.testing.assert_allclose(err, ref_err, rtol=1e-12, atol=1e-9)
    assert err[::7].min() > 1e199
    np.testing.assert_array_equal(behind, ref_behind)
    assert obs.reprojection_errors(scene, xyz, observed)[1] is None
    # without a known front the majority's side is taken (numpy path): here, in front
    _, voted = obs.reprojection_errors(scene, xyz, observed, cheirality=obs.Cheirality(
        None, test.pinhole, test.view_size, test.point_size))
    np.testing.assert_array_equal(voted, ref_behind)


@pytest.mark.parametrize("model", ["SIMPLE_RADIAL", "RADIAL", "OPENCV", "OPENCV_FISHEYE",
                                   "FULL_OPENCV", "SIMPLE_RADIAL_FISHEYE", "RADIAL_FISHEYE",
                                   "SIMPLE_FISHEYE", "FISHEYE", "FOV", "THIN_PRISM_FISHEYE",
                                   "RAD_TAN_THIN_PRISM_FISHEYE", "SIMPLE_DIVISION", "DIVISION",
                                   "EUCM"])
def test_compiled_undistortion_equals_pycolmap(model, monkeypatch):
    import sys
    import tempfile

    from conftest import ROOT

    sys.path.insert(0, str(ROOT / "tests" / "benchmarks"))
    from synth import write_model

    import lcfact.kernels.observations as obs
    from lcfact import read_scene
    from lcfact.geometry.camera_models import pack

    with tempfile.TemporaryDirectory() as tmp:
        scene = read_scene(str(write_model(f"{tmp}/m", 5000, model)))
    monkeypatch.setattr(obs, "_compiled_models", lambda s, m, jit=None: None)
    ref = obs.undistorted(scene, scene.obs_view, scene.obs_xy)
    monkeypatch.setattr(obs, "_compiled_models", lambda s, m, jit=None: pack(s))
    got = obs.undistorted(scene, scene.obs_view, scene.obs_xy)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-8)


@pytest.mark.parametrize("model", ["OPENCV", "OPENCV_FISHEYE", "FOV", "THIN_PRISM_FISHEYE",
                                   "RAD_TAN_THIN_PRISM_FISHEYE", "SIMPLE_DIVISION", "DIVISION",
                                   "EUCM"])
def test_compiled_projection_equals_numpy_centre_wide_and_behind(model, rng):
    """The compiled projection and Jacobian of a point equal the numpy twin's, also near
    the axis, at wide angles, behind the camera and at |z| < eps (NaN where it gives NaN)."""
    import sys

    from conftest import ROOT

    sys.path.insert(0, str(ROOT / "tests"))
    from test_refine import directions, in_camera_frame, synthetic

    from lcfact.geometry.refine import project_packed
    from lcfact.kernels import build, numba_camera_models

    build.jit_helpers(numba_camera_models)  # its helpers callable from Python, as numba's
    _project = numba_camera_models._project
    packed = in_camera_frame(synthetic(model, 500))
    x = directions(rng, 1000)
    pixel, jac, _ = project_packed(packed, np.zeros(len(x), dtype=np.int64), x)
    assert jac is not None
    q, m = packed.intrinsics[0], packed.transform[0]
    got = np.array([_project(int(packed.code[0]), q, m, *p) for p in x])
    want = np.concatenate([pixel, jac.reshape(-1, 6)], axis=1)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    ok = ~np.isnan(want)
    np.testing.assert_allclose(got[ok], want[ok], rtol=1e-12, atol=1e-9)


def test_kernels_load_from_the_user_cache_folder_without_numba(tmp_path):
    """Compiled kernels are cached in a per-user folder (here LCFACT_CACHE_DIR), never beside
    the installed package, which a read-only install cannot write; a process that runs them
    loads them from there and imports no numba."""
    import os
    import shutil
    import subprocess
    import sys

    cached = native.library() and native.cache_file()
    env = {**os.environ, "LCFACT_CACHE_DIR": str(tmp_path)}
    (tmp_path / "kernels").mkdir()
    shutil.copy(cached, tmp_path / "kernels" / cached.name)  # built already: the same key
    code = ("import sys, numpy as np, lcfact; from lcfact.kernels import native;"
            "f = lcfact.factorize(np.random.rand(4, 3, 4), jit=True);"
            "print(native.cache_file(), native.loaded(), 'numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == [str(tmp_path / "kernels" / cached.name), "True", "False"]


def test_the_first_run_compiles_once_and_says_so(tmp_path, monkeypatch):
    """Where the cache has no library for this machine (or one built from other sources),
    the kernels are compiled once, and the progress shown is told so; a changed source
    means compiling again; a cache file that is not one is compiled over."""
    import shutil

    from lcfact import progress

    cached = native.library() and native.cache_file()
    monkeypatch.setenv("LCFACT_CACHE_DIR", str(tmp_path))
    builds: list[Path] = []

    def build(path: Path) -> None:  # the real build writes the same file (38 s)
        builds.append(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(cached, path)

    notes: list[str] = []

    class Notes(progress.Quiet):
        def note(self, text: str) -> None:
            notes.append(text)

    monkeypatch.setattr(native, "build", build)
    with progress.shown(Notes()):
        for _ in range(2):
            monkeypatch.setattr(native, "_library", None)
            assert native.usable()
    assert len(builds) == 1 and builds[0].parent == tmp_path / "kernels"
    assert len(notes) == 1 and "compiling lcfact's kernels" in notes[0]
    assert str(tmp_path / "kernels") in notes[0]
    index, body = native.read_cache(builds[0])
    assert set(index["kernels"]) >= {"lcfact.kernels.numba_symmedian._kernel"}
    source = next(iter(index["sources"]))
    index["sources"][source] = "0" * 64  # as if that source had changed since
    builds[0].write_bytes(json.dumps(index).encode() + b"\n" + body)
    assert native.read_cache(builds[0]) is None
    index["sources"][source] = native.fingerprint(Path(source).read_bytes())
    damaged = bytes([body[0] ^ 1]) + body[1:]
    builds[0].write_bytes(json.dumps(index).encode() + b"\n" + damaged)
    assert native.read_cache(builds[0]) is None  # object code damaged since
    builds[0].write_bytes(b"not a library")
    assert native.read_cache(builds[0]) is None
    monkeypatch.setattr(native, "_library", None)
    assert native.usable() and len(builds) == 2


def test_jit_false_runs_no_compiled_kernel():
    """``jit=False`` reaches every step: no numba module is imported for the work."""
    import subprocess
    import sys

    code = ("import sys, lcfact; s = lcfact.read('fixtures/colmap-bartoszek');"
            "f = lcfact.factorize(s.cameras, jit=False);"
            "lcfact.triangulate(s, f, refine=True, jit=False);"
            "print(sorted(m for m in sys.modules if m.startswith('lcfact.kernels.numba')))")
    from conftest import ROOT

    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True).stdout.strip()
    assert out == "[]"


def test_observations_are_estimated_before_reading():
    """The estimate of a COLMAP model's observations from its points3D file is within 2x
    of the count (binary and text), a text model's characters of numbers are its images.txt
    and points3D.txt; other inputs and unreadable paths give 0."""
    from conftest import FIXTURES

    from lcfact import read_scene
    from lcfact.io import estimated_observations

    for model in ("colmap-bartoszek/sparse/0", "colmap-hexgp/colmap_sparse/0",
                  "colmap-hexgp/colmap_text"):
        n = read_scene(str(FIXTURES / model)).num_observations
        observations, text = estimated_observations(FIXTURES / model)
        assert n / 2 <= observations <= 2 * n, model
        files = [FIXTURES / model / f for f in ("images.txt", "points3D.txt")]
        assert text == sum(f.stat().st_size for f in files if f.is_file()), model
    assert estimated_observations(FIXTURES / "vgg-house") == (0, 0)
    assert estimated_observations(FIXTURES / "no-such-model") == (0, 0)


def test_a_numba_that_does_not_import_leaves_numpy_the_work(tmp_path):
    """An installed numba that refuses to import (as one built for another numpy does), on a
    machine whose cache has no compiled kernels yet, costs nothing but a warning: every step
    runs in numpy, the results are the numpy path's, and the CLI says why on stderr, once."""
    import json
    import os
    import subprocess
    import sys

    from conftest import FIXTURES, ROOT

    fake = tmp_path / "site" / "numba"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text(
        'raise ImportError("Numba needs NumPy 2.3 or less. Got NumPy 2.4.")\n')
    env = {**os.environ, "PYTHONPATH": f"{tmp_path / 'site'}{os.pathsep}{ROOT}",
           "LCFACT_CACHE_DIR": str(tmp_path / "cache")}
    code = """
import sys
from lcfact.kernels import dispatch, preload
assert dispatch.AVAILABLE and not dispatch.use_compiled("refine", 10**8)
assert "Numba needs NumPy" in dispatch.broken()
assert not preload.now({"refine": 10**8})
print("ok")
"""
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
    # the CLI on a model, compiled kernels asked for by a tiny cost of loading them
    cli = ("import sys; from lcfact.kernels import dispatch; dispatch.COLD_SECONDS = 0.0;"
           "dispatch.WARM_SECONDS = 0.0; from lcfact.cli import main; main(sys.argv[1:])")
    model = str(FIXTURES / "colmap-bartoszek")
    run = subprocess.run([sys.executable, "-c", cli, "triangulate", model, "--json", "--refine"],
                         env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert run.stderr.count("Warning: the compiled kernels do not load (RuntimeError: "
                            "compiling the kernels failed (exit status 1): ImportError: "
                            "Numba needs NumPy") == 1
    assert "Traceback" not in run.stderr
    numpy_only = subprocess.run(
        [sys.executable, "-m", "lcfact", "triangulate", model, "--json", "--refine"],
        env={**os.environ, "LCFACT_NO_JIT": "1"}, capture_output=True, text=True, check=True)
    got, want = json.loads(run.stdout), json.loads(numpy_only.stdout)
    assert got["reprojection"] == want["reprojection"]


def test_the_kernels_load_before_the_input_is_read(monkeypatch):
    """``triangulate`` asks once, before reading, whether to load the compiled kernels,
    weighing a text model's numbers too; ``preload.now`` loads only where that pays."""
    import subprocess
    import sys

    from click.testing import CliRunner
    from conftest import FIXTURES

    from lcfact.cli import cli
    from lcfact.kernels import preload

    asked = []
    for model in ("colmap_sparse/0", "colmap_text"):
        loaded: list[dict[str, int]] = []
        monkeypatch.setattr(preload, "now", lambda work, to=loaded: to.append(work) or False)
        result = CliRunner().invoke(cli, ["triangulate", str(FIXTURES / "colmap-hexgp" / model),
                                          "--json"])
        assert result.exit_code == 0, result.output
        assert len(loaded) == 2  # before reading, then by the triangulation (its real size)
        asked.append(loaded[0])
    assert "decimals" not in asked[0]
    assert asked[1]["decimals"] == sum(
        (FIXTURES / "colmap-hexgp" / "colmap_text" / f).stat().st_size
        for f in ("images.txt", "points3D.txt"))
    code = """
import sys
from lcfact.kernels import dispatch, preload
assert not preload.now({"decimals": 1000}) and not dispatch.kernels_loaded()  # does not pay
assert preload.now({"decimals": 10**9}) and dispatch.kernels_loaded()
assert preload.now({"decimals": 1000})  # loaded already
assert "numba" not in sys.modules
print("ok")
"""
    env = {k: v for k, v in __import__("os").environ.items() if k != "LCFACT_NO_JIT"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def test_an_error_in_a_large_model_is_one_clean_line(tmp_path):
    """A model whose points3D file is large loads the compiled kernels before it is read; an
    error in images.bin then is the usual one line and exit 2."""
    import shutil
    import subprocess
    import sys

    from conftest import FIXTURES

    from lcfact.io import estimated_observations
    from lcfact.kernels import dispatch
    from lcfact.kernels.triangulate import compiled_work

    model = tmp_path / "m"
    model.mkdir()
    src = FIXTURES / "colmap-bartoszek" / "sparse" / "0"
    shutil.copy(src / "cameras.bin", model)
    (model / "images.bin").write_bytes((src / "images.bin").read_bytes()[:5000])
    with open(model / "points3D.bin", "wb") as f:
        f.truncate(40 << 20)  # 40 MiB: about 2e6 observations by its size
    env = {k: v for k, v in __import__("os").environ.items() if k != "LCFACT_NO_JIT"}
    work = compiled_work(estimated_observations(model)[0], refine=True)
    cold = dispatch.COLD_SECONDS + dispatch.WARM_SECONDS * len(work)
    assert sum(dispatch.GAIN_US[k] * n for k, n in work.items()) * 1e-6 > cold  # it loads
    out = subprocess.run([sys.executable, "-m", "lcfact", "triangulate", str(model), "--refine",
                          "--json"], capture_output=True, text=True, env=env)
    assert out.returncode == 2
    assert out.stderr.startswith("Error: ") and out.stderr.count("\n") == 1, out.stderr
    assert "images.bin" in out.stderr and out.stdout == ""


def _decimal_tokens(rng) -> list[str]:
    """Decimal spellings that test correct rounding: the shortest and the 17-digit spellings
    of random bit patterns (subnormals included) and of pixel-like values, 6 significant
    digits, random 1-19 digit mantissas with exponents across the whole range (zero and
    infinity included), integers halfway between two doubles and their neighbours (ties to
    even), decimals within 1e-18 of a halfway point, and spellings float() reads that the
    kernel leaves to it."""
    import decimal

    bits = rng.integers(0, 2**63, 20_000, dtype=np.uint64).view(np.float64)
    bits = bits[np.isfinite(bits)]
    subnormal = rng.integers(1, 2**52, 2_000, dtype=np.uint64).view(np.float64)
    pixels = rng.uniform(-3000, 3000, 20_000)
    tokens = [repr(float(x)) for x in bits] + [f"{x:.17g}" for x in -bits[:5000]]
    tokens += [f"{x:.17g}" for x in subnormal] + [repr(float(x)) for x in pixels]
    tokens += [f"{x:.17g}" for x in pixels] + [f"{x:.6g}" for x in pixels]
    for _ in range(20_000):
        digits = "".join(map(str, rng.integers(0, 10, int(rng.integers(1, 20)))))
        tokens.append(f"{digits}e{int(rng.integers(-360, 330))}")
    for x in rng.integers(2**53, 2**63, 5_000).astype(np.float64):
        n = int(x)
        mid = (n + int(np.nextafter(x, np.inf))) // 2
        tokens += [str(mid), str(mid - 1), str(mid + 1), f"{mid}.0", f"{mid // 10}.{mid % 10}e1"]
    decimal.getcontext().prec = 60
    for x in rng.uniform(1, 2**20, 5_000):
        mid = (decimal.Decimal(float(x)) + decimal.Decimal(float(np.nextafter(x, np.inf)))) / 2
        tokens.append(f"{mid:.18e}")
    tokens += ["4.9406564584124654e-324", "2.4703282292062327e-324",
               "2.4703282292062328e-324", "1.7976931348623157e308", "1.7976931348623158e308",
               "1.7976931348623159e308", "2.2250738585072011e-308", "2.2250738585072014e-308",
               "0", "-0", "0.0", "-0.0", "0e5", "1e400", "-1e400", "1e-400", "1.", ".5", "-.5",
               "+3", "1E+05", "1e-0", "0000000000000000000000000001", "9007199254740993",
               "9007199254740993.0000000000", "1234567890123456789012345", "nan", "-inf",
               "Infinity", "1_000", "0.000000000000000000000000000001234567890123456789",
               "1e100000", "1e-100000", "0." + "0" * 150_000 + "1e150005",
               "0." + "0" * 1000 + "1e1005", "1" + "0" * 30 + "e-30"]
    return tokens


def test_decimals_are_the_doubles_float_gives():
    """The compiled decimal parser (Eisel-Lemire) gives every token's double bit for bit as
    Python's float() does, on spellings chosen to test rounding; the powers of five table
    starts and centres where the algorithm's published table does."""
    from lcfact.kernels.numba_decimals import POWERS, numbers

    assert (int(POWERS[0, 0]), int(POWERS[0, 1])) == (0xEEF453D6923BD65A, 0x113FAA2906A13B3F)
    assert (int(POWERS[342, 0]), int(POWERS[342, 1])) == (1 << 63, 0)  # 5^0
    tokens = _decimal_tokens(np.random.default_rng(7))
    order = np.random.default_rng(8).permutation(len(tokens))  # lines of mixed tokens
    tokens = [tokens[i] for i in order]
    lines = [" ".join(tokens[a:a + 9]) for a in range(0, len(tokens), 9)]
    parsed = numbers(lines)
    assert parsed is not None
    flat, counts = parsed
    expected = np.array([float(t) for t in tokens])
    assert counts.tolist() == [len(ln.split(" ")) for ln in lines]
    wrong = np.flatnonzero(flat.view(np.uint64) != expected.view(np.uint64))
    assert not len(wrong), [(tokens[i], flat[i], expected[i]) for i in wrong[:5]]


@pytest.mark.parametrize("lines", [
    ["1 2  3"], [" 1"], ["1 x"], ["1\t2"], ["1 2", "3 4 5 ", "", "6"], ["-1 0.5e3 7"],
    ["1e", "2"], ["."], ["+"], ["1 2", "3 nan"], [], ["1\n2"], [""],
    ["1  2", "3\t4"], ["1 2 ", "", "3"], ["\t3 4"], [" "], ["1 2  "], ["", ""],
])
def test_bulk_numbers_compiled_and_numpy_agree(lines):
    """Where the spacing is off or a token is not a number both paths give None, and else
    the same numbers and counts (line by line: two spaces on one line and a tab on another
    are refused, not counted as one token moved between lines)."""
    from lcfact.io.colmap.parse import bulk_numbers

    compiled, plain = bulk_numbers(lines, jit=True), bulk_numbers(lines, jit=False)
    assert (compiled is None) == (plain is None)
    if compiled is not None and plain is not None:
        assert compiled[1].tolist() == plain[1].tolist()
        np.testing.assert_array_equal(compiled[0], plain[0])


def test_text_models_spaced_otherwise_read_the_same(monkeypatch, tmp_path):
    """Keypoint lines with runs of spaces and tabs (which pycolmap reads) are read line by
    line, the same as the model as COLMAP spaces it, on both paths."""
    import shutil

    from conftest import FIXTURES

    from lcfact import read_scene

    source = FIXTURES / "colmap-hexgp" / "colmap_text"
    model = tmp_path / "m"
    shutil.copytree(source, model)
    lines = (source / "images.txt").read_text().split("\n")
    keypoints = [i + 1 for i, ln in enumerate(lines) if ln and ln[0] != "#"][0::2]
    lines[keypoints[0]] = lines[keypoints[0]].replace(" ", "    ", 1)
    lines[keypoints[1]] = lines[keypoints[1]].replace(" ", "\t", 3)
    (model / "images.txt").write_text("\n".join(lines))
    plain = read_scene(str(source))
    for gain in (dispatch.GAIN_US["decimals"], 1e6):  # numpy, then compiled
        monkeypatch.setitem(dispatch.GAIN_US, "decimals", gain)
        spaced = read_scene(str(model))
        for name in ("obs_xy", "obs_track", "obs_view", "points", "cam_from_world"):
            np.testing.assert_array_equal(getattr(spaced, name), getattr(plain, name), name)


def test_text_models_read_the_same_compiled(monkeypatch):
    """A COLMAP text model read with the compiled number parser (made to pay here) is the
    one the numpy parser reads, bit for bit; the decision is the dispatch module's."""
    from conftest import FIXTURES

    from lcfact import read_scene
    from lcfact.io.colmap import parse

    calls = []
    real = parse.bulk_numbers

    def spy(lines, jit=None):
        calls.append(dispatch.use_compiled("decimals", sum(map(len, lines)), jit))
        return real(lines, jit)

    monkeypatch.setattr(parse, "bulk_numbers", spy)
    model = FIXTURES / "colmap-hexgp" / "colmap_text"
    monkeypatch.setitem(dispatch.GAIN_US, "decimals", 0.0)  # never pays
    plain = read_scene(str(model))
    monkeypatch.setitem(dispatch.GAIN_US, "decimals", 1e6)
    compiled = read_scene(str(model))
    assert calls == [False, False, True, True]
    for name in ("obs_xy", "obs_track", "obs_view", "points", "cam_from_world", "cameras"):
        np.testing.assert_array_equal(getattr(compiled, name), getattr(plain, name), name)
