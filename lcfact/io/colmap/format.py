"""COLMAP's sparse-model format, described once: file names, ids and binary record layouts.

Used by the exact parser (:mod:`.parse`), the streaming reader (:mod:`.stream`), the writers
(:mod:`.write`) and, through offsets passed as arguments, the compiled record walk
(:mod:`lcfact.kernels.numba_colmap_records`). Layouts follow COLMAP's
``src/colmap/scene/reconstruction_io.cc`` (little-endian, packed).
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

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
MAX_IMAGE_SIDE = 2**31 - 1
"""The largest plausible width or height of a camera (COLMAP keeps them as int)."""


def camera_record(num_params: int) -> np.dtype:
    """A whole cameras.bin record of a model with ``num_params`` parameters, as a numpy dtype
    (:data:`CAMERA_HEADER`'s fields, then the parameters)."""
    return np.dtype([("id", "<u4"), ("model", "<i4"), ("width", "<u8"), ("height", "<u8"),
                     ("params", "<f8", (num_params,))])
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

BYTES_PER_OBSERVATION = {".bin": 20, ".txt": 25}
"""About how many bytes of a points3D file each observation takes (a track element, and its
share of the point's head; 18-21 in binary and 23-29 in text on the benchmark corpus and the
fixtures, tracks of 3-7 observations): the size of the work before the file is read."""


SENSOR_NAMES = {-1: "INVALID", 0: "CAMERA", 1: "IMU"}
"""Sensor types of rigs and frames, as the text files name them."""
SENSOR_IDS = {v: k for k, v in SENSOR_NAMES.items()}


def rig_frame_fields(part: str, tokens: list[str]) -> int | None:
    """How many tokens a rigs.txt or frames.txt line with these leading tokens must have
    (None where its leading counts are not integers)."""
    try:
        if part == "frames":
            return 10 + 3 * int(tokens[9]) if len(tokens) >= 10 else 10
        num = int(tokens[1]) if len(tokens) >= 2 else 0
    except ValueError:
        return None
    if part != "rigs":
        raise ValueError(part)
    n, k = 2 + (2 if num > 0 else 0), 4
    for _ in range(max(0, num - 1)):
        if len(tokens) < k + 3:
            return k + 3
        n += 3 + (7 if tokens[k + 2] == "1" else 0)
        k += 3 + (7 if tokens[k + 2] == "1" else 0)
    return n


class CutShort(Exception):  # noqa: N818 - carries where a rigs/frames file ends
    """A binary rigs or frames file ends inside its header (``record`` None) or inside
    record ``record`` (0-based) of the ``count`` its header counts: at byte ``at``, ``need``
    bytes were expected and ``left`` remain."""

    def __init__(self, record: int | None, count: int, at: int, need: int, left: int) -> None:
        super().__init__(record, count, at, need, left)
        self.record, self.count, self.at, self.need, self.left = record, count, at, need, left


class _Records:
    """Unpacks a binary rigs/frames file, knowing which record it is in (for CutShort)."""

    def __init__(self, data: bytes) -> None:
        self.data, self.pos, self.record, self.count = data, 0, None, 0
        self.count = int(self.take("<Q")[0])
        self.record = 0

    def take(self, fmt: str) -> tuple[Any, ...]:
        size = struct.calcsize(fmt)
        if self.pos + size > len(self.data):
            raise CutShort(self.record, self.count, self.pos, size, len(self.data) - self.pos)
        out = struct.unpack_from(fmt, self.data, self.pos)
        self.pos += size
        return out

    def rows(self, record: Callable[[_Records], list[str]]) -> tuple[list[list[str]], int]:
        """Every record the header counts, each read by ``record``, and the bytes read."""
        out = []
        for k in range(self.count):
            self.record = k
            out.append(record(self))
        return out, self.pos


def rigs_from_bin(data: bytes) -> tuple[list[list[str]], int]:
    """rigs.bin -> rows of text tokens (COLMAP's rigs.txt layout), and the bytes read.

    Raises :class:`CutShort` where the file ends inside its header or a record."""
    return _Records(data).rows(_rig)


def _rig(f: _Records) -> list[str]:
    rig_id, num = f.take("<II")
    row = [str(rig_id), str(num)]
    if num > 0:
        t, sid = f.take("<iI")
        row += [SENSOR_NAMES.get(t, str(t)), str(sid)]
    for _ in range(max(0, num - 1)):
        t, sid, has = f.take("<iIB")
        row += [SENSOR_NAMES.get(t, str(t)), str(sid), str(has)]
        if has:
            row += [repr(float(v)) for v in f.take("<7d")]
    return row


def frames_from_bin(data: bytes) -> tuple[list[list[str]], int]:
    """frames.bin -> rows of text tokens (COLMAP's frames.txt layout), and the bytes read.

    Raises :class:`CutShort` where the file ends inside its header or a record."""
    return _Records(data).rows(_frame)


def _frame(f: _Records) -> list[str]:
    frame_id, rig_id = f.take("<II")
    pose = f.take("<7d")
    (num,) = f.take("<I")
    row = [str(frame_id), str(rig_id), *(repr(float(v)) for v in pose), str(num)]
    for _ in range(num):
        t, sid, did = f.take("<iIQ")
        row += [SENSOR_NAMES.get(t, str(t)), str(sid), str(did)]
    return row
