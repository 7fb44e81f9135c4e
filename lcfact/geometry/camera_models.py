"""COLMAP camera models through pycolmap: the only module that imports pycolmap.

Models are identified by COLMAP's numeric id or name. Intrinsics of the linear camera
``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` come from each model's focal-length and
principal-point parameters; distortion is applied or removed through pycolmap's own
vectorized ``img_from_cam`` / ``cam_from_img``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from typing import TYPE_CHECKING

import numpy as np

from lcfact.types import F64
from lcfact.scene import CameraModel

if TYPE_CHECKING:
    import pycolmap


@dataclass(frozen=True)
class ModelInfo:
    """What lcfact needs to know of a COLMAP camera model."""

    model_id: int
    name: str
    num_params: int
    focal_idxs: tuple[int, ...]
    pp_idxs: tuple[int, ...]
    linear: bool
    """True for SIMPLE_PINHOLE and PINHOLE: K alone is the whole model."""


KNOWN = (
    ModelInfo(0, "SIMPLE_PINHOLE", 3, (0,), (1, 2), True),
    ModelInfo(1, "PINHOLE", 4, (0, 1), (2, 3), True),
    ModelInfo(2, "SIMPLE_RADIAL", 4, (0,), (1, 2), False),
    ModelInfo(3, "RADIAL", 5, (0,), (1, 2), False),
    ModelInfo(4, "OPENCV", 8, (0, 1), (2, 3), False),
    ModelInfo(5, "OPENCV_FISHEYE", 8, (0, 1), (2, 3), False),
    ModelInfo(6, "FULL_OPENCV", 12, (0, 1), (2, 3), False),
    ModelInfo(7, "FOV", 5, (0, 1), (2, 3), False),
    ModelInfo(8, "SIMPLE_RADIAL_FISHEYE", 4, (0,), (1, 2), False),
    ModelInfo(9, "RADIAL_FISHEYE", 5, (0,), (1, 2), False),
    ModelInfo(10, "THIN_PRISM_FISHEYE", 12, (0, 1), (2, 3), False),
)
"""COLMAP's long-standing models, so reading a model needs no pycolmap import (~60 MB and
0.1 s); the tests check each against pycolmap. Newer ones come from pycolmap itself."""
_KNOWN_BY_ID = {m.model_id: m for m in KNOWN}
_KNOWN_BY_NAME = {m.name: m for m in KNOWN}


@cache
def _table() -> dict[int, ModelInfo]:
    """Every model pycolmap knows, by id (asked of pycolmap)."""
    import pycolmap

    out: dict[int, ModelInfo] = {}
    model_id = 0
    while True:
        try:
            cam = pycolmap.Camera.create_from_model_id(1, pycolmap.CameraModelId(model_id),
                                                       1.0, 2, 2)
        except Exception:  # pycolmap raises a plain error past the last model id
            break
        name = cam.model.name
        out[model_id] = ModelInfo(
            model_id=model_id,
            name=name,
            num_params=len(cam.params),
            focal_idxs=tuple(cam.focal_length_idxs()),
            pp_idxs=tuple(cam.principal_point_idxs()),
            linear=name in ("SIMPLE_PINHOLE", "PINHOLE"),
        )
        model_id += 1
    return out


def model_by_id(model_id: int) -> ModelInfo | None:
    """The model with COLMAP id ``model_id``, or None if pycolmap does not know it."""
    return _KNOWN_BY_ID.get(model_id) or _table().get(model_id)


def model_by_name(name: str) -> ModelInfo | None:
    """The model called ``name`` (e.g. ``"OPENCV"``), or None."""
    if name in _KNOWN_BY_NAME:
        return _KNOWN_BY_NAME[name]
    for info in _table().values():
        if info.name == name:
            return info
    return None


def model_names() -> tuple[str, ...]:
    """Every model name pycolmap knows, by id."""
    return tuple(i.name for i in _table().values())


def intrinsics(info: ModelInfo, params: F64) -> F64 | None:
    """K (3x3) of the linear camera of a model, or None if it has no focal length.

    Parameters
    ----------
    info : ModelInfo
    params : ndarray, shape (info.num_params,)
    """
    if not info.focal_idxs or len(info.pp_idxs) != 2:
        return None
    fx = params[info.focal_idxs[0]]
    fy = params[info.focal_idxs[-1]]
    cx, cy = params[info.pp_idxs[0]], params[info.pp_idxs[1]]
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def _camera(cm: CameraModel) -> pycolmap.Camera:
    import pycolmap

    info = model_by_name(cm.model)
    if info is None:  # readers only build CameraModel for known models
        raise ValueError(f"unknown camera model {cm.model!r}")
    cam = pycolmap.Camera.create_from_model_id(
        cm.camera_id, pycolmap.CameraModelId(info.model_id), 1.0, cm.width, cm.height
    )
    cam.params = [float(x) for x in cm.params]
    return cam


def undistort(cm: CameraModel, xy: F64) -> F64:
    """Observed pixels -> pixels of the model's linear camera K (distortion removed).

    Parameters
    ----------
    cm : CameraModel
    xy : ndarray, shape (M, 2)

    Returns
    -------
    ndarray, shape (M, 2)
        NaN rows where the model cannot be inverted at that pixel.
    """
    info = model_by_name(cm.model)
    if info is not None and info.linear:
        return np.asarray(xy, dtype=np.float64).copy()
    k = intrinsics(info, np.asarray(cm.params)) if info else None
    if k is None:
        raise ValueError(f"camera model {cm.model} has no linear camera")
    norm = np.asarray(_camera(cm).cam_from_img(np.ascontiguousarray(xy, dtype=np.float64)))
    return norm @ k[:2, :2].T + k[:2, 2]


def project(cm: CameraModel, xyz_in_cam: F64) -> F64:
    """Points in the camera frame -> observed pixels through the full model.

    Parameters
    ----------
    cm : CameraModel
    xyz_in_cam : ndarray, shape (M, 3)

    Returns
    -------
    ndarray, shape (M, 2)
        NaN rows for points the model cannot project (e.g. behind the camera).
    """
    cam = _camera(cm)
    pts = np.ascontiguousarray(xyz_in_cam, dtype=np.float64)
    # no cheirality check: points behind the camera get a number, flagged by the caller
    out = np.asarray(cam.img_from_cam(pts, check_cheirality=False), dtype=np.float64)
    return out
