"""COLMAP's sparse-model format, described once: file names, ids and binary record layouts.

Used by the exact parser (:mod:`.parse`), the streaming reader (:mod:`.stream`), the writers
(:mod:`.write`) and, through offsets passed as arguments, the compiled record walk
(:mod:`lcfact.kernels.numba_colmap_records`). Layouts follow COLMAP's
``src/colmap/scene/reconstruction_io.cc`` (little-endian, packed).
"""

from __future__ import annotations

import struct

import numpy as np

PARTS = ("cameras", "images", "points3D")
"""The files every model has (``.bin`` or ``.txt``)."""
EXTRA_PARTS = ("rigs", "frames")
"""The files COLMAP >= 3.12 adds; kept verbatim (or converted) when a model is written."""
MODEL_FILES = frozenset(f"{part}{ext}" for part in PARTS + EXTRA_PARTS
                        for ext in (".bin", ".txt"))

INVALID_ID = 2**64 - 1
"""``kInvalidPoint3DId``: a keypoint that observes no 3D point."""
INVALID_ID_U64 = np.uint64(INVALID_ID)
MAX_ID32 = 2**32 - 1
"""Camera, image and keypoint-index fields are 32-bit."""

CAMERA_HEADER = struct.Struct("<IiQQ")
"""cameras.bin record head: camera id, model id, width, height; the parameters (f8) follow."""
IMAGE_HEADER = struct.Struct("<I7dI")
"""images.bin record head: image id, qvec (w x y z), tvec, camera id; then the NUL-terminated
name, the keypoint count (u64) and the keypoints."""
KEYPOINT = np.dtype([("x", "<f8"), ("y", "<f8"), ("id", "<u8")])
"""One keypoint of images.bin: pixel x, y and the 3D point it observes (or INVALID_ID)."""
POINT_RECORD = np.dtype([("id", "<u8"), ("xyz", "<f8", 3), ("rgb", "u1", 3),
                         ("error", "<f8"), ("length", "<u8")])
"""points3D.bin record head; ``length`` track elements follow it."""
TRACK_ELEMENT = np.dtype([("image", "<u4"), ("idx", "<u4")])
"""One track element: image id and keypoint index."""


def _offset(name: str) -> int:
    fields = POINT_RECORD.fields
    assert fields is not None  # a structured dtype
    return int(fields[name][1])


POINT_HEADER = POINT_RECORD.itemsize
POINT_XYZ, POINT_RGB, POINT_ERROR, POINT_LENGTH = (
    _offset(name) for name in ("xyz", "rgb", "error", "length"))
"""Byte offsets in a point3D record (its head is 51 bytes: xyz at 8, rgb 32, error 35,
track length 43)."""
