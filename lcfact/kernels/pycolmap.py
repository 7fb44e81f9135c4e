"""COLMAP camera models through pycolmap's own C++ (``img_from_cam`` / ``cam_from_img``):
the kernel for every model the compiled kernels do not write out, and the only module that
imports pycolmap."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from lcfact.geometry.camera_models import intrinsics, model_by_name
from lcfact.scene import CameraModel
from lcfact.types import F64

if TYPE_CHECKING:
    import pycolmap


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
