"""Triangulation: rays, symmedian points on synthetic and real scenes, statuses, refinement."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np
import pycolmap
import pytest
from click.testing import CliRunner
from conftest import (
    BARTOSZEK,
    COLMAP_MODELS,
    DINO,
    FIXTURES,
    HEXGP_BIN,
    HOUSE,
    StepRecorder,
    assert_symmedians_close,
    symmedian_tolerance,
)

from lcfact import read_scene
from lcfact.cli import cli
from lcfact.geometry.rays import rays, view_geometry
from lcfact.kernels.factorize import factorize
from lcfact.kernels.triangulate import triangulate
from lcfact.reports.triangulation import StatusCounts, build_report
from lcfact.scene import Scene


def look_at(rng, n: int, dist: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """Rotations looking at the origin from random directions, and their centres."""
    c = rng.normal(size=(n, 3))
    c = dist * c / np.linalg.norm(c, axis=1, keepdims=True)
    z = -c / dist
    up = np.where(np.abs(z[:, 1:2]) < 0.9, [[0, 1, 0]], [[1, 0, 0]])
    x = np.cross(up, z)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1), c


def synthetic(rng, kinds: list[str], tracks: int = 300) -> Scene:
    """A noise-free scene: points in [-1, 1]^3, one camera per entry of ``kinds``."""
    rot, centre = look_at(rng, len(kinds))
    cams = []
    for kind, r, c in zip(kinds, rot, centre, strict=False):
        if kind == "pinhole":
            k = np.array([[1000.0, 0, 320], [0, 1000, 240], [0, 0, 1]])
            cams.append(k @ np.hstack([r, -(r @ c)[:, None]]))
        else:
            a = np.vstack([np.hstack([100 * r[:2], rng.normal(300, 50, (2, 1))]),
                           [0, 0, 0, 1]])
            if kind == "general":
                g = np.eye(3) + 0.05 * rng.normal(size=(3, 3))
                g[2, :2] = rng.normal(0, 1e-3, 2)
                a = g @ a
            cams.append(a)
    cams = np.array(cams)
    pts = rng.uniform(-1, 1, (tracks, 3))
    track, view = np.meshgrid(np.arange(tracks), np.arange(len(kinds)), indexing="ij")
    keep = rng.random(track.shape) < 0.8
    keep[:, :2] = True  # every track has >= 2 views
    track, view = track[keep], view[keep]
    h = np.einsum("mij,mj->mi", cams[view], np.hstack([pts[track], np.ones((len(track), 1))]))
    return Scene(cameras=cams, names=tuple(map(str, range(len(kinds)))), format="camlist",
                 path="synthetic", obs_track=track, obs_view=view, obs_xy=h[:, :2] / h[:, 2:],
                 points=pts, point_ids=np.arange(tracks))


SETUPS = {
    "pinhole": ["pinhole"] * 5,
    "affine": ["affine"] * 5,
    "general": ["general"] * 5,
    "mixed": ["pinhole", "affine", "general", "pinhole", "affine", "general"],
}


@pytest.mark.parametrize("setup", SETUPS)
def test_noise_free_recovery(rng, setup):
    scene = synthetic(rng, SETUPS[setup])
    fact = factorize(scene.cameras)
    assert set(fact.kind) == set(SETUPS[setup])
    tri = triangulate(scene, fact)
    assert (tri.status == "ok").all()
    err = np.linalg.norm(tri.xyz - scene.points, axis=1)
    assert err.max() <= 1e-9  # scene scale 1
    assert np.nanmax(tri.error) <= 1e-6


def test_rays_pass_through_centre_and_point(rng):
    scene = synthetic(rng, SETUPS["mixed"])
    fact = factorize(scene.cameras)
    geom = view_geometry(fact)
    x, w = rays(geom, scene.obs_view, scene.obs_xy)
    np.testing.assert_allclose(np.linalg.norm(w, axis=1), 1.0, atol=1e-12)

    def dist(p: np.ndarray) -> np.ndarray:
        d = p - x
        return np.linalg.norm(d - np.einsum("ij,ij->i", d, w)[:, None] * w, axis=1)

    assert dist(scene.points[scene.obs_track]).max() <= 1e-9
    pin = geom.pinhole[scene.obs_view]
    assert dist(geom.centre[scene.obs_view])[pin].max() <= 1e-9
    par = ~pin
    cross = np.cross(w[par], geom.direction[scene.obs_view][par])
    assert np.abs(cross).max() <= 1e-12
    # X_i lies on the view's image plane: the 3D image (3.7), (3.8)
    for v in range(len(scene.cameras)):
        sel = scene.obs_view == v
        p = scene.cameras[v] @ np.hstack([x[sel], np.ones((sel.sum(), 1))]).T
        np.testing.assert_allclose((p[:2] / p[2]).T, scene.obs_xy[sel], atol=1e-8)


def test_statuses(rng):
    scene = synthetic(rng, ["pinhole", "pinhole", "affine", "affine"], tracks=4)
    cams = scene.cameras.copy()
    cams[3] = cams[2] + np.hstack([np.zeros((3, 3)), [[5], [7], [0]]])  # same direction
    # track 0: one view; track 1: the two parallel affine views only; others: all views
    track = np.array([0, 1, 1, 2, 2, 2, 3, 3, 3])
    view = np.array([0, 2, 3, 0, 1, 2, 0, 1, 3])
    pts = scene.points
    h = np.einsum("mij,mj->mi", cams[view], np.hstack([pts[track], np.ones((len(track), 1))]))
    s = Scene(cameras=cams, names=("a", "b", "c", "d"), format="camlist", path="s",
              obs_track=track, obs_view=view, obs_xy=h[:, :2] / h[:, 2:], points=pts,
              point_ids=np.arange(4))
    tri = triangulate(s, factorize(cams))
    assert list(tri.status) == ["too_few_views", "degenerate", "ok", "ok"]
    assert np.isnan(tri.xyz[:2]).all()
    report = build_report(s, factorize(cams), tri)
    assert report.counts.status == StatusCounts(ok=2, too_few_views=1, degenerate=1,
                                                behind_camera=0)
    assert report.counts.skipped == 2


def test_tiny_baseline_is_degenerate():
    k = np.array([[1000.0, 0, 0], [0, 1000, 0], [0, 0, 1]])
    cams = np.array([k @ np.hstack([np.eye(3), [[-b], [0], [0]]]) for b in (0.0, 1e-7)])
    x = np.array([[0.1, 0.2, 10.0]])
    h = np.einsum("vij,j->vi", cams, np.append(x[0], 1))
    s = Scene(cameras=cams, names=("a", "b"), format="camlist", path="s",
              obs_track=np.array([0, 0]), obs_view=np.array([0, 1]),
              obs_xy=h[:, :2] / h[:, 2:], point_ids=np.arange(1))
    tri = triangulate(s, factorize(cams))
    assert tri.status[0] == "degenerate" and tri.cond[0] > 1e10


def test_behind_camera_flagged_but_kept(rng):
    scene = synthetic(rng, ["pinhole"] * 4, tracks=50)
    pts = scene.points.copy()
    geom = view_geometry(factorize(scene.cameras))
    # put track 0 behind camera 0: mirror it through that camera's centre
    pts[0] = 2 * geom.centre[0] - pts[0] * 0.01
    h = np.einsum("mij,mj->mi", scene.cameras[scene.obs_view],
                  np.hstack([pts[scene.obs_track], np.ones((scene.num_observations, 1))]))
    s = Scene(cameras=scene.cameras, names=scene.names, format="camlist", path="s",
              obs_track=scene.obs_track, obs_view=scene.obs_view, obs_xy=h[:, :2] / h[:, 2:],
              points=pts, point_ids=scene.point_ids)
    tri = triangulate(s, factorize(s.cameras))
    assert tri.status[0] == "behind_camera"
    assert np.isfinite(tri.xyz[0]).all()
    assert (tri.status[1:] == "ok").all()


# ------------------------------------------------------------------------------ real data


def test_house_symmedian_within_2_percent():
    scene = read_scene(str(HOUSE))
    tri = triangulate(scene, factorize(scene.cameras), refine=True)
    assert scene.num_observations == 2846
    orig, sym = tri.original_error.mean(), tri.error.mean()
    assert orig == pytest.approx(0.372, abs=5e-4)
    assert abs(sym - orig) <= 0.02 * orig
    assert (tri.status == "ok").all()  # the mirrored reconstruction is not "behind"
    ref = tri.refined
    assert (ref.cost <= ref.cost_start).all()
    assert ref.converged.all()


def test_dino_affine_triangulates():
    scene = read_scene(str(DINO))
    tri = triangulate(scene, factorize(scene.cameras), refine=True)
    assert (tri.status == "ok").all()
    # affine cameras and their fitted points: refinement reaches the fitted optimum
    rms = np.sqrt(np.mean(tri.refined_error**2))
    assert rms == pytest.approx(np.sqrt(np.mean(tri.original_error**2)), rel=1e-6)
    assert (tri.refined.cost <= tri.refined.cost_start).all()


@pytest.mark.parametrize("path", COLMAP_MODELS, ids=lambda p: str(p.relative_to(FIXTURES)))
def test_colmap_refine_not_worse_than_original(path):
    scene = read_scene(str(path))
    fact = factorize(scene.cameras)
    tri = triangulate(scene, fact, refine=True)
    refinement = build_report(scene, fact, tri).refinement
    assert refinement is not None and refinement.not_worse_than_original is not None
    assert refinement.not_worse_than_original.fraction >= 0.99
    assert refinement.worse_than_start == 0
    # the original points' errors, recomputed, equal pycolmap's own reprojection
    rec = pycolmap.Reconstruction(str(path))
    rec.update_point_3d_errors()
    pids = sorted(rec.points3D)
    mine = np.bincount(scene.obs_track, tri.original_error) / np.bincount(scene.obs_track)
    np.testing.assert_allclose(mine, [rec.points3D[i].error for i in pids], atol=1e-9)


def test_bartoszek_stored_errors_current():
    scene = read_scene(str(BARTOSZEK))
    fact = factorize(scene.cameras)
    reprojection = build_report(scene, fact, triangulate(scene, fact)).reprojection
    stored = reprojection.stored_error
    assert stored is not None
    assert stored.current == stored.points == 1443
    assert stored.max_abs_diff <= 1e-6
    assert reprojection.sets.original.colmap_mean == pytest.approx(
        pycolmap.Reconstruction(str(BARTOSZEK)).compute_mean_reprojection_error(), abs=1e-9)


# ------------------------------------------------------------------------------ CLI


def run(*args: str):
    return CliRunner().invoke(cli, list(args))


def test_cli_json_report_keys(tmp_path):
    res = run("triangulate", str(HOUSE), "--json", "--refine", "--per-image", "--worst", "3",
              "--report", str(tmp_path / "r.json"))
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    assert doc == json.loads((tmp_path / "r.json").read_text())
    assert doc["schema"] == "lcfact.triangulation/2"
    assert set(doc) >= {"schema", "lcfact_version", "input", "counts", "reprojection",
                        "displacement", "per_image", "worst", "refinement"}
    for k in ("original", "symmedian", "refined"):
        assert set(doc["reprojection"][k]) == {"mean", "rms", "median", "p90", "p99", "max",
                                               "n"}
    assert doc["reprojection"]["original"]["n"] == 2846
    assert len(doc["per_image"]) == 10 and len(doc["worst"]) == 3
    assert doc["counts"]["triangulated"] == 672


def test_cli_gates(tmp_path):
    res = run("triangulate", str(HOUSE), "--max-mean-error", "0.1")
    assert res.exit_code == 1
    assert res.output.strip().splitlines()[-1].startswith(
        "Gate failed: symmedian mean reprojection error 0.37398")
    assert run("triangulate", str(HOUSE), "--max-mean-error", "1").exit_code == 0
    res = run("triangulate", str(HOUSE), "--max-rms-error", "0.5", "--refine")
    assert res.exit_code == 1 and "refined RMS reprojection error" in res.output
    res = run("triangulate", str(HOUSE), "--fail-if-worse", "0.0001")
    assert res.exit_code == 1 and "exceeds the original points'" in res.output
    assert run("triangulate", str(HOUSE), "--refine", "--fail-if-worse", "1e-6").exit_code == 0


@pytest.mark.parametrize("source", [BARTOSZEK, HEXGP_BIN], ids=["bartoszek", "hexgp"])
def test_patched_copy_equals_rewritten_model(tmp_path, source):
    """--output in the input's binary encoding streams a copy with the new points: the same
    model the full writer produces, with every other file byte for byte."""
    from lcfact.io.colmap.parse import read_model
    from lcfact.io.colmap.write import write_colmap, write_colmap_patched

    m = read_model(source)
    rng = np.random.default_rng(4)
    xyz, err = m.point_xyz + rng.normal(size=m.point_xyz.shape), rng.random(len(m.point_id))
    write_colmap(m, xyz, err, tmp_path / "full", binary=True)
    write_colmap_patched(source, m.point_id, xyz, err, tmp_path / "patched")
    a, b = read_model(tmp_path / "full"), read_model(tmp_path / "patched")
    for field in a.__dataclass_fields__:
        x, y = getattr(a, field), getattr(b, field)
        if field == "camera_params":
            assert all(np.array_equal(p, q) for p, q in zip(x, y, strict=True))
        elif isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=field)
        else:
            assert x == y, field
    np.testing.assert_array_equal(b.point_xyz, xyz)
    for f in source.iterdir():
        if f.name != "points3D.bin" and f.suffix == ".bin":
            assert (tmp_path / "patched" / f.name).read_bytes() == f.read_bytes()


def test_cli_outputs(tmp_path):
    out = tmp_path / "model"
    res = run("triangulate", str(BARTOSZEK), "--refine", "--output", str(out), "--ply",
              str(tmp_path / "p.ply"))
    assert res.exit_code == 0, res.output
    rec = pycolmap.Reconstruction(str(out))
    orig = pycolmap.Reconstruction(str(BARTOSZEK))
    assert sorted(rec.images) == sorted(orig.images)
    assert rec.num_points3D() == orig.num_points3D()
    scene = read_scene(str(BARTOSZEK))
    tri = triangulate(scene, factorize(scene.cameras), refine=True)
    pids = sorted(rec.points3D)
    np.testing.assert_allclose([rec.points3D[i].xyz for i in pids], tri.refined.xyz,
                               rtol=1e-12, atol=1e-12)
    rec.update_point_3d_errors()
    np.testing.assert_allclose(
        [rec.points3D[i].error for i in pids],
        np.bincount(scene.obs_track, tri.refined_error) / np.bincount(scene.obs_track),
        atol=1e-9)
    ply = (tmp_path / "p.ply").read_bytes()
    assert ply.startswith(b"ply\nformat binary_little_endian 1.0\n")
    assert b"element vertex 1443\n" in ply
    res = run("triangulate", str(HOUSE), "--p3d", str(tmp_path / "h.p3d"))
    assert np.loadtxt(tmp_path / "h.p3d").shape == (672, 3)
    res = run("triangulate", str(HOUSE), "--output", str(tmp_path / "x"))
    assert res.exit_code == 2
    assert res.output == ("Error: --output writes a COLMAP model and needs an input with camera "
                          "models and poses (COLMAP, Bundler, NVM, OpenMVG, transforms.json); use "
                          "--ply or --p3d\n")


def test_cli_cameras_only_input(tmp_path):
    res = run("triangulate", str(HOUSE / "3D" / "house.000.P"))
    assert res.exit_code == 2
    assert "no points to triangulate" in res.output


def test_fused_kernel_equals_rays_then_symmedian(rng, monkeypatch):
    import lcfact.geometry.symmedian as sm
    from lcfact.kernels.symmedian import triangulate_observations

    scene = synthetic(rng, SETUPS["mixed"], tracks=500)
    geom = view_geometry(factorize(scene.cameras))
    x, w = rays(geom, scene.obs_view, scene.obs_xy)
    ref = sm.symmedian_points(scene.obs_track, x, w, scene.num_tracks)
    monkeypatch.setattr(sm, "CHUNK_OBS", 64)  # many chunks, threads, track-aligned cuts
    # (CHUNK_OBS sizes the numpy path only: asked for explicitly, whatever the JIT threshold)
    perm = rng.permutation(scene.num_observations)  # tracks not grouped: sorted inside
    got = triangulate_observations(geom, scene.obs_track[perm], scene.obs_view[perm],
                                   scene.obs_xy[perm], scene.num_tracks, jit=False)
    # sums in another order: the same points to roundoff (see conftest.symmedian_tolerance)
    tol = symmedian_tolerance(geom, scene.obs_track, scene.obs_view, scene.obs_xy, ref)
    assert_symmedians_close(got, ref, tol)


@pytest.mark.parametrize("jit", [False, True])
def test_progress_counts_observations_and_points(jit):
    """The triangulation tells its steps with their sizes and counts every item done: the
    observations triangulated, the points refined (numpy and compiled)."""
    from lcfact.io import read_scene as read_counted
    from lcfact.kernels.factorize import factorize
    from lcfact.kernels.triangulate import triangulate

    rec = StepRecorder()
    scene = read_counted(str(BARTOSZEK), step=rec)
    triangulate(scene, factorize(scene.cameras), refine=True, step=rec, jit=jit)
    counted = {name: (total, done) for name, total, done in rec.steps if total is not None}
    size = sum(f.stat().st_size for f in BARTOSZEK.iterdir()
               if f.stem in ("cameras", "images", "points3D", "rigs", "frames"))
    assert counted == {
        "reading": (size, size),
        "undistorting and triangulating symmedian points (observations)":
            (scene.num_observations, scene.num_observations),
        "reprojecting (observations)": (2 * scene.num_observations,) * 2,
        "refining (L2, points)": (scene.num_tracks, scene.num_tracks)}


def test_stored_errors_of_minus_one_or_rounded_are_not_current(tmp_path):
    """The currency tolerance follows the digits of the points, not of the errors: COLMAP's
    -1 ("no error") and errors rounded in a binary file are stale, not current."""
    import json

    import pycolmap
    from click.testing import CliRunner

    from lcfact.cli import cli

    for name, change in (("minus-one", lambda e: -1.0), ("rounded", lambda e: round(e, 1))):
        rec = pycolmap.Reconstruction(str(BARTOSZEK))
        for p in rec.points3D.values():
            p.error = change(p.error)
        (tmp_path / name).mkdir()
        rec.write(str(tmp_path / name))
        res = CliRunner().invoke(cli, ["triangulate", str(tmp_path / name), "--json"])
        stored = json.loads(res.stdout)["reprojection"]["colmap_stored_error"]
        assert stored["digits"] is None and stored["tolerance_px"] == 1e-6
        assert stored["current"] < stored["points"] // 10


def test_results_do_not_depend_on_the_cores(tmp_path, monkeypatch):
    """Reprojection, angles and the numpy refinement split their work into one block per
    core: the numbers are the same bit for bit whatever the number of cores (each block's
    values are per observation, per track or per point)."""
    import importlib.util

    from lcfact.geometry import linalg
    from lcfact.kernels.factorize import factorize
    from lcfact.kernels.triangulate import triangulate

    spec = importlib.util.spec_from_file_location(
        "synth", FIXTURES.parent / "tests" / "benchmarks" / "synth.py")
    assert spec is not None and spec.loader is not None
    synth = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(synth)
    model = synth.write_model(tmp_path / "m", 150_000, "OPENCV", per_image=True, images=120)
    scene = read_scene(str(model))
    assert scene.num_observations > 2 * (1 << 16)  # several blocks on several cores
    runs = []
    for cores in (1, 3):
        monkeypatch.setattr(linalg, "workers", lambda cores=cores: cores)
        t = triangulate(scene, factorize(scene.cameras), refine=True, jit=False)
        assert t.refined is not None
        runs.append((t.error, t.angle, t.refined.xyz, t.refined.cost, t.refined_error))
    for a, b in zip(*runs, strict=True):
        assert np.array_equal(a, b, equal_nan=True)


def test_on_threads_keeps_order_context_and_errors(monkeypatch):
    """``on_threads`` returns the items' results in order, runs each in the caller's
    context (what ``lcfact.progress.note`` reaches), and raises an item's exception."""
    import contextvars
    import threading

    from lcfact.geometry import linalg

    monkeypatch.setattr(linalg, "workers", lambda: 3)
    var: contextvars.ContextVar[str] = contextvars.ContextVar("v", default="unset")
    var.set("caller")
    seen: set[int] = set()

    def fn(x: int) -> tuple[int, str]:
        seen.add(threading.get_ident())
        time.sleep(0.002)
        return x * x, var.get()

    assert linalg.on_threads(fn, list(range(50))) == [(x * x, "caller") for x in range(50)]
    assert len(seen) == 3  # the caller's thread and two kept ones

    def nested(x: int) -> list[tuple[int, str]]:  # the kept threads are busy: fresh ones
        return linalg.on_threads(fn, [x, x + 1])

    assert linalg.on_threads(nested, [0, 10, 20]) == [
        [(x * x, "caller"), ((x + 1) ** 2, "caller")] for x in (0, 10, 20)]

    def fails(x: int) -> int:
        if x == 7:
            raise ValueError("item 7")
        return x

    with pytest.raises(ValueError, match="item 7"):
        linalg.on_threads(fails, list(range(20)))
    assert linalg.on_threads(fn, [4]) == [(16, "caller")]


@pytest.mark.skipif(not hasattr(os, "fork"), reason="no fork")
@pytest.mark.parametrize("busy", [False, True])
def test_on_threads_in_a_forked_child(busy):
    """A process forks with no kept thread left where they are idle (they stop before the
    fork: Python 3.12 warns at a fork with several threads), and a child forked while they
    work, from an item, gets threads of its own (the parent's do not exist in it): either
    way the child's call returns instead of waiting forever."""
    code = ("import os, threading\n"
            "from lcfact.geometry import linalg\n"
            "linalg.workers = lambda: 2\n"
            "def child():\n"
            "    os._exit(0 if linalg.on_threads(abs, [-4, -5]) == [4, 5] else 1)\n"
            "def kept():\n"
            "    return [t for t in threading.enumerate() if t.name == 'lcfact-worker']\n"
            "def item(x):\n"
            "    if x == 0 and threading.current_thread() is threading.main_thread():\n"
            "        pid = os.fork()\n"
            "        if pid == 0:\n"
            "            child()\n"
            "        assert os.waitpid(pid, 0)[1] == 0\n"
            "        return 'forked'\n"
            "    return abs(x)\n"
            "assert linalg.on_threads(abs, [-1, -2, -3]) == [1, 2, 3]\n"
            "assert len(kept()) == 1\n"
            f"if {busy}:\n"
            "    linalg.on_threads(lambda x: x, [0, 1])  # warm\n"
            "    forked = []\n"
            "    while 'forked' not in forked:  # until the caller's thread takes item 0\n"
            "        forked = linalg.on_threads(item, [0, -1, -2, -3])\n"
            "else:\n"
            "    pid = os.fork()\n"
            "    if pid == 0:\n"
            "        child()\n"
            "    assert not kept()\n"
            "    assert os.waitpid(pid, 0)[1] == 0\n"
            "assert linalg.on_threads(abs, [-6, -7]) == [6, 7]\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_on_threads_keeps_no_stray_threads(monkeypatch):
    """The kept threads number ``workers() - 1`` whatever the calls' sizes; where more
    cores are allowed, or a call is interrupted while it waits, the replaced threads stop."""
    import threading

    from lcfact.geometry import linalg

    def kept() -> list[threading.Thread]:
        return [t for t in threading.enumerate() if t.name == "lcfact-worker"]

    linalg._Pool.stop_idle()
    assert not kept()
    monkeypatch.setattr(linalg, "workers", lambda: 8)
    for n in range(2, 17):
        assert linalg.on_threads(abs, list(range(-n, 0))) == list(range(n, 0, -1))
    assert len(kept()) == 7
    first = linalg._Pool._kept
    assert first is not None

    monkeypatch.setattr(linalg, "workers", lambda: 12)
    assert linalg.on_threads(abs, list(range(-20, 0))) == list(range(20, 0, -1))
    for t in first.threads:
        t.join(timeout=10)
    assert len(kept()) == 11

    pool = linalg._Pool._kept
    assert pool is not None
    done = pool.done

    class Interrupted:
        def get(self) -> None:
            raise KeyboardInterrupt

        def put(self, x: None) -> None:
            done.put(x)

    monkeypatch.setattr(pool, "done", Interrupted())
    with pytest.raises(KeyboardInterrupt):
        linalg.on_threads(lambda x: time.sleep(0.01), list(range(40)))
    for t in pool.threads:
        t.join(timeout=10)
    assert not kept() and linalg._Pool._kept is None
    assert linalg.on_threads(abs, [-1, -2]) == [1, 2]
    linalg._Pool.stop_idle()
