"""instant-ngp and nerfstudio ``transforms.json`` (cameras only), converted to COLMAP.

Sources: instant-ngp's ``scripts/colmap2nerf.py`` (writes the file from a COLMAP model) and
``src/nerf_loader.cu`` (reads it), nerfstudio's ``nerfstudio/data/dataparsers/
nerfstudio_dataparser.py`` and ``process_data/colmap_utils.py``. The conventions, in
``docs/conventions.md`` §11.4:

* intrinsics at the top level, each key overridden by the same key in a frame (a frame that
  gives any focal key gives its focal length whole, as instant-ngp reads it);
* focal length: ``x_fov`` (degrees), else ``fl_x``, else ``camera_angle_x`` (radians),
  f = w / (2 tan(angle / 2)); likewise for y; one axis given serves both;
* ``w``/``h``; where neither the file nor the frame has them (NeRF-synthetic), the image's
  own size from its PNG/JPEG header (``file_path`` without a suffix is taken as ``.png``, as
  instant-ngp does);
* ``cx``/``cy`` default to w/2, h/2; they are in COLMAP's pixel frame (colmap2nerf copies
  COLMAP's principal point, and both loaders cast rays through pixel centres at + 0.5), so
  nothing is shifted;
* distortion: ``is_fisheye`` (instant-ngp) or ``camera_model: OPENCV_FISHEYE`` (nerfstudio) ->
  OPENCV_FISHEYE (k1..k4); otherwise OpenCV's radial-tangential model -> PINHOLE, OPENCV (k1 k2
  p1 p2) or FULL_OPENCV (k3 too); nerfstudio's perspective ``k4`` is an r^8 term no COLMAP
  model has: such frames are not reconstructed;
* ``transform_matrix`` is camera-to-world with OpenGL's camera axes (x right, y up, looking
  down -z): flip y and z to get OpenCV's, then invert. A rotation block that carries a scale
  gives the same camera up to that scale: the scale is dropped and reported in a note.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from lcfact.errors import InputError
from lcfact.io.converted import ConvertedSource, Unreconstructed
from lcfact.io.imagesize import image_size
from lcfact.io.text import decode, read_bytes
from lcfact.scene import CameraModel, Scene
from lcfact.types import F64
from lcfact.words import counted

FORMAT = "transforms"

USUAL_NAME = "transforms.json"
"""The file a folder is looked in for. NeRF-synthetic's split files (``transforms_train.json``,
``_val``, ``_test``) are read when named; a folder does not choose one of them."""
_SNIFF_BYTES = 1 << 20
_FLIP_YZ = np.diag([1.0, -1.0, -1.0])
"""OpenGL camera axes -> OpenCV's (and back)."""
_NERFSTUDIO_KEYS = ("camera_model", "applied_transform", "applied_scale", "ply_file_path",
                    "orientation_override")
_INSTANT_NGP_KEYS = ("aabb_scale", "scale", "offset", "is_fisheye", "sharpness",
                     "integer_depth_scale", "x_fov", "y_fov")
_DISTORTION_KEYS = ("k1", "k2", "k3", "k4", "p1", "p2")
_UNSUPPORTED_LENSES = {
    "ftheta_p0": "instant-ngp's f-theta lens has no exact COLMAP model",
    "latlong": "a latitude-longitude (spherical) camera has no 3x4 projection matrix",
    "equirectangular": "an equirectangular camera has no 3x4 projection matrix",
}
_NERFSTUDIO_MODELS = {"OPENCV": "perspective", "PINHOLE": "perspective",
                      "SIMPLE_PINHOLE": "perspective", "SIMPLE_RADIAL": "perspective",
                      "RADIAL": "perspective", "OPENCV_FISHEYE": "fisheye"}


def _sniff(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            head = f.read(_SNIFF_BYTES)
    except OSError:
        return False
    # "frames" alone (an empty or broken frame list is still this format, and gets its own
    # message); lcfact's own JSON never has it
    return (head.lstrip(b"\xef\xbb\xbf \t\r\n").startswith(b"{") and b'"frames"' in head
            and b'"schema": "lcfact.' not in head)


def locate(path: Path) -> Path | None:
    """The ``transforms.json`` ``path`` is (a JSON object whose first MiB names ``"frames"``),
    or holds as :data:`USUAL_NAME` (else as the only ``*.json`` of the folder that is one)."""
    p = Path(path)
    try:
        if p.is_dir():
            if (p / USUAL_NAME).is_file():
                return p / USUAL_NAME if _sniff(p / USUAL_NAME) else None
            # else the only *.json of the folder that is one (NeRF-synthetic's three splits
            # are not chosen among: name one)
            found = [f for f in sorted(p.glob("*.json")) if f.is_file() and _sniff(f)]
            return found[0] if len(found) == 1 else None
        if not p.is_file():
            return None
    except OSError:
        return None
    return p if _sniff(p) else None


def files(found: Path) -> tuple[Path, ...]:
    """Every file reading ``found`` reads: the file, and the images whose headers give a
    frame's size where the file does not."""
    try:
        doc = json.loads(found.read_text(encoding="utf-8-sig"))
    except (OSError, ValueError, RecursionError):
        return (found,)
    if not isinstance(doc, dict) or not isinstance(doc.get("frames"), list):
        return (found,)
    images = [_image_path(found, f) for f in doc["frames"] if isinstance(f, dict)
              and not all(k in f or k in doc for k in ("w", "h"))]
    return (found, *dict.fromkeys(p for p in images if p is not None))


def _image_path(found: Path, frame: dict[str, Any]) -> Path | None:
    name = frame.get("file_path")
    if not isinstance(name, str) or not name:
        return None
    p = found.parent / name.replace("\\", "/")
    return p.with_suffix(".png") if p.suffix == "" else p


def _found(value: Any) -> str:
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _variant(doc: dict[str, Any]) -> str:
    if any(k in doc for k in _NERFSTUDIO_KEYS):
        return "nerfstudio"
    if any(k in doc for k in _INSTANT_NGP_KEYS) or "fl_x" in doc or "cx" in doc:
        return "instant-ngp"
    return "nerf-synthetic"


_NERFSTUDIO_FIXED = ("fl_x", "fl_y", "cx", "cy", "w", "h")
"""nerfstudio's dataparser takes these from the file whenever the file has them
(``fx_fixed = "fl_x" in meta``, ...), a frame's own value only otherwise."""
_NERFSTUDIO_DISTORTION_FIXED = ("k1", "k2", "k3", "k4", "p1", "p2")
"""Any of these in a nerfstudio file fixes the whole distortion for every frame
(``distort_fixed``): the frames' own distortion keys are then not read."""


class _Frame:
    """One frame's keys over the file's (instant-ngp: a frame's value wins; nerfstudio: the
    file's, where its dataparser fixes it): the checks name the JSON path of each value."""

    def __init__(self, path: Path, doc: dict[str, Any], frame: dict[str, Any], i: int,
                 nerfstudio: bool = False) -> None:
        self.path, self.doc, self.i = path, doc, i
        self.frame = frame
        if nerfstudio:
            fixed = {k for k in _NERFSTUDIO_FIXED if k in doc}
            if any(k in doc for k in _NERFSTUDIO_DISTORTION_FIXED):
                fixed |= set(_NERFSTUDIO_DISTORTION_FIXED)
            self.frame = {k: v for k, v in frame.items() if k not in fixed}

    def where(self, key: str) -> str:
        return f"frames[{self.i}].{key}" if key in self.frame else key

    def has(self, key: str) -> bool:
        return key in self.frame or key in self.doc

    def raw(self, key: str) -> Any:
        return self.frame[key] if key in self.frame else self.doc.get(key)

    def number(self, key: str, default: float | None = None) -> float:
        if not self.has(key):
            if default is None:
                raise InputError(self.path, f"missing key frames[{self.i}].{key}")
            return default
        value = self.raw(key)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(self.path, f"{self.where(key)}: expected a number, found "
                             f"{_found(value)}")
        if not math.isfinite(value):
            raise InputError(self.path, f"{self.where(key)}: expected a finite number, found "
                             f"{_found(value)}")
        return float(value)


def read(path: str | Path) -> Scene:
    """Read a ``transforms.json`` (or a folder holding one) into COLMAP's conventions.

    The scene has cameras and camera models, no observations.

    Raises
    ------
    InputError
        For invalid JSON (with its line and column), a missing key or a value of the wrong
        type or shape (with its JSON path, e.g. ``frames[3].transform_matrix``), non-finite
        numbers, a frame without a focal length, or without an image size where no image
        header gives one.
    """
    p = Path(path)
    found = (p / USUAL_NAME) if p.is_dir() else p
    text = decode(found, read_bytes(found))
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(found, f"invalid JSON: {exc.msg} (column {exc.colno})",
                         line=exc.lineno) from None
    except RecursionError:
        raise InputError(found, "invalid JSON: nested too deeply") from None
    if not isinstance(doc, dict):
        raise InputError(found, f"expected a JSON object with 'frames', found {_found(doc)}")
    if "frames" not in doc:
        raise InputError(found, "missing key frames")
    frames = doc["frames"]
    if not isinstance(frames, list):
        raise InputError(found, f"frames: expected a list of frames, found {_found(frames)}")
    variant = _variant(doc)
    names: list[str] = []
    intrinsics: list[tuple[str, int, int, tuple[float, ...]]] = []
    c2w: list[F64] = []
    unreconstructed: list[Unreconstructed] = []
    notes: list[str] = []
    sizes_from_images = 0
    k3_used = False
    for i, frame in enumerate(frames):
        if not isinstance(frame, dict):
            raise InputError(found, f"frames[{i}]: expected an object, found {_found(frame)}")
        f = _Frame(found, doc, frame, i, nerfstudio=variant == "nerfstudio")
        name = _name(f)
        matrix = _matrix(f)
        reason = _refusal(f)
        if reason is not None:
            unreconstructed.append(Unreconstructed(name, reason))
            continue
        w, h, from_image = _size(f)
        sizes_from_images += from_image
        fx, fy = _focal(f, w, h)
        cx, cy = f.number("cx", w / 2), f.number("cy", h / 2)
        d = {k: f.number(k, 0.0) for k in _DISTORTION_KEYS}
        params: tuple[float, ...]
        if _fisheye(f):
            model, params = "OPENCV_FISHEYE", (fx, fy, cx, cy, d["k1"], d["k2"], d["k3"], d["k4"])
        elif d["k4"] != 0:
            unreconstructed.append(Unreconstructed(name, "k4 of a perspective camera "
                                                   "(nerfstudio's r^8 radial term) has no exact "
                                                   "COLMAP model"))
            continue
        elif d["k3"] != 0:
            k3_used = True
            model, params = "FULL_OPENCV", (fx, fy, cx, cy, d["k1"], d["k2"], d["p1"], d["p2"],
                                            d["k3"], 0.0, 0.0, 0.0)
        elif any(d[k] != 0 for k in ("k1", "k2", "p1", "p2")):
            model, params = "OPENCV", (fx, fy, cx, cy, d["k1"], d["k2"], d["p1"], d["p2"])
        else:
            model, params = "PINHOLE", (fx, fy, cx, cy)
        if fx <= 0 or fy <= 0:
            raise InputError(found, f"frames[{i}]: expected a positive focal length, found "
                             f"fl_x {fx:g}, fl_y {fy:g}")
        intrinsics.append((model, w, h, params))
        c2w.append(matrix)
        names.append(name)
    n = len(names)
    if n == 0:
        first = (f": {unreconstructed[0].name}: {unreconstructed[0].reason}"
                 if unreconstructed else "")
        raise InputError(found, "no camera: " + (
            f"none of the {counted(len(frames), 'frame')} has a camera lcfact converts{first}"
            if frames else "frames is empty"))
    exact, cam_from_world = _poses(np.array(c2w).reshape(n, 3, 4), notes)
    ids = {key: j + 1 for j, key in enumerate(dict.fromkeys(intrinsics))}
    models = tuple(CameraModel(m, w, h, params, ids[(m, w, h, params)])
                   for m, w, h, params in intrinsics)
    k = np.array([_k(cm) for cm in models]).reshape(n, 3, 3)
    if sizes_from_images:
        notes.append(f"image sizes of {counted(sizes_from_images, 'frame')} read from the images' "
                     "headers (the file has no w, h)")
    if k3_used and variant == "instant-ngp":
        notes.append("k3 taken as OpenCV's (nerfstudio's reading); instant-ngp's OpenCV lens "
                     "ignores it")
    if any("rolling_shutter" in fr for fr in frames if isinstance(fr, dict)) or \
            "rolling_shutter" in doc:
        notes.append("rolling_shutter ignored (a global-shutter camera per frame)")
    return Scene(
        cameras=k @ exact,
        names=tuple(names),
        format=FORMAT,
        path=str(path),
        camera_models=models,
        cam_from_world=cam_from_world,
        source=ConvertedSource(path=found, variant=variant,
                               unreconstructed=tuple(unreconstructed), notes=tuple(notes)),
    )


def _name(f: _Frame) -> str:
    if "file_path" not in f.frame:
        return f"frame {f.i}"
    name = f.frame["file_path"]
    if not isinstance(name, str):
        raise InputError(f.path, f"frames[{f.i}].file_path: expected a path, found "
                         f"{_found(name)}")
    name = name.replace("\\", "/")
    while name.startswith("./"):
        name = name[2:]
    return name or f"frame {f.i}"


def _matrix(f: _Frame) -> F64:
    """The frame's camera-to-world 3x4 ([R | C], OpenGL camera axes)."""
    key = "transform_matrix"
    if key not in f.frame:
        raise InputError(f.path, f"missing key frames[{f.i}].{key}")
    value = f.frame[key]
    where = f"frames[{f.i}].{key}"
    rows = value if isinstance(value, list) else None
    if (rows is None or len(rows) not in (3, 4)
            or any(not isinstance(r, list) or len(r) != 4 for r in rows)):
        raise InputError(f.path, f"{where}: expected a 4x4 (or 3x4) matrix, found "
                         f"{_shape(value)}")
    if any(isinstance(x, bool) or not isinstance(x, (int, float)) for r in rows for x in r):
        raise InputError(f.path, f"{where}: expected numbers, found {_found(value)}")
    m = np.array(rows, dtype=np.float64)
    if not np.isfinite(m).all():
        raise InputError(f.path, f"{where}: expected finite numbers, found {_found(value)}")
    if len(m) == 4 and not np.array_equal(m[3], [0.0, 0.0, 0.0, 1.0]):
        raise InputError(f.path, f"{where}: expected the last row 0 0 0 1, found "
                         f"{' '.join(f'{x:g}' for x in m[3])}")
    det = float(np.linalg.det(m[:3, :3]))
    if not det > 0:
        raise InputError(f.path, f"{where}: the rotation block is "
                         f"{'a reflection' if det < 0 else 'singular'} (determinant {det:.6g})")
    return m[:3]


def _shape(value: Any) -> str:
    """A nested list's shape as ``3x3``, or the value itself when it has none."""
    if not isinstance(value, list):
        return _found(value)
    lengths = sorted({len(r) if isinstance(r, list) else 0 for r in value})
    if lengths and lengths[0] > 0 and len(lengths) == 1:
        return f"{len(value)}x{lengths[0]}"
    return f"{len(value)} rows" if value else "an empty list"


def _refusal(f: _Frame) -> str | None:
    for key, reason in _UNSUPPORTED_LENSES.items():
        if f.has(key) and (key == "ftheta_p0" or f.raw(key) is True):
            return reason
    if f.has("camera_model"):
        model = f.raw("camera_model")
        if not isinstance(model, str) or model not in _NERFSTUDIO_MODELS:
            return f"camera_model {_found(model)}: no exact COLMAP pinhole model"
    return None


def _fisheye(f: _Frame) -> bool:
    if f.has("camera_model"):
        return _NERFSTUDIO_MODELS[f.raw("camera_model")] == "fisheye"
    return f.has("is_fisheye") and bool(f.raw("is_fisheye"))


def _size(f: _Frame) -> tuple[int, int, bool]:
    """(w, h, whether they came from the image's header)."""
    if f.has("w") and f.has("h"):
        w, h = f.number("w"), f.number("h")
        for key, v in (("w", w), ("h", h)):
            if v != int(v) or v <= 0:
                raise InputError(f.path, f"{f.where(key)}: expected a whole number of pixels "
                                 f"> 0, found {v:g}")
        return int(w), int(h), False
    image = _image_path(f.path, f.frame)
    size = image_size(image) if image is not None else None
    if size is None:
        missing = " and ".join(k for k in ("w", "h") if not f.has(k))
        what = ("the frame has no file_path" if image is None
                else f"{image} does not exist" if not image.exists()
                else f"{image} has no readable PNG or JPEG header")
        raise InputError(f.path, f"frames[{f.i}]: no image size: {missing} not given and "
                         f"{what}")
    return size[0], size[1], True


def _focal(f: _Frame, w: int, h: int) -> tuple[float, float]:
    """instant-ngp's ``read_focal_length``: the frame's own keys if it has any, else the
    file's; per axis ``{axis}_fov`` (degrees), ``fl_{axis}``, ``camera_angle_{axis}``."""
    keys = ("x_fov", "fl_x", "camera_angle_x", "y_fov", "fl_y", "camera_angle_y")
    source = f.frame if any(k in f.frame for k in keys) else f.doc

    def axis(a: str, size: int) -> float | None:
        for key, kind in ((f"{a}_fov", "deg"), (f"fl_{a}", "px"), (f"camera_angle_{a}", "rad")):
            if key in source:
                sub = _Frame(f.path, {}, source, f.i) if source is f.frame else \
                    _Frame(f.path, source, {}, f.i)
                v = sub.number(key)
                if kind == "px":
                    return v
                angle = math.radians(v) if kind == "deg" else v
                if not 0 < angle < math.pi:
                    raise InputError(f.path, f"{sub.where(key)}: expected a field of view in "
                                     f"(0, {'180' if kind == 'deg' else 'pi'}), found {v:g}")
                return 0.5 * size / math.tan(0.5 * angle)
        return None

    fx, fy = axis("x", w), axis("y", h)
    if fx is None and fy is None:
        raise InputError(f.path, f"frames[{f.i}]: no focal length: expected fl_x, "
                         "camera_angle_x or x_fov (or their y counterparts)")
    if fx is None or fy is None:
        both = fx if fx is not None else fy
        assert both is not None
        return both, both
    return fx, fy


def _poses(c2w: F64, notes: list[str]) -> tuple[F64, F64]:
    """World-to-camera matrices (OpenCV axes) of OpenGL camera-to-world matrices.

    Parameters
    ----------
    c2w : ndarray, shape (N, 3, 4)
        ``[A | C]``: the camera's axes (x right, y up, z backwards) and centre in the world.

    Returns
    -------
    exact : ndarray, shape (N, 3, 4)
        ``s B^-1 [I | -C]`` with ``B = A diag(1, -1, -1)`` and ``s = det(B)^(1/3)``: the file's
        projection exactly, its scale divided out.
    cam_from_world : ndarray, shape (N, 3, 4)
        ``[R | -R C]`` with R the rotation nearest ``B^T / s`` (what a COLMAP model stores);
        equal to ``exact`` where B is a scaled rotation.
    """
    n = len(c2w)
    if not n:
        return np.zeros((0, 3, 4)), np.zeros((0, 3, 4))
    b = c2w[:, :, :3] @ _FLIP_YZ  # columns: the OpenCV camera's axes in the world
    center = c2w[:, :, 3:]
    scale = np.cbrt(np.linalg.det(b))  # > 0: reflections and singular blocks were refused
    u, _, vt = np.linalg.svd(b)
    r_c2w = u @ vt
    dev = np.abs(b / scale[:, None, None] - r_c2w).max(axis=(1, 2))
    if np.abs(scale - 1).max() > 1e-6:
        notes.append(f"rotation blocks carry a scale ({scale.min():.9g} to {scale.max():.9g}): "
                     "divided out; the cameras are exact up to that scale")
    if dev.max() > 1e-6:
        notes.append(f"rotation blocks are not scaled rotations (off by up to {dev.max():.2g}): "
                     "the COLMAP pose uses the nearest rotation")
    m = np.linalg.inv(b) * scale[:, None, None]
    r = r_c2w.transpose(0, 2, 1)
    exact = np.concatenate([m, -(m @ center)], axis=2)
    return exact, np.concatenate([r, -(r @ center)], axis=2)


def _k(cm: CameraModel) -> F64:
    fx, fy, cx, cy = cm.params[:4]
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
