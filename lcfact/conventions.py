"""Every convention lcfact fixes, written once; the JSON headers and the README echo these."""

from __future__ import annotations

from enum import Enum

VERSION = "0.1.0"
"""lcfact's version, written into every JSON document and model marker it writes."""

INPUT_FORMATS = ("colmap", "vgg", "bundler", "nvm", "openmvg", "transforms", "camlist", "factors")
"""The input formats lcfact reads (``--format``)."""

FACTORS_SCHEMA = "lcfact.factors/2"
"""``lcfact factorize``'s JSON (read back by the ``factors`` reader)."""
FACTORS_SCHEMAS = ("lcfact.factors/1", FACTORS_SCHEMA)
"""The factors documents the ``factors`` reader accepts: ``/1`` (``cameras[]`` with
``type``) and ``/2`` (``images[]`` with ``class``)."""
TRIANGULATION_SCHEMA = "lcfact.triangulation/2"
"""``lcfact triangulate``'s JSON report."""
FILTER_SCHEMA = "lcfact.filter/2"
"""``lcfact filter``'s JSON report."""
INFO_SCHEMA = "lcfact.info/2"
"""``lcfact info``'s JSON of one model."""
MODELS_INFO_SCHEMA = "lcfact.info-models/2"
"""``lcfact info``'s JSON of a folder holding several COLMAP models: ``models`` holds
one ``lcfact.info/2`` document per model (or ``{input, error}`` for one that cannot be read)."""
MODEL_SCHEMA = "lcfact.model/1"
"""The marker file in every COLMAP model folder lcfact writes."""


class Mirror(str, Enum):
    """Mirror plane of the reflection factor: the bisector ``pi + xoy`` or ``pi - xoy``."""

    PLUS = "plus"
    MINUS = "minus"


class FSign(str, Enum):
    """Sign of the oriented focal length of pinhole cameras (the paper's default: negative)."""

    NEGATIVE = "negative"
    POSITIVE = "positive"


NORMALIZATION = "n_z >= 0 (tie-break n_y > 0, then n_x > 0); theta = 0 when r = 0"
ANGLE_UNIT = "radians"

PIXEL_ORIGIN = {
    "colmap": (
        "COLMAP: (0, 0) is the top-left corner of the top-left pixel; pixel centres at "
        "integer + 0.5"
    ),
    "vgg": "VGG: coordinates as stored in the .corners files (the P matrices map to them)",
    "bundler": (
        "COLMAP's, converted on reading from Bundler's (origin at the image centre, COLMAP's "
        "(w/2, h/2); y up)"
    ),
    "nvm": (
        "COLMAP's, converted on reading from VisualSfM's (origin at the image centre, COLMAP's "
        "(w/2, h/2); y down); keypoints undistorted by VisualSfM's measurement-side radial term"
    ),
    "openmvg": (
        "COLMAP's, converted on reading from OpenMVG's (pixel centres at integers: x + 0.5, "
        "y + 0.5)"
    ),
    "transforms": (
        "COLMAP's, as written (colmap2nerf copies COLMAP's principal point; instant-ngp and "
        "nerfstudio cast rays through pixel centres at integer + 0.5)"
    ),
    "camlist": "as defined by the matrices; lcfact never shifts coordinates",
    "factors": "as recorded in the factors file's own input",
}
"""Pixel coordinate frame of each input format. lcfact never shifts the coordinates of the
formats it reads natively (COLMAP, VGG, camera lists); the converted formats are brought to
COLMAP's frame on reading, as docs/conventions.md states for each."""

PERMUTATIONS = "0: I, 1: swap rows 2,3, 2: swap rows 1,3 (pivot = argmax |l_k|)"
