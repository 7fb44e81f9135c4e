"""instant-ngp / nerfstudio transforms.json: the fox's cameras equal an independent conversion
(colmap2nerf's steps undone) and face the point they all look at; synthetic files written
from the formats' documentation, with known cameras, project exactly through lcfact's
camera models and poses."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from conftest import FIXTURES, random_rotations

from lcfact.cli import cli
from lcfact.errors import InputError
from lcfact.io import detect, input_paths, read_scene, transforms
from lcfact.kernels.observations import reproject

FOX = FIXTURES / "transforms-fox" / "transforms.json"


def independent_cameras(doc):
    """colmap2nerf's conversion undone: OpenGL camera-to-world -> flip the y and z axes ->
    invert -> K [R | t] (fl_x, fl_y, cx, cy as written)."""
    out = []
    for frame in doc["frames"]:
        c2w = np.array(frame["transform_matrix"], dtype=float)
        c2w[0:3, 1:3] *= -1
        w2c = np.linalg.inv(c2w)[:3]
        k = np.array([[doc["fl_x"], 0, doc["cx"]], [0, doc["fl_y"], doc["cy"]], [0, 0, 1]])
        out.append(k @ w2c)
    return np.array(out)


def same_up_to_scale(a, b):
    """Max relative difference of 3x4 matrices after each is scaled to unit norm (same sign)."""
    a = a / np.linalg.norm(a, axis=(1, 2), keepdims=True)
    b = b / np.linalg.norm(b, axis=(1, 2), keepdims=True)
    sign = np.sign(np.sum(a * b, axis=(1, 2)))[:, None, None]
    return float(np.abs(a - sign * b).max())


def nearest_to_axes(cameras):
    """The point nearest (least squares) to every camera's optical axis, and its depth in each
    camera (H&Z 6.2.3: sign(det M) P_3 X)."""
    m = cameras[:, :, :3]
    centres = -np.linalg.solve(m, cameras[:, :, 3:])[:, :, 0]
    axes = m[:, 2] * np.sign(np.linalg.det(m))[:, None]
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    proj = np.eye(3) - axes[:, :, None] * axes[:, None, :]
    point = np.linalg.solve(proj.sum(0), np.einsum("nij,nj->i", proj, centres))
    depth = np.einsum("ni,ni->n", axes, point - centres)
    return point, depth


# --- the fox ---

def test_fox_cameras_equal_an_independent_conversion():
    doc = json.loads(FOX.read_text())
    scene = read_scene(FOX)
    assert len(scene.cameras) == 67 and scene.num_observations == 0
    assert same_up_to_scale(scene.cameras, independent_cameras(doc)) < 1e-9
    cm = scene.camera_models[0]
    assert cm.model == "OPENCV" and (cm.width, cm.height) == (1080, 1920)
    assert cm.params == (1375.52, 1374.49, 554.558, 965.268, 0.0578421, -0.0805099,
                         -0.000980296, 0.00015575)
    assert {c.camera_id for c in scene.camera_models} == {1}
    assert scene.names[0] == "images/0001.jpg"
    assert scene.source.variant == "instant-ngp" and scene.source.notes == ()
    # the COLMAP pose is a rotation and gives the same camera to the file's rounding (4e-7)
    r = scene.cam_from_world[:, :, :3]
    assert np.allclose(r @ r.transpose(0, 2, 1), np.eye(3), atol=1e-12)
    k = np.array([[1375.52, 0, 554.558], [0, 1374.49, 965.268], [0, 0, 1]])
    assert same_up_to_scale(k @ scene.cam_from_world, scene.cameras) < 1e-6


def test_fox_cameras_face_the_point_they_look_at():
    scene = read_scene(FOX)
    _, depth = nearest_to_axes(scene.cameras)
    assert (depth > 0).sum() == 67
    # without the OpenGL -> OpenCV flip every camera would face away from it
    doc = json.loads(FOX.read_text())
    unflipped = []
    for frame in doc["frames"]:
        w2c = np.linalg.inv(np.array(frame["transform_matrix"]))[:3]
        unflipped.append(w2c)
    point, _ = nearest_to_axes(scene.cameras)
    depths = [w2c[2] @ np.append(point, 1) for w2c in unflipped]
    assert sum(d > 0 for d in depths) == 0


def test_fox_commands():
    runner = CliRunner()
    res = runner.invoke(cli, ["info", str(FOX.parent), "--json"])
    assert res.exit_code == 0, res.output
    info = json.loads(res.stdout)
    assert info["input"]["format"] == "transforms" and info["images"] == 67
    res = runner.invoke(cli, ["factorize", str(FOX)])
    assert res.exit_code == 0, res.output
    assert len(json.loads(res.stdout)["images"]) == 67
    res = runner.invoke(cli, ["triangulate", str(FOX)])
    assert res.exit_code == 2 and "no points to triangulate" in res.stderr


def test_detection(tmp_path):
    assert detect(FOX) == detect(FOX.parent) == "transforms"
    assert transforms.locate(FOX.parent) == FOX
    assert input_paths(FOX) == ((FOX,), ())
    split = tmp_path / "transforms_train.json"
    split.write_text(FOX.read_text())
    assert detect(split) == "transforms"
    assert transforms.locate(tmp_path) == split  # the folder's only transforms file
    (tmp_path / "transforms_val.json").write_text(FOX.read_text())
    assert transforms.locate(tmp_path) is None  # a folder does not choose among splits
    empty = tmp_path / "x.json"
    empty.write_text('{"frames": []}')
    assert transforms.locate(empty) == empty  # detected, then refused with a clear message
    with pytest.raises(InputError, match=r"x.json: no camera: frames is empty"):
        read_scene(empty)


def test_nerfstudio_takes_the_files_intrinsics_over_the_frames(tmp_path):
    """nerfstudio's dataparser: a value in the file is fixed for every frame (fx_fixed, ...),
    and any distortion key in the file fixes the whole distortion; instant-ngp lets a frame's
    own keys win."""
    c2w = np.eye(4).tolist()
    base = {"fl_x": 1200.0, "fl_y": 1200.0, "cx": 500.0, "cy": 400.0, "w": 1000, "h": 800,
            "k1": 0.01}
    frames = [{"file_path": "a.png", "transform_matrix": c2w, "fl_x": 900.0, "fl_y": 900.0,
               "k2": 0.5}, {"file_path": "b.png", "transform_matrix": c2w}]
    for variant, expected_f, expected_k2 in (("nerfstudio", 1200.0, 0.0),
                                            ("instant-ngp", 900.0, 0.5)):
        doc = {**base, "frames": frames}
        if variant == "nerfstudio":
            doc["camera_model"] = "OPENCV"
        else:
            doc["aabb_scale"] = 4
        path = tmp_path / f"{variant}.json"
        path.write_text(json.dumps(doc))
        scene = read_scene(path)
        first = scene.camera_models[0]
        assert scene.source.variant == variant
        assert first.params[0] == expected_f
        assert first.params[5] == expected_k2


# --- synthetic files with known cameras ---

def gl_c2w(rot, centre, scale=1.0):
    """The OpenGL camera-to-world matrix of an OpenCV world-to-camera rotation and centre."""
    c2w = np.eye(4)
    c2w[:3, :3] = scale * rot.T @ np.diag([1.0, -1.0, -1.0])
    c2w[:3, 3] = centre
    return c2w.tolist()


def opencv_project(xyz, rot, centre, fx, fy, cx, cy, d, fisheye=False):
    """OpenCV's projection (calib3d docs): radial-tangential or the fisheye model."""
    xc = (xyz - centre) @ rot.T
    x, y = xc[:, 0] / xc[:, 2], xc[:, 1] / xc[:, 2]
    r2 = x * x + y * y
    if fisheye:
        r = np.sqrt(r2)
        th = np.arctan(r)
        td = th * (1 + d["k1"] * th**2 + d["k2"] * th**4 + d["k3"] * th**6 + d["k4"] * th**8)
        xd, yd = x * td / r, y * td / r
    else:
        radial = 1 + d["k1"] * r2 + d["k2"] * r2**2 + d["k3"] * r2**3
        xd = x * radial + 2 * d["p1"] * x * y + d["p2"] * (r2 + 2 * x * x)
        yd = y * radial + d["p1"] * (r2 + 2 * y * y) + 2 * d["p2"] * x * y
    return np.stack([fx * xd + cx, fy * yd + cy], axis=1)


def make(rng, n=6, **top):
    """Cameras around the origin looking at it: (rotations, centres, points in front)."""
    rots = random_rotations(rng, n)
    centres = np.array([-r.T @ np.array([0, 0, rng.uniform(4, 6)]) for r in rots])
    xyz = rng.uniform(-0.5, 0.5, (30, 3))
    return rots, centres, xyz


def check_projections(scene, xyz, expected):
    """lcfact's projection of ``xyz`` into every view equals ``expected[v]`` (T, 2)."""
    t = len(xyz)
    track = np.tile(np.arange(t), len(scene.cameras))
    view = np.repeat(np.arange(len(scene.cameras)), t)
    pred, depth = reproject(scene, xyz, track, view)
    assert (depth > 0).all()
    err = np.linalg.norm(pred - np.concatenate(expected), axis=1)
    assert err.max() < 1e-9, err.max()


ZERO = {"k1": 0.0, "k2": 0.0, "k3": 0.0, "k4": 0.0, "p1": 0.0, "p2": 0.0}


def test_per_frame_intrinsics(tmp_path):
    """nerfstudio: every frame its own fl, c, w, h; distortion at the top."""
    rng = np.random.default_rng(1)
    rots, centres, xyz = make(rng)
    d = {**ZERO, "k1": -0.05, "k2": 0.01, "p1": 0.001, "p2": -0.0005}
    frames, expected = [], []
    for i, (r, c) in enumerate(zip(rots, centres, strict=True)):
        fx, fy = rng.uniform(500, 900, 2)
        cx, cy = rng.uniform(300, 340), rng.uniform(230, 250)
        w, h = 640 + 2 * i, 480
        frames.append({"file_path": f"images/frame_{i:05d}.png", "fl_x": fx, "fl_y": fy,
                       "cx": cx, "cy": cy, "w": w, "h": h, "transform_matrix": gl_c2w(r, c)})
        expected.append(opencv_project(xyz, r, c, fx, fy, cx, cy, d))
    doc = {"camera_model": "OPENCV", **{k: d[k] for k in ("k1", "k2", "p1", "p2")},
           "frames": frames, "applied_transform": np.eye(4)[:3].tolist()}
    path = tmp_path / "transforms.json"
    path.write_text(json.dumps(doc))
    scene = read_scene(tmp_path)
    assert scene.source.variant == "nerfstudio"
    assert [c.model for c in scene.camera_models] == ["OPENCV"] * 6
    assert [c.camera_id for c in scene.camera_models] == [1, 2, 3, 4, 5, 6]
    assert [c.width for c in scene.camera_models] == [640 + 2 * i for i in range(6)]
    check_projections(scene, xyz, expected)


def test_camera_angle_x_only_sizes_from_images(tmp_path):
    """NeRF-synthetic: camera_angle_x alone, file paths without a suffix, no w/h."""
    rng = np.random.default_rng(2)
    rots, centres, xyz = make(rng, 4)
    (tmp_path / "train").mkdir()
    angle = 0.6911112070083618
    w = h = 80
    f = 0.5 * w / np.tan(0.5 * angle)
    frames, expected = [], []
    for i, (r, c) in enumerate(zip(rots, centres, strict=True)):
        cv2.imwrite(str(tmp_path / "train" / f"r_{i}.png"), np.zeros((h, w, 3), np.uint8))
        frames.append({"file_path": f"./train/r_{i}", "rotation": 0.0125,
                       "transform_matrix": gl_c2w(r, c)})
        expected.append(opencv_project(xyz, r, c, f, f, w / 2, h / 2, ZERO))
    path = tmp_path / "transforms_train.json"
    path.write_text(json.dumps({"camera_angle_x": angle, "frames": frames}))
    scene = read_scene(path)
    assert scene.source.variant == "nerf-synthetic"
    assert scene.names[0] == "train/r_0"
    assert scene.camera_models[0].model == "PINHOLE"
    assert scene.camera_models[0].params == pytest.approx((f, f, 40.0, 40.0), rel=1e-15)
    assert any("headers" in n for n in scene.source.notes)
    check_projections(scene, xyz, expected)
    files, _ = input_paths(path)
    assert files == (path, *(tmp_path / "train" / f"r_{i}.png" for i in range(4)))
    (tmp_path / "train" / "r_2.png").write_bytes(b"GIF89a")
    with pytest.raises(InputError, match=r"frames\[2\]: no image size: w and h not given and "
                       r".*r_2\.png has no readable PNG or JPEG header"):
        read_scene(path)
    (tmp_path / "train" / "r_2.png").unlink()
    with pytest.raises(InputError, match=r"frames\[2\]: .*r_2\.png does not exist"):
        read_scene(path)


@pytest.mark.parametrize("spelling", ["instant-ngp", "nerfstudio"])
def test_fisheye(spelling, tmp_path):
    rng = np.random.default_rng(3)
    rots, centres, xyz = make(rng)
    d = {**ZERO, "k1": 0.04, "k2": -0.01, "k3": 0.002, "k4": -0.0004}
    top = {"fl_x": 300.0, "fl_y": 310.0, "cx": 322.0, "cy": 241.0, "w": 640, "h": 480,
           **{k: d[k] for k in ("k1", "k2", "k3", "k4")}}
    top.update({"is_fisheye": True} if spelling == "instant-ngp" else
               {"camera_model": "OPENCV_FISHEYE"})
    frames = [{"file_path": f"{i}.jpg", "transform_matrix": gl_c2w(r, c)}
              for i, (r, c) in enumerate(zip(rots, centres, strict=True))]
    (tmp_path / "transforms.json").write_text(json.dumps({**top, "frames": frames}))
    scene = read_scene(tmp_path / "transforms.json")
    assert {c.model for c in scene.camera_models} == {"OPENCV_FISHEYE"}
    assert scene.source.variant == spelling
    check_projections(scene, xyz, [opencv_project(xyz, r, c, 300.0, 310.0, 322.0, 241.0, d,
                                                  fisheye=True)
                                   for r, c in zip(rots, centres, strict=True)])


def test_k3_and_scaled_rotations(tmp_path):
    """k3 -> FULL_OPENCV; a rotation block scaled by s is the same camera up to scale."""
    rng = np.random.default_rng(4)
    rots, centres, xyz = make(rng)
    d = {**ZERO, "k1": -0.1, "k2": 0.02, "k3": -0.003, "p1": 0.0004, "p2": 0.0002}
    scales = [2.5, 0.4, 1.0, 3.0, 1.7, 0.9]
    frames = [{"file_path": f"{i}.jpg", "transform_matrix": gl_c2w(r, c, s)}
              for i, (r, c, s) in enumerate(zip(rots, centres, scales, strict=True))]
    top = {"fl_x": 700.0, "fl_y": 690.0, "cx": 330.0, "cy": 250.0, "w": 640, "h": 480,
           **{k: d[k] for k in ("k1", "k2", "k3", "p1", "p2")}, "aabb_scale": 16}
    (tmp_path / "transforms.json").write_text(json.dumps({**top, "frames": frames}))
    scene = read_scene(tmp_path)
    assert {c.model for c in scene.camera_models} == {"FULL_OPENCV"}
    assert scene.camera_models[0].params[8] == -0.003
    assert any("scale (0.4 to 3)" in n for n in scene.source.notes)
    check_projections(scene, xyz, [opencv_project(xyz, r, c, 700.0, 690.0, 330.0, 250.0, d)
                                   for r, c in zip(rots, centres, strict=True)])
    k = np.array([[700.0, 0, 330.0], [0, 690.0, 250.0], [0, 0, 1]])
    truth = np.array([k @ np.hstack([r, -(r @ c)[:, None]]) for r, c in
                      zip(rots, centres, strict=True)])
    assert same_up_to_scale(scene.cameras, truth) < 1e-12
    assert same_up_to_scale(scene.cameras, independent_cameras({**top, "frames": frames})) < 1e-12


def test_frames_without_an_exact_colmap_model(tmp_path):
    rng = np.random.default_rng(5)
    rots, centres, _ = make(rng, 4)
    m = [gl_c2w(r, c) for r, c in zip(rots, centres, strict=True)]
    frames = [{"file_path": "ok.jpg", "transform_matrix": m[0]},
              {"file_path": "k4.jpg", "transform_matrix": m[1], "k4": 0.001},
              {"file_path": "pano.jpg", "transform_matrix": m[2],
               "camera_model": "EQUIRECTANGULAR"},
              {"file_path": "ftheta.jpg", "transform_matrix": m[3], "ftheta_p0": 0.0,
               "ftheta_p1": 1.0}]
    doc = {"fl_x": 500.0, "w": 640, "h": 480, "camera_model": "OPENCV", "frames": frames}
    (tmp_path / "transforms.json").write_text(json.dumps(doc))
    scene = read_scene(tmp_path)
    assert scene.names == ("ok.jpg",)
    reasons = {u.name: u.reason for u in scene.source.unreconstructed}
    assert list(reasons) == ["k4.jpg", "pano.jpg", "ftheta.jpg"]
    assert "r^8" in reasons["k4.jpg"] and "EQUIRECTANGULAR" in reasons["pano.jpg"]
    assert "f-theta" in reasons["ftheta.jpg"]
    # fl_x alone serves both axes, c defaults to the image centre
    assert scene.camera_models[0].params == (500.0, 500.0, 320.0, 240.0)


def test_frame_focal_overrides_the_file(tmp_path):
    rng = np.random.default_rng(6)
    rots, centres, xyz = make(rng, 2)
    frames = [{"file_path": "a.jpg", "transform_matrix": gl_c2w(rots[0], centres[0])},
              {"file_path": "b.jpg", "transform_matrix": gl_c2w(rots[1], centres[1]),
               "camera_angle_x": 1.0}]
    doc = {"fl_x": 500.0, "fl_y": 520.0, "w": 640, "h": 480, "frames": frames}
    (tmp_path / "transforms.json").write_text(json.dumps(doc))
    scene = read_scene(tmp_path)
    f = 320 / np.tan(0.5)
    assert scene.camera_models[0].params == (500.0, 520.0, 320.0, 240.0)
    assert scene.camera_models[1].params == pytest.approx((f, f, 320.0, 240.0), rel=1e-15)
