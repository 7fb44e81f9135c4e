"""``lcfact filter`` is COLMAP's point filtering: the same surviving observations as pycolmap's
ObservationManager, a consistent model, and triangulation angles as pycolmap computes them."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pycolmap
import pytest
from click.testing import CliRunner
from conftest import COLMAP_MODELS, HOUSE

from lcfact.cli import cli
from lcfact.geometry.angles import group_pairs, triangulation_angles, view_rays
from lcfact.io import read_scene

THRESHOLDS = [(4.0, 1.5, 2), (1.0, 3.0, 3), (0.5, 10.0, 4), (2.0, 0.0, 2), (8.0, 20.0, 5),
              (0.3, 1.0, 2)]
MODEL_IDS = [p.parent.name + "/" + p.name for p in COLMAP_MODELS]


def observations(rec: pycolmap.Reconstruction) -> set[tuple[int, int, int]]:
    """(point id, image id, keypoint index) of every track element."""
    return {(int(pid), int(e.image_id), int(e.point2D_idx))
            for pid, p in rec.points3D.items() for e in p.track.elements}


def pycolmap_filter(model, max_error: float, min_angle: float, min_length: int):
    rec = pycolmap.Reconstruction(str(model))
    manager = pycolmap.ObservationManager(rec)
    n = manager.filter_all_points3D(max_error, min_angle)
    n += manager.filter_points3D_with_short_tracks(min_length)
    return rec, n


@pytest.mark.parametrize("thresholds", THRESHOLDS, ids=lambda t: "-".join(map(str, t)))
@pytest.mark.parametrize("model", COLMAP_MODELS, ids=MODEL_IDS)
def test_filter_is_observation_managers(model, thresholds, tmp_path):
    max_error, min_angle, min_length = thresholds
    out = tmp_path / "clean"
    res = CliRunner().invoke(cli, ["filter", str(model), "-o", str(out), "--json",
                                   "--max-reproj-error", str(max_error),
                                   "--min-tri-angle", str(min_angle),
                                   "--min-track-length", str(min_length)])
    assert res.exit_code == 0, res.output
    report = json.loads(res.stdout)
    ref, n_filtered = pycolmap_filter(model, max_error, min_angle, min_length)
    got = pycolmap.Reconstruction(str(out))
    assert observations(got) == observations(ref)
    assert report["before"]["observations"] - report["after"]["observations"] == n_filtered
    assert report["after"]["points"] == ref.num_points3D()
    for pid, p in ref.points3D.items():  # the points, and COLMAP's updated ERROR
        assert np.array_equal(got.points3D[pid].xyz, p.xyz)
        assert got.points3D[pid].error == pytest.approx(p.error, rel=1e-9, abs=1e-12)
    # consistent: a keypoint has a point exactly when it is in that point's track
    linked = {(int(i), k, int(p.point3D_id)) for i, im in got.images.items()
              for k, p in enumerate(im.points2D) if p.has_point3D()}
    assert linked == {(i, k, pid) for pid, i, k in observations(got)}
    # cameras, images, poses, keypoints, rigs and frames are kept
    original = pycolmap.Reconstruction(str(model))
    assert got.num_cameras() == original.num_cameras()
    assert got.num_rigs() == original.num_rigs()
    assert got.num_frames() == original.num_frames()
    assert got.num_reg_images() == original.num_reg_images()
    for i, im in original.images.items():
        assert got.images[i].name == im.name
        assert np.array_equal(got.images[i].cam_from_world().matrix(),
                              im.cam_from_world().matrix())
        assert len(got.images[i].points2D) == len(im.points2D)


def test_filter_keeps_the_encoding_and_removes_by_rule(tmp_path):
    text = COLMAP_MODELS[3]
    out = tmp_path / "t"
    res = CliRunner().invoke(cli, ["filter", str(text), "-o", str(out), "--json",
                                   "--max-reproj-error", "1", "--min-tri-angle", "3",
                                   "--min-track-length", "3"])
    assert res.exit_code == 0, res.output
    assert (out / "points3D.txt").is_file() and not (out / "points3D.bin").exists()
    removed = json.loads(res.stdout)["removed"]
    assert removed["observations_large_error"] > 0
    assert removed["points_large_error"] > 0
    assert removed["points_small_angle"] > 0
    assert removed["points_short_track"] > 0


def test_filter_needs_a_model_with_poses(tmp_path):
    res = CliRunner().invoke(cli, ["filter", str(HOUSE), "-o", str(tmp_path / "x")])
    assert res.exit_code == 2
    assert res.stderr == ("Error: --output writes a COLMAP model and needs an input with camera "
                          "models and poses (COLMAP, Bundler, NVM, OpenMVG, "
                          "transforms.json)\n")
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("model", COLMAP_MODELS, ids=MODEL_IDS)
def test_angles_are_pycolmaps(model):
    """The largest angle of each track equals pycolmap.calculate_triangulation_angle taken
    over every pair of its images' projection centres."""
    scene = read_scene(model)
    centre, direction = view_rays(scene.cam_from_world)
    groups = scene.by_track
    got = triangulation_angles(scene.points, groups.offsets, groups.sort(scene.obs_view),
                               centre, direction)
    rec = pycolmap.Reconstruction(str(model))
    ref = []
    for pid in scene.point_ids:
        p = rec.points3D[int(pid)]
        centres = [rec.images[e.image_id].projection_center() for e in p.track.elements]
        ref.append(max(pycolmap.calculate_triangulation_angle(a, b, p.xyz)
                       for a, b in itertools.combinations(centres, 2)))
    assert np.allclose(got, ref, rtol=0, atol=1e-12)


def test_group_pairs_are_every_pair():
    offsets = np.array([0, 0, 1, 4, 6, 10])
    i, j = group_pairs(offsets)
    expected = [p for a, b in zip(offsets[:-1], offsets[1:], strict=True)
                for p in itertools.combinations(range(a, b), 2)]
    assert list(zip(i.tolist(), j.tolist(), strict=True)) == expected


def test_filter_edges(tmp_path):
    """A huge threshold keeps everything (it squares to inf, as in C++); the angle's unit is
    degrees; a model without points is written unchanged."""
    res = CliRunner().invoke(cli, ["filter", str(COLMAP_MODELS[0]), "-o", str(tmp_path / "a"),
                                   "--json", "--max-reproj-error", "1e200",
                                   "--min-tri-angle", "0"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["removed"]["observations_large_error"] == 0
    res = CliRunner().invoke(cli, ["filter", str(COLMAP_MODELS[0]), "-o", str(tmp_path / "b"),
                                   "--min-tri-angle", "nan"])
    assert res.exit_code == 2
    assert res.stderr == "Error: --min-tri-angle nan: expected a finite number >= 0 (degrees)\n"
    rec = pycolmap.Reconstruction(str(COLMAP_MODELS[0]))
    for pid in list(rec.points3D):
        rec.delete_point3D(pid)
    (tmp_path / "empty").mkdir()
    rec.write(str(tmp_path / "empty"))
    res = CliRunner().invoke(cli, ["filter", str(tmp_path / "empty"), "-o",
                                   str(tmp_path / "c"), "--json"])
    assert res.exit_code == 0, res.output
    out = pycolmap.Reconstruction(str(tmp_path / "c"))
    assert out.num_points3D() == 0 and out.num_reg_images() == rec.num_reg_images()


def test_filter_cameras_only_and_output_to_stdout(tmp_path):
    """A transforms.json (cameras and images only) is written as it is, as a COLMAP model
    without points is; a model cannot go to standard output."""
    from conftest import FIXTURES

    res = CliRunner().invoke(cli, ["filter", str(FIXTURES / "transforms-fox"), "-o",
                                   str(tmp_path / "fox"), "--json"])
    assert res.exit_code == 0, res.output
    assert pycolmap.Reconstruction(str(tmp_path / "fox")).num_reg_images() == 67
    res = CliRunner().invoke(cli, ["triangulate", str(COLMAP_MODELS[0]), "-o", "-"])
    assert res.exit_code == 2
    assert res.stderr == ("Error: --output -: a COLMAP model is a folder; standard output "
                          "cannot hold it\n")
