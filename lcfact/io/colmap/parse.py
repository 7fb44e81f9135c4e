"""COLMAP sparse models, binary or text, parsed into arrays with numpy.

Accepted paths: the model folder itself (``cameras``, ``images``, ``points3D`` as ``.bin`` or
``.txt``), its parent (``sparse/`` holding ``0/``), a project folder holding ``sparse/``, or
one of the model's files. Models of COLMAP >= 3.12 carry ``rigs`` and ``frames`` files; the
image records still hold each registered image's ``cam_from_world``, which is what lcfact
uses, and the rig/frame files are kept verbatim so a written model keeps them.

Each registered image becomes ``P = K [R | t]`` with K from its camera's focal length(s) and
principal point; the camera model and its distortion stay in :class:`~lcfact.scene.CameraModel`.
Pixel frame: COLMAP's, with (0, 0) the top-left corner of the top-left pixel.

Binary models are streamed into the Scene by :mod:`lcfact.io.colmap.stream` (bounded
memory, no ColmapModel); :func:`read_model` is the exact whole-file parser, used for text
models, for files the streaming reader declines (it then names the first problem) and to
write a model in another encoding.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lcfact.errors import InputError
from lcfact.geometry import camera_models
from lcfact.geometry.rotations import rotation_from_quaternion
from lcfact.io.colmap.format import (
    CAMERA_HEADER,
    EXTRA_PARTS,
    IMAGE_HEADER,
    INVALID_ID_U64,
    KEYPOINT,
    MAX_ID32,
    MAX_IMAGE_SIDE,
    MODEL_FILES,
    PARTS,
    POINT_HEADER,
    POINT_LENGTH,
    POINT_RECORD,
    TRACK_ELEMENT,
    CutShort,
    camera_record,
    frames_from_bin,
    rig_frame_fields,
    rigs_from_bin,
)
from lcfact.io.colmap.stream import (
    Fallback,
    index_of,
    predicted_starts,
    read_arrays,
    walk_records,
)
from lcfact.io.text import decode, lines, read_bytes
from lcfact.kernels import dispatch
from lcfact.progress import Quiet, Step
from lcfact.scene import CameraModel, Scene, Source
from lcfact.types import F64, I64
from lcfact.words import counted

FORMAT = "colmap"
MAX_COUNT = 10**10
"""Largest element count a header may claim (checked against the file size as well)."""



@dataclass(frozen=True)
class ColmapModel:
    """A COLMAP model as arrays (ids as in the files; images and points sorted by id).

    Attributes
    ----------
    camera_id, camera_model, camera_width, camera_height : ndarray, shape (C,)
    camera_params : tuple of ndarray
    image_id, image_camera_id : ndarray of int, shape (I,)
    image_qvec : ndarray, shape (I, 4)
        ``cam_from_world`` rotation, (w, x, y, z).
    image_tvec : ndarray, shape (I, 3)
    image_name : tuple of str
    p2d_offsets : ndarray of int, shape (I + 1,)
        Image i's keypoints are ``p2d_xy[p2d_offsets[i]:p2d_offsets[i+1]]``.
    p2d_xy : ndarray, shape (K, 2)
    p2d_point_id : ndarray of int, shape (K,)
        -1 where the keypoint has no 3D point.
    point_id : ndarray of int, shape (T,)
    point_xyz : ndarray, shape (T, 3)
    point_rgb : ndarray of uint8, shape (T, 3)
    point_error : ndarray, shape (T,)
    track_offsets : ndarray of int, shape (T + 1,)
    track_image_id, track_p2d_idx : ndarray of int, shape (L,)
    passthrough : dict of str to bytes
        ``rigs``/``frames`` files, verbatim, by file name.
    binary : bool
    """

    camera_id: I64
    camera_model: I64
    camera_width: I64
    camera_height: I64
    camera_params: tuple[F64, ...]
    image_id: I64
    image_camera_id: I64
    image_qvec: F64
    image_tvec: F64
    image_name: tuple[str, ...]
    p2d_offsets: I64
    p2d_xy: F64
    p2d_point_id: I64
    point_id: I64
    point_xyz: F64
    point_rgb: NDArray[np.uint8]
    point_error: F64
    track_offsets: I64
    track_image_id: I64
    track_p2d_idx: I64
    passthrough: dict[str, bytes]
    binary: bool


# ------------------------------------------------------------------------------ locating


def _model_files(d: Path) -> tuple[dict[str, Path], bool] | None:
    """The model files in ``d`` (all .bin or all .txt, .bin preferred), or None.

    ``points3D`` is left out of a poses-only model (cameras and images, no points3D file in
    either encoding)."""
    for ext, binary in ((".bin", True), (".txt", False)):
        files = {p: d / f"{p}{ext}" for p in PARTS}
        if all(f.is_file() for f in files.values()):
            return files, binary
    for ext, binary in ((".bin", True), (".txt", False)):
        files = {p: d / f"{p}{ext}" for p in PARTS[:2]}
        if all(f.is_file() for f in files.values()) and not any(
                (d / f"points3D{e}").exists() for e in (".bin", ".txt")):
            return files, binary
    return None


def locate(path: str | Path) -> Path | None:
    """The model folder for ``path``, or None if it holds no COLMAP model.

    Raises
    ------
    InputError
        For a folder with only some of the model files, or several models to choose from.
    """
    p = Path(path)
    if p.is_file():
        stem = p.name.rsplit(".", 1)[0]
        if stem in PARTS + EXTRA_PARTS and p.suffix in (".bin", ".txt"):
            # one of a model's files; alone in its folder it is no model (a camera list
            # called cameras.txt, say): the other readers try it
            if not _model_files(p.parent) and len(_model_parts(p.parent)) < 2:
                return None
            p = p.parent
        else:
            return None
    if not p.is_dir():
        return None
    if _model_files(p):
        return p
    present = _model_parts(p)
    if present:
        raise InputError(
            p,
            f"incomplete COLMAP model: found {', '.join(present)}; a model needs cameras "
            "and images (and points3D, if it has points), all .bin or all .txt",
        )
    if (p / "sparse").is_dir():
        return locate(p / "sparse")
    # numbered models (COLMAP's mapper writes 0/, 1/, ...): complete or not, each counts
    subs = sorted((d for d in p.iterdir() if d.is_dir() and d.name.isdigit() and
                   _model_parts(d)), key=lambda d: int(d.name))
    if not subs:
        return None
    if len(subs) > 1:
        raise SeveralModels(p, tuple(subs))
    return subs[0]


def rig_frame_rows(path: Path, data: bytes) -> list[list[str]]:
    """The records of a rigs or frames file (as text tokens), checked whole: a binary file
    must hold exactly the records its header counts, a text line the tokens its counts say.

    Raises
    ------
    InputError
        Naming the file and the byte or line where it goes wrong.
    """
    part = path.name.split(".")[0]
    one = part[:-1]  # rig, frame
    if path.suffix == ".bin":
        try:
            rows, end = (rigs_from_bin if part == "rigs" else frames_from_bin)(data)
        except CutShort as cut:
            where = ("its header (the count of " + part + ")" if cut.record is None else
                     f"{one} record {cut.record + 1} of {cut.count}")
            raise InputError(path, f"truncated file: the file ends in {where}: expected "
                             f"{counted(cut.need, 'byte')} here, found {cut.left}",
                             record=f"byte {cut.at}") from None
        if end != len(data):
            raise InputError(path, f"{counted(len(data) - end, 'byte')} after the "
                             f"{counted(len(rows), one)} its header counts",
                             record=f"byte {end}")
        return rows
    rows = []
    for line, text in lines(decode(path, data)):
        if not text or text.startswith("#"):
            continue
        tokens = text.split()
        need = rig_frame_fields(part, tokens)
        if need is None or len(tokens) != need:
            expected = "integer counts and tokens" if need is None else counted(need, "token")
            raise InputError(path, f"expected {expected} for this {one}, found "
                             f"{len(tokens)}", line=line)
        rows.append(tokens)
    return rows


def read_rig_frame(path: Path) -> bytes:
    """A rigs or frames file's bytes, once :func:`rig_frame_rows` has checked them."""
    data = read_bytes(path)
    rig_frame_rows(path, data)
    return data


def _model_parts(d: Path) -> list[str]:
    """The names of the model files (cameras, images, points3D) in the folder ``d``."""
    return sorted(f.name for f in d.iterdir() if f.name.rsplit(".", 1)[0] in PARTS
                  and f.suffix in (".bin", ".txt"))


class SeveralModels(InputError):
    """A folder holding several COLMAP models (``sparse/0``, ``sparse/1``, ... as COLMAP's
    mapper writes them): the user names one; ``lcfact info`` lists them all.

    Attributes
    ----------
    models : tuple of Path
        The numbered folders holding model files, in numeric order (complete or not).
    """

    def __init__(self, path: Path, models: tuple[Path, ...]) -> None:
        self.models = models
        names = ", ".join(str(d) for d in models)
        super().__init__(path, f"{len(models)} COLMAP models here ({names}); give one of "
                         f"them as INPUT, e.g. {models[0]}")


def model_part_files(d: Path) -> tuple[Path, ...]:
    """Every model file in the folder ``d`` (either encoding, rigs and frames included)."""
    return tuple(d / name for name in sorted(MODEL_FILES) if (d / name).is_file())


# ------------------------------------------------------------------------------ binary


class _Bin:
    """Little-endian reader over a bytes object with positions for messages."""

    def __init__(self, path: Path, data: bytes) -> None:
        self.path, self.data, self.pos = path, data, 0

    def need(self, n: int, what: str) -> None:
        end = len(self.data)
        if self.pos > end:  # a record before ran past the end, by its own count
            raise InputError(
                self.path,
                f"truncated file: expected {what} ({counted(n, 'byte')}) here, but the file ends "
                f"at byte {end}: the record before it runs {counted(self.pos - end, 'byte')} "
                "past the end",
                record=f"byte {self.pos}",
            )
        if self.pos + n > end:
            raise InputError(
                self.path,
                f"truncated file: expected {what} ({counted(n, 'byte')}), found "
                f"{end - self.pos} before the end of the file at byte {end}",
                record=f"byte {self.pos}",
            )

    def unpack(self, fmt: str, what: str) -> tuple[int | float, ...]:
        size = struct.calcsize(fmt)
        self.need(size, what)
        out = struct.unpack_from(fmt, self.data, self.pos)
        self.pos += size
        return out

    def count(self, what: str, item_size: int, fits: bool = True,
              singular: str = "") -> int:
        """A header's count of ``what`` (records of at least ``item_size`` bytes; one is a
        ``singular``); unless ``fits`` is False (the caller walks the records and says where
        they end), they must fit in the rest of the file."""
        (n,) = self.unpack("<Q", f"the {what} count")
        left = len(self.data) - self.pos
        if n > MAX_COUNT or (fits and n * item_size > left):
            raise InputError(
                self.path,
                f"header claims {n} {what if n != 1 else singular}, but only "
                f"{counted(left, 'byte')} follow "
                f"(at least {counted(item_size, 'byte')} each)",
                record=f"byte {self.pos - 8}",
            )
        return int(n)

    def array(self, dtype: np.dtype, n: int, what: str) -> np.ndarray:
        self.need(n * dtype.itemsize, what)
        out = np.frombuffer(self.data, dtype=dtype, count=n, offset=self.pos)
        self.pos += n * dtype.itemsize
        return out

    def end(self) -> None:
        if self.pos != len(self.data):
            raise InputError(
                self.path,
                f"{counted(len(self.data) - self.pos, 'byte')} of trailing garbage after the "
                "last record",
                record=f"byte {self.pos}",
            )




def _read_cameras_bin(path: Path) -> list[tuple[int, int, int, int, F64, str]]:
    b = _Bin(path, read_bytes(path))
    n = b.count("cameras", CAMERA_HEADER.size, singular="camera")
    alike = _cameras_alike(b.data, n)
    if alike is not None:
        return alike
    out = []
    for i in range(n):
        at = b.pos
        cam_id, model_id, width, height = b.unpack(CAMERA_HEADER.format,
                                                   f"camera record {i + 1} of {n}")
        if width > MAX_IMAGE_SIDE or height > MAX_IMAGE_SIDE:
            raise InputError(path, f"camera {cam_id}: implausible image size {width} x "
                             f"{height}", record=f"byte {at}")
        info = camera_models.model_by_id(int(model_id))
        if info is None:
            raise InputError(path, f"camera {cam_id}: unknown camera model id {model_id}",
                             record=f"byte {at}")
        params = b.array(np.dtype("<f8"), info.num_params, f"camera {cam_id} parameters")
        out.append((int(cam_id), int(model_id), int(width), int(height), params.copy(),
                    f"byte {at}"))
    b.end()
    return out


def _cameras_alike(data: bytes, n: int) -> list[tuple[int, int, int, int, F64, str]] | None:
    """The records of a cameras.bin whose ``n`` cameras all have one known model (COLMAP's
    one camera per image, say) and plausible sizes, read as one array; None otherwise (the
    record-by-record reader then reads it, and names what is wrong)."""
    if n == 0 or len(data) < 8 + CAMERA_HEADER.size:
        return None
    info = camera_models.model_by_id(CAMERA_HEADER.unpack_from(data, 8)[1])
    if info is None:
        return None
    record = camera_record(info.num_params)
    if len(data) != 8 + n * record.itemsize:
        return None
    rows = np.frombuffer(data, dtype=record, count=n, offset=8)
    if not ((rows["model"] == info.model_id).all() and (rows["width"] <= MAX_IMAGE_SIDE).all()
            and (rows["height"] <= MAX_IMAGE_SIDE).all()):
        return None
    params = rows["params"].reshape(n, info.num_params).copy()
    at = 8 + record.itemsize * np.arange(n)
    return [(cid, info.model_id, w, h, p, f"byte {a}") for cid, w, h, p, a in zip(
        rows["id"].tolist(), rows["width"].tolist(), rows["height"].tolist(), params,
        at.tolist(), strict=True)]


def _split(data: bytes, starts: I64, sizes: I64) -> tuple[np.ndarray, np.ndarray]:
    """Bytes inside the regions ``[starts, starts + sizes)`` and the bytes outside them.

    One vectorized pass over the file (the regions are sorted and disjoint); the first 8
    bytes (the record count) belong to neither.
    """
    buf = np.frombuffer(data, dtype=np.uint8)
    marks = np.zeros(len(buf) + 1, dtype=np.int8)
    marks[starts] = 1
    np.subtract.at(marks, starts + sizes, 1)
    inside = np.cumsum(marks[:-1], dtype=np.int8).view(bool)  # values are 0 or 1
    outside = ~inside
    outside[:8] = False
    return buf[inside], buf[outside]


def _read_images_bin(path: Path) -> tuple[list[tuple[Any, ...]], list[np.ndarray]]:
    data = read_bytes(path)
    b = _Bin(path, data)
    records, kp_starts, kp_counts = [], [], []
    count = b.count("images", IMAGE_HEADER.size + 1 + 8, singular="image")
    for i in range(count):
        at = b.pos
        vals = b.unpack(IMAGE_HEADER.format, f"image record {i + 1} of {count}")
        try:
            end = data.index(b"\0", b.pos)
        except ValueError:
            raise InputError(path, f"image {vals[0]}: name is not terminated",
                             record=f"byte {b.pos}") from None
        name = data[b.pos:end].decode("utf-8", errors="replace")
        b.pos = end + 1
        n = b.count(f"points2D of image {vals[0]}", KEYPOINT.itemsize,
                    singular=f"point2D of image {vals[0]}")
        kp_starts.append(b.pos)
        kp_counts.append(n)
        b.need(KEYPOINT.itemsize * n, f"points2D of image {vals[0]}")
        b.pos += KEYPOINT.itemsize * n
        records.append((int(vals[0]), vals[1:5], vals[5:8], int(vals[8]), name, f"byte {at}"))
    b.end()
    buf = np.frombuffer(data, dtype=np.uint8)
    size = KEYPOINT.itemsize
    blocks = [buf[s:s + size * n].view(KEYPOINT) for s, n in zip(kp_starts, kp_counts,
                                                                  strict=False)]
    return records, blocks


def _read_points_bin(path: Path, lengths: I64 | None = None,
                     ) -> tuple[np.ndarray, np.ndarray, I64]:
    """Point records (structured, file order), their track elements, and byte offsets.

    The record offsets are predicted from ``lengths`` (track lengths by ascending point id,
    from the images) when the file agrees, else walked (:func:`stream.walk_records`);
    headers and tracks are then cut out of the file with one vectorized pass.
    """
    data = read_bytes(path)
    b = _Bin(path, data)
    n = b.count("points3D", POINT_RECORD.itemsize, fits=False, singular="point3D")
    predicted = predicted_starts(data, n, lengths)
    if predicted is not None:
        head, tracks = _split(data, predicted, np.full(n, POINT_RECORD.itemsize))
        return head.view(POINT_RECORD), tracks.view(TRACK_ELEMENT), predicted
    # no more records than whole headers fit: a count past the file is walked to its end
    st, walked, pos = walk_records(data, min(n, (len(data) - 8) // POINT_HEADER + 1))
    if walked < n or pos > len(data):
        raise _cut_short(path, data, n, st, walked, pos)
    b.pos = pos
    b.end()
    head, tracks = _split(data, st, np.full(len(st), POINT_RECORD.itemsize))
    return head.view(POINT_RECORD), tracks.view(TRACK_ELEMENT), st


def _cut_short(path: Path, data: bytes, n: int, starts: I64, walked: int,
               end: int) -> InputError:
    """The error of a ``points3D.bin`` that ends before the ``n`` records its header counts:
    the record it ends in, what that record needs and what is left (see
    :func:`stream.walk_records` for ``starts``, ``walked`` and ``end``)."""
    size = len(data)
    counted_n = counted(n, "point3D", "points3D")
    if end > size:  # the last record walked runs past the end
        k, at = walked - 1, int(starts[walked - 1])
    elif end + POINT_HEADER > size:  # the file ends before the next record's header
        if end == size:
            return InputError(path, f"truncated file: the header counts {counted_n}, the file "
                              f"ends after {walked} of them", record=f"byte {end}")
        return InputError(path, f"truncated file: the header counts {counted_n}, the file "
                          f"ends in the header of record {walked + 1}: expected "
                          f"{POINT_HEADER} bytes, found {size - end}", record=f"byte {end}")
    else:  # the next record's track is longer than the rest of the file
        k, at = walked, end
    pid = struct.unpack_from("<Q", data, at)[0]
    length = struct.unpack_from("<Q", data, at + POINT_LENGTH)[0]
    return InputError(path, f"truncated file: point3D {pid} (record {k + 1} of {n}) needs "
                      f"{counted(POINT_HEADER + 8 * length, 'byte')} (a track of "
                      f"{counted(length, 'element')}), found {size - at} before the end",
                      record=f"byte {at}")


# ------------------------------------------------------------------------------ text


def _data_lines(path: Path) -> list[tuple[int, str]]:
    return [(n, ln) for n, ln in lines(decode(path, read_bytes(path)))
            if ln and not ln.startswith("#")]


def _nums(path: Path, line: int, tokens: list[str], what: str, dtype: type,
          limit: int = 2**63 - 1, low: int = 0) -> np.ndarray:
    """Tokens as float64 (finite) or int64 (within low..limit), with the bad token named."""
    try:
        out = np.array(tokens, dtype=np.float64 if dtype is float else np.int64)
    except (ValueError, OverflowError):
        for t in tokens:
            try:
                v = (float if dtype is float else int)(t)
            except ValueError:
                raise InputError(path, f"expected {what}, found {t!r}", line=line) from None
            if dtype is int and not low <= v <= limit:
                raise InputError(path, f"expected {what} in {low}..{limit}, found {t!r}",
                                 line=line) from None
        raise
    if dtype is int and len(out) and (int(out.max()) > limit or int(out.min()) < low):
        bad = tokens[int(np.argmax((out > limit) | (out < low)))]
        raise InputError(path, f"expected {what} in {low}..{limit}, found {bad!r}", line=line)
    if dtype is float and not np.isfinite(out).all():
        bad = tokens[int(np.argmin(np.isfinite(out)))]
        raise InputError(path, f"expected a finite number, found {bad!r}", line=line)
    return out


def _read_cameras_txt(path: Path) -> list[tuple[int, int, int, int, F64, str]]:
    out = []
    for line, text in _data_lines(path):
        tok = text.split()
        if len(tok) < 4:
            raise InputError(path, "expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS[], found "
                             f"{counted(len(tok), 'token')}", line=line)
        info = camera_models.model_by_name(tok[1])
        if info is None:
            raise InputError(path, f"unknown camera model {tok[1]!r} (known: "
                             f"{', '.join(camera_models.model_names())})", line=line)
        ids = _nums(path, line, [tok[0], tok[2], tok[3]], "an integer", int, MAX_ID32)
        if len(tok) - 4 != info.num_params:
            raise InputError(path, f"camera model {info.name} takes {info.num_params} "
                             f"parameters, found {len(tok) - 4}", line=line)
        params = _nums(path, line, tok[4:], "a number", float)
        out.append((int(ids[0]), info.model_id, int(ids[1]), int(ids[2]), params,
                    f"line {line}"))
    return out


def bulk_numbers(lines: list[str], jit: bool | None = None) -> tuple[F64, I64] | None:
    """The numbers of lines whose tokens are separated by single spaces (as COLMAP writes
    them; one trailing space allowed, as pycolmap writes keypoint lines), parsed in one call,
    and the count per line; None where the spacing differs or a token is not a number (the
    caller then parses line by line and names the bad one).

    Compiled (:mod:`lcfact.kernels.numba_decimals`: the same doubles as ``float`` gives, bit
    for bit) where ``jit`` or, by default, where the text is long enough to pay for it."""
    if dispatch.use_compiled("decimals", sum(map(len, lines)), jit):
        from lcfact.kernels.numba_decimals import numbers

        return numbers(lines)
    counts = np.array([ln.count(" ") + 1 - ln.endswith(" ") if ln else 0 for ln in lines],
                      dtype=np.int64)
    # tokens are what single spaces separate, as counted: another space or other whitespace
    # makes a token float() refuses ("", "1\t2"), never a token more on one line and one
    # fewer on another
    text = " ".join(ln[:-1] if ln.endswith(" ") else ln for ln in lines if ln)
    try:
        flat = np.array(text.split(" ") if text else [], dtype=np.float64)
    except ValueError:
        return None
    if len(flat) != int(counts.sum()):
        return None
    return flat, counts


def _read_images_txt(path: Path) -> tuple[list[tuple[Any, ...]], list[np.ndarray]]:
    raw = decode(path, read_bytes(path)).splitlines()
    fast = _read_images_txt_fast(path, raw)
    return fast if fast is not None else _read_images_txt_lines(path, raw)


def _read_images_txt_fast(path: Path, raw: list[str],
                          ) -> tuple[list[tuple[Any, ...]], list[np.ndarray]] | None:
    """Image lines one by one (few), every keypoint line in one bulk parse; None where
    anything is off (then :func:`_read_images_txt_lines` finds and names it)."""
    records, point_lines = [], []
    i = 0
    while i < len(raw):
        text = raw[i]
        i += 1
        if not text or text[0] == "#":
            continue
        tok = text.split(maxsplit=9)
        if len(tok) < 10 or text != text.strip():
            return None
        try:
            vals = [float(t) for t in tok[1:8]]
            ids = (int(tok[0]), int(tok[8]))
        except ValueError:
            return None
        if not (all(math.isfinite(v) for v in vals) and 0 <= ids[0] <= MAX_ID32
                and 0 <= ids[1] <= MAX_ID32):
            return None
        point_lines.append(raw[i] if i < len(raw) else "")
        i += 1
        records.append((ids[0], tuple(vals[:4]), tuple(vals[4:7]), ids[1], tok[9],
                        f"line {i - 1}"))
    bulk = bulk_numbers(point_lines)
    if bulk is None:
        return None
    flat, counts = bulk
    pid = flat[2::3]
    if ((counts % 3) != 0).any() or not np.isfinite(flat).all() or not (
            (pid == np.round(pid)) & (pid >= -1) & (pid < 2**53)).all():
        return None
    keypoints = np.zeros(len(flat) // 3, dtype=KEYPOINT)
    keypoints["x"], keypoints["y"] = flat[0::3], flat[1::3]
    keypoints["id"] = np.where(pid < 0, INVALID_ID_U64, np.maximum(pid, 0).astype(np.uint64))
    blocks = np.split(keypoints, np.cumsum(counts // 3)[:-1]) if len(counts) else []
    return records, blocks


def _read_images_txt_lines(path: Path, raw: list[str],
                           ) -> tuple[list[tuple[Any, ...]], list[np.ndarray]]:
    records, blocks = [], []
    i = 0
    while i < len(raw):
        text = raw[i].strip()
        i += 1
        if not text or text.startswith("#"):
            continue
        line = i
        tok = text.split(maxsplit=9)
        if len(tok) < 10:
            raise InputError(path, "expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME, "
                             f"found {counted(len(tok), 'token')}", line=line)
        vals = _nums(path, line, tok[1:8], "a number", float)
        ids = _nums(path, line, [tok[0], tok[8]], "an integer", int, MAX_ID32)
        # The keypoint line follows directly and may be empty (COLMAP reads it verbatim).
        pts = raw[i].split() if i < len(raw) else []
        i += 1
        if len(pts) % 3:
            raise InputError(path, f"expected POINTS2D as X Y POINT3D_ID triples, found "
                             f"{counted(len(pts), 'token')}", line=i)
        block = np.zeros(len(pts) // 3, dtype=KEYPOINT)
        block["x"] = _nums(path, i, pts[0::3], "a number", float)
        block["y"] = _nums(path, i, pts[1::3], "a number", float)
        pid = _nums(path, i, pts[2::3], "a point3D id or -1", int, low=-1)
        block["id"] = np.where(pid < 0, INVALID_ID_U64, pid.astype(np.uint64))
        blocks.append(block)
        records.append((int(ids[0]), tuple(vals[:4]), tuple(vals[4:7]), int(ids[1]),
                        tok[9], f"line {line}"))
    return records, blocks


def _read_points_txt(path: Path) -> tuple[np.ndarray, np.ndarray, I64]:
    """Point records, track elements and line numbers, as :func:`_read_points_bin`.

    A vectorized pass parses the whole file at once; if anything in it is off, the
    line-by-line parser below runs instead and names the first bad line.
    """
    fast = _read_points_txt_fast(path)
    return fast if fast is not None else _read_points_txt_lines(path)


def _read_points_txt_fast(path: Path) -> tuple[np.ndarray, np.ndarray, I64] | None:
    lines = decode(path, read_bytes(path)).splitlines()
    where = np.array([n for n, ln in enumerate(lines, start=1) if ln and ln[0] != "#"],
                     dtype=np.int64)
    if not len(where):
        return None
    bulk = bulk_numbers([lines[n - 1] for n in where.tolist()])
    if bulk is None:
        return None
    flat, ntok = bulk
    if ((ntok < 8) | ((ntok - 8) % 2 == 1)).any():
        return None
    off = np.concatenate([[0], np.cumsum(ntok)[:-1]])
    head = flat[off[:, None] + np.arange(8)]
    length = (ntok - 8) // 2
    starts = np.repeat(off + 8, 2 * length) + (np.arange(int(2 * length.sum())) -
                                                np.repeat(np.cumsum(2 * length) - 2 * length,
                                                          2 * length))
    pairs = flat[starts]
    ints = np.concatenate([head[:, [0, 4, 5, 6]].ravel(), pairs])
    if not (np.isfinite(head).all() and (ints == np.round(ints)).all() and (ints >= 0).all()
            and head[:, 0].max() < 2**53 and (head[:, 4:7] <= 255).all()
            and (pairs < 2**32).all()):
        return None
    points = np.zeros(len(head), dtype=POINT_RECORD)
    points["id"] = head[:, 0].astype(np.uint64)
    points["xyz"] = head[:, 1:4]
    points["rgb"] = head[:, 4:7].astype(np.uint8)
    points["error"] = head[:, 7]
    points["length"] = length
    tr = np.zeros(len(pairs) // 2, dtype=TRACK_ELEMENT)
    tr["image"], tr["idx"] = pairs[0::2].astype(np.uint32), pairs[1::2].astype(np.uint32)
    return points, tr, where


def _read_points_txt_lines(path: Path) -> tuple[np.ndarray, np.ndarray, I64]:
    rows, tracks, where = [], [], []
    for line, text in _data_lines(path):
        tok = text.split()
        if len(tok) < 8 or (len(tok) - 8) % 2:
            raise InputError(path, "expected POINT3D_ID X Y Z R G B ERROR and (IMAGE_ID "
                             f"POINT2D_IDX) pairs, found {counted(len(tok), 'token')}", line=line)
        xyz_err = _nums(path, line, tok[1:4] + tok[7:8], "a number", float)
        ints = np.concatenate([_nums(path, line, [tok[0]], "an integer", int),
                               _nums(path, line, tok[4:7] + tok[8:], "an integer", int,
                                     MAX_ID32)])
        if ((ints[1:4] < 0) | (ints[1:4] > 255)).any():
            raise InputError(path, "expected R G B in 0..255", line=line)
        if (ints[4:] < 0).any():
            raise InputError(path, "expected non-negative IMAGE_ID and POINT2D_IDX",
                             line=line)
        tracks.append(ints[4:])
        rows.append((ints[0], xyz_err[:3], ints[1:4], xyz_err[3], (len(tok) - 8) // 2))
        where.append(line)
    points = np.zeros(len(rows), dtype=POINT_RECORD)
    if rows:
        points["id"] = [r[0] for r in rows]
        points["xyz"] = [r[1] for r in rows]
        points["rgb"] = [r[2] for r in rows]
        points["error"] = [r[3] for r in rows]
        points["length"] = [r[4] for r in rows]
    flat = np.concatenate(tracks) if tracks else np.zeros(0, dtype=np.int64)
    tr = np.zeros(len(flat) // 2, dtype=TRACK_ELEMENT)
    tr["image"], tr["idx"] = flat[0::2], flat[1::2]
    return points, tr, np.array(where, dtype=np.int64)


# ------------------------------------------------------------------------------ assembling


def _pos(path: Path, where: str) -> dict[str, Any]:
    if where.startswith("line "):
        return {"line": int(where[5:])}
    return {"record": where}


def _unique(path: Path, ids: I64, pos: Callable[[int], dict[str, Any]], what: str,
            ) -> None:
    order = np.argsort(ids, kind="stable")
    dup = np.flatnonzero(np.diff(ids[order]) == 0)
    if len(dup):
        k = int(order[dup[0] + 1])
        raise InputError(path, f"duplicate {what} id {ids[k]}", **pos(k))


def _track_lengths(blocks: list[np.ndarray]) -> I64 | None:
    """Keypoints referencing each point id, by ascending id (a guess at the track lengths)."""
    ids = np.concatenate([b["id"] for b in blocks]) if blocks else np.zeros(0, np.uint64)
    ids = ids[ids != INVALID_ID_U64]
    if not len(ids):
        return None
    if int(ids.max()) < 8 * len(ids) + 1024:  # dense ids: a histogram, no sort
        counts = np.bincount(ids.astype(np.int64))
        return counts[counts > 0].astype(np.int64)
    _, counts = np.unique(ids, return_counts=True)
    return counts.astype(np.int64)


def read_model(path: str | Path, step: Step | None = None) -> ColmapModel:
    """Parse a COLMAP model into arrays, validating ids and cross references; ``step`` is
    told each file's size as it is read.

    Raises
    ------
    InputError
        With the file and the line (text) or byte offset (binary) of the first problem.
    """
    d = locate(path)
    if d is None:
        raise InputError(path, "no COLMAP model (cameras, images, points3D .bin or .txt) "
                         "found")
    found = _model_files(d)
    assert found is not None
    files, binary = found
    ext = ".bin" if binary else ".txt"
    # poses only: no points3D file, or an empty one
    has_points = "points3D" in files and files["points3D"].stat().st_size > 0
    files = {"points3D": d / f"points3D{ext}", **files}
    say = _ByFile(step)
    if binary:
        cams = say.read(files["cameras"], _read_cameras_bin)
        imgs, blocks = say.read(files["images"], _read_images_bin)
        if has_points:
            pts, tracks, where = say.read(
                files["points3D"], lambda f: _read_points_bin(f, _track_lengths(blocks)))
    else:
        cams = say.read(files["cameras"], _read_cameras_txt)
        imgs, blocks = say.read(files["images"], _read_images_txt)
        if has_points:
            pts, tracks, where = say.read(files["points3D"], _read_points_txt)
    if not has_points:
        pts, tracks = np.zeros(0, POINT_RECORD), np.zeros(0, TRACK_ELEMENT)
        where = np.zeros(0, dtype=np.int64)
    passthrough = _rigs_frames(d, ext, say)
    cam_ids = np.array([c[0] for c in cams], dtype=np.int64)
    _unique(files["cameras"], cam_ids, lambda k: _pos(files["cameras"], cams[k][5]), "camera")
    img_ids = np.array([r[0] for r in imgs], dtype=np.int64)
    _unique(files["images"], img_ids, lambda k: _pos(files["images"], imgs[k][5]), "image")
    img_cam = np.array([r[3] for r in imgs], dtype=np.int64)
    missing = ~np.isin(img_cam, cam_ids)
    if missing.any():
        k = int(np.argmax(missing))
        raise InputError(files["images"], f"image {img_ids[k]} references camera "
                         f"{img_cam[k]}, which is not in {files['cameras'].name}",
                         **_pos(files["images"], imgs[k][5]))
    _check_rigs_frames(d, ext, passthrough, cam_ids, img_ids)
    pt_ids = pts["id"].astype(np.int64)

    def pt_pos(k: int) -> dict[str, Any]:
        return {"record": f"byte {where[k]}"} if binary else {"line": int(where[k])}

    _unique(files["points3D"], pt_ids, pt_pos, "point3D")

    # sort images and points by id; keypoint blocks follow their image
    io = np.argsort(img_ids, kind="stable")
    po = np.argsort(pt_ids, kind="stable")
    counts = np.array([len(blocks[k]) for k in io], dtype=np.int64)
    p2d = np.concatenate([blocks[k] for k in io]) if len(io) else np.zeros(0, KEYPOINT)
    offsets = np.concatenate([[0], np.cumsum(counts)])
    raw_pid = p2d["id"]
    p2d_pid = np.where(raw_pid == INVALID_ID_U64, -1, raw_pid.astype(np.int64))
    if not len(pts):
        if has_points and (p2d_pid >= 0).any():  # a file of no points, but references
            k = int(np.argmax(p2d_pid >= 0))
            img = int(np.searchsorted(offsets, k, side="right") - 1)
            raise InputError(files["images"], f"image {img_ids[io[img]]}: point2D "
                             f"{k - offsets[img]} references point3D {p2d_pid[k]}, but "
                             f"{files['points3D'].name} holds no point (a cut file? a "
                             "poses-only model has no points3D file, or an empty one)",
                             **_pos(files["images"], imgs[io[img]][5]))
        p2d_pid[:] = -1  # no points3D file, or an empty one: poses only, no observation
    length = pts["length"].astype(np.int64)
    if (np.diff(pt_ids) > 0).all():  # COLMAP writes points sorted by id
        tlen, tr = length, tracks
    else:
        first = np.concatenate([[0], np.cumsum(length)])[:-1]
        tlen = length[po]
        starts = np.repeat(first[po] - (np.cumsum(tlen) - tlen), tlen)
        tr = tracks[starts + np.arange(len(starts))]
    model = ColmapModel(
        camera_id=cam_ids,
        camera_model=np.array([c[1] for c in cams], dtype=np.int64),
        camera_width=np.array([c[2] for c in cams], dtype=np.int64),
        camera_height=np.array([c[3] for c in cams], dtype=np.int64),
        camera_params=tuple(c[4] for c in cams),
        image_id=img_ids[io],
        image_camera_id=img_cam[io],
        image_qvec=np.array([imgs[k][1] for k in io], dtype=np.float64).reshape(-1, 4),
        image_tvec=np.array([imgs[k][2] for k in io], dtype=np.float64).reshape(-1, 3),
        image_name=tuple(imgs[k][4] for k in io),
        p2d_offsets=offsets,
        p2d_xy=np.stack([p2d["x"], p2d["y"]], axis=-1).astype(np.float64),
        p2d_point_id=p2d_pid,
        point_id=pt_ids[po],
        point_xyz=pts["xyz"][po].astype(np.float64),
        point_rgb=pts["rgb"][po].astype(np.uint8),
        point_error=pts["error"][po].astype(np.float64),
        track_offsets=np.concatenate([[0], np.cumsum(tlen)]),
        track_image_id=tr["image"].astype(np.int64),
        track_p2d_idx=tr["idx"].astype(np.int64),
        passthrough=passthrough,
        binary=binary,
    )
    if not (np.isfinite(model.point_xyz).all() and np.isfinite(model.point_error).all()):
        k = int(po[np.argmax(~(np.isfinite(model.point_xyz).all(1)
                                & np.isfinite(model.point_error)))])
        raise InputError(files["points3D"], f"point3D {pt_ids[k]} has non-finite "
                         "coordinates or error", **pt_pos(k))
    _check_references(model, files, lambda k: pt_pos(int(po[k])),
                      [imgs[k][5] for k in io])
    return model


def _check_references(
    m: ColmapModel,
    files: dict[str, Path],
    pt_pos: Callable[[int], dict[str, Any]],
    img_where: list[str],
) -> None:
    """Tracks point at existing keypoints that point back, and vice versa."""
    pfile, ifile = files["points3D"], files["images"]
    owner = np.repeat(np.arange(len(m.point_id)), np.diff(m.track_offsets))
    view = index_of(m.image_id, m.track_image_id)
    bad = view >= len(m.image_id)
    if bad.any():
        k = int(np.argmax(bad))
        raise InputError(pfile, f"point3D {m.point_id[owner[k]]} references image "
                         f"{m.track_image_id[k]}, which is not in {ifile.name}",
                         **pt_pos(int(owner[k])))
    nkp = np.diff(m.p2d_offsets)
    bad = m.track_p2d_idx >= nkp[view]
    if bad.any():
        k = int(np.argmax(bad))
        raise InputError(pfile, f"point3D {m.point_id[owner[k]]} references point2D "
                         f"{m.track_p2d_idx[k]} of image {m.track_image_id[k]}, which has "
                         f"{nkp[view[k]]}", **pt_pos(int(owner[k])))
    has = m.p2d_point_id >= 0
    missing = has.copy()
    missing[has] = index_of(m.point_id, m.p2d_point_id[has]) >= len(m.point_id)
    if missing.any():
        k = int(np.argmax(missing))
        img = int(np.searchsorted(m.p2d_offsets, k, side="right") - 1)
        raise InputError(ifile, f"image {m.image_id[img]}: point2D {k - m.p2d_offsets[img]} "
                         f"references point3D {m.p2d_point_id[k]}, which is not in "
                         f"{pfile.name}", **_pos(ifile, img_where[img]))
    back = m.p2d_point_id[m.p2d_offsets[view] + m.track_p2d_idx]
    bad = back != m.point_id[owner]
    if bad.any():
        k = int(np.argmax(bad))
        raise InputError(pfile, f"point3D {m.point_id[owner[k]]}: its track lists point2D "
                         f"{m.track_p2d_idx[k]} of image {m.track_image_id[k]}, which "
                         f"references point3D {back[k]}", **pt_pos(int(owner[k])))
    if has.sum() != len(m.track_image_id):
        # every referencing keypoint is in some track, else counts would differ
        raise InputError(ifile, f"{counted(int(has.sum()), 'keypoint')} reference points3D, "
                         f"but the tracks hold {len(m.track_image_id)} elements")


@dataclass(frozen=True)
class ColmapSource(Source):
    """What a Scene read from COLMAP keeps to write COLMAP (``Scene.source``).

    Attributes
    ----------
    path : Path
        The model folder.
    binary : bool
    passthrough : dict of str to bytes
        ``rigs``/``frames`` files, verbatim, by file name.
    point_rgb : ndarray of uint8, shape (T, 3)
    parsed : ColmapModel, optional
        The whole model, where it was parsed (else :meth:`model` parses it on demand).
    """

    binary: bool
    passthrough: dict[str, bytes]
    point_rgb: NDArray[np.uint8]
    parsed: ColmapModel | None = None

    def model(self) -> ColmapModel:
        """The whole model: every keypoint and track, as needed to write it back."""
        return self.parsed if self.parsed is not None else read_model(self.path)


def _views(cameras: list[tuple[int, int, int, int, F64, str]], image_id: I64,
           image_camera_id: I64, qvec: F64, tvec: F64, path: str | Path,
           ) -> tuple[F64, tuple[CameraModel, ...], F64]:
    """Linear cameras ``K [R | t]`` (N, 3, 4), camera models and ``[R | t]`` of images.

    Each camera's K and model are made once, then gathered for its images (one camera per
    image, COLMAP's default, makes as many as there are images: no work per image beyond a
    lookup)."""
    cam_index = {c[0]: i for i, c in enumerate(cameras)}
    rows = []  # fx, fy, cx, cy of each camera
    has_focal = []  # the model has a focal length
    models = []
    for cid, model_id, width, height, params, _ in cameras:
        info = camera_models.model_by_id(model_id)
        assert info is not None  # checked when parsing
        values = params.tolist()
        columns = camera_models.linear_columns(info)
        rows.append([0.0] * 4 if columns is None else [values[i] for i in columns])
        has_focal.append(columns is not None)
        models.append(CameraModel(info.name, width, height, tuple(values), cid))
    focal = np.array(rows, dtype=np.float64).reshape(-1, 4)
    linear = np.array(has_focal, dtype=bool)
    which = np.array([cam_index[c] for c in image_camera_id.tolist()], dtype=np.int64)
    fx, fy, cx, cy = focal[which].T
    lacking = np.flatnonzero(~linear[which])
    if len(lacking):
        i = int(lacking[0])
        name = models[int(which[i])].model
        raise InputError(path, f"image {image_id[i]}: camera model {name} has no "
                         "focal length, so no linear camera")
    k = np.zeros((len(which), 3, 3))
    k[:, 0, 0], k[:, 1, 1], k[:, 0, 2], k[:, 1, 2], k[:, 2, 2] = fx, fy, cx, cy, 1.0
    zero = np.flatnonzero((qvec == 0).all(axis=1))
    if len(zero):
        raise InputError(path, f"image {image_id[int(zero[0])]}: its quaternion QW QX QY QZ "
                         "is zero, which is no rotation")
    rot = rotation_from_quaternion(qvec)
    rt = np.concatenate([rot, tvec[:, :, None]], axis=2)
    return k @ rt, tuple(models[c] for c in which.tolist()), rt


def _cameras_of(m: ColmapModel) -> list[tuple[int, int, int, int, F64, str]]:
    return [(int(m.camera_id[i]), int(m.camera_model[i]), int(m.camera_width[i]),
             int(m.camera_height[i]), m.camera_params[i], "") for i in range(len(m.camera_id))]


def to_scene(m: ColmapModel, path: str | Path, folder: Path | None = None) -> Scene:
    """The :class:`Scene` of a parsed model: one camera per registered image."""
    cams, models, rt = _views(_cameras_of(m), m.image_id, m.image_camera_id, m.image_qvec,
                              m.image_tvec, path)
    view = index_of(m.image_id, m.track_image_id)
    track = np.repeat(np.arange(len(m.point_id)), np.diff(m.track_offsets))
    xy = m.p2d_xy[m.p2d_offsets[view] + m.track_p2d_idx]
    source = ColmapSource(folder or Path(path), m.binary, m.passthrough, m.point_rgb, m)
    return Scene(
        cameras=cams,
        names=m.image_name,
        format=FORMAT,
        path=str(path),
        obs_track=track.astype(np.int64),
        obs_view=view.astype(np.int64),
        obs_xy=xy,
        points=m.point_xyz,
        point_ids=m.point_id,
        point_errors=m.point_error,
        camera_models=models,
        cam_from_world=rt,
        source=source,
    )


class _ByFile:
    """Reads a model's files one by one, telling ``step`` each one's size once read."""

    def __init__(self, step: Step | None) -> None:
        self.step = step or Quiet()

    def read(self, path: Path, parse: Callable[[Path], Any]) -> Any:
        """``parse(path)``, then the file's size counted."""
        out = parse(path)
        self.step.advance(path.stat().st_size)
        return out

    def done(self, *paths: Path) -> None:
        """``paths`` were read (together)."""
        self.step.advance(sum(p.stat().st_size for p in paths))


def _rigs_frames(d: Path, ext: str, say: _ByFile) -> dict[str, bytes]:
    """The rigs and frames files of the model in ``d``, whole (written back as they are)."""
    return {f"{part}{ext}": say.read(d / f"{part}{ext}", read_rig_frame)
            for part in EXTRA_PARTS if (d / f"{part}{ext}").is_file()}


def _check_rigs_frames(d: Path, ext: str, passthrough: dict[str, bytes], camera_ids: I64,
                       image_ids: I64) -> None:
    """What COLMAP (pycolmap 4) refuses in rigs and frames: a rig sensor that is no camera of
    the model, a frame of a rig that is not in the rigs file, a frame holding an image that
    is not in the images file, and an image in no frame (where a frames file exists)."""
    rows = {part: rig_frame_rows(d / f"{part}{ext}", passthrough[f"{part}{ext}"])
            for part in EXTRA_PARTS if f"{part}{ext}" in passthrough}
    cams = set(camera_ids.tolist())
    rig_ids = set()
    for row in rows.get("rigs", []):
        rig_ids.add(int(row[0]))
        sensors = [(row[2], row[3])] if int(row[1]) > 0 else []
        k = 4
        while k < len(row):
            sensors.append((row[k], row[k + 1]))
            k += 3 + (7 if row[k + 2] == "1" else 0)
        for kind, sensor in sensors:
            if kind == "CAMERA" and int(sensor) not in cams:
                raise InputError(d / f"rigs{ext}", f"rig {row[0]}: its sensor CAMERA {sensor} "
                                 f"is not in cameras{ext}")
    if "frames" not in rows:
        return
    images, framed = set(image_ids.tolist()), set()
    for row in rows["frames"]:
        if "rigs" in rows and int(row[1]) not in rig_ids:
            raise InputError(d / f"frames{ext}", f"frame {row[0]} is of rig {row[1]}, which "
                             f"is not in rigs{ext}")
        for k in range(10, len(row), 3):
            if row[k] == "CAMERA":
                if int(row[k + 2]) not in images:
                    raise InputError(d / f"frames{ext}", f"frame {row[0]} holds image "
                                     f"{row[k + 2]}, which is not in images{ext}")
                framed.add(int(row[k + 2]))
    alone = sorted(images - framed)
    if alone:
        raise InputError(d / f"images{ext}", f"image {alone[0]} is in no frame of "
                         f"frames{ext}" + (f" (nor are {len(alone) - 1} more)"
                                           if len(alone) > 1 else ""))


def _read_streaming(d: Path, files: dict[str, Path], path: str | Path,
                    step: Step | None = None) -> Scene:
    """A binary model through :mod:`lcfact.io.colmap.stream` (raises Fallback)."""
    say = _ByFile(step)
    cams = _read_cameras_bin(files["cameras"])
    cam_ids = [c[0] for c in cams]
    a = read_arrays(files["images"], files["points3D"])
    if len(set(cam_ids)) != len(cam_ids) or not np.isin(a.image_camera_id, cam_ids).all():
        raise Fallback
    say.done(files["cameras"], files["images"], files["points3D"])
    cameras, models, rt = _views(cams, a.image_id, a.image_camera_id, a.image_qvec,
                                 a.image_tvec, path)
    passthrough = _rigs_frames(d, ".bin", say)
    _check_rigs_frames(d, ".bin", passthrough, np.array(cam_ids), a.image_id)
    return Scene(
        cameras=cameras,
        names=a.image_name,
        format=FORMAT,
        path=str(path),
        obs_track=a.obs_track,
        obs_view=a.obs_image,
        obs_xy=a.obs_xy,
        points=a.point_xyz,
        point_ids=a.point_id,
        point_errors=a.point_error,
        camera_models=models,
        cam_from_world=rt,
        source=ColmapSource(d, True, passthrough, a.point_rgb),
    )


def read(path: str | Path, step: Step | None = None) -> Scene:
    """Read a COLMAP model (binary or text); see the module docstring. ``step`` is told each
    file's size as it is read.

    Binary models as COLMAP writes them are streamed (:mod:`lcfact.io.colmap.stream`);
    any other layout, and every damaged file, goes through :func:`read_model`.
    """
    d = locate(path)
    found = _model_files(d) if d is not None else None
    if d is not None and found is not None and found[1] and "points3D" in found[0] and \
            found[0]["points3D"].stat().st_size > 0:
        try:
            return _read_streaming(d, found[0], path, step)
        except Fallback:
            pass
    return to_scene(read_model(path, step), path, d)
