"""Degenerate geometry is reported with reasons; outputs are atomic and deterministic."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import BARTOSZEK, HOUSE, ROOT

from lcfact.cli import cli
from lcfact.io.colmap import write as writers
from lcfact.kernels.factorize import factorize
from lcfact.kernels.triangulate import triangulate
from lcfact.reports.factors import factors_document
from lcfact.reports.triangulation import Problem, StatusCounts, build_report
from lcfact.scene import Scene

K = np.array([[1000.0, 0, 320], [0, 1000, 240], [0, 0, 1]])


def cam(centre, rot=None) -> np.ndarray:
    rot = np.eye(3) if rot is None else rot
    return K @ np.hstack([rot, -(rot @ np.asarray(centre, float))[:, None]])


def scene_of(cams, track, view, xy, points=None) -> Scene:
    n = int(max(track)) + 1
    return Scene(cameras=np.array(cams), names=tuple(f"c{i}" for i in range(len(cams))),
                 format="camlist", path="s", obs_track=np.array(track),
                 obs_view=np.array(view), obs_xy=np.array(xy, float),
                 points=points, point_ids=np.arange(n))


def project(p, x) -> list[float]:
    h = p @ np.append(x, 1.0)
    return list(h[:2] / h[2])


# ------------------------------------------------------------------------------ cameras


def test_camera_edges_are_warned():
    near_affine = np.array([[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1e-10, 1]])
    nearly_rank2 = np.array([[1.0, 0, 0, 0], [0, 1, 0, 0], [1, 1, 0, 1e-10]])
    far = K @ np.hstack([np.eye(3), [[0], [0], [1e7]]])  # centre 1e7 away: P ill-conditioned
    cams = np.stack([cam([0, 0, -5]), near_affine, nearly_rank2, far])
    fact = factorize(cams)
    assert list(fact.kind) == ["pinhole", "pinhole", "general", "pinhole"]
    doc = factors_document(Scene(cameras=cams, names=("a", "b", "c", "d"), format="camlist",
                                 path="x"), fact)
    w = [c["warnings"] for c in doc["images"]]
    assert w[0] == []
    assert w[1] == ["nearly affine: sigma3/sigma1 of M ~ 7.07e-11 (the centre is far and "
                    "ill-determined)"]
    assert len(w[2]) == 1 and w[2][0].startswith("nearly rank-deficient: sigma3/sigma1 of P")
    assert len(w[3]) == 1 and w[3][0].startswith("nearly rank-deficient: sigma3/sigma1 of P")
    assert doc["summary"]["warnings"] == 3
    assert np.nanmax(fact.residual) <= 1e-12
    assert all(set(c["conditioning"]) == {"p", "m", "m3"} for c in doc["images"])


def test_rank_deficient_camera_listed_with_reason():
    cams = np.stack([cam([0, 0, -5]), np.array([[1.0, 2, 3, 4], [2, 4, 6, 8], [0, 0, 1, 1]])])
    fact = factorize(cams)
    assert fact.error[0] is None
    assert fact.error[1].startswith("rank P < 3 (sigma3/sigma1 ~ ")


# ------------------------------------------------------------------------------ tracks


def test_track_problems_have_exact_reasons():
    x = np.array([0.1, 0.2, 0.0])
    c = [cam([0, 0, -10]), cam([0, 0, -10]), cam([2, 0, -10]), cam([0, 0, 5]),
         cam([1e-7, 0, -10])]
    # track 0: one view; track 1: zero baseline; track 2: fine; track 3: behind camera 3
    # (which looks along +z from z = 5); track 4: a 1e-7 baseline at distance 10
    track = [0, 1, 1, 2, 2, 3, 3, 3, 4, 4]
    view = [0, 0, 1, 0, 2, 0, 2, 3, 0, 4]
    xy = [project(c[v], x) for v in view]
    s = scene_of(c, track, view, xy)
    fact = factorize(s.cameras)
    tri = triangulate(s, fact)
    assert list(tri.status) == ["too_few_views", "degenerate", "ok", "behind_camera",
                                "degenerate"]
    report = build_report(s, fact, tri)
    assert report.counts.status == StatusCounts(ok=1, too_few_views=1, degenerate=2,
                                                behind_camera=1)
    problems = {p.point: p for p in report.problems}
    assert set(problems) == {0, 1, 3, 4}
    assert problems[0].reason == "1 projection line(s); 2 are needed"
    assert problems[1].reason == "zero baseline: every image of the track has the same centre"
    assert problems[3].reason == "at or behind image(s) c3"
    assert problems[4].reason.startswith("projection lines nearly parallel: condition "
                                         "number ")
    assert problems[4].reason.endswith(" > 1e+10")


def test_zero_baseline_with_noise_is_degenerate():
    """Two lines from one centre meet only at the centre: no depth, whatever the noise."""
    c = [cam([0, 0, -10]), cam([0, 0, -10], rot=np.diag([-1.0, -1, 1]))]
    xy = [project(c[0], [0.1, 0.2, 0]), project(c[1], [0.1, 0.2, 0])]
    xy[1][0] += 0.5
    s = scene_of(c, [0, 0], [0, 1], xy)
    fact = factorize(s.cameras)
    tri = triangulate(s, fact)
    assert tri.status[0] == "degenerate" and np.isnan(tri.xyz[0]).all()
    assert build_report(s, fact, tri).problems == (
        Problem(point=0, status="degenerate", lines=2,
                reason="zero baseline: every image of the track has the same centre"),)


# ------------------------------------------------------------------------------ outputs


def test_factorize_json_is_byte_identical():
    a = CliRunner().invoke(cli, ["factorize", str(HOUSE), "--krt", "--matrices"]).output
    b = CliRunner().invoke(cli, ["factorize", str(HOUSE), "--krt", "--matrices"]).output
    assert a == b and "NaN" not in a and "Infinity" not in a


def test_triangulate_json_is_byte_identical():
    args = ["triangulate", str(BARTOSZEK), "--json", "--refine", "--per-image", "--worst", "5"]
    a, b = (CliRunner().invoke(cli, args).output for _ in range(2))
    assert a == b and "NaN" not in a
    json.loads(a)


def test_injected_failure_keeps_previous_json(tmp_path, monkeypatch):
    out = tmp_path / "f.json"
    out.write_text("previous")

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    res = CliRunner().invoke(cli, ["factorize", str(HOUSE), "-o", str(out)])
    assert res.exit_code != 0
    assert out.read_text() == "previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.json"]


def test_injected_failure_keeps_previous_model(tmp_path, monkeypatch):
    out = tmp_path / "model"
    assert CliRunner().invoke(cli, ["triangulate", str(BARTOSZEK), "--output",
                                    str(out)]).exit_code == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(writers, "_points", boom)  # the full writer (another encoding)
    monkeypatch.setattr(writers, "_patch_points", boom)  # the streamed copy (same encoding)
    for extra in ([], ["--output-type", "txt"]):
        res = CliRunner().invoke(cli, ["triangulate", str(BARTOSZEK), "--refine", "--output",
                                       str(out), *extra])
        assert res.exit_code != 0
        assert {p.name: p.read_bytes() for p in out.iterdir()} == before
        assert sorted(p.name for p in tmp_path.iterdir()) == ["model"]


@pytest.mark.parametrize("env", [{"NO_COLOR": "1"}, {}])
def test_plain_output_when_not_a_terminal(env):
    proc = subprocess.run([sys.executable, "-m", "lcfact", "triangulate", str(HOUSE)],
                          capture_output=True, text=True, cwd=ROOT,
                          env={**os.environ, **env, "TERM": "xterm-256color"})
    assert proc.returncode == 0
    assert "\x1b[" not in proc.stdout and proc.stderr == ""


def test_a_zero_quaternion_and_an_empty_path_are_one_clean_line(tmp_path):
    """A zero quaternion in images.txt names the image (no numpy warning before it); an
    empty INPUT says so instead of ': unrecognised input folder'."""
    import shutil

    from conftest import FIXTURES

    model = tmp_path / "m"
    shutil.copytree(FIXTURES / "colmap-hexgp" / "colmap_text", model)
    lines = (model / "images.txt").read_text().split("\n")
    first = next(i for i, ln in enumerate(lines) if ln and not ln.startswith("#"))
    tok = lines[first].split()
    tok[1:5] = ["0", "0", "0", "0"]
    lines[first] = " ".join(tok)
    (model / "images.txt").write_text("\n".join(lines))
    for args in (["info", str(model)], ["triangulate", ""]):
        out = subprocess.run([sys.executable, "-m", "lcfact", *args], capture_output=True,
                             text=True)
        assert out.returncode == 2 and out.stderr.count("\n") == 1, out.stderr
    out = subprocess.run([sys.executable, "-m", "lcfact", "info", str(model)],
                         capture_output=True, text=True)
    assert out.stderr == (f"Error: {model}: image {tok[0]}: its quaternion QW QX QY QZ is "
                          "zero, which is no rotation\n")
    out = subprocess.run([sys.executable, "-m", "lcfact", "triangulate", ""],
                         capture_output=True, text=True)
    assert out.stderr.startswith("Error: the input is an empty path")
