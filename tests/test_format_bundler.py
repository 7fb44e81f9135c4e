"""Bundler v0.3 ``bundle.out``: the real kermit file against SOURCE.md and Bundler's own log,
an independent check from Bundler's manual, synthetic round trips from an independent
writer, detection by content, and the COLMAP model written from it in pycolmap.

The independent code here is written from the manual (``snavely/bundler_sfm`` README,
"Output format"): ``P = R X + t``, ``p = -P / P.z``, ``p' = f r(p) p``, ``r(p) = 1 + k1
|p|^2 + k2 |p|^4``, pixels from the image centre with y up. It uses no lcfact code.
"""

from __future__ import annotations

import json
import re
import shutil
import struct
import zlib

import numpy as np
import pycolmap
import pytest
from click.testing import CliRunner
from conftest import FIXTURES

from lcfact.cli import cli
from lcfact.io import bundler, detect, read_scene
from lcfact.io.colmap.convert import model_from_scene
from lcfact.io.colmap.write import write_colmap
from lcfact.kernels.observations import reproject, reprojection_errors

KERMIT = FIXTURES / "bundler-kermit"
KERMIT_OUT = KERMIT / "bundle" / "bundle.out"
SOURCE = {"mean": 0.2639, "median": 0.1635, "rms": 0.4604, "max": 7.450}
"""SOURCE.md's statistics, as printed (4 significant digits)."""


# ------------------------------------------------------------------ independent reading


def manual_read(path):
    """bundle.out read line by line, as the manual describes it (no lcfact code)."""
    lines = [ln.split() for ln in path.read_text().splitlines()]
    assert lines[0] == ["#", "Bundle", "file", "v0.3"]
    rows = [r for r in lines[1:] if r]
    ncam, npts = int(rows[0][0]), int(rows[0][1])
    cams = []
    for i in range(ncam):
        block = np.array([[float(v) for v in rows[1 + 5 * i + j]] for j in range(5)])
        cams.append({"f": block[0, 0], "k1": block[0, 1], "k2": block[0, 2],
                     "R": block[1:4], "t": block[4]})
    tokens = [float(v) for r in rows[1 + 5 * ncam:] for v in r]
    points, obs = [], []
    pos = 0
    for p in range(npts):
        xyz = tokens[pos:pos + 3]
        n = int(tokens[pos + 6])
        points.append(xyz)
        for j in range(n):
            c, _key, x, y = tokens[pos + 7 + 4 * j:pos + 11 + 4 * j]
            obs.append((p, int(c), x, y))
        pos += 7 + 4 * n
    assert pos == len(tokens)
    return cams, np.array(points), obs


def manual_project(cam, xyz):
    """Bundler's projection (pixels from the image centre, y up)."""
    p = cam["R"] @ np.asarray(xyz) + cam["t"]
    q = -p[:2] / p[2]
    n2 = q @ q
    return cam["f"] * (1.0 + cam["k1"] * n2 + cam["k2"] * n2 * n2) * q


def manual_errors(path):
    """Reprojection error of every observation on a reconstructed camera, in file order."""
    cams, points, obs = manual_read(path)
    out = []
    for p, c, x, y in obs:
        if cams[c]["f"] == 0 and not cams[c]["R"].any():
            continue
        out.append(np.hypot(*(manual_project(cams[c], points[p]) - (x, y))))
    return np.array(out)


def lcfact_errors(scene):
    err, _ = reprojection_errors(scene, scene.points, scene.obs_xy)
    return err


# ------------------------------------------------------------------ the real file


def test_kermit_reproduces_source(tmp_path):
    res = CliRunner().invoke(cli, ["triangulate", str(KERMIT), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    orig = doc["reprojection"]["original"]
    for key in ("mean", "median", "rms"):
        assert abs(orig[key] - SOURCE[key]) < 1e-4, key
    assert abs(orig["max"] - SOURCE["max"]) < 5e-4  # SOURCE.md prints 3 decimals
    assert orig["n"] == 2033
    assert doc["counts"]["images"] == 9 and doc["counts"]["points"] == 631
    assert doc["input"]["format"] == "bundler" and doc["input"]["variant"] == "v0.3"
    assert [u["name"] for u in doc["input"]["unreconstructed_images"]] == ["image_0004",
                                                                           "image_0006"]


def test_kermit_matches_independent_formula():
    scene = read_scene(KERMIT)
    ref = manual_errors(KERMIT_OUT)
    got = lcfact_errors(scene)
    assert len(got) == len(ref) == 2033
    np.testing.assert_allclose(got, ref, rtol=1e-6, atol=1e-12)
    assert abs(ref.mean() - SOURCE["mean"]) < 1e-4


def test_kermit_per_image_means_match_bundlers_log():
    """The last ``[RunSFM] Mean error cam i[image] [n pts]: e`` block of Bundler's log."""
    log = (KERMIT / "bundle" / "out").read_text().splitlines()
    pat = re.compile(r"\[RunSFM\] Mean error cam (\d+)\[(\d+)\] \[(\d+) pts\]: (\S+)")
    blocks, current = [], {}
    for line in log:
        m = pat.search(line)
        if m:
            cam, image, n, e = int(m[1]), int(m[2]), int(m[3]), float(m[4])
            if cam == 0 and current:
                blocks.append(current)
                current = {}
            current[image] = (n, e)
    blocks.append(current)
    last = blocks[-1]
    assert len(last) == 9
    scene = read_scene(KERMIT)
    err = lcfact_errors(scene)
    for image, (n, e) in last.items():
        view = scene.names.index(f"image_{image:04d}")
        mine = err[scene.obs_view == view]
        assert len(mine) == n
        assert abs(mine.mean() - e) < 2e-3, image


def test_kermit_refine_never_worse():
    res = CliRunner().invoke(cli, ["triangulate", str(KERMIT), "--refine", "--json"])
    assert res.exit_code == 0, res.output
    rep = json.loads(res.stdout)["reprojection"]
    # the refinement minimizes each track's squared error: its RMS is never worse; its mean
    # may exceed the file's (Bundler's optimum of the same squares) by roundoff only
    assert rep["refined"]["rms"] <= rep["original"]["rms"] + 1e-9
    assert rep["refined"]["mean"] <= rep["original"]["mean"] + 1e-6


def test_kermit_factorize_and_info():
    res = CliRunner().invoke(cli, ["factorize", str(KERMIT_OUT)])
    assert res.exit_code == 0, res.output
    assert len(json.loads(res.stdout)["images"]) == 9
    res = CliRunner().invoke(cli, ["info", str(KERMIT), "--json"])
    assert res.exit_code == 0, res.output
    info = json.loads(res.stdout)
    assert "bundler" in json.dumps(info) and "image_0004" in json.dumps(info)


def test_kermit_radial_is_exact_in_pycolmap(tmp_path):
    """The COLMAP model written from the scene alone, reprojected by pycolmap through RADIAL:
    the manual's errors again."""
    scene = read_scene(KERMIT)
    write_colmap(model_from_scene(scene), scene.points, np.zeros(scene.num_tracks),
                 tmp_path / "m", binary=True)
    rec = pycolmap.Reconstruction(str(tmp_path / "m"))
    out = []
    for pid in sorted(rec.points3D):
        p = rec.points3D[pid]
        for el in p.track.elements:
            image = rec.images[el.image_id]
            cam = rec.cameras[image.camera_id]
            assert cam.model == pycolmap.CameraModelId.RADIAL
            proj = cam.img_from_cam(image.cam_from_world() * p.xyz)
            out.append(np.linalg.norm(proj - image.points2D[el.point2D_idx].xy))
    ref = manual_errors(KERMIT_OUT)
    np.testing.assert_allclose(np.sort(out), np.sort(ref), rtol=1e-6, atol=1e-9)


# ------------------------------------------------------------------ synthetic files


def png(path, w, h):
    """A valid 1-bit PNG of w x h (the header is what is read)."""
    raw = b"".join(b"\0" + bytes((w + 7) // 8) for _ in range(h))

    def chunk(kind, data):
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 1, 0,
                                                                       0, 0, 0))
                     + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def num(v) -> str:
    """A float written to round-trip exactly."""
    return repr(float(v))


def random_rotation(rng):
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def write_bundle(folder, rng, *, ncam=6, npts=40, zero=(2,), layout="bundler", sizes=None):
    """A random bundle.out (+ list.txt) written from the manual; returns what was written.

    Cameras look at the origin from ~5 units (Bundler: the camera looks down -z); every
    point is seen by 2..ncam cameras, with its exact projection as the keypoint; cameras
    in ``zero`` are written as 15 zeros, and points still name them (observations that
    must be dropped)."""
    folder.mkdir(parents=True, exist_ok=True)
    cams = []
    for _ in range(ncam):
        r = random_rotation(rng)
        centre = r.T @ np.array([0.0, 0.0, 5.0 + rng.uniform(0, 2)])  # origin at z = -5..-7
        cams.append({"f": rng.uniform(400, 900), "k1": rng.uniform(-0.2, 0.2),
                     "k2": rng.uniform(-0.05, 0.05), "R": r, "t": -r @ centre})
    lines = ["# Bundle file v0.3", f"{ncam} {npts}"]
    for i, c in enumerate(cams):
        if i in zero:
            lines += ["0 0 0"] * 5
            continue
        lines.append(f"{num(c['f'])} {num(c['k1'])} {num(c['k2'])}")
        lines += [" ".join(num(v) for v in row) for row in c["R"]]
        lines.append(" ".join(num(v) for v in c["t"]))
    points = rng.uniform(-1, 1, size=(npts, 3))
    obs = []
    for p in range(npts):
        k = rng.integers(2, ncam + 1)
        views = sorted(rng.choice(ncam, size=k, replace=False))
        entries = []
        for c in views:
            x, y = manual_project(cams[c], points[p])
            entries.append((int(c), int(rng.integers(0, 5000)), x, y))
            obs.append((p, int(c), x, y))
        rgb = rng.integers(0, 256, size=3)
        head = [" ".join(num(v) for v in points[p]), " ".join(str(v) for v in rgb)]
        if layout == "bundler":
            lines += head + [f"{len(entries)} " + " ".join(f"{c} {kk} {num(x)} {num(y)}"
                                                           for c, kk, x, y in entries)]
        else:  # PBA's SaveBundlerOut: one measurement a line, a blank line after each point
            lines += head + [f"{len(entries)} "] + [f"{c} {kk} {num(x)} {num(y)}"
                                                    for c, kk, x, y in entries] + [""]
    (folder / "bundle.out").write_text("\n".join(lines) + "\n")
    names = [f"images/cam{i:02d}.png" for i in range(ncam)]
    (folder / "list.txt").write_text("".join(f"./{n} 0 {cams[i]['f']:.1f}\n"
                                             for i, n in enumerate(names)))
    if sizes is not None:
        (folder / "images").mkdir(exist_ok=True)
        for i, (w, h) in sizes.items():
            png(folder / names[i], w, h)
    return cams, points, obs, names


@pytest.mark.parametrize("layout", ["bundler", "pba"])
def test_synthetic_round_trip(tmp_path, layout):
    rng = np.random.default_rng(11)
    sizes = {0: (640, 480), 1: (1001, 667), 3: (800, 800)}
    cams, points, obs, names = write_bundle(tmp_path / "set", rng, zero=(2, 4), layout=layout,
                                            sizes=sizes)
    scene = read_scene(tmp_path / "set")
    assert scene.format == "bundler"
    kept = [i for i in range(len(cams)) if i not in (2, 4)]
    assert scene.names == tuple(names[i] for i in kept)
    src = scene.source
    assert [u.name for u in src.unreconstructed] == [names[2], names[4]]
    n_dropped = sum(1 for _, c, _, _ in obs if c in (2, 4))
    assert any(f"{n_dropped} observations of unreconstructed cameras dropped" in n
               for n in src.notes)
    np.testing.assert_array_equal(scene.points, points)
    # sizes from the PNG headers where present, from the keypoints otherwise
    for j, i in enumerate(kept):
        cm = scene.camera_models[j]
        assert cm.model == "RADIAL"
        if i in sizes:
            assert (cm.width, cm.height) == sizes[i]
        xy = [(x, y) for _, c, x, y in obs if c == i]
        assert cm.width >= 2 * np.abs(xy).max(axis=0)[0] - 1e-9
    # the generator's exact points reproject with no error, to the generator's pixels
    err = lcfact_errors(scene)
    assert err.max() < 1e-9
    kept_obs = [(p, c, x, y) for p, c, x, y in obs if c not in (2, 4)]
    pred, depth = reproject(scene, scene.points, scene.obs_track, scene.obs_view)
    assert (depth > 0).all()
    for row, (p, c, x, y) in enumerate(kept_obs):
        cm = scene.camera_models[kept.index(c)]
        assert scene.obs_track[row] == p
        expected = (x + cm.width / 2, cm.height / 2 - y)  # COLMAP's frame
        np.testing.assert_allclose(pred[row], expected, rtol=0, atol=1e-9)
        np.testing.assert_allclose(scene.obs_xy[row], expected, rtol=0, atol=1e-9)


def test_synthetic_refine_factorize_info(tmp_path):
    write_bundle(tmp_path / "set", np.random.default_rng(3))
    for args in (["triangulate", "--refine", "--json"], ["factorize"], ["info", "--json"]):
        res = CliRunner().invoke(cli, [args[0], str(tmp_path / "set"), *args[1:]])
        assert res.exit_code == 0, res.output
    res = CliRunner().invoke(cli, ["triangulate", str(tmp_path / "set"), "--refine", "--json"])
    rep = json.loads(res.stdout)["reprojection"]
    assert rep["original"]["max"] < 1e-9
    assert rep["refined"]["mean"] <= rep["original"]["mean"] + 1e-9


def test_no_list_no_images_names_and_sizes(tmp_path):
    cams, _, obs, _ = write_bundle(tmp_path / "set", np.random.default_rng(5), zero=())
    (tmp_path / "set" / "list.txt").unlink()
    scene = read_scene(tmp_path / "set" / "bundle.out")
    assert scene.names[0] == "image_0000"
    assert "image sizes derived from the keypoints (the file has none)" in scene.source.notes
    for i, cm in enumerate(scene.camera_models):
        ax = max(abs(x) for _, c, x, _ in obs if c == i)
        assert cm.width == max(2, 2 * int(np.ceil(ax)))
        assert cm.params[1] == cm.width / 2


def test_list_length_must_match(tmp_path):
    write_bundle(tmp_path / "set", np.random.default_rng(5))
    (tmp_path / "set" / "list.txt").write_text("a.jpg\nb.jpg\n")
    res = CliRunner().invoke(cli, ["info", str(tmp_path / "set")])
    assert res.exit_code == 2
    assert "2 images listed, but bundle.out has 6 cameras" in res.stderr


# ------------------------------------------------------------------ detection


def test_detected_by_content_and_layout(tmp_path):
    shutil.copy(KERMIT_OUT, tmp_path / "model.txt")
    assert detect(tmp_path / "model.txt") == "bundler"  # by content, whatever the name
    assert bundler.locate(tmp_path) is None
    (tmp_path / "bundle").mkdir()
    shutil.copy(KERMIT_OUT, tmp_path / "bundle" / "bundle.out")
    assert bundler.locate(tmp_path) == tmp_path / "bundle" / "bundle.out"
    (tmp_path / "list.txt").write_text("".join(f"k{i}.jpg\n" for i in range(11)))
    assert bundler.files(tmp_path / "bundle" / "bundle.out") == (
        tmp_path / "bundle" / "bundle.out", tmp_path / "list.txt")
    assert read_scene(tmp_path).names[0] == "k0.jpg"


@pytest.mark.parametrize("content", [b"", b"\x00\x01binary", b"1 2 3 4\n", b"# Bundle fil"])
def test_locate_ignores_other_files(tmp_path, content):
    f = tmp_path / "x.out"
    f.write_bytes(content)
    assert bundler.locate(f) is None
    assert bundler.locate(tmp_path / "missing") is None


def written_model_errors(input_path, out):
    """``triangulate INPUT --output DIR``: (errors lcfact stored, pycolmap's recomputed)."""
    res = CliRunner().invoke(cli, ["triangulate", str(input_path), "--output", str(out)])
    assert res.exit_code == 0, res.output
    rec = pycolmap.Reconstruction(str(out))
    stored = {int(pid): float(p.error) for pid, p in rec.points3D.items()}
    rec.update_point_3d_errors()
    again = {int(pid): float(p.error) for pid, p in rec.points3D.items()}
    ids = sorted(stored)
    return np.array([stored[i] for i in ids]), np.array([again[i] for i in ids])


def test_written_colmap_model_agrees_in_pycolmap(tmp_path):
    stored, again = written_model_errors(KERMIT, tmp_path / "out")
    assert len(stored) == 631
    np.testing.assert_allclose(again, stored, rtol=1e-6, atol=1e-9)
