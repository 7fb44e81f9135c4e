"""``triangulate --robust`` on real models with injected outliers, the per-track file, the
triangulation angles of the report and the point filter on what ``--output`` writes."""

from __future__ import annotations

import csv
import json

import numpy as np
import pycolmap
import pytest
from benchmarks.outliers import corrupt
from click.testing import CliRunner
from conftest import BARTOSZEK, BARTOSZEK_PINHOLE, HEXGP_BIN, HOUSE
from test_filter import observations, pycolmap_filter

from lcfact.cli import cli


def run(*args: str) -> dict:
    res = CliRunner().invoke(cli, [*args])
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout) if "--json" in args else {}


def found_outliers(tracks_file) -> set[tuple[int, int]]:
    return {(row["track"], k) for row in map(json.loads, tracks_file.read_text().splitlines())
            for k in row["outlier_elements"]}


@pytest.mark.parametrize("refine", [False, True], ids=["plain", "refine"])
@pytest.mark.parametrize("model,seed", [(BARTOSZEK, 1), (BARTOSZEK_PINHOLE, 2), (HEXGP_BIN, 3)],
                         ids=["bartoszek", "bartoszek-pinhole", "hexgp"])
def test_robust_finds_the_moved_observations(model, seed, refine, tmp_path):
    moved = corrupt(model, tmp_path / "bad", seed)
    extra = ["--refine"] if refine else []
    clean = run("triangulate", str(model), "--json", *extra)
    report = run("triangulate", str(tmp_path / "bad"), "--robust", "--max-reproj-error", "8",
                 "--json", "--tracks", str(tmp_path / "t.jsonl"), *extra)
    found = found_outliers(tmp_path / "t.jsonl")
    hits = len(found & moved)
    assert hits / len(found) >= 0.97  # precision
    assert hits / len(moved) >= 0.97  # recall
    assert report["robust"]["outliers"] == len(found)
    assert sum(r["outliers"] for r in report["robust"]["per_image"]) == len(found)
    final = "refined" if refine else "symmedian"
    assert report["reprojection"][final]["rms"] <= 1.05 * clean["reprojection"][final]["rms"]


def test_robust_output_leaves_outliers_and_no_consensus_out(tmp_path):
    """Outliers are unlinked; a track whose observations disagree has no consensus and its
    point is deleted; pycolmap's errors of what is written equal lcfact's."""
    rec = pycolmap.Reconstruction(str(BARTOSZEK))
    pid = next(p for p in sorted(rec.points3D) if rec.points3D[p].track.length() == 3)
    for k, el in enumerate(rec.points3D[pid].track.elements):  # every pair disagrees
        p2d = rec.images[el.image_id].points2D[el.point2D_idx]
        p2d.xy = p2d.xy + 40.0 * (k + 1) * np.array([1.0, (-1.0) ** k])
    (tmp_path / "bad").mkdir()
    rec.write(str(tmp_path / "bad"))
    report = run("triangulate", str(tmp_path / "bad"), "--robust", "--refine", "--json",
                 "--output", str(tmp_path / "out"), "--tracks", str(tmp_path / "t.csv"))
    assert report["counts"]["status"]["no_consensus"] == 1
    assert report["robust"]["no_consensus_points"] == 1
    problem = next(p for p in report["problems"] if p["status"] == "no_consensus")
    assert problem["point"] == pid
    rows = {int(r["track"]): r for r in csv.DictReader((tmp_path / "t.csv").open())}
    assert rows[pid]["status"] == "no_consensus" and rows[pid]["outliers"] == "3"
    out = pycolmap.Reconstruction(str(tmp_path / "out"))
    assert pid not in out.points3D
    assert out.compute_num_observations() == report["robust"]["inliers"]
    stored = {p: out.points3D[p].error for p in out.points3D}
    out.update_point_3d_errors()
    assert all(abs(out.points3D[p].error - e) <= 1e-6 * max(1.0, e) for p, e in stored.items())
    linked = {(int(i), k, int(p.point3D_id)) for i, im in out.images.items()
              for k, p in enumerate(im.points2D) if p.has_point3D()}
    assert linked == {(i, k, p) for p, i, k in observations(out)}


def test_triangulate_filters_what_it_writes_as_colmap(tmp_path):
    """The filter options of triangulate equal pycolmap's ObservationManager run on the
    model with lcfact's refined points."""
    run("triangulate", str(BARTOSZEK), "--refine", "--output", str(tmp_path / "refined"))
    run("triangulate", str(BARTOSZEK), "--refine", "--output", str(tmp_path / "clean"),
        "--max-reproj-error", "1", "--min-tri-angle", "3", "--min-track-length", "3")
    ref, _ = pycolmap_filter(tmp_path / "refined", 1.0, 3.0, 3)
    got = pycolmap.Reconstruction(str(tmp_path / "clean"))
    assert observations(got) == observations(ref)
    for p in ref.points3D:
        assert got.points3D[p].error == pytest.approx(ref.points3D[p].error, rel=1e-9)


def test_report_angles_and_worst_by_angle(tmp_path):
    report = run("triangulate", str(BARTOSZEK), "--json", "--worst", "5", "--worst-by",
                 "angle", "--per-image", "--tracks", str(tmp_path / "t.jsonl"))
    rows = [json.loads(line) for line in (tmp_path / "t.jsonl").read_text().splitlines()]
    angles = np.array([r["angle_deg"] for r in rows])
    stats = report["triangulation_angles"]
    assert stats["points"] == len(rows) == 1443
    assert stats["median_deg"] == pytest.approx(np.median(angles), rel=1e-12)
    assert stats["share_below_5_deg"] == pytest.approx(np.mean(angles < 5))
    assert [w["angle_deg"] for w in report["worst"]] == pytest.approx(np.sort(angles)[:5])
    assert report["worst_by"] == "angle"
    assert all(img["median_angle_deg"] > 0 for img in report["per_image"])


def test_angles_of_parallel_views():
    """The affine dinosaur has no centres: angles come from the projection directions."""
    from conftest import DINO

    report = run("triangulate", str(DINO), "--json")
    assert 0 < report["triangulation_angles"]["median_deg"] < 90
    report = run("triangulate", str(HOUSE), "--json")
    assert 0 < report["triangulation_angles"]["median_deg"] < 90


def test_tracks_say_what_output_writes_and_filter_skips_emptied_tracks(tmp_path):
    """With --robust and the filter options, --tracks marks the points the filter deletes as
    not written, and tracks emptied by --robust are not counted again by the filter."""
    rec = pycolmap.Reconstruction(str(BARTOSZEK))
    pid = next(p for p in sorted(rec.points3D) if rec.points3D[p].track.length() == 3)
    for k, el in enumerate(rec.points3D[pid].track.elements):  # no consensus
        p2d = rec.images[el.image_id].points2D[el.point2D_idx]
        p2d.xy = p2d.xy + 40.0 * (k + 1) * np.array([1.0, (-1.0) ** k])
    (tmp_path / "bad").mkdir()
    rec.write(str(tmp_path / "bad"))
    report = run("triangulate", str(tmp_path / "bad"), "--robust", "--json", "--min-tri-angle",
                 "20", "--output", str(tmp_path / "out"), "--tracks", str(tmp_path / "t.jsonl"),
                 "--max-reproj-error", "8")
    assert report["robust"]["no_consensus_points"] == 1
    rows = {r["track"]: r for r in map(json.loads,
                                        (tmp_path / "t.jsonl").read_text().splitlines())}
    written = {p for p, r in rows.items() if r["written"]}
    assert written == set(pycolmap.Reconstruction(str(tmp_path / "out")).points3D)
    assert len(written) < len(rows)
    removed = report["filter"]["removed"]
    assert report["filter"]["before"]["points"] == len(rows)
    assert removed["points_large_error"] == 0 and removed["points_small_angle"] > 0
    assert not rows[pid]["written"]
    run("triangulate", str(BARTOSZEK), "--robust", "--max-reproj-error", "1e200", "--json")
