"""Every reader on its real fixture and in every layout; COLMAP against pycolmap."""

from __future__ import annotations

import shutil
import struct

import numpy as np
import pycolmap
import pytest
from conftest import (
    BARTOSZEK,
    COLMAP_MODELS,
    DINO,
    FIXTURES,
    HEXGP_BIN,
    HEXGP_TXT,
    HOUSE,
    affine_cameras,
    general_cameras,
    pinhole_cameras,
)

from lcfact.errors import InputError
from lcfact.io import detect, read_scene
from lcfact.io.camlist import parse as parse_camlist
from lcfact.io.factors_json import parse as parse_factors
from lcfact.io.jsonio import dumps
from lcfact.kernels import dispatch
from lcfact.kernels.factorize import factorize
from lcfact.reports.factors import factors_document


@pytest.fixture(scope="module")
def house():
    return read_scene(str(HOUSE))


def same_scene(a, b) -> None:
    np.testing.assert_array_equal(a.cameras, b.cameras)
    np.testing.assert_array_equal(a.obs_track, b.obs_track)
    np.testing.assert_array_equal(a.obs_view, b.obs_view)
    np.testing.assert_array_equal(a.obs_xy, b.obs_xy)
    if a.points is None:
        assert b.points is None
    else:
        np.testing.assert_array_equal(a.points, b.points)


# ------------------------------------------------------------------------------ VGG


def test_house_original_layout(house):
    assert house.format == "vgg"
    assert house.cameras.shape == (10, 3, 4)
    assert house.names[0] == "house.000" and house.names[-1] == "house.009"
    assert house.num_tracks == 672 and house.num_observations == 2846
    assert house.points.shape == (672, 3)
    # first nview row: "21 24 37 28 32 36 47 56 48 34" -> corner 21 of view 0
    corners0 = np.loadtxt(HOUSE / "2D" / "house.000.corners")
    np.testing.assert_array_equal(house.obs_xy[0], corners0[21])
    np.testing.assert_array_equal(house.cameras[0], np.loadtxt(HOUSE / "3D" / "house.000.P"))


def test_house_flat_layout(tmp_path, house):
    for f in list((HOUSE / "2D").glob("house.*")) + list((HOUSE / "3D").glob("house.*")):
        shutil.copy(f, tmp_path / f.name)
    same_scene(read_scene(str(tmp_path)), house)


@pytest.mark.parametrize("pdir", ["2D", "3D"])
def test_house_numbered_layout(tmp_path, house, pdir):
    (tmp_path / "2D").mkdir()
    (tmp_path / "3D").mkdir()
    for i in range(10):
        shutil.copy(HOUSE / "3D" / f"house.{i:03d}.P", tmp_path / pdir / f"{i + 1:03d}.P")
        shutil.copy(HOUSE / "2D" / f"house.{i:03d}.corners",
                    tmp_path / "2D" / f"{i + 1:03d}.corners")
    shutil.copy(HOUSE / "2D" / "house.nview-corners", tmp_path / "2D" / "nview-corners")
    shutil.copy(HOUSE / "3D" / "house.p3d", tmp_path / "3D" / "p3d")
    scene = read_scene(str(tmp_path))
    same_scene(scene, house)
    assert scene.names[0] == "001"


def test_views_ordered_by_number(tmp_path):
    (tmp_path / "3D").mkdir()
    for i in (10, 2, 1):  # 1 < 2 < 10 numerically, not as text
        (tmp_path / "3D" / f"{i}.P").write_text(f"{i} 0 0 0\n0 1 0 0\n0 0 1 1\n")
    scene = read_scene(str(tmp_path))
    assert scene.names == ("1", "2", "10")
    assert scene.cameras[:, 0, 0].tolist() == [1, 2, 10]


@pytest.mark.parametrize("prefix", ["2D/house", "3D/house", "3D/house."])
def test_house_by_prefix(house, prefix):
    same_scene(read_scene(str(HOUSE / prefix)), house)


def test_minus_one_marks_missing(tmp_path, house):
    shutil.copytree(HOUSE, tmp_path / "h")
    nv = tmp_path / "h" / "2D" / "house.nview-corners"
    nv.write_text(nv.read_text().replace("*", "-1"))
    same_scene(read_scene(str(tmp_path / "h")), house)


def test_cameras_only(tmp_path, house):
    for i in range(10):
        shutil.copy(HOUSE / "3D" / f"house.{i:03d}.P", tmp_path)
    scene = read_scene(str(tmp_path))
    np.testing.assert_array_equal(scene.cameras, house.cameras)
    assert scene.num_observations == 0 and scene.points is None


def test_dino_flat_affine():
    scene = read_scene(str(DINO))
    assert scene.cameras.shape == (36, 3, 4)
    assert scene.num_tracks == 319 and scene.num_observations == 2651
    assert (factorize(scene.cameras).kind == "affine").all()


def test_vgg_errors(tmp_path):
    shutil.copytree(HOUSE, tmp_path / "h")
    nv = tmp_path / "h" / "2D" / "house.nview-corners"
    text = nv.read_text().splitlines()
    nv.write_text("\n".join(text[:2] + [text[2] + " 5"] + text[3:]) + "\n")
    with pytest.raises(InputError, match=r"house.nview-corners:3: expected 10 entries \(one "
                                         r"per image with a .P file\), found 11"):
        read_scene(str(tmp_path / "h"))
    nv.write_text("\n".join(text[:1] + ["9999" + text[1][2:]] + text[2:]) + "\n")
    with pytest.raises(InputError, match=r"house.nview-corners:2: corner index 9999 is beyond "
                                         r"house.000.corners \(\d+ corners\)"):
        read_scene(str(tmp_path / "h"))
    nv.write_text("\n".join(["-2" + text[0][2:]] + text[1:]) + "\n")
    with pytest.raises(InputError, match=r"house.nview-corners:1: expected a corner index >= 0, "
                                         r"or '\*' or -1 for a missing entry, found '-2'"):
        read_scene(str(tmp_path / "h"))


# ------------------------------------------------------------------------------ camera lists


def test_camlist_blocks_names_and_blank_lines(rng):
    p, *_ = pinhole_cameras(rng, 3)
    text = "# front\n" + "\n".join(" ".join(repr(float(x)) for x in row) for row in p[0]) + "\n\n\n"
    text += "\n".join(" ".join(repr(float(x)) for x in row) for row in p[1]) + "\n"
    text += "# a comment\n# back\n" + "\n".join(" ".join(repr(float(x)) for x in row)
                                                 for row in p[2])
    scene = parse_camlist("cams.txt", text)
    np.testing.assert_array_equal(scene.cameras, p)
    assert scene.names == ("front", "1", "back")


def test_camlist_one_per_line_with_and_without_names(rng):
    p, *_ = pinhole_cameras(rng, 2)
    text = "left " + " ".join(repr(float(x)) for x in p[0].ravel()) + "\n"
    text += " ".join(repr(float(x)) for x in p[1].ravel()) + "\n"
    scene = parse_camlist("cams.txt", text)
    np.testing.assert_array_equal(scene.cameras, p)
    assert scene.names == ("left", "1")
    numeric_name = "001 " + " ".join(repr(float(x)) for x in p[0].ravel())
    assert parse_camlist("c.txt", numeric_name).names == ("001",)


def test_single_p_file_is_a_one_camera_list(house):
    scene = read_scene(str(HOUSE / "3D" / "house.003.P"))
    assert scene.format == "camlist" and scene.names == ("house.003",)
    np.testing.assert_array_equal(scene.cameras[0], house.cameras[3])


@pytest.mark.parametrize("text,message", [
    ("1 2 3 4\n5 6 7 8\n", r"c.txt:2: 3x4 matrix cut short: 2 of 3 rows \(block started at "
                           r"line 1\) before the end of the file"),
    ("1 2 3 4\n\n5 6 7 8\n", r"c.txt:2: 3x4 matrix cut short: 1 of 3 rows"),
    ("1 2 3\n", r"c.txt:1: expected 4 numbers \(a matrix row\) or 12 numbers \(a whole "
                r"camera\), found 3 tokens"),
    ("1 2 3 4\n1 2 3 4\n1 2 3 4\n" + "1 " * 12 + "\n", r"c.txt:4: mixed layouts: 12 tokens "
                                                      r"here, but line 1 started a file of "
                                                      r"3x4 blocks"),
    ("1 2 x 4\n", r"c.txt:1: expected a number, found 'x'"),
    ("1 2 nan 4\n", r"c.txt:1: expected a finite number, found 'nan'"),
    ("# only a comment\n", r"c.txt: no camera found"),
    ("", r"c.txt: no camera found"),
])
def test_camlist_errors(text, message):
    with pytest.raises(InputError, match=message):
        parse_camlist("c.txt", text)


# ------------------------------------------------------------------------------ COLMAP


@pytest.mark.parametrize("path", COLMAP_MODELS, ids=lambda p: str(p.relative_to(FIXTURES)))
def test_colmap_matches_pycolmap(path):
    scene = read_scene(str(path))
    rec = pycolmap.Reconstruction(str(path))
    ids = sorted(rec.reg_image_ids())
    assert scene.names == tuple(rec.images[i].name for i in ids)
    for view, iid in enumerate(ids):
        im = rec.images[iid]
        p = im.camera.calibration_matrix() @ im.cam_from_world().matrix()
        np.testing.assert_allclose(scene.cameras[view], p, rtol=1e-13, atol=1e-12)
        assert scene.camera_models[view].model == im.camera.model.name
        np.testing.assert_array_equal(scene.camera_models[view].params, im.camera.params)
    pids = sorted(rec.points3D)
    np.testing.assert_array_equal(scene.point_ids, pids)
    np.testing.assert_array_equal(scene.points, [rec.points3D[i].xyz for i in pids])
    np.testing.assert_array_equal(scene.point_errors, [rec.points3D[i].error for i in pids])
    expected = []
    for t, pid in enumerate(pids):
        for el in rec.points3D[pid].track.elements:
            xy = rec.images[el.image_id].points2D[el.point2D_idx].xy
            expected.append((t, ids.index(el.image_id), xy[0], xy[1]))
    got = sorted(zip(scene.obs_track, scene.obs_view, scene.obs_xy[:, 0], scene.obs_xy[:, 1],
                     strict=True))
    assert got == sorted(expected)
    assert scene.num_observations == rec.compute_num_observations()


def test_colmap_parent_and_project_folders():
    a = read_scene(str(BARTOSZEK))
    for p in (BARTOSZEK.parent, BARTOSZEK.parent.parent, BARTOSZEK / "cameras.bin"):
        assert detect(p) == "colmap"
        same_scene(read_scene(str(p)), a)
    assert read_scene(str(FIXTURES / "colmap-bartoszek" / "dense" / "0")).camera_models[
        0].model == "PINHOLE"


def test_colmap_text_equals_binary():
    """The same model in both encodings gives the same scene, bit for bit: COLMAP writes its
    text files with 17 significant digits (e.g. ``0.98838403511952111``), which round-trip
    every float64 exactly, so no tolerance is needed (or allowed)."""
    b, t = read_scene(str(HEXGP_BIN)), read_scene(str(HEXGP_TXT))
    assert b.format == t.format == "colmap"
    assert b.num_observations == 863 and b.num_tracks == 214  # not two empty scenes
    same_scene(b, t)
    assert b.names == t.names
    assert b.camera_models == t.camera_models
    np.testing.assert_array_equal(b.point_ids, t.point_ids)
    np.testing.assert_array_equal(b.point_errors, t.point_errors)
    np.testing.assert_array_equal(b.cam_from_world, t.cam_from_world)
    assert set(b.source.passthrough) == {"rigs.bin", "frames.bin"}
    assert set(t.source.passthrough) == {"rigs.txt", "frames.txt"}


def test_colmap_incomplete_folder(tmp_path):
    shutil.copy(BARTOSZEK / "cameras.bin", tmp_path)
    shutil.copy(BARTOSZEK / "points3D.bin", tmp_path)  # without images.bin (points3D is optional)
    with pytest.raises(InputError, match=r"incomplete COLMAP model: found cameras.bin, "
                                         r"points3D.bin; a model needs cameras and images \(and "
                                         r"points3D, if it has points\), all .bin or all .txt"):
        read_scene(str(tmp_path))


# ------------------------------------------------------------------------------ factors JSON


def test_factors_json_round_trip(rng, house, tmp_path):
    p, *_ = pinhole_cameras(rng, 50)
    cams = np.concatenate([p, affine_cameras(rng, 20), general_cameras(rng, 20)])
    for mirror in ("plus", "minus"):
        for scene in (house, parse_camlist("c.txt", "\n".join(
                " ".join(repr(float(x)) for x in c.ravel()) for c in cams))):
            fact = factorize(scene.cameras, mirror=mirror)
            text = dumps(factors_document(scene, fact))
            back = parse_factors("f.json", text)
            assert back.names == scene.names
            err = np.linalg.norm(back.cameras - scene.cameras, axis=(1, 2)) / np.linalg.norm(
                scene.cameras, axis=(1, 2))
            assert err.max() <= 1e-12
    f = tmp_path / "house.json"
    f.write_text(dumps(factors_document(house, factorize(house.cameras))))
    assert detect(f) == "factors"
    assert read_scene(str(f)).format == "factors"


@pytest.mark.parametrize("text,message", [
    ("{", r"f.json:1: invalid JSON: Expecting property name enclosed in double quotes"),
    ('{"schema": "other"}', r"f.json: expected a JSON document with schema "
                            r"'lcfact.factors/2' \(or 'lcfact.factors/1'\), found \"other\""),
    ('{"schema": "lcfact.factors/1", "cameras": [{"type": "pinhole", "params": {"f": 1}}]}',
     r"f.json: camera 0: params of a pinhole camera: missing sigma"),
    ('{"schema": "lcfact.factors/1", "cameras": [{"type": "lens"}]}',
     r"f.json: camera 0: type: expected one of pinhole, affine, general, invalid"),
])
def test_factors_json_errors(text, message):
    with pytest.raises(InputError, match=message):
        parse_factors("f.json", text)


def test_unrecognised_inputs(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match=r"unrecognised input folder: tried colmap"):
        read_scene(str(tmp_path / "empty"))
    binary = tmp_path / "blob.dat"
    binary.write_bytes(b"\x00\x01\x02")
    with pytest.raises(InputError, match=r"blob.dat: byte 0: unrecognised format: not a text file "
                                         r"\(found a NUL byte\); tried colmap, vgg, "
                                         r"bundler, nvm, openmvg, transforms, camlist, factors"):
        read_scene(str(binary))
    with pytest.raises(InputError, match=r"nope: no such file or directory"):
        read_scene(str(tmp_path / "nope" / "nope"))


def test_forced_format(tmp_path):
    with pytest.raises(InputError, match="unknown format 'jpeg'"):
        read_scene(str(HOUSE), "jpeg")
    assert read_scene(str(HOUSE / "3D" / "house.000.P"), "camlist").format == "camlist"


def test_points_text_fast_path_equals_line_parser(tmp_path):
    from lcfact.io.colmap.parse import _read_points_txt_fast, _read_points_txt_lines

    f = HEXGP_TXT / "points3D.txt"
    fast = _read_points_txt_fast(f)
    assert fast is not None
    slow = _read_points_txt_lines(f)
    for a, b in zip(fast, slow, strict=True):
        np.testing.assert_array_equal(a, b)
    bad = tmp_path / "points3D.txt"
    bad.write_text(f.read_text().replace(" 71 55 44 ", " 71 55 444 ", 1))
    assert _read_points_txt_fast(bad) is None  # falls back: the line parser names the line


@pytest.mark.parametrize("binary", [True, False])
def test_colmap_points_in_any_order(tmp_path, binary):
    """Third-party writers need not sort points by id: same scene, any file order."""
    from dataclasses import replace

    from lcfact.io.colmap.parse import read_model
    from lcfact.io.colmap.write import write_colmap

    m = read_model(BARTOSZEK)
    order = np.random.default_rng(3).permutation(len(m.point_id))
    length = np.diff(m.track_offsets)
    starts = m.track_offsets[:-1][order]
    elems = np.concatenate([np.arange(s, s + n) for s, n in zip(starts, length[order],
                                                                strict=True)])
    shuffled = replace(
        m, point_id=m.point_id[order], point_xyz=m.point_xyz[order],
        point_rgb=m.point_rgb[order], point_error=m.point_error[order],
        track_offsets=np.concatenate([[0], np.cumsum(length[order])]),
        track_image_id=m.track_image_id[elems], track_p2d_idx=m.track_p2d_idx[elems])
    write_colmap(shuffled, shuffled.point_xyz, shuffled.point_error, tmp_path / "m",
                 binary=binary)
    same_scene(read_scene(str(tmp_path / "m")), read_scene(str(BARTOSZEK)))


STREAMED = [p for p in COLMAP_MODELS if (p / "points3D.bin").is_file()]
JIT = dispatch.AVAILABLE


@pytest.mark.parametrize("jit", [False, True], ids=["numpy", "compiled"])
@pytest.mark.parametrize("path", STREAMED, ids=lambda p: str(p.relative_to(FIXTURES)))
def test_colmap_streaming_equals_exact_parser(path, jit):
    """The streaming binary reader gives the exact parser's scene, in both of its paths."""
    from lcfact.io.colmap import parse as colmap
    from lcfact.io.colmap.stream import read_arrays

    if jit and not JIT:
        pytest.skip("numba is not installed")
    exact = colmap.to_scene(colmap.read_model(path), path)
    a = read_arrays(path / "images.bin", path / "points3D.bin", jit=jit)
    np.testing.assert_array_equal(a.obs_track, exact.obs_track)
    np.testing.assert_array_equal(a.obs_image, exact.obs_view)
    np.testing.assert_array_equal(a.obs_xy, exact.obs_xy)
    np.testing.assert_array_equal(a.point_xyz, exact.points)
    np.testing.assert_array_equal(a.point_id, exact.point_ids)
    np.testing.assert_array_equal(a.point_error, exact.point_errors)
    np.testing.assert_array_equal(a.point_rgb, exact.source.point_rgb)
    assert a.image_name == exact.names
    streamed = read_scene(str(path))
    assert streamed.source.parsed is None  # the streaming path was taken
    same_scene(streamed, exact)
    np.testing.assert_array_equal(streamed.cam_from_world, exact.cam_from_world)
    assert streamed.camera_models == exact.camera_models


@pytest.mark.parametrize("jit", [False, True], ids=["numpy", "compiled"])
@pytest.mark.parametrize("damage", ["element index", "element image", "point id", "length"])
def test_colmap_streaming_falls_back_on_inconsistent_tracks(tmp_path, jit, damage):
    """A track that disagrees with the keypoints: the streaming reader gives up and the
    exact parser names the record."""
    from lcfact.io.colmap.stream import Fallback, read_arrays

    if jit and not JIT:
        pytest.skip("numba is not installed")
    for f in ("cameras.bin", "images.bin", "points3D.bin"):
        shutil.copy(HEXGP_BIN / f, tmp_path)
    data = bytearray((tmp_path / "points3D.bin").read_bytes())
    length = struct.unpack_from("<Q", data, 8 + 43)[0]
    at = {"element index": 8 + 51 + 4, "element image": 8 + 51, "point id": 8,
          "length": 8 + 43}[damage]
    value = struct.unpack_from("<I", data, at)[0]
    struct.pack_into("<I", data, at, value + (1 if damage != "length" else length))
    (tmp_path / "points3D.bin").write_bytes(bytes(data))
    with pytest.raises(Fallback):
        read_arrays(tmp_path / "images.bin", tmp_path / "points3D.bin", jit=jit)
    with pytest.raises(InputError, match=r"points3D\.bin|images\.bin"):
        read_scene(str(tmp_path))


@pytest.mark.parametrize("jit", [False, True], ids=["numpy", "compiled"])
def test_colmap_streaming_falls_back_on_a_point_id_beyond_32_bits(tmp_path, jit):
    """A keypoint that observes a point id of more than 32 bits: the streaming reader's
    gathering (both paths) gives up, and the exact parser reads the model."""
    from lcfact.io.colmap.format import IMAGE_HEADER, INVALID_ID, KEYPOINT
    from lcfact.io.colmap.stream import Fallback, read_arrays

    if jit and not JIT:
        pytest.skip("numba is not installed")
    for f in ("cameras.bin", "images.bin", "points3D.bin"):
        shutil.copy(HEXGP_BIN / f, tmp_path)
    data = bytearray((tmp_path / "images.bin").read_bytes())
    end = data.index(b"\0", 8 + IMAGE_HEADER.size)
    first = end + 9  # the first image's first keypoint
    n = struct.unpack_from("<Q", data, end + 1)[0]
    ids = [struct.unpack_from("<Q", data, first + KEYPOINT.itemsize * j + 16)[0]
           for j in range(n)]
    j = next(j for j, i in enumerate(ids) if i != INVALID_ID)
    struct.pack_into("<Q", data, first + KEYPOINT.itemsize * j + 16, 2**40)
    (tmp_path / "images.bin").write_bytes(bytes(data))
    with pytest.raises(Fallback):
        read_arrays(tmp_path / "images.bin", tmp_path / "points3D.bin", jit=jit)


def test_colmap_point_records_match_struct_packing():
    from lcfact.io.colmap.write import point_records

    rng = np.random.default_rng(5)
    lengths = np.array([2, 0, 5, 1])
    ids, xyz = np.array([3, 9, 10, 2**40]), rng.normal(size=(4, 3))
    rgb, err = rng.integers(0, 256, (4, 3)).astype(np.uint8), rng.random(4)
    track = np.zeros(lengths.sum(), dtype=[("image", "<u4"), ("idx", "<u4")])
    track["image"], track["idx"] = rng.integers(1, 99, len(track)), rng.integers(0, 9, len(track))
    expected, k = b"", 0
    for i in range(4):
        expected += struct.pack("<Q3d3BdQ", ids[i], *xyz[i], *rgb[i], err[i], lengths[i])
        expected += track[k:k + lengths[i]].tobytes()
        k += lengths[i]
    assert point_records(ids, xyz, rgb, err, lengths, track) == expected


def test_static_camera_models_are_pycolmaps():
    """The models lcfact knows without importing pycolmap are exactly pycolmap's."""
    from lcfact.geometry import camera_models

    table = {}
    model_id = 0
    while True:
        try:
            cam = pycolmap.Camera.create_from_model_id(1, pycolmap.CameraModelId(model_id),
                                                       1.0, 2, 2)
        except Exception:  # pycolmap raises a plain error past the last model id
            break
        name = cam.model.name
        table[model_id] = camera_models.ModelInfo(
            model_id, name, len(cam.params), tuple(cam.focal_length_idxs()),
            tuple(cam.principal_point_idxs()), name in ("SIMPLE_PINHOLE", "PINHOLE"))
        model_id += 1
    for info in camera_models.KNOWN:
        assert table[info.model_id] == info
    assert {camera_models.model_by_id(i) for i in table} == set(table.values())
    assert camera_models.model_names() == tuple(m.name for m in table.values())


@pytest.mark.parametrize("cut", [0, 7, 60, 1000, -1, -9, -60])
def test_colmap_record_walk_same_in_both_paths(cut):
    """The compiled and the Python walk over point3D records stop at the same record, for
    whole, truncated and over-long files (the exact parser's messages rest on it)."""
    from lcfact.io.colmap.stream import walk_records

    if not JIT:
        pytest.skip("numba is not installed")
    data = (BARTOSZEK / "points3D.bin").read_bytes()
    data = data[:cut] if cut < 0 else data[:8 + cut] if cut else data
    data = bytes(data) + (b"\0" * 3 if cut == 1000 else b"")
    n = struct.unpack_from("<Q", data, 0)[0]
    a, wa, ea = walk_records(data, n, jit=False)
    b, wb, eb = walk_records(data, n, jit=True)
    assert (wa, ea) == (wb, eb)
    np.testing.assert_array_equal(a[:wa], b[:wb])
    assert (wa == n and ea == len(data)) == (cut == 0)  # else the exact parser names why


def test_text_model_spacing_does_not_change_it(tmp_path):
    """The bulk text parse (single spaces, as COLMAP and pycolmap write) and the line by
    line one (any white space) read the same model: here with tabs, doubled spaces and
    trailing blanks in every line."""
    out = tmp_path / "m"
    shutil.copytree(HEXGP_TXT, out)
    for name in ("images.txt", "points3D.txt"):
        lines = (out / name).read_text().splitlines()
        (out / name).write_text("\n".join(
            ln if ln.startswith("#") or not ln else ln.replace(" ", "\t  ", 3) + "  "
            for ln in lines) + "\n")
    same_scene(read_scene(out), read_scene(HEXGP_TXT))


def test_rigs_and_frames_are_read_whole(tmp_path):
    """A truncated or padded frames.bin, or a short frames.txt line, is an error naming the
    file (it was counted from its header and copied to --output before)."""
    for cut, message in ((10, "byte 8: truncated file: the file ends in frame record 1 of 13: "
                              "expected 8 bytes here, found 2"),
                         (3, "byte 0: truncated file: the file ends in its header \\(the "
                             "count of frames\\): expected 8 bytes here, found 3"),
                         (None, "3 bytes after the 13 frames its header counts")):
        model = tmp_path / f"b{cut}"
        shutil.copytree(HEXGP_BIN, model)
        data = (model / "frames.bin").read_bytes()
        (model / "frames.bin").write_bytes(data[:cut] if cut else data + b"\0\0\0")
        with pytest.raises(InputError, match=message):
            read_scene(model)
    model = tmp_path / "t"
    shutil.copytree(HEXGP_TXT, model)
    text = (model / "frames.txt").read_text().splitlines()
    (model / "frames.txt").write_text("\n".join(text + ["99 1 1 0 0 0 0 0 0 2 CAMERA 1"]) + "\n")
    with pytest.raises(InputError, match=r"frames.txt:\d+: expected 16 tokens for this frame, "
                                         r"found 12"):
        read_scene(model)


def _cameras_bin(records: list[tuple[int, int, int, int, list[float]]]) -> bytes:
    out = struct.pack("<Q", len(records))
    for cid, model, width, height, params in records:
        out += struct.pack("<IiQQ", cid, model, width, height) + struct.pack(
            f"<{len(params)}d", *params)
    return out


@pytest.mark.parametrize("records, alike", [
    ([(1, 2, 640, 480, [500.0, 320, 240, 0.1]), (7, 2, 800, 600, [510.0, 400, 300, -0.2])],
     True),  # one model: read as one array
    ([(1, 2, 640, 480, [500.0, 320, 240, 0.1]), (2, 4, 640, 480, [1.0] * 8)], False),
    ([(1, 2, 640, 480, [500.0, 320, 240, 0.1]), (2, 2, 2**40, 480, [1.0] * 4)], False),
    ([(1, 99, 640, 480, [1.0] * 4)], False),
])
def test_cameras_of_one_model_read_as_one_array(tmp_path, monkeypatch, records, alike):
    """A cameras.bin whose cameras share a model is read as one array, the same records as
    the record-by-record reader gives (also on the real models); mixed models, an
    implausible size or an unknown model go record by record (which names the bad one)."""
    from lcfact.io.colmap import parse

    path = tmp_path / "cameras.bin"
    path.write_bytes(_cameras_bin(records))
    assert (parse._cameras_alike(path.read_bytes(), len(records)) is not None) == alike
    if not alike:
        return
    files = [path, BARTOSZEK / "cameras.bin", HEXGP_BIN / "cameras.bin"]
    fast = [parse._read_cameras_bin(f) for f in files]
    monkeypatch.setattr(parse, "_cameras_alike", lambda data, n: None)
    for got, f in zip(fast, files, strict=True):
        slow = parse._read_cameras_bin(f)
        assert [r[:4] + r[5:] for r in got] == [r[:4] + r[5:] for r in slow], f
        for a, b in zip(got, slow, strict=True):
            np.testing.assert_array_equal(a[4], b[4])


def test_a_bad_camera_record_is_named_after_alike_ones(tmp_path):
    """Cameras alike but one with an implausible size: the record-by-record reader names it."""
    path = tmp_path / "cameras.bin"
    path.write_bytes(_cameras_bin([(1, 2, 640, 480, [500.0, 320, 240, 0.1]),
                                   (2, 2, 2**40, 480, [1.0] * 4)]))
    from lcfact.io.colmap import parse

    with pytest.raises(InputError, match=r"camera 2: implausible image size"):
        parse._read_cameras_bin(path)
