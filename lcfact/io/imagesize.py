"""An image's size in pixels: from its file header (PNG or JPEG, with the standard library
only), or derived from its keypoints where the file is not there.

The size is the one stored in the file (the pixel grid COLMAP, instant-ngp and nerfstudio
load); an EXIF orientation tag is not applied, as none of them applies it.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from lcfact.types import F64, I64

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
"""JPEG start-of-frame markers (baseline, progressive, lossless, ...); C4 (DHT), C8 (JPG) and
CC (DAC) share the range but are not frames."""
_HEADER_LIMIT = 1 << 20
"""JPEG frame headers sit after the APP segments (EXIF thumbnails can be tens of KiB)."""


def image_size(path: str | Path) -> tuple[int, int] | None:
    """(width, height) of a PNG or JPEG file, or None if the file is missing, unreadable or
    neither (never raises for such a file).

    Parameters
    ----------
    path : str or Path
    """
    try:
        with open(path, "rb") as f:
            head = f.read(_HEADER_LIMIT)
    except OSError:
        return None
    if head.startswith(_PNG_SIGNATURE):
        return _png(head)
    if head.startswith(b"\xff\xd8"):
        return _jpeg(head)
    return None


def _png(head: bytes) -> tuple[int, int] | None:
    # the IHDR chunk comes first: length (4), "IHDR", width (4), height (4), big-endian
    if len(head) < 24 or head[12:16] != b"IHDR":
        return None
    w, h = struct.unpack(">II", head[16:24])
    return (w, h) if w > 0 and h > 0 else None


def _jpeg(head: bytes) -> tuple[int, int] | None:
    i = 2
    while i + 4 <= len(head):
        if head[i] != 0xFF:
            return None
        marker = head[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0x01, *range(0xD0, 0xD8)):  # TEM, RSTn: no length
            i += 2
            continue
        (length,) = struct.unpack(">H", head[i + 2:i + 4])
        if marker in _JPEG_SOF:
            if i + 9 > len(head):
                return None
            h, w = struct.unpack(">HH", head[i + 5:i + 9])
            return (w, h) if w > 0 and h > 0 else None
        if marker in (0xD9, 0xDA) or length < 2:  # end of image, start of scan: no frame
            return None
        i += 2 + length
    return None


def derived_sizes(xy: F64, view: I64, n: int, cx: F64 | None = None,
                  cy: F64 | None = None) -> tuple[I64, I64]:
    """Image sizes from centred keypoints: ``2 ceil(max |x|)`` (at least 2) per image, or,
    with principal points ``cx, cy`` (COLMAP frame) given, the smallest even size holding
    them and every keypoint (``xy`` then in COLMAP's frame)."""
    if cx is None or cy is None:
        ax = np.zeros(n)
        ay = np.zeros(n)
        np.maximum.at(ax, view, np.abs(xy[:, 0]))
        np.maximum.at(ay, view, np.abs(xy[:, 1]))
        w = np.maximum(2, 2 * np.ceil(ax)).astype(np.int64)
        h = np.maximum(2, 2 * np.ceil(ay)).astype(np.int64)
        return w, h
    mx = 2 * cx
    my = 2 * cy
    np.maximum.at(mx, view, xy[:, 0])
    np.maximum.at(my, view, xy[:, 1])
    return (np.maximum(2, np.ceil(mx)).astype(np.int64),
            np.maximum(2, np.ceil(my)).astype(np.int64))
