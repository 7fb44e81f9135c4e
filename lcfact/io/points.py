"""Point clouds: binary PLY and VGG ``p3d`` files (written atomically)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from lcfact.io.jsonio import write_atomic
from lcfact.types import F64


def write_ply(path: str | Path, xyz: F64, rgb: NDArray[np.uint8] | None = None) -> None:
    """Binary little-endian PLY of the finite points (float64 xyz, optional uchar rgb)."""
    keep = np.isfinite(xyz).all(axis=1)
    fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    if rgb is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    rec = np.zeros(int(keep.sum()), dtype=fields)
    rec["x"], rec["y"], rec["z"] = xyz[keep].T
    if rgb is not None:
        rec["red"], rec["green"], rec["blue"] = rgb[keep].T
    props = "".join(f"property {'double' if t == '<f8' else 'uchar'} {n}\n" for n, t in fields)
    header = (f"ply\nformat binary_little_endian 1.0\ncomment written by lcfact\n"
              f"element vertex {len(rec)}\n{props}end_header\n").encode()
    write_atomic(path, lambda p: p.write_bytes(header + rec.tobytes()))


def write_p3d(path: str | Path, xyz: F64) -> None:
    """VGG ``p3d``: one ``x y z`` line per track, in track order (``nan`` where untriangulated)."""
    text = "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in xyz.tolist())
    write_atomic(path, lambda p: p.write_text(text))
