"""OpenMVG ``sfm_data.json`` (cereal's JSON archive of an ``SfM_Data``), converted to COLMAP.

The layout is cereal's (``src/openMVG/sfm/sfm_data_io_cereal.hpp`` and each type's
``save``/``load``): ``sfm_data_version``, ``root_path``, then four maps written as lists of
``{"key": k, "value": v}``:

* ``views``: polymorphic pointers to a ``View`` (``local_path``, ``filename``, ``width``,
  ``height``, ``id_view``, ``id_intrinsic``, ``id_pose``); ``4294967295`` is OpenMVG's
  ``UndefinedIndexT``;
* ``intrinsics``: polymorphic pointers; a type's name (``polymorphic_name``) is written with
  the first pointer of that type, whose ``polymorphic_id`` has the high bit set (0x80000001 for
  the first name of the archive), and later pointers of the type give the id alone
  (``polymorphic_id`` 1). 0x40000000 marks the declared type itself (a plain ``View``), 0 a null
  pointer. Likewise a ``ptr_wrapper`` ``id`` with the high bit set carries its ``data``, and an id
  without it refers back to data written before;
* ``extrinsics``: ``rotation`` (3x3, row by row) and ``center``; X_cam = R (X - C);
* ``structure``: landmarks with ``X`` and ``observations`` (view id -> ``id_feat``, ``x``).

Fields of a base class may sit under cereal's ``value0`` (``cereal::base_class``, as the
spherical camera writes its width and height); both spellings are read.

Conventions converted on reading (``docs/conventions.md`` §11.3): OpenMVG's pixel centres are
at integers (its image undistortion samples pixel (i, j) at (i, j)), COLMAP's at integer + 0.5,
so observations and principal points get + 0.5; the camera models map exactly to COLMAP's:
``pinhole`` -> SIMPLE_PINHOLE, ``pinhole_radial_k1`` -> SIMPLE_RADIAL, ``pinhole_radial_k3`` ->
FULL_OPENCV (k1, k2, 0, 0, k3), ``pinhole_brown_t2`` -> FULL_OPENCV (k1, k2, t1, t2, k3),
``fisheye`` -> OPENCV_FISHEYE; ``spherical`` views are not reconstructed.
"""

from __future__ import annotations

import gc
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lcfact.errors import InputError
from lcfact.io.converted import ConvertedSource, Unreconstructed
from lcfact.io.text import decode, read_bytes
from lcfact.scene import CameraModel, Scene
from lcfact.types import F64, I64

FORMAT = "openmvg"

UNDEFINED = 2**32 - 1
"""OpenMVG's ``UndefinedIndexT``: a view without a pose or without intrinsics."""
_MSB = 0x80000000
"""cereal: an id with this bit is new (its name or data follow)."""
_MSB2 = 0x40000000
"""cereal: a polymorphic pointer to the declared type itself (no name needed)."""

USUAL_NAMES = ("sfm_data.json", "reconstruction_sequential/sfm_data.json",
               "reconstruction_global/sfm_data.json", "reconstruction/sfm_data.json",
               "reconstruction_sequential/sfm_data.bin", "reconstruction_global/sfm_data.bin",
               "sfm_data.bin")
"""Where a folder holds its scene: OpenMVG's pipelines (``SfM_SequentialPipeline.py``,
``SfM_GlobalPipeline.py``) write ``reconstruction_sequential/`` or ``reconstruction_global/``
(``matches/sfm_data.json`` is the image listing before any pose, and is not looked for). A
binary ``sfm_data.bin`` is found only to be refused with the conversion command."""
_SNIFF_BYTES = 1 << 20
_MODELS = {
    "pinhole": ("SIMPLE_PINHOLE", None, 0),
    "pinhole_radial_k1": ("SIMPLE_RADIAL", "disto_k1", 1),
    "pinhole_radial_k3": ("FULL_OPENCV", "disto_k3", 3),
    "pinhole_brown_t2": ("FULL_OPENCV", "disto_t2", 5),
    "fisheye": ("OPENCV_FISHEYE", "fisheye", 4),
}
"""OpenMVG intrinsic type -> (COLMAP model, the key of its distortion list, its length)."""
_REFUSED = {"spherical": "spherical camera: no 3x4 projection matrix"}
KNOWN_TYPES = (*_MODELS, *_REFUSED)


def _head(path: Path) -> bytes | None:
    try:
        with open(path, "rb") as f:
            return f.read(_SNIFF_BYTES)
    except OSError:
        return None


def _is_json(head: bytes) -> bool:
    return head.lstrip(b"\xef\xbb\xbf \t\r\n").startswith(b"{") and b'"sfm_data_version"' in head


def _is_binary(head: bytes) -> bool:
    """cereal's portable binary archive of an SfM_Data: an endianness byte, then the version
    string (8-byte length, then e.g. ``0.3``)."""
    if len(head) < 12 or head[0] not in (0, 1):
        return False
    n = int.from_bytes(head[1:9], "little" if head[0] == 1 else "big")
    return 1 <= n <= 16 and re.fullmatch(rb"\d+(\.\d+)*", head[9:9 + n]) is not None


def locate(path: Path) -> Path | None:
    """The ``sfm_data`` file ``path`` is, or holds under one of :data:`USUAL_NAMES` (else as
    the only ``*.json`` file of the folder that is one).

    A file is recognised by its first MiB: a JSON object naming ``"sfm_data_version"``, or a
    cereal portable binary archive named ``*.bin`` (recognised to be refused with a message).
    """
    p = Path(path)
    try:
        if p.is_dir():
            for name in USUAL_NAMES:
                f = p / name
                if f.is_file() and locate(f) is not None:
                    return f
            # else the only *.json of the folder that is an sfm_data file (any name)
            found = [f for f in sorted(p.glob("*.json")) if f.is_file()
                     and (head := _head(f)) is not None and _is_json(head)]
            return found[0] if len(found) == 1 else None
        if not p.is_file():
            return None
    except OSError:
        return None
    head = _head(p)
    if head is None:
        return None
    if _is_json(head) or (p.suffix == ".bin" and _is_binary(head)):
        return p
    return None


def files(found: Path) -> tuple[Path, ...]:
    """Every file reading ``found`` reads: the file alone."""
    return (found,)


def _where(parent: str, key: str | int) -> str:
    return f"{parent}[{key}]" if isinstance(key, int) else (f"{parent}.{key}" if parent else key)


def _found(value: Any) -> str:
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:37] + "..."


class _Reader:
    """The checks of one file: every message names the JSON path of what is wrong."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.type_names: dict[int, str] = {}
        self.shared: dict[int, Any] = {}

    def fail(self, where: str, message: str) -> InputError:
        return InputError(self.path, f"{where}: {message}" if where else message)

    def get(self, obj: Any, key: str, where: str) -> Any:
        if not isinstance(obj, dict):
            raise self.fail(where, f"expected an object, found {_found(obj)}")
        if key not in obj:
            raise InputError(self.path, f"missing key {_where(where, key)}")
        return obj[key]

    def field(self, obj: dict[str, Any], key: str, where: str) -> tuple[Any, str]:
        """``obj[key]``, also found under cereal's ``value0`` (a base class's fields)."""
        node, at = obj, where
        for _ in range(4):
            if key in node:
                return node[key], _where(at, key)
            base = node.get("value0")
            if not isinstance(base, dict):
                break
            node, at = base, _where(at, "value0")
        raise InputError(self.path, f"missing key {_where(where, key)}")

    def integer(self, value: Any, where: str, what: str = "an integer") -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(where, f"expected {what}, found {_found(value)}")
        return value

    def index(self, value: Any, where: str, what: str = "an id") -> int:
        """An OpenMVG ``IndexT``: an integer 0..4294967295."""
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= UNDEFINED:
            raise self.fail(where, f"expected {what} (an integer 0..{UNDEFINED}), found "
                            f"{_found(value)}")
        return value

    def number(self, value: Any, where: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(where, f"expected a number, found {_found(value)}")
        if not math.isfinite(value):
            raise self.fail(where, f"expected a finite number, found {_found(value)}")
        return float(value)

    def numbers(self, value: Any, shape: tuple[int, ...], where: str) -> F64:
        what = f"{shape[0]} numbers" if len(shape) == 1 else \
            f"a {'x'.join(map(str, shape))} array of numbers"
        try:
            a = np.array(value, dtype=np.float64)
        except (ValueError, TypeError):
            a = None
        ok = (a is not None and a.shape == shape and _plain_numbers(value))
        if not ok or a is None:
            raise self.fail(where, f"expected {what}, found {_found(value)}")
        if not np.isfinite(a).all():
            raise self.fail(where, f"expected finite numbers, found {_found(value)}")
        return a

    def entries(self, doc: dict[str, Any], key: str) -> list[tuple[int, Any, str]]:
        """A cereal map: (key, value, JSON path of the value) per entry, keys unique."""
        items = doc.get(key, [])
        if not isinstance(items, list):
            raise self.fail(key, f"expected a list of key/value entries, found {_found(items)}")
        out = []
        seen: set[int] = set()
        for i, e in enumerate(items):
            where = f"{key}[{i}]"
            k = self.index(self.get(e, "key", where), f"{where}.key")
            if k in seen:
                raise self.fail(f"{where}.key", f"id {k} given twice")
            seen.add(k)
            out.append((k, self.get(e, "value", where), f"{where}.value"))
        return out

    def pointer(self, value: Any, where: str) -> tuple[str | None, Any, str]:
        """A cereal polymorphic shared pointer: (type name, or None for the declared type or
        a null pointer; its data, or None for null; the data's JSON path)."""
        if not isinstance(value, dict):
            raise self.fail(where, f"expected an object, found {_found(value)}")
        if "ptr_wrapper" not in value and "polymorphic_id" not in value:
            return value.get("polymorphic_name"), value, where  # written by hand, no pointer
        name: str | None = None
        if "polymorphic_id" in value:
            pid = self.integer(value["polymorphic_id"], f"{where}.polymorphic_id")
            if pid == 0:
                return None, None, where
            if pid & _MSB:
                got = self.get(value, "polymorphic_name", where)
                if not isinstance(got, str):
                    raise self.fail(f"{where}.polymorphic_name",
                                    f"expected a type name, found {_found(got)}")
                name = self.type_names[pid & ~_MSB] = got
            elif not pid & _MSB2:
                if pid not in self.type_names:
                    raise self.fail(f"{where}.polymorphic_id", f"polymorphic_id {pid} is "
                                    "referenced before a polymorphic_name was given for it")
                name = self.type_names[pid]
        else:
            name = value.get("polymorphic_name")
        at = f"{where}.ptr_wrapper"
        wrapper = self.get(value, "ptr_wrapper", where)
        if "id" not in wrapper and "data" in wrapper:
            return name, wrapper["data"], f"{at}.data"
        sid = self.integer(self.get(wrapper, "id", at), f"{at}.id")
        if sid & _MSB:
            data = self.shared[sid & ~_MSB] = self.get(wrapper, "data", at)
        elif sid in self.shared:
            data = self.shared[sid]
        else:
            raise self.fail(f"{at}.id", f"ptr_wrapper id {sid} is referenced before its data "
                            "was given")
        return name, data, f"{at}.data"


def _plain_numbers(value: Any) -> bool:
    """No booleans or strings hiding in a nested list that numpy accepted as numbers."""
    if isinstance(value, list):
        return all(_plain_numbers(v) for v in value)
    return isinstance(value, (int, float)) and not isinstance(value, bool)


_NUMBER = (int, float)
_SENTINEL = "lcfact: structure parsed apart"
_WHITE = b" \t\r\n"
_OBS = b'{"key":#,"value":{"id_feat":#,"x":[#,#]}}'
_LANDMARK_HEAD = b'{"key":#,"value":{"X":[#,#,#],"observations":['
"""An observation and a landmark's head with their numbers as ``#``, white space removed (an
``e`` after a non-digit is a key's letter, never an exponent)."""
_MAX_DIGITS = 18
_REDUCED = re.compile(rb"\[(?:L(?:@(?:,@)*)?;(?:,L(?:@(?:,@)*)?;)*)?\]")


def _fast_parse(found: Path, data: bytes) -> tuple[Any, Landmarks | None]:
    """The document parsed with ``structure`` read apart, straight from the bytes into arrays,
    when it is laid out as cereal writes it (any white space, cereal's keys in cereal's
    order, nothing but numbers in them); (None, None) otherwise: then the general path parses
    the whole file (and reports what is wrong, with its position).

    No Python object is made per observation: at 10^6 observations (a 416 MB file) this takes
    about half the general path's time. It accepts a few number spellings JSON does not (a
    leading zero); everything else not JSON goes the general path."""
    split = _split_structure(data)
    if split is None:
        return None, None
    rest, span = split
    landmarks = _span_landmarks(span)
    del span
    if landmarks is None:
        return None, None
    try:
        doc = _loads(decode(found, rest))
    except (InputError, json.JSONDecodeError, RecursionError):
        return None, None
    if not isinstance(doc, dict) or doc.get("structure") != _SENTINEL:
        return None, None
    return doc, landmarks


def _split_structure(data: bytes) -> tuple[bytes, NDArray[np.uint8]] | None:
    """(the file with its ``structure`` array replaced by a sentinel string, that array's
    bytes without white space), the array taken to end at the ``]`` before
    ``"control_points"`` (cereal's next key) or before the document's closing brace;
    :func:`_span_landmarks` then checks that it is one whole array, so a wrong guess only
    sends the file the general way. (Outside strings, which cannot hold an unescaped ``"``,
    the first ``"structure"`` key is the same with and without white space.)"""
    match = re.search(rb'"structure"[ \t\r\n]*:[ \t\r\n]*\[', data)
    if match is None:
        return None
    begin = match.end() - 1
    end = _array_end(data, begin, _WHITE + b",")
    squeezed = data.translate(None, _WHITE)  # one pass, no copy of the array's 400 MB
    s_begin = squeezed.find(b'"structure":[') + len(b'"structure":')
    s_end = _array_end(squeezed, s_begin, b",")
    if end is None or s_end is None or s_begin < len(b'"structure":'):
        return None
    span = np.frombuffer(squeezed, np.uint8, count=s_end + 1 - s_begin, offset=s_begin)
    return data[:begin] + json.dumps(_SENTINEL).encode() + data[end + 1:], span


def _array_end(data: bytes, begin: int, between: bytes) -> int | None:
    """The ``]`` before ``"control_points"`` (or before the last ``}``), with only
    ``between`` bytes after it."""
    after = data.find(b'"control_points"', begin)
    stop = after if after >= 0 else data.rfind(b"}")
    end = data.rfind(b"]", begin, stop)
    return end if end >= 0 and not data[end + 1:stop].strip(between) else None


def _span_landmarks(arr: NDArray[np.uint8]) -> Landmarks | None:
    """:data:`Landmarks` of a ``structure`` array's bytes (white space removed) laid out as
    cereal writes it, or None if it is laid out otherwise (then the general path reads it)."""
    num = _number_bytes(arr)
    if num is None:
        return None
    start = num & ~_shift(num, False)
    keep = ~num | start
    skeleton = np.where(start[keep], np.uint8(ord("#")), arr[keep]).tobytes()
    reduced = (skeleton.replace(_OBS, b"@").replace(_LANDMARK_HEAD, b"L")
               .replace(b"]}}", b";"))
    if _REDUCED.fullmatch(reduced) is None:
        return None
    r = np.frombuffer(reduced, np.uint8)
    heads = np.flatnonzero(r == ord("L"))
    obs = np.flatnonzero(r == ord("@"))
    counts = np.diff(np.searchsorted(obs, np.append(heads, len(r)))).astype(np.int64)
    t, m = len(heads), len(obs)
    begin = np.flatnonzero(start)
    if len(begin) != 4 * (t + m):
        return None
    end = np.flatnonzero(num & ~_shift(num, False, back=True)) + 1
    # number runs in file order: per landmark its key and X (3), per observation its view,
    # id_feat (not needed) and x (2)
    before = np.cumsum(counts) - counts
    head = 4 * (np.arange(t) + before)
    pos = 4 * (np.repeat(np.arange(t), counts) + 1 + np.arange(m))
    id_runs = np.concatenate([head, pos])
    ids = _integers(arr, begin[id_runs], end[id_runs])
    if ids is None or (ids > UNDEFINED).any():
        return None
    float_runs = np.sort(np.concatenate([head[:, None] + np.arange(1, 4),
                                         pos[:, None] + np.arange(2, 4)], axis=None))
    # the float runs alone, each followed by a space (the byte after a run is no number byte)
    mark = np.zeros(len(arr) + 1, np.int8)
    mark[begin[float_runs]] = 1
    mark[end[float_runs]] = -1
    inside = np.cumsum(mark[:-1], dtype=np.int8).view(bool)
    text = arr.copy()
    text[end[float_runs]] = ord(" ")
    inside[end[float_runs]] = True
    try:
        values = np.fromstring(text[inside].tobytes(), dtype=np.float64, sep=" ")
    except ValueError:
        return None
    if len(values) != 3 * t + 2 * m or not np.isfinite(values).all():
        return None
    xyz = values[np.searchsorted(float_runs, head + 1)[:, None] + np.arange(3)]
    xy = values[np.searchsorted(float_runs, pos + 2)[:, None] + np.arange(2)]
    return ids[:t], xyz, counts, ids[t:], xy


def _shift(a: NDArray[Any], fill: Any, back: bool = False) -> NDArray[Any]:
    """``a`` moved one place later (each entry sees its predecessor), or earlier."""
    pad = np.array([fill], dtype=a.dtype)
    return np.concatenate([a[1:], pad]) if back else np.concatenate([pad, a[:-1]])


def _number_bytes(arr: NDArray[np.uint8]) -> NDArray[np.bool_] | None:
    """Which bytes are in numbers (digits, ``.``, signs, an ``e``/``E`` after a digit; other
    ``e`` are keys' letters), or None where the runs are not JSON numbers as far as
    ``np.fromstring`` would take other spellings: a sign only first or after an exponent
    (``+`` only there), ``.`` between digits, an exponent before a digit or sign. Anything else
    ``np.fromstring`` rejects or splits into more numbers than the layout has."""
    if not len(arr):
        return np.zeros(0, bool)
    digit = (arr >= ord("0")) & (arr <= ord("9"))
    e = ((arr | 32) == ord("e")) & _shift(digit, False)
    sign = (arr == ord("-")) | (arr == ord("+"))
    dot = arr == ord(".")
    num = digit | e | sign | dot
    n = len(arr)

    def at(mask: NDArray[np.bool_], idx: NDArray[np.intp]) -> NDArray[np.bool_]:
        out: NDArray[np.bool_] = mask[np.clip(idx, 0, n - 1)] & (idx >= 0) & (idx < n)
        return out

    s_idx, d_idx, e_idx = np.flatnonzero(sign), np.flatnonzero(dot), np.flatnonzero(e)
    first = ~at(num, s_idx - 1)
    ok = (((first & (arr[s_idx] == ord("-"))) | at(e, s_idx - 1)).all()
          and (at(digit, d_idx - 1) & at(digit, d_idx + 1)).all()
          and (at(digit, e_idx + 1) | at(sign, e_idx + 1)).all())
    return num if ok else None


def _integers(arr: NDArray[np.uint8], begin: I64, end: I64) -> I64 | None:
    """The non-negative integers written in the runs ``arr[begin:end]``, or None if some run
    is not all digits (a float, a sign) or too long."""
    length = end - begin
    if not len(length):
        return np.zeros(0, np.int64)
    if length.max() > _MAX_DIGITS:
        return None
    value = np.zeros(len(begin), np.int64)
    for k in range(int(length.max())):
        live = length > k
        d = arr[np.where(live, begin + k, 0)].astype(np.int64) - ord("0")
        if ((d < 0) | (d > 9))[live].any():
            return None
        value = np.where(live, value * 10 + d, value)
    return value


def _loads(text: str) -> Any:
    """``json.loads`` with the cyclic garbage collector paused: parsing millions of small
    objects otherwise triggers collections that traverse them all, again and again (2x the
    parse time at 10^6 observations); JSON objects hold no cycles."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        return json.loads(text)
    finally:
        if enabled:
            gc.enable()


def read(path: str | Path) -> Scene:
    """Read an OpenMVG ``sfm_data.json`` (or a folder holding one) into COLMAP's conventions.

    Views without a pose, without intrinsics, with an intrinsic id the file does not define,
    or with a spherical camera are kept as unreconstructed images; observations in them are
    dropped (with a note).

    Raises
    ------
    InputError
        For invalid JSON (with its line and column), a missing or mistyped field (with its
        JSON path), an unknown intrinsic type, a polymorphic or pointer id used before it was
        defined, non-finite numbers, observations of views the file does not have, or a
        binary ``sfm_data.bin``.
    """
    p = Path(path)
    found = locate(p) if p.is_dir() else p
    if found is None:
        raise InputError(path, "no OpenMVG sfm_data.json here (looked for "
                         f"{', '.join(n for n in USUAL_NAMES if n.endswith('.json'))})")
    data = read_bytes(found)
    if found.suffix == ".bin" and _is_binary(data[:64]):
        raise InputError(found, "OpenMVG's binary sfm_data is not read; convert it to JSON "
                         f"first: openMVG_main_ConvertSfM_DataFormat -i {found.name} -o "
                         f"{found.with_suffix('.json').name}")
    doc, landmarks = _fast_parse(found, data)
    if doc is None:  # the general path: every object parsed, every error with its position
        text = decode(found, data)
        del data
        try:
            doc = _loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(found, f"invalid JSON: {exc.msg} (column {exc.colno})",
                             line=exc.lineno) from None
        except RecursionError:
            raise InputError(found, "invalid JSON: nested too deeply") from None
        del text
    else:
        del data
    r = _Reader(found)
    if not isinstance(doc, dict) or "sfm_data_version" not in doc:
        raise InputError(found, "expected an OpenMVG sfm_data JSON object with "
                         f"'sfm_data_version', found {_found(doc)}")
    version = doc["sfm_data_version"]
    if not isinstance(version, str):
        raise r.fail("sfm_data_version", f"expected a version string, found {_found(version)}")
    # cereal reads views before intrinsics: polymorphic names are numbered in that order
    views = [(k, *r.pointer(v, where)) for k, v, where in r.entries(doc, "views")]
    intrinsics = {k: (*r.pointer(v, where), where) for k, v, where in r.entries(doc, "intrinsics")}
    poses = {k: (v, where) for k, v, where in r.entries(doc, "extrinsics")}

    models: dict[int, CameraModel | str] = {}
    for k, (name, data_, at, _) in intrinsics.items():
        models[k] = _intrinsic(r, k, name, data_, at)

    names: list[str] = []
    view_ids: list[int] = []
    kept_cams: list[CameraModel] = []
    rotations: list[F64] = []
    centers: list[F64] = []
    pose_paths: list[str] = []
    unreconstructed: list[Unreconstructed] = []
    all_view_ids: set[int] = set()
    for key, _name, view, at in views:
        if view is None:
            raise r.fail(at, "null view pointer")
        all_view_ids.add(key)
        filename, f_at = r.field(view, "filename", at)
        local, _ = r.field(view, "local_path", at) if _has(view, "local_path") else ("", "")
        if not isinstance(filename, str) or not isinstance(local, str):
            raise r.fail(f_at, f"expected a file name, found {_found(filename)}")
        name = filename if local.strip("/") == "" else f"{local.rstrip('/')}/{filename}"
        id_i, i_at = r.field(view, "id_intrinsic", at)
        id_p, p_at = r.field(view, "id_pose", at)
        id_i, id_p = r.index(id_i, i_at), r.index(id_p, p_at)
        reason = None
        if id_p == UNDEFINED:
            reason = "no pose (id_pose undefined)"
        elif id_p not in poses:
            reason = f"no pose (pose {id_p} is not in extrinsics)"
        elif id_i == UNDEFINED:
            reason = "no intrinsics (id_intrinsic undefined)"
        elif id_i not in models:
            reason = f"no intrinsics (intrinsic {id_i} is not in intrinsics)"
        elif isinstance(models[id_i], str):
            reason = str(models[id_i])
        if reason is not None:
            unreconstructed.append(Unreconstructed(name, reason))
            continue
        pose, pose_at = poses[id_p]
        rotations.append(r.numbers(r.get(pose, "rotation", pose_at), (3, 3),
                                   f"{pose_at}.rotation"))
        centers.append(r.numbers(r.get(pose, "center", pose_at), (3,), f"{pose_at}.center"))
        pose_paths.append(pose_at)
        cm = models[id_i]
        assert isinstance(cm, CameraModel)
        kept_cams.append(cm)
        names.append(name)
        view_ids.append(key)

    notes: list[str] = []
    n = len(names)
    rot = np.array(rotations).reshape(n, 3, 3)
    c = np.array(centers).reshape(n, 3)
    _check_rotations(r, rot, pose_paths, notes)
    cam_from_world = np.concatenate([rot, -(rot @ c[:, :, None])], axis=2)
    kmat = np.array([_k(cm) for cm in kept_cams]).reshape(n, 3, 3)
    if landmarks is None:
        landmarks = _parsed_landmarks(r, doc.get("structure", []))
    control_points = doc.get("control_points")
    control = len(control_points) if isinstance(control_points, list) else 0
    del doc
    track, view, xy, points, point_ids, dropped = _tracks(r, landmarks, view_ids, all_view_ids)
    if dropped:
        notes.append(f"{dropped} observations in unreconstructed views dropped")
    if control:
        notes.append(f"{control} control points (ground control, with their own "
                     "observations) not read")
    return Scene(
        cameras=kmat @ cam_from_world,
        names=tuple(names),
        format=FORMAT,
        path=str(path),
        obs_track=track,
        obs_view=view,
        obs_xy=xy,
        points=points,
        point_ids=point_ids,
        camera_models=tuple(kept_cams),
        cam_from_world=cam_from_world,
        source=ConvertedSource(path=found, variant=f"sfm_data_version {version}",
                               point_rgb=np.zeros((len(point_ids), 3), np.uint8),
                               unreconstructed=tuple(unreconstructed), notes=tuple(notes)),
    )


def _has(view: dict[str, Any], key: str) -> bool:
    node: Any = view
    for _ in range(4):
        if not isinstance(node, dict):
            return False
        if key in node:
            return True
        node = node.get("value0")
    return False


def _intrinsic(r: _Reader, key: int, name: str | None, data: Any, at: str) -> CameraModel | str:
    """The COLMAP camera of an OpenMVG intrinsic, or the reason it has none."""
    if data is None:
        return "no intrinsics (null intrinsic pointer)"
    if name in _REFUSED:
        return _REFUSED[name]
    if name not in _MODELS:
        raise r.fail(at.rsplit(".ptr_wrapper", 1)[0], f"unknown intrinsic type {_found(name)}; "
                     f"expected one of {', '.join(KNOWN_TYPES)}")
    if not isinstance(data, dict):
        raise r.fail(at, f"expected an object, found {_found(data)}")
    model, disto_key, count = _MODELS[name]
    w, w_at = r.field(data, "width", at)
    h, h_at = r.field(data, "height", at)
    w, h = r.integer(w, w_at, "a width in pixels"), r.integer(h, h_at, "a height in pixels")
    f_val, f_at = r.field(data, "focal_length", at)
    f = r.number(f_val, f_at)
    pp_val, pp_at = r.field(data, "principal_point", at)
    cx, cy = r.numbers(pp_val, (2,), pp_at) + 0.5  # OpenMVG's pixel centres at integers
    d = np.zeros(0)
    if disto_key is not None:
        d_val, d_at = r.field(data, disto_key, at)
        d = r.numbers(d_val, (count,), d_at)
    if model == "SIMPLE_PINHOLE":
        params: tuple[float, ...] = (f, cx, cy)
    elif model == "SIMPLE_RADIAL":
        params = (f, cx, cy, d[0])
    elif name == "pinhole_radial_k3":  # k1 k2 k3 -> FULL_OPENCV k1 k2 p1=0 p2=0 k3
        params = (f, f, cx, cy, d[0], d[1], 0.0, 0.0, d[2], 0.0, 0.0, 0.0)
    elif name == "pinhole_brown_t2":  # k1 k2 k3 t1 t2: OpenMVG's t1, t2 are OpenCV's p1, p2
        params = (f, f, cx, cy, d[0], d[1], d[3], d[4], d[2], 0.0, 0.0, 0.0)
    else:  # fisheye k1..k4: OpenCV's equidistant model, as COLMAP's OPENCV_FISHEYE
        params = (f, f, cx, cy, d[0], d[1], d[2], d[3])
    return CameraModel(model, w, h, tuple(float(x) for x in params), key)


def _k(cm: CameraModel) -> F64:
    p = cm.params
    f, cx, cy = (p[0], p[1], p[2]) if cm.model in ("SIMPLE_PINHOLE", "SIMPLE_RADIAL") \
        else (p[0], p[2], p[3])
    return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])


def _check_rotations(r: _Reader, rot: F64, where: list[str], notes: list[str]) -> None:
    if not len(rot):
        return
    dev = np.abs(rot @ rot.transpose(0, 2, 1) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(rot)
    bad = (dev > 1e-3) | (det <= 0)
    if bad.any():
        i = int(np.argmax(bad))
        found = (f"determinant {det[i]:.6g}" if det[i] <= 0
                 else f"|R R^T - I| up to {dev[i]:.3g}")
        raise r.fail(f"{where[i]}.rotation", f"expected a rotation matrix (orthonormal, "
                     f"determinant +1), found {found}")
    if dev.max() > 1e-9:
        notes.append(f"rotations orthonormal only to {dev.max():.2g}: used as written (a "
                     "written COLMAP model stores the nearest rotation)")


Landmarks = tuple[I64, F64, I64, I64, F64]
"""``structure`` as arrays: landmark ids (T,), X (T, 3), observations per landmark (T,), then
per observation its view id (M,) and x (M, 2), in file order (OpenMVG's pixel frame)."""


def _parsed_landmarks(r: _Reader, items: Any) -> Landmarks:
    """:data:`Landmarks` of a parsed ``structure``: one pass over the objects, and the slow,
    precise checks only if that pass fails."""
    if not isinstance(items, list):
        raise r.fail("structure", f"expected a list of key/value entries, found {_found(items)}")
    if not items:
        return (np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0, np.int64),
                np.zeros(0, np.int64), np.zeros((0, 2)))
    try:
        key_list = [e["key"] for e in items]
        values = [e["value"] for e in items]
        x_list = [v["X"] for v in values]
        lists = [v["observations"] for v in values]
        flat = [o for obs in lists for o in obs]
        view_list = [o["key"] for o in flat]
        xy_list = [o["value"]["x"] for o in flat]
        # numpy takes true, false and numeric strings as numbers: JSON's types checked first
        ok = (all(type(k) is int for k in key_list) and all(type(k) is int for k in view_list)
              and all(type(x) is list for x in lists)
              and all(type(x) is list and len(x) == 3 and all(type(c) in _NUMBER for c in x)
                      for x in x_list)
              and all(type(x) is list and len(x) == 2 and type(x[0]) in _NUMBER
                      and type(x[1]) in _NUMBER for x in xy_list))
        if ok:
            keys = np.array(key_list, dtype=np.int64)
            xyz = np.array(x_list, dtype=np.float64).reshape(-1, 3)
            counts = np.array([len(o) for o in lists], dtype=np.int64)
            o_view = np.array(view_list, dtype=np.int64)
            o_xy = np.array(xy_list, dtype=np.float64).reshape(-1, 2)
            ids = np.concatenate([keys, o_view])
            ok = bool(((ids >= 0) & (ids <= UNDEFINED)).all() and np.isfinite(xyz).all()
                  and np.isfinite(o_xy).all())
    except (KeyError, TypeError, ValueError, IndexError, OverflowError):
        ok = False
    if not ok:
        _find_bad_structure(r, items)
        raise AssertionError("unreachable: structure failed the fast path but passed the checks")
    return keys, xyz, counts, o_view, o_xy


def _tracks(r: _Reader, landmarks: Landmarks, view_ids: list[int],
            all_view_ids: set[int]) -> tuple[I64, I64, F64, F64, I64, int]:
    """Tracks of the landmarks in file order: (obs_track, obs_view, obs_xy in COLMAP's pixel
    frame, points (T, 3), landmark ids (T,), observations dropped in unreconstructed views)."""
    keys, xyz, counts, o_view, o_xy = landmarks
    items = keys
    if len(np.unique(keys)) != len(keys):
        uniq, first = np.unique(keys, return_index=True)
        dup = np.setdiff1d(np.arange(len(keys)), first)[0]
        raise r.fail(f"structure[{dup}].key", f"id {keys[dup]} given twice")
    o_track = np.repeat(np.arange(len(items), dtype=np.int64), counts)
    if len(o_view):  # a landmark's observations are a map: one per view
        pair = o_track * (int(o_view.max()) + 1) + o_view
        order_pair = np.argsort(pair, kind="stable")
        same = np.flatnonzero(np.diff(pair[order_pair]) == 0)
        if len(same):
            m = int(order_pair[same[0] + 1])
            t = int(o_track[m])
            k = m - int(counts[:t].sum())
            raise r.fail(f"structure[{t}].value.observations[{k}].key",
                         f"view {o_view[m]} given twice")
    known = np.array(sorted(all_view_ids), dtype=np.int64)
    pos = np.searchsorted(known, o_view)
    unknown = (pos >= len(known)) | (known[np.minimum(pos, len(known) - 1)] != o_view) \
        if len(known) else np.ones(len(o_view), bool)
    if unknown.any():
        m = int(np.argmax(unknown))
        t = int(o_track[m])
        k = m - int(counts[:t].sum())
        raise r.fail(f"structure[{t}].value.observations[{k}].key",
                     f"view {o_view[m]} is not in views")
    rec_ids = np.array(view_ids, dtype=np.int64)
    order = np.argsort(rec_ids, kind="stable")
    sorted_ids = rec_ids[order]
    pos = np.searchsorted(sorted_ids, o_view)
    pos_c = np.minimum(pos, max(len(sorted_ids) - 1, 0))
    keep = (pos < len(sorted_ids)) & (sorted_ids[pos_c] == o_view) if len(sorted_ids) \
        else np.zeros(len(o_view), bool)
    view = order[pos_c[keep]].astype(np.int64) if len(sorted_ids) else np.zeros(0, np.int64)
    track = o_track[keep]
    xy = o_xy[keep] + 0.5  # OpenMVG's pixel centres at integers, COLMAP's at + 0.5
    dropped = int((~keep).sum())
    # landmarks left without an observation are dropped (COLMAP has no empty tracks)
    used = np.bincount(track, minlength=len(items)) > 0
    if not used.all():
        new_index = np.cumsum(used) - 1
        track = new_index[track]
        xyz, keys = xyz[used], keys[used]
    return track, view, xy, xyz.reshape(-1, 3), keys, dropped


def _find_bad_structure(r: _Reader, items: list[Any]) -> None:
    """Raise the precise error for the first malformed landmark (the slow path)."""
    for t, e in enumerate(items):
        where = f"structure[{t}]"
        r.index(r.get(e, "key", where), f"{where}.key")
        value = r.get(e, "value", where)
        at = f"{where}.value"
        r.numbers(r.get(value, "X", at), (3,), f"{at}.X")
        obs = r.get(value, "observations", at)
        if not isinstance(obs, list):
            raise r.fail(f"{at}.observations", f"expected a list of key/value entries, found "
                         f"{_found(obs)}")
        for k, o in enumerate(obs):
            o_at = f"{at}.observations[{k}]"
            r.index(r.get(o, "key", o_at), f"{o_at}.key", "a view id")
            ov = r.get(o, "value", o_at)
            r.numbers(r.get(ov, "x", f"{o_at}.value"), (2,), f"{o_at}.value.x")
