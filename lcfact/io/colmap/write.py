"""Written outputs: COLMAP models (binary or text), PLY point clouds, VGG p3d files.

Every output is written atomically: files go to a temporary name (a temporary folder for a
model) and are renamed into place only when complete, so a failure leaves existing outputs
untouched.
"""

from __future__ import annotations

import os
import shutil
import struct
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from lcfact.conventions import MODEL_SCHEMA, VERSION
from lcfact.errors import LcfactError
from lcfact.geometry import camera_models
from lcfact.io.colmap.format import (
    CAMERA_HEADER,
    IMAGE_HEADER,
    INVALID_ID_U64,
    KEYPOINT,
    POINT_ERROR,
    POINT_RECORD,
    POINT_XYZ,
    SENSOR_IDS,
    TRACK_ELEMENT,
    frames_from_bin,
    rigs_from_bin,
)
from lcfact.io.colmap.parse import ColmapModel, ColmapSource
from lcfact.io.colmap.stream import Fallback, IdIndex, Mapped, record_starts
from lcfact.io.jsonio import dumps
from lcfact.io.outputs import MARKER
from lcfact.progress import Quiet, Step
from lcfact.types import F64


def _r(x: float) -> str:
    return repr(float(x))


# ------------------------------------------------------------------------ rigs and frames


def _rigs_to_bin(rows: list[list[str]]) -> bytes:
    out = [struct.pack("<Q", len(rows))]
    for row in rows:
        rig_id, num = int(row[0]), int(row[1])
        out.append(struct.pack("<II", rig_id, num))
        k = 2
        if num > 0:
            out.append(struct.pack("<iI", SENSOR_IDS[row[k]], int(row[k + 1])))
            k += 2
        for _ in range(max(0, num - 1)):
            has = row[k + 2] == "1"
            out.append(struct.pack("<iIB", SENSOR_IDS[row[k]], int(row[k + 1]), has))
            k += 3
            if has:
                out.append(struct.pack("<7d", *map(float, row[k:k + 7])))
                k += 7
    return b"".join(out)


def _frames_to_bin(rows: list[list[str]]) -> bytes:
    out = [struct.pack("<Q", len(rows))]
    for row in rows:
        out.append(struct.pack("<II7dI", int(row[0]), int(row[1]), *map(float, row[2:9]),
                               int(row[9])))
        for k in range(int(row[9])):
            t, sid, did = row[10 + 3 * k:13 + 3 * k]
            out.append(struct.pack("<iIQ", SENSOR_IDS[t], int(sid), int(did)))
    return b"".join(out)


_HEADERS = {
    "rigs": "# Rig calib list with one line of data per calib:\n#   RIG_ID, NUM_SENSORS, "
            "REF_SENSOR_TYPE, REF_SENSOR_ID, SENSORS[] as (SENSOR_TYPE, SENSOR_ID, HAS_POSE, "
            "[QW, QX, QY, QZ, TX, TY, TZ])\n# Number of rigs: {n}\n",
    "frames": "# Frame list with one line of data per frame:\n#   FRAME_ID, RIG_ID, "
              "RIG_FROM_WORLD[QW, QX, QY, QZ, TX, TY, TZ], NUM_DATA_IDS, DATA_IDS[] as "
              "(SENSOR_TYPE, SENSOR_ID, DATA_ID)\n# Number of frames: {n}\n",
}


def _passthrough(name: str, data: bytes, binary: bool) -> tuple[str, bytes]:
    """A rigs/frames file in the requested encoding (converted if needed)."""
    part, ext = name.rsplit(".", 1)
    if (ext == "bin") == binary:
        return name, data
    if ext == "bin":
        rows = (rigs_from_bin if part == "rigs" else frames_from_bin)(data)[0]
        text = _HEADERS[part].format(n=len(rows)) + "".join(" ".join(r) + "\n" for r in rows)
        return f"{part}.txt", text.encode()
    rows = [ln.split() for ln in data.decode().splitlines() if ln.strip()
            and not ln.startswith("#")]
    return f"{part}.bin", (_rigs_to_bin if part == "rigs" else _frames_to_bin)(rows)


# ------------------------------------------------------------------------------ models


def _cameras(m: ColmapModel, binary: bool) -> bytes:
    if binary:
        out = [struct.pack("<Q", len(m.camera_id))]
        for i in range(len(m.camera_id)):
            out.append(CAMERA_HEADER.pack(m.camera_id[i], m.camera_model[i],
                                          m.camera_width[i], m.camera_height[i]))
            out.append(np.asarray(m.camera_params[i], "<f8").tobytes())
        return b"".join(out)
    lines = ["# Camera list with one line of data per camera:",
             "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]",
             f"# Number of cameras: {len(m.camera_id)}"]
    for i in range(len(m.camera_id)):
        info = camera_models.model_by_id(int(m.camera_model[i]))
        assert info is not None
        lines.append(" ".join([str(m.camera_id[i]), info.name, str(m.camera_width[i]),
                               str(m.camera_height[i]), *map(_r, m.camera_params[i])]))
    return ("\n".join(lines) + "\n").encode()


def _images(m: ColmapModel, binary: bool) -> bytes:
    n = len(m.image_id)
    if binary:
        out = [struct.pack("<Q", n)]
        kp = np.zeros(len(m.p2d_point_id), dtype=KEYPOINT)
        kp["x"], kp["y"] = m.p2d_xy[:, 0], m.p2d_xy[:, 1]
        kp["id"] = np.where(m.p2d_point_id < 0, INVALID_ID_U64,
                            m.p2d_point_id.astype(np.uint64))
        for i in range(n):
            a, b = m.p2d_offsets[i], m.p2d_offsets[i + 1]
            out.append(IMAGE_HEADER.pack(m.image_id[i], *m.image_qvec[i], *m.image_tvec[i],
                                   m.image_camera_id[i]))
            out.append(m.image_name[i].encode() + b"\0" + struct.pack("<Q", b - a))
            out.append(kp[a:b].tobytes())
        return b"".join(out)
    lines = ["# Image list with two lines of data per image:",
             "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME",
             "#   POINTS2D[] as (X, Y, POINT3D_ID)",
             f"# Number of images: {n}"]
    # numbers to text in bulk (one C-level map per column), then one join per line
    tokens = _interleave(_floats(m.p2d_xy[:, 0]), _floats(m.p2d_xy[:, 1]),
                         _ints(m.p2d_point_id))
    for i in range(n):
        a, b = m.p2d_offsets[i], m.p2d_offsets[i + 1]
        lines.append(" ".join([str(m.image_id[i]), *map(_r, m.image_qvec[i]),
                               *map(_r, m.image_tvec[i]), str(m.image_camera_id[i]),
                               m.image_name[i]]))
        lines.append(" ".join(tokens[3 * a:3 * b]))
    return ("\n".join(lines) + "\n").encode()


def _floats(x: F64) -> list[str]:
    """Shortest round-trip text of each value (``repr``)."""
    return list(map(repr, np.asarray(x, dtype=np.float64).tolist()))


def _ints(x: NDArray[np.integer]) -> list[str]:
    return list(map(str, np.asarray(x).tolist()))


def _interleave(*columns: list[str]) -> list[str]:
    """Row-major tokens of equally long columns."""
    out: list[str] = [""] * (len(columns) * len(columns[0]) if columns else 0)
    for k, col in enumerate(columns):
        out[k::len(columns)] = col
    return out


def _points(m: ColmapModel, xyz: F64, err: F64, binary: bool) -> bytes:
    n = len(m.point_id)
    tr = np.zeros(len(m.track_image_id), dtype=TRACK_ELEMENT)
    tr["image"], tr["idx"] = m.track_image_id, m.track_p2d_idx
    if binary:
        out = [struct.pack("<Q", n)]
        lengths = np.diff(m.track_offsets)
        for a in range(0, n, RECORD_BLOCK):
            b = min(a + RECORD_BLOCK, n)
            t0, t1 = m.track_offsets[a], m.track_offsets[b]
            out.append(point_records(m.point_id[a:b], xyz[a:b], m.point_rgb[a:b], err[a:b],
                                     lengths[a:b], tr[t0:t1]))
        return b"".join(out)
    lines = ["# 3D point list with one line of data per point:",
             "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)",
             f"# Number of points: {n}"]
    head = _interleave(_ints(m.point_id), _floats(xyz[:, 0]), _floats(xyz[:, 1]),
                       _floats(xyz[:, 2]), _ints(m.point_rgb[:, 0]), _ints(m.point_rgb[:, 1]),
                       _ints(m.point_rgb[:, 2]), _floats(err))
    track = _interleave(_ints(m.track_image_id), _ints(m.track_p2d_idx))
    for i in range(n):
        a, b = m.track_offsets[i], m.track_offsets[i + 1]
        lines.append(" ".join([*head[8 * i:8 * i + 8], " ".join(track[2 * a:2 * b])]))
    return ("\n".join(lines) + "\n").encode()


RECORD_BLOCK = 1 << 16
"""Point records packed per block by :func:`point_records` callers (bounds temporaries)."""


def point_records(ids: NDArray[np.int64], xyz: F64, rgb: NDArray[np.uint8], err: F64,
                  lengths: NDArray[np.int64], track: np.ndarray) -> bytes:
    """COLMAP ``points3D.bin`` records of consecutive points, packed without a Python loop.

    Parameters
    ----------
    ids, err, lengths : ndarray, shape (P,)
    xyz : ndarray, shape (P, 3)
    rgb : ndarray of uint8, shape (P, 3)
    track : ndarray, shape (sum(lengths),)
        Structured ``image`` (<u4), ``idx`` (<u4) elements, point by point.
    """
    head = np.zeros(len(ids), dtype=POINT_RECORD)
    head["id"], head["xyz"], head["rgb"] = ids, xyz, rgb
    head["error"], head["length"] = err, lengths
    starts = np.concatenate([[0], np.cumsum(POINT_RECORD.itemsize + 8 * lengths)])
    out = np.empty(int(starts[-1]), dtype=np.uint8)
    in_head = np.zeros(len(out), dtype=bool)
    in_head[(starts[:-1, None] + np.arange(POINT_RECORD.itemsize)).ravel()] = True
    out[in_head] = head.view(np.uint8)
    out[~in_head] = np.ascontiguousarray(track).view(np.uint8)
    return out.tobytes()


def write_colmap(
    model: ColmapModel, xyz: F64, errors: F64, directory: str | Path, *, binary: bool,
    step: Step | None = None,
) -> None:
    """Write ``model`` with its points replaced by ``xyz`` and their ``errors``.

    Parameters
    ----------
    model : ColmapModel
        Cameras, images, tracks and rig/frame files are written unchanged.
    xyz : ndarray, shape (T, 3)
    errors : ndarray, shape (T,)
        Mean reprojection error of each new point over its track (px), COLMAP's ``ERROR``.
    directory : str or Path
        Created if missing; an existing model there is replaced as a whole.
    binary : bool
        ``.bin`` files, else ``.txt``.
    step : Step, optional
        Told the step "writing (files)" with their number, and each file written.
    """
    ext = ".bin" if binary else ".txt"
    if not binary:
        spaced = [n for n in model.image_name if any(c.isspace() for c in n)]
        if spaced:
            raise LcfactError(f"image name {spaced[0]!r} holds white space, which COLMAP's "
                              "text format cannot hold (it reads up to the first space); "
                              "write the model binary (--output-type bin)")

    say = step or Quiet()
    say("writing (files)", 3 + len(model.passthrough))

    def fill(tmp: Path) -> None:
        (tmp / f"cameras{ext}").write_bytes(_cameras(model, binary))
        say.advance()
        (tmp / f"images{ext}").write_bytes(_images(model, binary))
        say.advance()
        (tmp / f"points3D{ext}").write_bytes(_points(model, xyz, errors, binary))
        say.advance()
        for name, data in model.passthrough.items():
            out_name, out_data = _passthrough(name, data, binary)
            (tmp / out_name).write_bytes(out_data)
            say.advance()

    _write_model_dir(Path(directory), fill)


def write_colmap_patched(source: Path, point_ids: NDArray[np.int64], xyz: F64, errors: F64,
                         directory: str | Path, step: Step | None = None) -> None:
    """Copy the binary model in ``source`` with each point's XYZ and ERROR replaced.

    Streams: every file but ``points3D.bin`` is copied byte for byte, and ``points3D.bin``
    is rewritten block by block with the new values patched into its records (any record
    order), so nothing of the model is held in memory.

    Parameters
    ----------
    source : Path
        A binary model folder (``cameras.bin``, ``images.bin``, ``points3D.bin``, and
        ``rigs.bin``/``frames.bin`` if present).
    point_ids : ndarray of int, shape (T,)
        Ascending; every point of the file must be among them.
    xyz : ndarray, shape (T, 3)
    errors : ndarray, shape (T,)
    directory : str or Path
        As for :func:`write_colmap`.
    step : Step, optional
        As for :func:`write_colmap`.
    """
    say = step or Quiet()
    copied = [name for name in ("cameras.bin", "images.bin", "rigs.bin", "frames.bin")
              if (source / name).is_file()]
    say("writing (files)", len(copied) + 1)

    def fill(tmp: Path) -> None:
        for name in copied:
            shutil.copyfile(source / name, tmp / name)
            say.advance()
        _patch_points(source / "points3D.bin", tmp / "points3D.bin", point_ids, xyz, errors)
        say.advance()

    _write_model_dir(Path(directory), fill)


def _patch_points(src: Path, dst: Path, point_ids: NDArray[np.int64], xyz: F64,
                  errors: F64) -> None:
    changed = LcfactError(f"{src}: the model changed while lcfact ran")
    try:
        f = Mapped(src)
        starts = record_starts(f, int(f.view("<u8")[0]) if f.size >= 8 else 0)
    except Fallback:
        raise changed from None
    n = len(starts)
    index = IdIndex(point_ids)
    head = f.view("<u8")
    with open(dst, "wb") as out:
        out.write(f.mm[:8])
        for a in range(0, n, RECORD_BLOCK):
            b = min(a + RECORD_BLOCK, n)
            lo, hi = int(starts[a]), int(starts[b]) if b < n else f.size
            buf = np.frombuffer(f.mm, dtype=np.uint8, count=hi - lo, offset=lo).copy()
            k = index(head[starts[a:b]].astype(np.int64))
            if (k == len(point_ids)).any():
                raise changed
            s = starts[a:b] - lo
            new_xyz = np.ascontiguousarray(xyz[k], dtype="<f8").view(np.uint8).ravel()
            new_err = np.ascontiguousarray(errors[k], dtype="<f8").view(np.uint8).ravel()
            buf[(s[:, None] + POINT_XYZ + np.arange(24)).ravel()] = new_xyz
            buf[(s[:, None] + POINT_ERROR + np.arange(8)).ravel()] = new_err
            out.write(buf.tobytes())
            f.release(hi)


def _write_model_dir(target: Path, fill: Callable[[Path], None]) -> None:
    """Fill a temporary folder beside ``target``, then swap it in.

    The folder appears complete or not at all: a kill at any moment leaves ``target`` as it
    was, or absent (between the two renames of a replacement), or complete; never partial.
    The new folder carries lcfact's marker file (:data:`lcfact.io.outputs.MARKER`).
    """
    target = target.resolve()  # through a symlink: the folder it names is replaced
    parent = target.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)  # as mkdir -p: ``-o sparse/0``
    except OSError as exc:
        raise LcfactError(f"{target}: cannot create the folder {parent}: "
                          f"{exc.strerror or exc}") from None
    if target.exists() and not target.is_dir():
        raise LcfactError(f"{target}: exists and is not a folder")
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=parent))
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes 0700
    try:
        fill(tmp)
        (tmp / MARKER).write_text(dumps({"schema": MODEL_SCHEMA, "lcfact_version": VERSION}))
        if target.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old.", dir=parent))
            os.replace(target, old / "model")
            os.replace(tmp, target)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def write_points(source: ColmapSource, point_ids: NDArray[np.int64], xyz: F64, errors: F64,
                 directory: str | Path, *, binary: bool | None = None,
                 step: Step | None = None) -> None:
    """Write the model read from ``source`` back with new points, into ``directory``.

    Parameters
    ----------
    source : ColmapSource
        ``Scene.source`` of a COLMAP scene.
    point_ids : ndarray of int, shape (T,)
    xyz : ndarray, shape (T, 3)
    errors : ndarray, shape (T,)
        COLMAP's per-point ``ERROR`` (mean reprojection error over the track, px).
    directory : str or Path
    binary : bool, optional
        The encoding to write; default: the input's. The same binary encoding is a streamed
        copy with the new values patched in (:func:`write_colmap_patched`); anything else
        parses the whole model and writes it (:func:`write_colmap`).
    step : Step, optional
        As for :func:`write_colmap`.
    """
    binary = source.binary if binary is None else binary
    if binary and source.binary:
        write_colmap_patched(source.path, point_ids, xyz, errors, directory, step)
    else:
        write_colmap(source.model(), xyz, errors, directory, binary=binary, step=step)
