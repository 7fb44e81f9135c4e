"""VisualSfM NVM v3: the real frames3 file against SOURCE.md, an independent check from
VisualSfM's documentation, synthetic round trips from an independent writer (several
models, unregistered images, FixedK, R9T, non-unit quaternions, distortion), detection.

The independent code here follows http://ccwu.me/vsfm/doc.html#nvm and PBA's ``LoadNVM``
(``util.h``) / ``CameraT`` (``DataInterface.h``): ``X_cam = R (X - C)`` with R from the
quaternion normalized; measurement ``m`` relative to the image centre, y down; residual
``m (1 + r |m|^2 / f^2) - f X_cam.xy / X_cam.z``. It uses no lcfact code.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import FIXTURES
from test_format_bundler import num, png, written_model_errors

from lcfact.cli import cli
from lcfact.io import detect, nvm, read_scene
from lcfact.kernels.observations import reproject, reprojection_errors

FRAMES = FIXTURES / "nvm-frames3"
FRAMES_NVM = FRAMES / "test.nvm"
SOURCE = {"mean": 0.5890, "median": 0.4861, "rms": 0.7674, "max": 5.986}


# ------------------------------------------------------------------ independent reading


def quat_matrix(q):
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    return np.array([[w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z]])


def doc_read(path):
    """Model 0 of an NVM_V3 file, line by line (one camera and one point a line)."""
    rows = [ln.split() for ln in path.read_text().splitlines() if ln.strip()]
    assert rows[0][0] == "NVM_V3"
    ncam = int(rows[1][0])
    cams = []
    for r in rows[2:2 + ncam]:
        v = [float(x) for x in r[1:]]
        cams.append({"f": v[0], "R": quat_matrix(v[1:5]), "C": np.array(v[5:8]), "r": v[8]})
    npts = int(rows[2 + ncam][0])
    points, obs = [], []
    for p, r in enumerate(rows[3 + ncam:3 + ncam + npts]):
        v = [float(x) for x in r]
        points.append(v[:3])
        for j in range(int(v[6])):
            c, _, mx, my = v[7 + 4 * j:11 + 4 * j]
            obs.append((p, int(c), mx, my))
    return cams, np.array(points), obs


def doc_residual(cam, xyz, m, *, distortion="measurement", y_up=False, normalized=True):
    """VisualSfM's residual, or one of the wrong readings SOURCE.md names."""
    xc = cam["R"] @ (np.asarray(xyz) - cam["C"])
    proj = cam["f"] * xc[:2] / xc[2]
    m = np.array(m) * (1, -1 if y_up else 1)
    k = cam["r"] / cam["f"] ** 2 if normalized else cam["r"]
    if distortion == "measurement":
        return m * (1 + k * (m @ m)) - proj
    return m - proj * (1 + k * (proj @ proj))


def doc_errors(path, **kw):
    cams, points, obs = doc_read(path)
    return np.array([np.linalg.norm(doc_residual(cams[c], points[p], (mx, my), **kw))
                     for p, c, mx, my in obs])


def lcfact_errors(scene):
    err, _ = reprojection_errors(scene, scene.points, scene.obs_xy)
    return err


# ------------------------------------------------------------------ the real file


def test_frames3_reproduces_source():
    res = CliRunner().invoke(cli, ["triangulate", str(FRAMES), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    orig = doc["reprojection"]["original"]
    for key in ("mean", "median", "rms"):
        assert abs(orig[key] - SOURCE[key]) < 1e-4, key
    assert abs(orig["max"] - SOURCE["max"]) < 5e-4  # SOURCE.md prints 3 decimals
    assert orig["n"] == 2047
    assert doc["counts"]["images"] == 3 and doc["counts"]["points"] == 779
    assert doc["input"]["variant"] == "NVM_V3"
    assert nvm.UNDISTORTED_NOTE in doc["input"]["notes"]


def test_frames3_matches_independent_formula():
    got = lcfact_errors(read_scene(FRAMES_NVM))
    ref = doc_errors(FRAMES_NVM)
    assert len(got) == len(ref) == 2047
    np.testing.assert_allclose(got, ref, rtol=1e-6, atol=1e-12)
    # the readings SOURCE.md rules out are far off: the formula is the one that matters
    assert doc_errors(FRAMES_NVM, distortion="projection").mean() > 5
    assert doc_errors(FRAMES_NVM, y_up=True).mean() > 100
    assert doc_errors(FRAMES_NVM, normalized=False).mean() > 1e6


def test_frames3_first_quaternion_not_unit():
    first = FRAMES_NVM.read_text().splitlines()[3].split()
    q = np.array([float(v) for v in first[2:6]])
    assert abs(np.linalg.norm(q) - 1) > 1e-8
    scene = read_scene(FRAMES_NVM)
    r = scene.cam_from_world[0, :, :3]
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)


def test_frames3_refine_factorize_info():
    res = CliRunner().invoke(cli, ["triangulate", str(FRAMES), "--refine", "--json"])
    assert res.exit_code == 0, res.output
    rep = json.loads(res.stdout)["reprojection"]
    assert rep["refined"]["mean"] <= rep["original"]["mean"]
    assert rep["refined"]["rms"] <= rep["original"]["rms"]
    res = CliRunner().invoke(cli, ["factorize", str(FRAMES_NVM)])
    assert res.exit_code == 0, res.output
    assert len(json.loads(res.stdout)["images"]) == 3
    res = CliRunner().invoke(cli, ["info", str(FRAMES), "--json"])
    assert res.exit_code == 0, res.output
    assert "PINHOLE" in res.stdout


# ------------------------------------------------------------------ synthetic files


def distort(u, f, r):
    """The measurement m with m (1 + r |m|^2 / f^2) = u (Newton on |m|)."""
    n = np.linalg.norm(u)
    if n == 0 or r == 0:
        return np.array(u, float)
    k = r / f ** 2
    s = n
    for _ in range(50):
        s -= (s * (1 + k * s * s) - n) / (1 + 3 * k * s * s)
    return np.asarray(u) * (s / n)


def random_camera(rng, *, fixed_f=None):
    q = rng.normal(size=4)
    q *= rng.uniform(0.5, 2.0) / np.linalg.norm(q)  # not of unit length
    r = quat_matrix(q)
    centre = -r.T @ np.array([0.0, 0.0, rng.uniform(5, 7)])  # the origin in front (+z)
    f = fixed_f if fixed_f is not None else rng.uniform(800, 2500)
    return {"q": q, "R": r, "C": centre, "f": f, "r": rng.uniform(-0.3, 0.3)}


def write_nvm(path, rng, *, models=((4, 30), (3, 10)), unregistered=2, r9t=False,
              fixed=None, spaces=True, ply=True):
    """An NVM file from the documentation; returns each model's cameras, points and
    observations (with the ideal pixel of each observation in COLMAP's frame, for a
    principal point at (cx, cy) = (w/2, h/2) of the sizes used, or FixedK's + 0.5)."""
    header = "NVM_V3_R9T" if r9t else "NVM_V3"
    if fixed is not None:
        header += " FixedK " + " ".join(num(v) for v in fixed)
    lines = [header, ""]
    out = []
    for mi, (ncam, npts) in enumerate(models):
        cams = [random_camera(rng, fixed_f=None if fixed is None else fixed[0])
                for _ in range(ncam)]
        for i, c in enumerate(cams):
            c["name"] = f"m{mi}/view {i}.png" if spaces and i == 1 else f"m{mi}/view{i}.png"
        lines.append(str(ncam))
        for c in cams:
            name = c["name"].replace(" ", '"')
            if r9t:
                t = -c["R"] @ c["C"]
                vals = [c["f"], *c["R"].ravel(), *t, c["r"], 0]
            else:
                vals = [c["f"], *c["q"], *c["C"], c["r"], 0]
            lines.append(name + " " + " ".join(num(v) for v in vals))
        lines.append("")
        lines.append(str(npts))
        points = rng.uniform(-1, 1, size=(npts, 3))
        obs = []
        for p in range(npts):
            views = sorted(rng.choice(ncam, size=rng.integers(2, ncam + 1), replace=False))
            rgb = rng.integers(0, 256, size=3)
            fields = [num(v) for v in points[p]] + [str(v) for v in rgb] + [str(len(views))]
            for c in views:
                cam = cams[c]
                xc = cam["R"] @ (points[p] - cam["C"])
                u = cam["f"] * xc[:2] / xc[2]  # undistorted, square pixels of focal f
                aspect = 1.0 if fixed is None else fixed[2] / fixed[0]
                m = distort(u, cam["f"], cam["r"])
                fields += [str(int(c)), str(int(rng.integers(0, 9999))), num(m[0]), num(m[1])]
                obs.append((p, int(c), m, np.array([u[0], u[1] * aspect])))
            lines.append(" ".join(fields))
        lines.append("")
        out.append((cams, points, obs))
    if unregistered:
        lines.append(str(unregistered))
        for i in range(unregistered):
            lines.append(f"lost/img{i}.jpg 0 0 0 0 0 0 0 0 0 0")
        lines.append("0")
    lines += ["", "0", "", "#the last part of NVM file points to the PLY files",
              "#the first number is the number of associated PLY files", "0"] if ply else []
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return out


def check_round_trip(scene, cams, points, obs, centres):
    np.testing.assert_array_equal(scene.points, points)
    assert scene.names == tuple(c["name"] for c in cams)
    assert lcfact_errors(scene).max() < 1e-9
    pred, depth = reproject(scene, scene.points, scene.obs_track, scene.obs_view)
    assert (depth > 0).all()
    for row, (p, c, _m, ideal) in enumerate(obs):
        assert scene.obs_track[row] == p and scene.obs_view[row] == c
        expected = centres[c] + ideal
        np.testing.assert_allclose(pred[row], expected, rtol=0, atol=1e-9)
        np.testing.assert_allclose(scene.obs_xy[row], expected, rtol=0, atol=1e-9)


def test_synthetic_round_trip_models_and_unregistered(tmp_path):
    rng = np.random.default_rng(7)
    path = tmp_path / "set" / "scene.nvm"
    models = write_nvm(path, rng)
    (tmp_path / "set" / "m0").mkdir(exist_ok=True)
    png(tmp_path / "set" / "m0" / "view0.png", 1200, 800)
    scene = read_scene(tmp_path / "set")
    assert scene.format == "nvm" and scene.source.variant == "NVM_V3"
    cams, points, obs = models[0]
    sizes = [(cm.width, cm.height) for cm in scene.camera_models]
    assert sizes[0] == (1200, 800)
    assert scene.names[1] == "m0/view 1.png"  # '"' stands for a space
    centres = [np.array([w / 2, h / 2]) for w, h in sizes]
    check_round_trip(scene, cams, points, obs, centres)
    assert all(cm.model == "PINHOLE" for cm in scene.camera_models)
    unrec = scene.source.unreconstructed
    assert [u.name for u in unrec] == [c["name"] for c in models[1][0]] + [
        "lost/img0.jpg", "lost/img1.jpg"]
    assert "in model 1 of the file" in unrec[0].reason
    assert "unregistered" in unrec[-1].reason
    notes = " ".join(scene.source.notes)
    assert "3 models in the file" in notes and "model 0 is read" in notes
    assert "image sizes of 3 of 4 images derived from the keypoints" in notes


def test_synthetic_r9t_without_end_marker(tmp_path):
    """NVM_V3_R9T (PBA's SaveNVM: rotation matrix and translation); the file ends after
    the model's points, as COLMAP's exporter writes it."""
    rng = np.random.default_rng(8)
    path = tmp_path / "r9t.nvm"
    models = write_nvm(path, rng, models=((5, 40),), unregistered=0, r9t=True, ply=False)
    scene = read_scene(path)
    assert scene.source.variant == "NVM_V3_R9T"
    cams, points, obs = models[0]
    centres = [np.array([cm.width / 2, cm.height / 2]) for cm in scene.camera_models]
    check_round_trip(scene, cams, points, obs, centres)
    assert scene.source.unreconstructed == ()


def test_synthetic_fixed_k(tmp_path):
    rng = np.random.default_rng(9)
    fixed = (1500.0, 959.5, 1520.0, 539.5)
    path = tmp_path / "fixed.nvm"
    models = write_nvm(path, rng, models=((4, 30),), fixed=fixed)
    scene = read_scene(path)
    assert scene.source.variant == "NVM_V3 FixedK"
    cams, points, obs = models[0]
    centre = np.array([fixed[1] + 0.5, fixed[3] + 0.5])
    check_round_trip(scene, cams, points, obs, [centre] * len(cams))
    assert {cm.camera_id for cm in scene.camera_models} == {1}  # shared intrinsics
    cm = scene.camera_models[0]
    assert cm.params == (1500.0, 1520.0, 960.0, 540.0)
    assert any("FixedK" in n for n in scene.source.notes)


def test_synthetic_refine_factorize_info(tmp_path):
    path = tmp_path / "s.nvm"
    write_nvm(path, np.random.default_rng(10))
    res = CliRunner().invoke(cli, ["triangulate", str(path), "--refine", "--json"])
    assert res.exit_code == 0, res.output
    rep = json.loads(res.stdout)["reprojection"]
    assert rep["original"]["max"] < 1e-9
    assert rep["refined"]["mean"] <= rep["original"]["mean"] + 1e-9
    for args in (["factorize"], ["info", "--json"]):
        res = CliRunner().invoke(cli, [args[0], str(path), *args[1:]])
        assert res.exit_code == 0, res.output


def test_point_lines_in_any_layout(tmp_path):
    """Points spread over several lines (white space only separates tokens for PBA's
    stream reader): the walk finds the same scene."""
    path = tmp_path / "a.nvm"
    write_nvm(path, np.random.default_rng(12), models=((3, 12),), unregistered=0)
    lines = path.read_text().splitlines()
    ncam = int(lines[2])
    start = 2 + ncam + 3
    spread = lines[:start] + [" ".join(ln.split()[:5]) + "\n" + " ".join(ln.split()[5:])
                              if i < 12 else ln for i, ln in enumerate(lines[start:])]
    other = tmp_path / "b.nvm"
    other.write_text("\n".join(spread) + "\n")
    a, b = read_scene(path), read_scene(other)
    np.testing.assert_array_equal(a.obs_xy, b.obs_xy)
    np.testing.assert_array_equal(a.obs_track, b.obs_track)


# ------------------------------------------------------------------ detection


def test_detected_by_content(tmp_path):
    shutil.copy(FRAMES_NVM, tmp_path / "model.txt")
    assert detect(tmp_path / "model.txt") == "nvm"
    assert nvm.locate(tmp_path) is None  # no *.nvm in the folder
    shutil.copy(FRAMES_NVM, tmp_path / "a.nvm")
    assert nvm.locate(tmp_path) == tmp_path / "a.nvm"
    shutil.copy(FRAMES_NVM, tmp_path / "b.nvm")
    assert nvm.locate(tmp_path) is None  # two: the user names one


@pytest.mark.parametrize("content", [b"", b"\x00\x01", b"NVM_V", b"3\nNVM_V3\n"])
def test_locate_ignores_other_files(tmp_path, content):
    f = tmp_path / "x.nvm"
    f.write_bytes(content)
    assert nvm.locate(f) is None
    assert nvm.locate(tmp_path / "missing.nvm") is None


def test_written_colmap_model_agrees_in_pycolmap(tmp_path):
    stored, again = written_model_errors(FRAMES, tmp_path / "out")
    assert len(stored) == 779
    np.testing.assert_allclose(again, stored, rtol=1e-6, atol=1e-9)
