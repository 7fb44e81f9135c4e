"""What a scene read from a format other than COLMAP keeps, to be reported and written as a
COLMAP model (Bundler, VisualSfM NVM, OpenMVG, ``transforms.json``).

Every such reader converts on reading: pixel coordinates to COLMAP's frame (origin at the
top-left corner of the top-left pixel, y down), poses to COLMAP's ``cam_from_world`` with the
camera looking down +z, and each camera to the COLMAP camera model that is exact for it. So
the scene's cameras, observations and camera models mean what they mean for a COLMAP input,
and a COLMAP model is written from the scene alone (:func:`lcfact.io.colmap.convert.
model_from_scene`). The conventions of each format are in ``docs/conventions.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from lcfact.scene import Source


@dataclass(frozen=True)
class Unreconstructed:
    """An image the file names but does not reconstruct, and why."""

    name: str
    reason: str


@dataclass(frozen=True)
class ConvertedSource(Source):
    """``Scene.source`` of a scene converted from another format.

    Attributes
    ----------
    path : Path
        The file read.
    variant : str
        The format's version or variant, e.g. ``"v0.3"``, ``"NVM_V3"``, ``"instant-ngp"``.
    point_rgb : ndarray of uint8, shape (T, 3)
        Colour of each point (zeros where the file has none).
    unreconstructed : tuple of Unreconstructed
        Images named by the file without a usable camera or pose, in file order.
    notes : tuple of str
        What the conversion did that a user must know (e.g. keypoints stored undistorted,
        image sizes derived from the keypoints).
    """

    variant: str
    point_rgb: NDArray[np.uint8] = field(default_factory=lambda: np.zeros((0, 3), np.uint8))
    unreconstructed: tuple[Unreconstructed, ...] = ()
    notes: tuple[str, ...] = ()
