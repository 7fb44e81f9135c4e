"""OpenMVG sfm_data.json: the real turntable file reproduces its SOURCE.md, an independent
reprojection in OpenMVG's own frame agrees per observation, and synthetic files of every
intrinsic type, written by an independent cereal-style generator from OpenMVG's camera
formulas, read back with errors ~0 and the right images unreconstructed."""

from __future__ import annotations

import json

import numpy as np
import pycolmap
import pytest
from click.testing import CliRunner
from conftest import FIXTURES, random_rotations

import lcfact
from lcfact.cli import cli
from lcfact.errors import InputError
from lcfact.io import detect, input_paths, openmvg, read_scene
from lcfact.io.colmap.convert import model_from_scene
from lcfact.io.colmap.write import write_colmap
from lcfact.kernels.observations import reprojection_errors

TURNTABLE = FIXTURES / "openmvg-turntable5" / "point_cloud.json"
UNDEFINED = 2**32 - 1
MSB = 0x80000000


# --- an independent writer and OpenMVG's camera formulas (Camera_*.hpp), not lcfact code ---

class Cereal:
    """cereal's JSON of polymorphic shared pointers: a type name is written once, with the
    high bit in its id; later pointers of the type give the id alone; 0x40000000 marks the
    declared type (a plain View)."""

    def __init__(self):
        self.names: dict[str, int] = {}
        self.ptr = 0

    def pointer(self, name, data):
        if name is None:
            head = {"polymorphic_id": 0x40000000}
        elif name in self.names:
            head = {"polymorphic_id": self.names[name]}
        else:
            self.names[name] = len(self.names) + 1
            head = {"polymorphic_id": MSB | self.names[name], "polymorphic_name": name}
        self.ptr += 1
        return {**head, "ptr_wrapper": {"id": MSB | self.ptr, "data": data}}


def openmvg_project(kind, f, pp, disto, rot, center, xyz):
    """OpenMVG's ``cam2ima(add_disto(hnormalized(R (X - C))))``, in OpenMVG's pixel frame."""
    xc = (xyz - center) @ rot.T
    p = xc[:, :2] / xc[:, 2:]
    x, y = p[:, 0], p[:, 1]
    r2 = x * x + y * y
    if kind == "pinhole":
        pd = p
    elif kind == "pinhole_radial_k1":
        pd = p * (1 + disto[0] * r2)[:, None]
    elif kind == "pinhole_radial_k3":
        k1, k2, k3 = disto
        pd = p * (1 + k1 * r2 + k2 * r2**2 + k3 * r2**3)[:, None]
    elif kind == "pinhole_brown_t2":
        k1, k2, k3, t1, t2 = disto
        kd = k1 * r2 + k2 * r2**2 + k3 * r2**3
        tx = t2 * (r2 + 2 * x * x) + 2 * t1 * x * y
        ty = t1 * (r2 + 2 * y * y) + 2 * t2 * x * y
        pd = p + np.stack([x * kd + tx, y * kd + ty], axis=1)
    elif kind == "fisheye":
        k1, k2, k3, k4 = disto
        r = np.sqrt(r2)
        th = np.arctan(r)
        td = th + k1 * th**3 + k2 * th**5 + k3 * th**7 + k4 * th**9
        pd = p * np.where(r > 1e-8, td / np.where(r > 1e-8, r, 1), 1.0)[:, None]
    else:
        raise ValueError(kind)
    return f * pd + np.asarray(pp)


DISTO = {"pinhole": None, "pinhole_radial_k1": ("disto_k1", [-0.08]),
         "pinhole_radial_k3": ("disto_k3", [-0.1, 0.03, -0.004]),
         "pinhole_brown_t2": ("disto_t2", [-0.1, 0.02, -0.003, 0.0012, -0.0007]),
         "fisheye": ("fisheye", [0.05, -0.01, 0.002, -0.0003])}


def synthetic(kinds, rng, *, points=40, extra_views=True):
    """An sfm_data document: one intrinsic per kind (two views each), plus (if asked) views
    without a pose, without intrinsics, with an unknown intrinsic id and with a spherical
    camera. Returns (doc, expected image names, expected unreconstructed names, truth)."""
    cereal = Cereal()
    views, intrinsics, extrinsics = [], [], []
    truth = []  # (name, kind, f, pp, disto, R, C)
    xyz = rng.uniform(-1, 1, (points, 3))

    def add_view(name, id_intrinsic, id_pose, w=640, h=480):
        vid = len(views)
        data = {"local_path": "", "filename": name, "width": w, "height": h, "id_view": vid,
                "id_intrinsic": id_intrinsic, "id_pose": id_pose}
        views.append({"key": vid, "value": cereal.pointer(None, data)})
        return vid

    for i, kind in enumerate(kinds):
        f = rng.uniform(400, 900)
        pp = rng.uniform(250, 400, 2)
        data = {"width": 640, "height": 480, "focal_length": f, "principal_point": list(pp)}
        disto = None
        if DISTO[kind] is not None:
            key, disto = DISTO[kind]
            data[key] = disto
        intrinsics.append({"key": i, "value": cereal.pointer(kind, data)})
        for j in range(2):
            pid = len(extrinsics)
            rot = random_rotations(rng, 1)[0]
            center = -rot.T @ np.array([0, 0, rng.uniform(4, 6)])  # looks at the origin
            extrinsics.append({"key": pid, "value": {"rotation": rot.tolist(),
                                                     "center": center.tolist()}})
            name = f"{kind}_{j}.jpg"
            add_view(name, i, pid)
            truth.append((len(views) - 1, name, kind, f, pp, disto, rot, center))
    unrec = []
    if extra_views:
        spherical = len(intrinsics)
        intrinsics.append({"key": spherical, "value": cereal.pointer(
            "spherical", {"value0": {"width": 2000, "height": 1000}})})
        extrinsics.append({"key": len(extrinsics), "value": {
            "rotation": np.eye(3).tolist(), "center": [0.0, 0.0, -5.0]}})
        add_view("pano.jpg", spherical, len(extrinsics) - 1)
        add_view("noposeundefined.jpg", 0, UNDEFINED)
        add_view("noposemissing.jpg", 0, 999)
        add_view("nointrinsic.jpg", UNDEFINED, 0)
        add_view("unknownintrinsic.jpg", 77, 0)
        unrec = ["pano.jpg", "noposeundefined.jpg", "noposemissing.jpg", "nointrinsic.jpg",
                 "unknownintrinsic.jpg"]
    structure = []
    for t in range(points):
        obs = []
        for vid, _name, kind, f, pp, disto, rot, center in truth:
            if rng.random() < 0.8:
                x = openmvg_project(kind, f, pp, disto, rot, center, xyz[t:t + 1])[0]
                obs.append({"key": vid, "value": {"id_feat": t, "x": x.tolist()}})
        if extra_views:  # an observation in a view without a pose: dropped with a note
            obs.append({"key": len(views) - 4, "value": {"id_feat": 0, "x": [1.0, 2.0]}})
        structure.append({"key": 1000 + 3 * t, "value": {"X": xyz[t].tolist(),
                                                         "observations": obs}})
    doc = {"sfm_data_version": "0.3", "root_path": "/images", "views": views,
           "intrinsics": intrinsics, "extrinsics": extrinsics, "structure": structure,
           "control_points": []}
    return doc, [t[1] for t in truth], unrec, truth


def write(tmp_path, doc, name="sfm_data.json"):
    path = tmp_path / name
    path.write_text(json.dumps(doc, indent=4))
    return path


# --- the real file ---

def test_turntable_reproduces_source_md():
    res = CliRunner().invoke(cli, ["triangulate", str(TURNTABLE), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    orig = doc["reprojection"]["original"]
    for key, want in (("mean", 11.2089), ("median", 10.2790), ("rms", 13.2254),
                      ("max", 58.951)):
        assert abs(orig[key] - want) < 1e-4 if key != "max" else abs(orig[key] - want) < 1e-3
    assert orig["n"] == 180
    assert doc["counts"]["images"] == 5 and doc["counts"]["points"] == 60
    assert doc["counts"]["observations"] == 180
    assert doc["input"]["format"] == "openmvg"
    assert doc["input"]["variant"] == "sfm_data_version 0.3"
    # OpenMVG's own RMSE is per coordinate: sqrt(mean of squared x and y residuals)
    assert abs(orig["rms"] / np.sqrt(2) - 9.35178) < 1e-5


def test_turntable_matches_an_independent_reprojection():
    """Every observation's error, from OpenMVG's formulas on the raw numbers in OpenMVG's
    own pixel frame (no + 0.5 anywhere), equals lcfact's through COLMAP's FULL_OPENCV."""
    raw = json.loads(TURNTABLE.read_text())
    intr = raw["intrinsics"][0]["value"]
    assert intr["polymorphic_name"] == "pinhole_radial_k3"
    data = intr["ptr_wrapper"]["data"]
    poses = {e["key"]: e["value"] for e in raw["extrinsics"]}
    view_pose = {v["key"]: v["value"]["ptr_wrapper"]["data"]["id_pose"] for v in raw["views"]}
    want = []
    for lm in raw["structure"]:
        X = np.array([lm["value"]["X"]])
        for o in lm["value"]["observations"]:
            pose = poses[view_pose[o["key"]]]
            pred = openmvg_project("pinhole_radial_k3", data["focal_length"],
                                   data["principal_point"], data["disto_k3"],
                                   np.array(pose["rotation"]), np.array(pose["center"]), X)[0]
            want.append(np.linalg.norm(pred - np.array(o["value"]["x"])))
    scene = read_scene(TURNTABLE)
    got = reprojection_errors(scene, scene.points, scene.obs_xy)[0]
    assert len(got) == len(want) == 180
    np.testing.assert_allclose(got, want, rtol=1e-6)
    assert abs(np.mean(want) - 11.2089) < 1e-4


def test_turntable_scene_is_colmap_converted():
    scene = read_scene(TURNTABLE)
    raw = json.loads(TURNTABLE.read_text())
    first = raw["structure"][0]["value"]["observations"][0]["value"]["x"]
    assert np.allclose(scene.obs_xy[0], np.array(first) + 0.5)  # pixel centres +0.5
    cm = scene.camera_models[0]
    assert cm.model == "FULL_OPENCV" and (cm.width, cm.height) == (640, 480)
    assert cm.params[:4] == (500.0, 500.0, 240.5, 320.5)
    assert scene.names == ("im1.jpg", "im2.jpg", "im3.jpg", "im4.jpg", "im5.jpg")
    assert list(scene.point_ids[:3]) == [e["key"] for e in raw["structure"][:3]]
    assert np.allclose(scene.cameras, np.array([[[500, 0, 240.5], [0, 500, 320.5], [0, 0, 1]]])
                       @ scene.cam_from_world)


def test_turntable_refine_is_never_worse():
    scene = read_scene(TURNTABLE)
    tri = lcfact.triangulate(scene, lcfact.factorize(scene.cameras), refine=True)
    assert tri.original_error is not None and tri.refined_error is not None
    track = scene.obs_track
    orig = np.bincount(track, tri.original_error**2, minlength=scene.num_tracks)
    refined = np.bincount(track, tri.refined_error**2, minlength=scene.num_tracks)
    assert (refined <= orig * (1 + 1e-12) + 1e-12).all()
    res = CliRunner().invoke(cli, ["triangulate", str(TURNTABLE), "--refine", "--json"])
    rep = json.loads(res.stdout)["reprojection"]
    for key in ("mean", "rms", "max"):
        assert rep["refined"][key] <= rep["original"][key] + 1e-12


def test_detection_and_files(tmp_path):
    assert detect(TURNTABLE) == "openmvg"
    assert input_paths(TURNTABLE) == ((TURNTABLE,), ())
    doc, *_ = synthetic(["pinhole"], np.random.default_rng(0), extra_views=False)
    for sub in ("", "reconstruction_sequential", "reconstruction_global"):
        folder = tmp_path / (sub or "top")
        (folder / sub).mkdir(parents=True, exist_ok=True)
        f = write(folder / sub, doc)
        assert openmvg.locate(folder) == f
        assert detect(folder) == "openmvg"
    assert openmvg.locate(tmp_path / "nothing") is None
    other = tmp_path / "other.json"
    other.write_text('{"schema": "x"}')
    assert openmvg.locate(other) is None
    assert openmvg.locate(tmp_path) is None


# --- synthetic round trips ---

@pytest.mark.parametrize("kind", list(DISTO))
def test_round_trip_every_intrinsic(kind, tmp_path):
    rng = np.random.default_rng(sum(map(ord, kind)))
    doc, names, unrec, truth = synthetic([kind], rng)
    scene = read_scene(write(tmp_path, doc))
    assert scene.names == tuple(names)
    assert [u.name for u in scene.source.unreconstructed] == unrec
    reasons = {u.name: u.reason for u in scene.source.unreconstructed}
    assert "spherical" in reasons["pano.jpg"]
    assert "no pose" in reasons["noposeundefined.jpg"] and "999" in reasons["noposemissing.jpg"]
    assert "no intrinsics" in reasons["nointrinsic.jpg"]
    assert "77" in reasons["unknownintrinsic.jpg"]
    assert any("unreconstructed views dropped" in n for n in scene.source.notes)
    want_model = {"pinhole": "SIMPLE_PINHOLE", "pinhole_radial_k1": "SIMPLE_RADIAL",
                  "pinhole_radial_k3": "FULL_OPENCV", "pinhole_brown_t2": "FULL_OPENCV",
                  "fisheye": "OPENCV_FISHEYE"}[kind]
    assert {cm.model for cm in scene.camera_models} == {want_model}
    err = reprojection_errors(scene, scene.points, scene.obs_xy)[0]
    assert scene.num_observations > 40 and np.abs(err).max() < 1e-9
    # the COLMAP model written from the scene: pycolmap projects the points onto the keypoints
    write_colmap(model_from_scene(scene), scene.points, np.zeros(scene.num_tracks),
                 tmp_path / "m", binary=True)
    rec = pycolmap.Reconstruction(str(tmp_path / "m"))
    worst = 0.0
    for p in rec.points3D.values():
        for el in p.track.elements:
            im = rec.images[el.image_id]
            proj = rec.cameras[im.camera_id].img_from_cam(im.cam_from_world() * p.xyz)
            worst = max(worst, float(np.linalg.norm(proj - im.points2D[el.point2D_idx].xy)))
    assert worst < 1e-8
    # and the keypoints there are OpenMVG's + 0.5, in track order
    vid, name = truth[0][:2]
    image = next(im for im in rec.images.values() if im.name == name)
    raw = [o["value"]["x"] for lm in doc["structure"] for o in lm["value"]["observations"]
           if o["key"] == vid]
    assert np.allclose([p.xy for p in image.points2D], np.array(raw) + 0.5, atol=1e-12)


def test_all_types_in_one_file_share_cameras(tmp_path):
    rng = np.random.default_rng(7)
    doc, names, _, _ = synthetic(list(DISTO) + ["pinhole"], rng, extra_views=False)
    # the second pinhole intrinsic refers to the type by its id alone
    second = doc["intrinsics"][-1]["value"]
    assert "polymorphic_name" not in second and second["polymorphic_id"] == 1
    scene = read_scene(write(tmp_path, doc))
    ids = [cm.camera_id for cm in scene.camera_models]
    assert ids == [0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5]
    err = reprojection_errors(scene, scene.points, scene.obs_xy)[0]
    assert np.abs(err).max() < 1e-9
    assert scene.source.unreconstructed == () and scene.source.notes == ()


def test_shared_pointer_and_value0_spellings(tmp_path):
    """An intrinsic pointer that refers back to data written before (ptr_wrapper id without
    the high bit), and fields under cereal's value0 (a base class)."""
    rng = np.random.default_rng(3)
    doc, names, _, _ = synthetic(["pinhole_radial_k1", "pinhole_radial_k1"], rng,
                                 extra_views=False)
    first = doc["intrinsics"][0]["value"]
    data = first["ptr_wrapper"]["data"]
    first["ptr_wrapper"]["data"] = {"value0": {k: data[k] for k in ("width", "height",
                                                                    "focal_length",
                                                                    "principal_point")},
                                    "disto_k1": data["disto_k1"]}
    # intrinsic 1 becomes the same object as intrinsic 0: its views get intrinsic 0's camera
    doc["intrinsics"][1]["value"] = {"polymorphic_id": 1, "ptr_wrapper": {
        "id": first["ptr_wrapper"]["id"] & ~MSB}}
    scene = read_scene(write(tmp_path, doc))
    assert scene.camera_models[0].params == scene.camera_models[2].params
    assert scene.camera_models[2].camera_id == 1
    err = reprojection_errors(scene, scene.points, scene.obs_xy)[0]
    own = scene.obs_view < 2
    assert np.abs(err[own]).max() < 1e-9 and np.abs(err[~own]).max() > 1e-3


def test_structure_error_names_the_observation(tmp_path):
    doc, *_ = synthetic(["pinhole"], np.random.default_rng(1), extra_views=False)
    t = next(t for t, lm in enumerate(doc["structure"]) if len(lm["value"]["observations"]) > 1)
    doc["structure"][t]["value"]["observations"][1]["value"]["x"] = [1.0, "a"]
    with pytest.raises(InputError, match=rf"structure\[{t}\]\.value\.observations\[1\]"
                       r"\.value\.x: expected 2 numbers"):
        read_scene(write(tmp_path, doc))


# --- the byte-level reading of structure against the general path ---

def scenes_equal(a, b):
    for f in ("cameras", "obs_track", "obs_view", "obs_xy", "points", "point_ids",
              "cam_from_world"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f
    assert a.names == b.names and a.camera_models == b.camera_models
    assert a.source.unreconstructed == b.source.unreconstructed
    assert a.source.notes == b.source.notes


def general_only(monkeypatch, path):
    with monkeypatch.context() as m:
        m.setattr(openmvg, "_fast_parse", lambda found, data: (None, None))
        return read_scene(path)


@pytest.mark.parametrize("indent", [None, 1, 4, "\t"])
def test_fast_structure_equals_the_general_path(indent, tmp_path, monkeypatch):
    rng = np.random.default_rng(11)
    doc, *_ = synthetic(list(DISTO), rng)
    doc["structure"][0]["value"]["observations"] = []  # a landmark without observations
    doc["structure"][1]["value"]["X"] = [1e-300, -2.5e+17, 0]
    doc["views"][0]["value"]["ptr_wrapper"]["data"]["filename"] = '"structure": [x].jpg'
    path = tmp_path / "sfm_data.json"
    path.write_text(json.dumps(doc, indent=indent))
    fast_doc, landmarks = openmvg._fast_parse(path, path.read_bytes())
    assert landmarks is not None and fast_doc["structure"] == openmvg._SENTINEL
    scenes_equal(read_scene(path), general_only(monkeypatch, path))
    scenes_equal(read_scene(TURNTABLE), general_only(monkeypatch, TURNTABLE))


@pytest.mark.parametrize("edit", ["reordered", "extra_key", "leading_plus", "bool", "string",
                                  "nan", "negative_id", "no_control_points"])
def test_other_layouts_go_the_general_way(edit, tmp_path, monkeypatch):
    rng = np.random.default_rng(12)
    doc, *_ = synthetic(["pinhole_radial_k1"], rng, extra_views=False)
    lm = doc["structure"][3]
    o = lm["value"]["observations"][0]
    error = None
    if edit == "reordered":
        doc["structure"][3] = {"value": lm["value"], "key": lm["key"]}
    elif edit == "extra_key":
        lm["value"]["rgb"] = [1, 2, 3]
    elif edit == "bool":
        o["value"]["x"][0] = True
        error = r"structure\[3\]\.value\.observations\[0\]\.value\.x: expected 2 numbers"
    elif edit == "string":
        o["value"]["x"][1] = "7"
        error = r"structure\[3\]\.value\.observations\[0\]\.value\.x: expected 2 numbers"
    elif edit == "nan":
        o["value"]["x"][1] = float("nan")
        error = r"observations\[0\]\.value\.x: expected finite numbers, found \[.*, NaN\]"
    elif edit == "negative_id":
        o["key"] = -1
        error = r"observations\[0\]\.key: expected a view id \(an integer 0\.\.4294967295\)"
    elif edit == "no_control_points":
        del doc["control_points"]
    text = json.dumps(doc, indent=2)
    if edit == "leading_plus":  # not JSON: the general path says where
        text = text.replace('"X": [\n          ', '"X": [\n          +', 1)
        error = r"invalid JSON: Expecting value"
    path = tmp_path / "sfm_data.json"
    path.write_text(text)
    _, landmarks = openmvg._fast_parse(path, path.read_bytes())
    assert (landmarks is not None) == (edit == "no_control_points")
    if error is not None:
        with pytest.raises(InputError, match=error):
            read_scene(path)
    else:
        scenes_equal(read_scene(path), general_only(monkeypatch, path))


def _spellings(rng):
    """JSON numbers as writers spell them, and 16 to 19 digits next to the midpoint between
    two doubles (where a double rounding goes wrong)."""
    from decimal import Decimal, getcontext
    getcontext().prec = 60
    out = ["-0", "-0.0", "0e0", "1E+2", "-2.5e+17", "1e-300", "4.9e-324", "9007199254740993",
           "123456789012345678901", "0.30000000000000004", "1.00000000000000011102230246251565"
           "404236316680908203125", "0.0012345678901234567", "5e-27", "5e27"]
    for _ in range(400):
        d = float(rng.uniform(-1, 1) * 10.0 ** rng.integers(-8, 12))
        mid = (Decimal(d) + Decimal(np.nextafter(d, np.inf))) / 2
        p = int(rng.integers(16, 20))
        e, f = int(rng.integers(0, 18)), int(rng.integers(0, 20))
        out += [repr(d), f"{d:.17g}", f"{d:.{e}e}", f"{d:.{e}E}", f"{d:.{f}f}", str(int(d)),
                format(mid, f".{p - 1}e")]
    return out + ["1"] * (-len(out) % 5)


@pytest.mark.parametrize(("extended", "chunk"), [(True, 1 << 20), (True, 300), (False, 300)])
def test_fast_numbers_are_jsons_to_the_bit(extended, chunk, tmp_path, monkeypatch):
    doc, *_ = synthetic(["pinhole"], np.random.default_rng(14), extra_views=False)
    numbers = _spellings(np.random.default_rng(15))
    views = [v["key"] for v in doc["views"]][:2]
    landmarks = []
    for t in range(0, len(numbers), 5):
        x, xy = ",".join(numbers[t:t + 3]), ",".join(numbers[t + 3:t + 5])
        obs = "" if t % 3 == 0 else f'{{"key":{views[0]},"value":{{"id_feat":{t},"x":[{xy}]}}}}'
        landmarks.append(f'{{"key":{t},"value":{{"X":[{x}],"observations":[{obs}]}}}}')
    doc["structure"] = "@"
    path = tmp_path / "sfm_data.json"
    path.write_text(json.dumps(doc, indent=2).replace('"@"', "[" + ",\n".join(landmarks) + "]"))
    monkeypatch.setattr(openmvg, "_EXTENDED", extended)
    monkeypatch.setattr(openmvg, "_CHUNK", chunk)
    _, fast = openmvg._fast_parse(path, path.read_bytes())
    assert fast is not None
    general = openmvg._parsed_landmarks(openmvg._Reader(path), json.loads(path.read_text())
                                        ["structure"])
    for f, g in zip(fast, general, strict=True):
        assert f.dtype == g.dtype and f.shape == g.shape
        assert (f.view(np.uint8) == g.view(np.uint8)).all()


@pytest.mark.parametrize("number", ["01", "1.", ".5", "-", "1e", "1e+", "1.2.3", "1e5.3", "1-2",
                                    "--1", "-.5", "00.5", "1e5e3", "1E--2", "+1"])
def test_numbers_json_refuses_go_the_general_way(number, tmp_path):
    doc, *_ = synthetic(["pinhole_radial_k1"], np.random.default_rng(16), extra_views=False)
    doc["structure"][2]["value"]["X"][1] = "@"
    path = tmp_path / "sfm_data.json"
    path.write_text(json.dumps(doc, indent=1).replace('"@"', number))
    assert openmvg._fast_parse(path, path.read_bytes()) == (None, None)
    with pytest.raises(InputError, match="invalid JSON"):
        read_scene(path)
