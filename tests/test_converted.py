"""Writing COLMAP from a scene alone (``io/colmap/convert.py``), and from every converted format:
pycolmap reads the model written and its reprojection errors equal lcfact's."""

from __future__ import annotations

import json

import numpy as np
import pycolmap
import pytest
from click.testing import CliRunner
from conftest import COLMAP_MODELS, FIXTURES

from lcfact.cli import cli
from lcfact.io import read_scene
from lcfact.io.colmap.convert import model_from_scene
from lcfact.io.colmap.write import write_colmap


def pycolmap_point_errors(folder) -> dict[int, float]:
    """Each point's mean reprojection error, recomputed by pycolmap from the written model."""
    rec = pycolmap.Reconstruction(str(folder))
    rec.update_point_3d_errors()
    return {int(pid): float(p.error) for pid, p in rec.points3D.items()}


def pycolmap_observation_errors(folder) -> np.ndarray:
    """Every observation's reprojection error through pycolmap's camera model, by point id
    then track order (independent of lcfact: pycolmap projects, numpy measures)."""
    rec = pycolmap.Reconstruction(str(folder))
    out = []
    for pid in sorted(rec.points3D):
        p = rec.points3D[pid]
        for el in p.track.elements:
            image = rec.images[el.image_id]
            cam = rec.cameras[image.camera_id]
            xyz = image.cam_from_world() * p.xyz
            proj = cam.img_from_cam(xyz)
            out.append(np.linalg.norm(proj - image.points2D[el.point2D_idx].xy))
    return np.array(out)


@pytest.mark.parametrize("model", COLMAP_MODELS, ids=lambda p: p.parent.name + "/" + p.name)
def test_model_from_scene_is_the_model(model, tmp_path):
    """A COLMAP scene written from the scene alone: the same images, poses, keypoints of the
    tracks and points as pycolmap reads from the original."""
    scene = read_scene(model)
    write_colmap(model_from_scene(scene), scene.points, np.zeros(scene.num_tracks),
                 tmp_path / "m", binary=True)
    got, ref = pycolmap.Reconstruction(str(tmp_path / "m")), pycolmap.Reconstruction(str(model))
    assert got.num_reg_images() == ref.num_reg_images()
    assert got.num_points3D() == ref.num_points3D()
    assert got.compute_num_observations() == ref.compute_num_observations()
    by_name = {im.name: im for im in ref.images.values()}
    for im in got.images.values():
        r = by_name[im.name]
        assert np.allclose(im.cam_from_world().matrix(), r.cam_from_world().matrix(), atol=1e-12)
        assert got.cameras[im.camera_id].model == ref.cameras[r.camera_id].model
        assert np.array_equal(got.cameras[im.camera_id].params, ref.cameras[r.camera_id].params)
    got.update_point_3d_errors()
    ref.update_point_3d_errors()
    assert got.compute_mean_reprojection_error() == pytest.approx(
        ref.compute_mean_reprojection_error(), rel=1e-9)
    assert np.allclose(pycolmap_observation_errors(tmp_path / "m"),
                       pycolmap_observation_errors(model), rtol=1e-9, atol=1e-12)


def written_errors_agree(input_path, tmp_path, *args: str) -> dict:
    """``triangulate INPUT --output DIR``: pycolmap's recomputed error of every written point
    equals the error lcfact stored (1e-6 relative); returns lcfact's report."""
    out = tmp_path / "out"
    res = CliRunner().invoke(cli, ["triangulate", str(input_path), "--json", "--output",
                                   str(out), *args])
    assert res.exit_code in (0, 1), res.output
    report = json.loads(res.stdout)
    stored = {int(pid): float(p.error)
              for pid, p in pycolmap.Reconstruction(str(out)).points3D.items()}
    recomputed = pycolmap_point_errors(out)
    ids = sorted(stored)
    assert ids == sorted(recomputed)
    a = np.array([stored[i] for i in ids])
    b = np.array([recomputed[i] for i in ids])
    assert np.allclose(a, b, rtol=1e-6, atol=1e-9)
    return report


@pytest.mark.parametrize("model", COLMAP_MODELS[:2], ids=lambda p: p.parent.name)
def test_colmap_output_errors_are_pycolmaps(model, tmp_path):
    report = written_errors_agree(model, tmp_path, "--refine")
    assert report["reprojection"]["colmap_convention"]["refined"] == pytest.approx(
        pycolmap.Reconstruction(str(tmp_path / "out")).compute_mean_reprojection_error(),
        rel=1e-9)


CONVERTED = [FIXTURES / "bundler-kermit", FIXTURES / "nvm-frames3",
             FIXTURES / "openmvg-turntable5" / "point_cloud.json"]


@pytest.mark.parametrize("path", CONVERTED, ids=lambda p: p.parts[-2 if p.suffix else -1])
def test_converted_inputs_write_the_colmap_model_pycolmap_measures(path, tmp_path):
    """Each converted format's COLMAP model: pycolmap measures the file's own points with
    lcfact's 'original' errors, and the re-triangulated, refined ones with the errors lcfact
    stored, and refinement is never worse in RMS."""
    scene = read_scene(path)
    write_colmap(model_from_scene(scene, scene.source.point_rgb), scene.points,
                 np.zeros(scene.num_tracks), tmp_path / "own", binary=True)
    own = pycolmap.Reconstruction(str(tmp_path / "own"))
    assert own.num_reg_images() == len(scene.cameras)
    assert own.num_points3D() == scene.num_tracks
    assert own.compute_num_observations() == scene.num_observations
    own.update_point_3d_errors()
    report = written_errors_agree(path, tmp_path, "--refine")
    rep = report["reprojection"]
    assert own.compute_mean_reprojection_error() == pytest.approx(
        rep["colmap_convention"]["original"], rel=1e-6)
    assert rep["refined"]["rms"] <= rep["original"]["rms"] * (1 + 1e-12)
    out = pycolmap.Reconstruction(str(tmp_path / "out"))
    assert out.compute_mean_reprojection_error() == pytest.approx(
        rep["colmap_convention"]["refined"], rel=1e-6)
    assert report["input"]["variant"]


@pytest.mark.parametrize("path", [*CONVERTED, FIXTURES / "transforms-fox", COLMAP_MODELS[2]],
                         ids=lambda p: p.parts[-2 if p.suffix else -1])
def test_convert_writes_the_inputs_own_model(path, tmp_path):
    """``lcfact convert``: the input's own points (not re-triangulated), each with its
    ERROR as pycolmap recomputes it; cameras-only inputs give cameras and images; every
    image's projection is the scene's camera."""
    out = tmp_path / "m"
    res = CliRunner().invoke(cli, ["convert", str(path), "-o", str(out), "--json"])
    assert res.exit_code == 0, res.output
    scene = read_scene(path)
    rec = pycolmap.Reconstruction(str(out))
    assert rec.num_reg_images() == len(scene.cameras)
    assert rec.num_points3D() == scene.num_tracks
    assert rec.compute_num_observations() == scene.num_observations
    stored = {pid: p.error for pid, p in rec.points3D.items()}
    rec.update_point_3d_errors()
    for pid, p in rec.points3D.items():
        assert p.error == pytest.approx(stored[pid], rel=1e-9, abs=1e-12)
    if scene.points is not None:
        xyz = {int(i): x for i, x in zip(scene.point_ids, scene.points, strict=True)}
        assert all(np.array_equal(p.xyz, xyz[pid]) for pid, p in rec.points3D.items())
    by_name = {im.name: im for im in rec.images.values()}
    for name, cm, rt in zip(scene.names, scene.camera_models, scene.cam_from_world,
                            strict=True):
        im = by_name[name]
        assert list(rec.cameras[im.camera_id].params) == list(cm.params)
        # the pose as a unit quaternion: the file's rotation to its roundoff
        assert np.allclose(im.cam_from_world().matrix(), rt, atol=1e-9)
