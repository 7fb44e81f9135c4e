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
import mmap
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
from lcfact.words import counted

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
_GAPS = (b',"value":{"X":[', b",", b'],"observations":[{"key":', b',"value":{"id_feat":',
         b',"x":[', b']}},{"key":', b']}}]}},{"key":', b'],"observations":[]}},{"key":')
_GAP_KINDS = b"VcFIxOKk"
"""The text between two numbers of cereal's landmarks (white space removed), each of its own
length: after a landmark's key, between coordinates, before the first observation, before
``id_feat``, before ``x``, before a later observation, before the next landmark's key (after
one with observations, or one without)."""
_LANDMARKS = re.compile(rb"(?:Vcc(?:FIxc(?:OIxc)*K|k))*Vcc(?:FIxc(?:OIxc)*)?")
"""The sequence of :data:`_GAP_KINDS` of whole landmarks."""


def _gap_tables() -> tuple[NDArray[np.uint8], NDArray[np.uint64], NDArray[np.uint64]]:
    """Per text length: its kind (0 for none), and its four 8-byte words with their masks."""
    kind = np.zeros(32, np.uint8)
    words = np.zeros((4, 32), np.uint64)
    masks = np.zeros((4, 32), np.uint64)
    for gap, k in zip(_GAPS, _GAP_KINDS, strict=True):
        kind[len(gap)] = k
        for j in range(4):
            piece = gap[8 * j:8 * j + 8]
            words[j, len(gap)] = int.from_bytes(piece, "little")
            masks[j, len(gap)] = (1 << (8 * len(piece))) - 1
    return kind, words, masks


_GAP_TYPE, _GAP_WORDS, _GAP_MASKS = _gap_tables()
_BOUNDARY = b"]}}]}},{"
"""Between two landmarks: an observation's end, the landmark's end, a comma."""
_CHUNK = 1 << 20
"""Bytes of the structure array (white space removed) read at a time, cut between
landmarks: a chunk's byte masks stay in cache."""
_EXTENDED = np.finfo(np.longdouble).nmant >= 63
"""Whether ``long double`` holds every integer below 2^64 and 10^0..10^27 exactly (x86's
80-bit format, or quad precision); elsewhere every float is parsed by Python."""
_POW10 = np.cumprod(np.full(28, 10, np.longdouble)) / 10
"""10^0..10^27, exact when :data:`_EXTENDED` (5^27 < 2^64)."""
_POW10_INT = 10 ** np.arange(20, dtype=np.uint64)
_TOP_BYTES = np.array([0] + [(2**64 - 1) >> (8 * (8 - v)) << (8 * (8 - v)) for v in range(1, 9)],
                      np.uint64)
"""A little-endian word's last v bytes kept, v = 0..8."""


def _mapped(found: Path) -> mmap.mmap | None:
    """The file mapped into memory (read from the page cache without a copy), or None (an
    empty file, standard input, an error: :func:`read_bytes` then says what it is)."""
    try:
        with open(found, "rb") as f:
            return mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    except (OSError, ValueError):
        return None


def _fast_parse(found: Path, data: bytes | mmap.mmap) -> tuple[Any, Landmarks | None]:
    """The document parsed with ``structure`` read apart, straight from the bytes into arrays,
    when it is laid out as cereal writes it (any white space, cereal's keys in cereal's
    order, nothing but JSON numbers in them); (None, None) otherwise: then the general path
    parses the whole file (and reports what is wrong, with its position).

    No Python object is made per observation and floats are converted without a string
    parser (:meth:`_Runs.floats`): at 10^6 observations (a 416 MB file) the whole read takes
    about 3 s. Numbers must be JSON's (a leading zero, a ``+`` or a bare ``.`` goes the general
    way), but white space is removed before the check, so a number or key that white space
    splits (not JSON) is read joined."""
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


def _split_structure(data: bytes | mmap.mmap) -> tuple[bytes, bytes] | None:
    """(the file with its ``structure`` array replaced by a sentinel string, that array's
    bytes without white space), the array taken to end at the ``]`` before
    ``"control_points"`` (cereal's next key) or before the document's closing brace;
    :func:`_span_landmarks` then checks that it is one whole array, so a wrong guess only
    sends the file the general way (as does a ``"structure"`` found inside a string: the
    sentinel is then not the document's ``structure``)."""
    match = re.search(rb'"structure"[ \t\r\n]*:[ \t\r\n]*\[', data)
    if match is None:
        return None
    begin = match.end() - 1
    end = _array_end(data, begin, _WHITE + b",")
    if end is None:
        return None
    span = b"".join(data[i:min(i + _CHUNK, end + 1)].translate(None, _WHITE)
                    for i in range(begin, end + 1, _CHUNK))
    return data[:begin] + json.dumps(_SENTINEL).encode() + data[end + 1:], span


def _array_end(data: bytes | mmap.mmap, begin: int, between: bytes) -> int | None:
    """The ``]`` before ``"control_points"`` (or before the last ``}``), with only
    ``between`` bytes after it."""
    after = data.rfind(b'"control_points"', begin)
    stop = after if after >= 0 else data.rfind(b"}")
    end = data.rfind(b"]", begin, stop)
    return end if end >= 0 and not data[end + 1:stop].strip(between) else None


def _span_landmarks(span: bytes) -> Landmarks | None:
    """:data:`Landmarks` of a ``structure`` array's bytes (``[`` to ``]``, white space
    removed) laid out as cereal writes it, read in chunks of whole landmarks; None if it is
    laid out otherwise (then the general path reads it)."""
    parts = []
    pos, stop = 1, len(span) - 1
    words = np.ndarray((max(len(span) - 7, 0),), "<u8", buffer=span, strides=(1,))
    while pos < stop:
        cut = span.find(_BOUNDARY, pos + _CHUNK, stop)
        end = stop if cut < 0 else cut + len(_BOUNDARY) - 2
        part = _chunk_landmarks(span, words, pos, end)
        if part is None:
            return None
        parts.append(part)
        pos = end + 1
    if not parts:
        return (np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0, np.int64),
                np.zeros(0, np.int64), np.zeros((0, 2)))
    keys, xyz, counts, views, xy = zip(*parts, strict=True)
    return (np.concatenate(keys), np.concatenate(xyz), np.concatenate(counts),
            np.concatenate(views), np.concatenate(xy))


def _chunk_landmarks(span: bytes, words: NDArray[np.uint64], begin: int,
                     end: int) -> Landmarks | None:
    """:data:`Landmarks` of ``span[begin:end]``, whole landmarks separated by commas, or
    None if it is not that.

    Numbers are runs of digits, ``.``, signs and ``e``/``E`` after a digit (other ``e`` are
    keys' letters); the text between two runs must be one of cereal's :data:`_GAPS`, checked
    eight bytes at a time, and their sequence that of whole landmarks."""
    a = np.frombuffer(span, np.uint8, end - begin, begin)
    if span[begin:begin + 7] != b'{"key":' or span[end - 1:end] != b"}":
        return None
    digit = (a - 48) < 10
    exponent = (a | 32) == ord("e")
    exponent[1:] &= digit[:-1]
    num = digit | exponent | (a == ord(".")) | (a == ord("-")) | (a == ord("+"))
    edges = np.flatnonzero(num[1:] != num[:-1]) + 1  # a brace at either end: no run there
    starts, stops = edges[0::2], edges[1::2]
    if not len(starts) or starts[0] != 7:
        return None
    tail = span[begin + int(stops[-1]):end]
    gap_at = begin + stops[:-1]
    length = np.minimum(starts[1:] - stops[:-1], len(_GAP_TYPE) - 1)
    last = len(words) - 1
    same = np.ones(len(length), bool)
    for j in range(len(_GAP_WORDS)):
        same &= ((words[np.minimum(gap_at + 8 * j, last)] & _GAP_MASKS[j][length])
                 == _GAP_WORDS[j][length])
    kinds = _GAP_TYPE[length]
    sequence = kinds.tobytes()
    if (not same.all() or _LANDMARKS.fullmatch(sequence) is None
            or tail != (b"]}}]}}" if sequence.endswith(b"Ixc") else b'],"observations":[]}}')):
        return None
    # the runs in file order: per landmark its key and X (3), per observation its view,
    # id_feat (not needed) and x (2)
    head = np.concatenate([[0], np.flatnonzero((kinds == ord("K")) | (kinds == ord("k"))) + 1])
    pos = np.flatnonzero((kinds == ord("F")) | (kinds == ord("O"))) + 1
    counts = np.diff(np.searchsorted(pos, np.append(head, len(starts)))).astype(np.int64)
    t, m = len(head), len(pos)
    runs = _Runs(span, words, begin, a, num, digit, starts, stops)
    if not runs.valid:
        return None
    ids = runs.integers(np.concatenate([head, pos]))
    floats = runs.floats(np.concatenate([(head[:, None] + np.arange(1, 4)).ravel(),
                                         (pos[:, None] + np.arange(2, 4)).ravel()]))
    if ids is None or floats is None:
        return None
    return ids[:t], floats[:3 * t].reshape(t, 3), counts, ids[t:], floats[3 * t:].reshape(m, 2)


class _Runs:
    """The number runs ``a[starts[i]:stops[i]]`` of a chunk (``a`` is ``span[offset:]``,
    ``words`` the 8-byte words at every byte of ``span``): whether each is a JSON number
    (``valid``), and each one's sign, digits and exponent, read eight digits at a time."""

    def __init__(self, span: bytes, words: NDArray[np.uint64], offset: int,
                 a: NDArray[np.uint8], num: NDArray[np.bool_], digit: NDArray[np.bool_],
                 starts: I64, stops: I64) -> None:
        self.span, self.words, self.offset = span, words, offset
        self.starts, self.stops = starts, stops
        # the bytes that are not digits: a leading -, one . and one e (with an optional
        # sign) between digits (the chunk begins and ends with a brace: at - 1, at + 1 are in)
        at = np.flatnonzero(num & ~digit)
        run = np.searchsorted(starts, at, side="right") - 1
        kind = a[at]
        digit_after, digit_before, inside = digit[at + 1], digit[at - 1], num[at - 1]
        nxt = a[at + 1]
        dot = kind == ord(".")
        exp = (kind | 32) == ord("e")
        ok = np.where(dot, digit_before & digit_after,
                      np.where(exp, digit_after | (nxt == ord("+")) | (nxt == ord("-")),
                               digit_after & np.where(inside, (a[at - 1] | 32) == ord("e"),
                                                      kind == ord("-"))))
        n = len(starts)
        self.has_dot = np.zeros(n, bool)
        self.has_dot[run[dot]] = True
        self.has_exp = np.zeros(n, bool)
        self.has_exp[run[exp]] = True
        e_at = at[exp]
        self.end = stops.copy()  # of the digits before the exponent
        self.end[run[exp]] = e_at
        int_end = self.end.copy()
        int_end[run[dot]] = at[dot]
        self.neg = a[starts] == ord("-")
        first = starts + self.neg
        self.int_digits = int_end - first
        self.frac_digits = np.where(self.has_dot, self.end - int_end - 1, 0)
        self.int_end = int_end
        self.valid = bool(ok.all() and np.count_nonzero(self.has_dot) == np.count_nonzero(dot)
                          and np.count_nonzero(self.has_exp) == len(e_at)
                          and (self.frac_digits >= 0).all()
                          and not ((self.int_digits > 1) & (a[first] == ord("0"))).any())
        self.exponent = -self.frac_digits
        self.long_exponent = np.zeros(n, bool)
        e_runs = run[exp]
        if self.valid and len(e_runs):
            signed = (nxt[exp] == ord("+")) | (nxt[exp] == ord("-"))
            count = stops[e_runs] - e_at - 1 - signed
            value = _number(words, offset + stops[e_runs], count, 1).astype(np.int64)
            self.exponent[e_runs] += np.where(nxt[exp] == ord("-"), -value, value)
            self.long_exponent[e_runs] = count > 8

    def integers(self, runs: I64) -> I64 | None:
        """The runs as ids (integers 0..4294967295), or None if one is not."""
        count = self.int_digits[runs]
        if not (~self.neg[runs] & ~self.has_dot[runs] & ~self.has_exp[runs]
                & (count <= 10)).all():
            return None
        value = _number(self.words, self.offset + self.int_end[runs], count,
                        -(-int(count.max(initial=0)) // 8))
        return value.astype(np.int64) if (value <= UNDEFINED).all() else None

    def floats(self, runs: I64) -> F64 | None:
        """The runs as floats, each rounded as Python's ``float`` does (correctly), or None if
        one is not finite.

        ``long double`` holds the digits (up to 19) and 10^|exponent| (up to 27) exactly, so
        their product or quotient is rounded once there and once to a double; the two
        roundings give the correctly rounded double unless the first lands on a midpoint
        between two doubles (about 1 run in 2000): those runs, longer ones and larger
        exponents are parsed by Python."""
        n_int, n_frac = self.int_digits[runs], self.frac_digits[runs]
        short = (n_int + n_frac <= 19) & ~self.long_exponent[runs]
        w = (_number(self.words, self.offset + self.int_end[runs], n_int, _n_words(n_int, short))
             * _POW10_INT[np.minimum(n_frac, 19)]
             + _number(self.words, self.offset + self.end[runs], n_frac,
                       _n_words(n_frac, short)))
        q = self.exponent[runs]
        wide = w.astype(np.longdouble)
        near = wide / _POW10[np.clip(-q, 0, 27)]
        up = np.flatnonzero(q > 0)
        near[up] = wide[up] * _POW10[np.minimum(q[up], 27)]
        value = near.astype(np.float64)
        gap = np.abs(near - value).astype(np.float64)  # exact: a few bits
        half = np.spacing(np.abs(value)) / 2
        midpoint = (gap != 0) & ((gap == half) | (gap == half / 2))  # below a power of 2: 1/4
        slow = ~(_EXTENDED & short & (np.abs(q) <= 27)) | midpoint
        value = np.where(self.neg[runs], -value, value)
        for i in np.flatnonzero(slow):
            at = self.offset + int(self.starts[runs[i]])
            value[i] = float(self.span[at:self.offset + int(self.stops[runs[i]])])
        # JSON's -0 is an integer, 0 as a float
        value[~self.has_dot[runs] & ~self.has_exp[runs] & (value == 0)] = 0.0
        return value if np.isfinite(value).all() else None


def _n_words(count: I64, short: NDArray[np.bool_]) -> int:
    """How many 8-byte words hold the ``count`` digits of every ``short`` run."""
    return -(-int(count.max(where=short, initial=0)) // 8)


def _number(words: NDArray[np.uint64], end: I64, count: I64, n_words: int) -> NDArray[np.uint64]:
    """The integers written by the ``count`` digits before each ``end`` of ``words``' bytes
    (``count`` up to 8 ``n_words``)."""
    out = np.zeros(len(end), np.uint64)
    for j in range(n_words):
        out += _digits(words[np.maximum(end - 8 * (j + 1), 0)],
                       np.clip(count - 8 * j, 0, 8)) * np.uint64(10**(8 * j))
    return out


def _digits(words: NDArray[np.uint64], count: NDArray[np.int64]) -> NDArray[np.uint64]:
    """The number the last ``count`` bytes (ASCII digits) of each little-endian word write:
    pairs, then fours, then eights combined by multiplication (SWAR)."""
    v: NDArray[np.uint64] = words & _TOP_BYTES[count] & np.uint64(0x0F0F0F0F0F0F0F0F)
    v = (v * np.uint64(10) + (v >> np.uint64(8))) & np.uint64(0x00FF00FF00FF00FF)
    v = (v * np.uint64(100) + (v >> np.uint64(16))) & np.uint64(0x0000FFFF0000FFFF)
    v = (v * np.uint64(10000) + (v >> np.uint64(32))) & np.uint64(0xFFFFFFFF)
    return v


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
    data = _mapped(found) or read_bytes(found)
    if found.suffix == ".bin" and _is_binary(data[:64]):
        raise InputError(found, "OpenMVG's binary sfm_data is not read; convert it to JSON "
                         f"first: openMVG_main_ConvertSfM_DataFormat -i {found.name} -o "
                         f"{found.with_suffix('.json').name}")
    doc, landmarks = _fast_parse(found, data)
    if doc is None:  # the general path: every object parsed, every error with its position
        text = decode(found, data[:])  # bytes (of a mapped file, a copy)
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
        notes.append(f"{counted(dropped, 'observation')} in unreconstructed views dropped")
    if control:
        notes.append(f"{counted(control, 'control point')} (ground control, with their own "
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
