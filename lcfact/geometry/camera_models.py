"""COLMAP's camera models: the table of models, their linear cameras K, and their
parameters packed for the projections written out with analytic Jacobians.

Models are identified by COLMAP's numeric id or name. Intrinsics of the linear camera
``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` come from each model's focal-length and
principal-point parameters. Distortion is applied or removed by the kernels: the packed
models' formulas (:func:`lcfact.geometry.refine.project_packed` and its compiled twin
:mod:`lcfact.kernels.numba_camera_models`), or pycolmap's own ``img_from_cam`` /
``cam_from_img`` on the numpy paths (:mod:`lcfact.kernels.pycolmap`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from lcfact.scene import Scene
from lcfact.types import F64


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
    ModelInfo(11, "RAD_TAN_THIN_PRISM_FISHEYE", 16, (0, 1), (2, 3), False),
    ModelInfo(12, "SIMPLE_DIVISION", 4, (0,), (1, 2), False),
    ModelInfo(13, "DIVISION", 5, (0, 1), (2, 3), False),
    ModelInfo(14, "SIMPLE_FISHEYE", 3, (0,), (1, 2), False),
    ModelInfo(15, "FISHEYE", 4, (0, 1), (2, 3), False),
    ModelInfo(16, "EUCM", 6, (0, 1), (2, 3), False),
    ModelInfo(17, "EQUIRECTANGULAR", 2, (), (), False),
)
"""COLMAP's camera models by id, as pycolmap 4.2 has them, so that reading a model needs no
pycolmap import (~60 MB and 0.1 s); the tests check the table against the installed
pycolmap."""
_KNOWN_BY_ID = {m.model_id: m for m in KNOWN}
_KNOWN_BY_NAME = {m.name: m for m in KNOWN}


def model_by_id(model_id: int) -> ModelInfo | None:
    """The model with COLMAP id ``model_id``, or None if COLMAP has none."""
    return _KNOWN_BY_ID.get(model_id)


def model_by_name(name: str) -> ModelInfo | None:
    """The model called ``name`` (e.g. ``"OPENCV"``), or None."""
    return _KNOWN_BY_NAME.get(name)


def model_names() -> tuple[str, ...]:
    """Every model name, by id."""
    return tuple(i.name for i in KNOWN)


def intrinsics(info: ModelInfo, params: F64) -> F64 | None:
    """K (3x3) of the linear camera of a model, or None if it has no focal length.

    Parameters
    ----------
    info : ModelInfo
    params : ndarray, shape (info.num_params,)
    """
    columns = linear_columns(info)
    if columns is None:
        return None
    fx, fy, cx, cy = (params[i] for i in columns)
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def linear_columns(info: ModelInfo) -> tuple[int, int, int, int] | None:
    """Which of a model's parameters are its linear camera's ``fx fy cx cy`` (one focal
    length serves as both), or None if it has no focal length."""
    if not info.focal_idxs or len(info.pp_idxs) != 2:
        return None
    return info.focal_idxs[0], info.focal_idxs[-1], info.pp_idxs[0], info.pp_idxs[1]


LINEAR, PINHOLE, RADIAL, OPENCV, FISHEYE, FULL_OPENCV = 0, 1, 2, 3, 4, 5
FOV, FISHEYE624, DIVISION, EUCM = 6, 7, 8, 9
"""Codes of the projections the compiled kernels write out: a linear camera ``x ~ P X``
(VGG, camera lists), K alone, K with radial k1 (k2), K with OpenCV's k1 k2 p1 p2, the
fisheye (equidistant) k1..k4 of OPENCV_FISHEYE with THIN_PRISM_FISHEYE's tangential and
thin-prism terms, FULL_OPENCV's rational radial term, FOV's arctangent, the equidistant
fisheye k0..k5 with tangential and thin-prism terms after them of RAD_TAN_THIN_PRISM_FISHEYE
(Aria's Fisheye624), Fitzgibbon's one-parameter division model, and the enhanced unified
camera model."""
PACKED = {"SIMPLE_PINHOLE": PINHOLE, "PINHOLE": PINHOLE, "SIMPLE_RADIAL": RADIAL,
          "RADIAL": RADIAL, "OPENCV": OPENCV, "OPENCV_FISHEYE": FISHEYE,
          "FULL_OPENCV": FULL_OPENCV, "SIMPLE_RADIAL_FISHEYE": FISHEYE,
          "RADIAL_FISHEYE": FISHEYE, "SIMPLE_FISHEYE": FISHEYE, "FISHEYE": FISHEYE,
          "THIN_PRISM_FISHEYE": FISHEYE, "FOV": FOV, "RAD_TAN_THIN_PRISM_FISHEYE": FISHEYE624,
          "SIMPLE_DIVISION": DIVISION, "DIVISION": DIVISION, "EUCM": EUCM}
"""The COLMAP models each code writes out. The fisheye models are THIN_PRISM_FISHEYE's
projection with some of its coefficients zero (OPENCV_FISHEYE: p1 p2 sx1 sy1;
SIMPLE_RADIAL_FISHEYE: all but k1; RADIAL_FISHEYE: all but k1 k2; SIMPLE_FISHEYE and
FISHEYE: all), which pycolmap's projection confirms to 1e-13 px; SIMPLE_DIVISION is DIVISION
with fx = fy. Every COLMAP model with a focal length is here; EQUIRECTANGULAR has no linear
camera."""


class Packed(NamedTuple):
    """Every view's camera model as arrays, for the compiled kernels.

    Attributes
    ----------
    code : ndarray of int, shape (V,)
        :data:`LINEAR`, :data:`PINHOLE`, :data:`RADIAL`, :data:`OPENCV`, :data:`FISHEYE`,
        :data:`FULL_OPENCV`, :data:`FOV`, :data:`FISHEYE624`, :data:`DIVISION` or
        :data:`EUCM`.
    intrinsics : ndarray, shape (V, 16)
        ``fx fy cx cy`` then the model's own parameters in COLMAP's order: ``k1 k2 p1 p2
        k3 k4 k5 k6`` (FULL_OPENCV and the models with fewer of them), ``k1 k2 p1 p2 k3 k4
        sx1 sy1`` (THIN_PRISM_FISHEYE; OPENCV_FISHEYE's ``k1 k2 k3 k4`` go to columns 4, 5,
        8, 9), ``omega`` (FOV), ``k0 k1 k2 k3 k4 k5 p0 p1 s0 s1 s2 s3``
        (RAD_TAN_THIN_PRISM_FISHEYE), ``k`` (DIVISION), ``alpha beta`` (EUCM); zeros where
        a model has fewer.
    transform : ndarray, shape (V, 12)
        The 3x4 matrix row-major: ``[R | t]`` for COLMAP views, P for linear ones.
    """

    code: NDArray[np.int64]
    intrinsics: F64
    transform: F64


def pack(scene: Scene) -> Packed | None:
    """The scene's views as :class:`Packed` arrays, or None if some view's camera model is
    not among :data:`PACKED`."""
    n = len(scene.cameras)
    if scene.camera_models is None or scene.cam_from_world is None:
        return Packed(np.zeros(n, dtype=np.int64), np.zeros((n, 16)),
                      scene.cameras.reshape(n, 12))
    code = np.zeros(n, dtype=np.int64)
    intr = np.zeros((n, 16))
    for v, cm in enumerate(scene.camera_models):
        if cm.model not in PACKED:
            return None
        code[v] = PACKED[cm.model]
        p = cm.params
        info = _KNOWN_BY_NAME[cm.model]
        if len(info.focal_idxs) == 1:  # f cx cy extra... -> f f cx cy extra...
            intr[v, :len(p) + 1] = p[0], *p
        elif cm.model == "OPENCV_FISHEYE":  # k3 k4 in THIN_PRISM_FISHEYE's columns
            intr[v, :6], intr[v, 8:10] = p[:6], p[6:]
        else:
            intr[v, :len(p)] = p
    return Packed(code, intr, scene.cam_from_world.reshape(n, 12))
