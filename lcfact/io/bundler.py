"""Bundler v0.3 ``bundle.out`` (Noah Snavely's Bundler), converted to COLMAP's conventions.

The file (Bundler's manual, ``snavely/bundler_sfm`` README "Output format"; written by
``BaseApp::DumpOutputFile`` in ``src/BundleIO.cpp``)::

    # Bundle file v0.3
    <num_cameras> <num_points>
    <f> <k1> <k2>        # one camera: 5 lines of 3 numbers
    <R row 1>
    <R row 2>
    <R row 3>
    <t>
    ...
    <x y z>              # one point: position, colour, view list
    <r g b>
    <n> <camera> <key> <x> <y> ...

A camera projects ``P = R X + t``, ``p = -P / P.z``, ``p' = f r(p) p`` with
``r(p) = 1 + k1 |p|^2 + k2 |p|^4``: pixels with the origin at the image centre, x right, y up;
the camera looks down -z. A camera written as 15 zeros was not reconstructed. Image names
come from ``list.txt`` (beside the file or in its parent folder, Bundler's layout); image
sizes from the image files when present, else from the keypoints.

Conversion (``docs/conventions.md`` §11.1): ``cam_from_world = diag(1, -1, -1) [R | t]``, a
COLMAP ``RADIAL`` camera ``f, w/2, h/2, k1, k2`` (exact: COLMAP's normalized coordinates
after the flip are ``(p.x, -p.y)``, of the same length as ``p``), keypoints
``(x + w/2, h/2 - y)``.

The token machinery and the image-size reader here are shared with :mod:`lcfact.io.nvm`.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lcfact.errors import InputError
from lcfact.io.converted import ConvertedSource, Unreconstructed
from lcfact.io.text import decode, read_bytes
from lcfact.scene import CameraModel, Scene
from lcfact.types import F64, I64

FORMAT = "bundler"
HEADER = b"# Bundle file v"
VERSION = "v0.3"
USUAL_NAMES = ("bundle.out", "bundle/bundle.out")
"""Where the file is looked for in a folder (Bundler writes ``bundle/bundle.out``)."""
LIST_NAME = "list.txt"
ROTATION_TOLERANCE = 1e-5
"""Largest ``|R R^T - I|`` entry accepted as a rotation (Bundler writes 11 digits, other
writers 7)."""
_CAMERA_ROWS = ("f k1 k2", "R row 1", "R row 2", "R row 3", "t")


# ------------------------------------------------------------------ shared: tokens, sizes


_WHITESPACE = np.zeros(256, dtype=bool)
_WHITESPACE[list(b" \t\n\r\x0b\x0c")] = True  # exactly bytes.split()'s white space


@dataclass(frozen=True)
class Tokens:
    """The white-space separated tokens of a text file, with the line each is on.

    Attributes
    ----------
    path : Path
    tok : list of bytes
        ``data.split()``.
    per_line : ndarray of int, shape (L,)
        Tokens on each line (lines end at ``\\n``).
    first : ndarray of int, shape (L + 1,)
        Index of the first token of each line (``first[L]`` = number of tokens).
    """

    path: Path
    tok: list[bytes]
    per_line: I64
    first: I64

    @classmethod
    def of(cls, path: Path, data: bytes) -> Tokens:
        """Tokenize ``data`` (vectorized: no Python loop per token or line)."""
        b = np.frombuffer(data, dtype=np.uint8)
        ws = _WHITESPACE[b]
        starts = np.flatnonzero(~ws & np.concatenate(([True], ws[:-1])))
        newlines = np.flatnonzero(b == 10)
        line = np.searchsorted(newlines, starts)
        per_line = np.bincount(line, minlength=len(newlines) + 1).astype(np.int64)
        first = np.concatenate(([0], np.cumsum(per_line))).astype(np.int64)
        tok = data.split()
        assert len(tok) == len(starts)
        return cls(path, tok, per_line, first)

    def __len__(self) -> int:
        return len(self.tok)

    def line(self, k: int) -> int:
        """1-based line of token ``k`` (the last line for ``k`` past the end)."""
        k = min(k, len(self.tok) - 1) if self.tok else 0
        return int(np.searchsorted(self.first, k, side="right"))

    def text(self, k: int) -> str:
        """Token ``k`` as text."""
        return self.tok[k].decode("utf-8", "replace")

    def fail(self, k: int, message: str) -> InputError:
        """An :class:`InputError` at the line of token ``k``."""
        return InputError(self.path, message, line=self.line(k))

    def floats(self, a: int, b: int, what: str = "a number") -> F64:
        """Tokens ``a..b-1`` as finite floats; the first bad one is named with its line."""
        try:
            out: F64 = np.array(self.tok[a:b], dtype=np.float64)
        except ValueError:
            out = np.zeros(0)
            for k in range(a, b):
                try:
                    float(self.tok[k])
                except ValueError:
                    raise self.fail(k, f"expected {what}, found {self.text(k)!r}") from None
        bad = ~np.isfinite(out)
        if bad.any():
            k = a + int(np.argmax(bad))
            raise self.fail(k, f"expected a finite number, found {self.text(k)!r}")
        return out

    def integer(self, k: int, what: str, low: int = 0) -> int:
        """Token ``k`` as an integer >= ``low``."""
        if k >= len(self.tok):
            raise self.fail(k, f"file ends where {what} was expected")
        try:
            value = int(self.tok[k])
        except ValueError:
            raise self.fail(k, f"expected {what}, found {self.text(k)!r}") from None
        if value < low:
            raise self.fail(k, f"expected {what} >= {low}, found {value}")
        return value


def integral(tokens: Tokens, values: F64, at: I64, what: str, low: int,
             high: int | None = None, where: Callable[[int], str] | None = None) -> I64:
    """``values`` (read as floats) as integers in ``low..high-1``; token ``at[i]`` and
    ``where(i)`` (e.g. ``"point 3, measurement 1: "``) name entry i in the message."""
    out = values.astype(np.int64)
    bad = (out != values) | (out < low)
    if high is not None:
        bad |= out >= high
    if bad.any():
        i = int(np.argmax(bad))
        k = int(at[i])
        prefix = "" if where is None else where(i)
        if out[i] != values[i]:
            raise tokens.fail(k, f"{prefix}expected {what} (an integer), found "
                              f"{tokens.text(k)!r}")
        rng = f">= {low}" if high is None else f"in {low}..{high - 1}"
        raise tokens.fail(k, f"{prefix}expected {what} {rng}, found {tokens.text(k)}")
    return out


def measurement_label(track: I64, starts: I64, counts: I64) -> Callable[[int], str]:
    """``where`` for :func:`integral` over measurements: ``"point P, measurement J: "``."""
    before = np.cumsum(counts) - counts

    def where(i: int) -> str:
        p = int(track[i])
        return f"point {p}, measurement {i - int(before[p])}: "
    return where


def point_block(tokens: Tokens, start: int, count: int, head: int, layout: tuple[int, ...],
                what: str) -> tuple[F64, I64, I64, int]:
    """Parse ``count`` variable-length point records starting at token ``start``.

    Each record is ``head`` numbers, the last of them the number ``n`` of measurements, then
    ``4 n`` numbers. The records are found with numpy when they lie on lines as ``layout``
    says (tokens per line of one record, ``-1`` for the line holding the measurement
    count and the measurements): one line (NVM) or three (Bundler). Otherwise (any other
    white space) a walk over the records finds them, one step per record.

    Returns
    -------
    values : ndarray, shape (K,)
        The block's tokens as floats.
    starts : ndarray of int, shape (count,)
        Offset of each record in ``values``.
    counts : ndarray of int, shape (count,)
        Measurements of each record.
    end : int
        Token index after the block.
    """
    if count == 0:
        return np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64), start
    fast = _block_by_lines(tokens, start, count, head, layout)
    if fast is not None:
        return fast
    n = len(tokens) - start
    starts = np.empty(count, np.int64)
    counts = np.empty(count, np.int64)
    pos = 0
    for p in range(count):  # records are found one after the other
        if pos + head > n:
            raise tokens.fail(start + pos, f"file ends in {what} {p} of {count}")
        k = start + pos + head - 1
        try:
            c = float(tokens.tok[k])
        except ValueError:
            c = -1.0
        if c != int(c) or c < 0:
            raise tokens.fail(k, f"expected the number of measurements of {what} {p} "
                              f"(an integer >= 0), found {tokens.text(k)!r}")
        starts[p], counts[p] = pos, int(c)
        pos += head + 4 * int(c)
        if pos > n:
            raise tokens.fail(len(tokens), f"file ends in {what} {p} of {count}: "
                              f"{int(c)} measurements announced")
    return tokens.floats(start, start + pos), starts, counts, start + pos


def _block_by_lines(tokens: Tokens, start: int, count: int, head: int,
                    layout: tuple[int, ...]) -> tuple[F64, I64, I64, int] | None:
    """:func:`point_block` for records on lines as ``layout`` says, or None."""
    line0 = tokens.line(start) - 1
    if tokens.first[line0] != start:
        return None
    nonempty = np.flatnonzero(tokens.per_line[line0:]) + line0
    lines = nonempty[:count * len(layout)]
    if len(lines) != count * len(layout):
        return None
    per = tokens.per_line[lines].reshape(count, len(layout))
    var = layout.index(-1)
    for j, n in enumerate(layout):
        if n >= 0 and not (per[:, j] == n).all():
            return None
    end = int(tokens.first[lines[-1]] + tokens.per_line[lines[-1]])
    try:
        values = np.array(tokens.tok[start:end], dtype=np.float64)
    except ValueError:
        return None
    if not np.isfinite(values).all():
        return None
    rel = tokens.first[lines].reshape(count, len(layout)) - start
    starts = rel[:, 0]
    c = values[starts + head - 1]
    counts = c.astype(np.int64)
    if (counts != c).any() or (counts < 0).any():
        return None
    per_head = per[:, :var].sum(axis=1)
    if not ((per[:, var] == head - per_head + 4 * counts).all()):
        return None
    return values, starts.astype(np.int64), counts, end


def measurements(values: F64, starts: I64, counts: I64, head: int) -> tuple[I64, I64]:
    """(track of each measurement (M,), offset of its first number in ``values`` (M,))."""
    m = int(counts.sum())
    track = np.repeat(np.arange(len(counts), dtype=np.int64), counts)
    before = (np.cumsum(counts) - counts).astype(np.int64)
    j = np.arange(m, dtype=np.int64) - np.repeat(before, counts)
    base = np.repeat(starts + head, counts) + 4 * j
    return track, base


def image_size(path: Path) -> tuple[int, int] | None:
    """(width, height) of a JPEG or PNG file from its header, or None (no file, another
    format, a header cut short). Reads at most 64 KiB."""
    try:
        with path.open("rb") as f:
            head = f.read(1 << 16)
    except OSError:
        return None
    if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR" and len(head) >= 24:
        w, h = struct.unpack(">II", head[16:24])
        return (int(w), int(h)) if w > 0 and h > 0 else None
    if head[:2] != b"\xff\xd8":
        return None
    i = 2
    sof = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
    while i + 4 <= len(head):
        if head[i] != 0xFF:
            return None
        marker = head[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 2
            continue
        (size,) = struct.unpack(">H", head[i + 2:i + 4])
        if marker in sof:
            if i + 9 > len(head):
                return None
            h, w = struct.unpack(">HH", head[i + 5:i + 9])
            return (int(w), int(h)) if w > 0 and h > 0 else None
        i += 2 + size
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


def sniff(path: Path, magic: bytes) -> bool:
    """Whether the file ``path`` starts with ``magic`` (after a UTF-8 byte-order mark and
    white space); reads at most 4 KiB, never raises."""
    try:
        if not path.is_file():
            return False
        with path.open("rb") as f:
            head = f.read(4096)
    except OSError:
        return False
    return head.removeprefix(b"\xef\xbb\xbf").lstrip().startswith(magic)


def rotation_errors(r: F64) -> tuple[F64, F64]:
    """(max |R R^T - I| (N,), det R (N,)) of (N, 3, 3) matrices."""
    dev = np.abs(r @ np.swapaxes(r, 1, 2) - np.eye(3)).max(axis=(1, 2))
    return dev, np.linalg.det(r)


# ------------------------------------------------------------------------------ Bundler


def locate(path: Path) -> Path | None:
    """The bundle file: ``path`` itself if it starts with ``# Bundle file v``, or
    ``bundle.out`` or ``bundle/bundle.out`` in the folder ``path``; None otherwise."""
    p = Path(path)
    try:
        if p.is_dir():
            for name in USUAL_NAMES:
                if sniff(p / name, HEADER):
                    return p / name
            return None
    except OSError:
        return None
    return p if sniff(p, HEADER) else None


def list_file(found: Path) -> Path | None:
    """Bundler's ``list.txt`` for the bundle file ``found``: beside it or in its parent."""
    for d in (found.parent, found.parent.parent):
        candidate = d / LIST_NAME
        if candidate.is_file():
            return candidate
    return None


def files(found: Path) -> tuple[Path, ...]:
    """The bundle file and its ``list.txt`` when there is one."""
    lst = list_file(found)
    return (found,) if lst is None else (found, lst)


def _names(found: Path, ncam: int, notes: list[str]) -> tuple[list[str], Path | None]:
    lst = list_file(found)
    if lst is None:
        notes.append(f"no {LIST_NAME} beside the file or in its parent: images named "
                     "image_0000, image_0001, ... by camera index")
        return [f"image_{i:04d}" for i in range(ncam)], None
    text = decode(lst, read_bytes(lst))
    names = []
    for line in text.splitlines():
        fields = line.split()
        if fields:
            names.append(fields[0].removeprefix("./"))
    if len(names) != ncam:
        raise InputError(lst, f"{len(names)} {'image' if len(names) == 1 else 'images'} "
                         f"listed, but {found.name} has {ncam} cameras")
    return names, lst.parent


def read(path: str | Path) -> Scene:
    """Read a Bundler v0.3 file (or a folder holding ``bundle.out``) as a COLMAP scene.

    Raises
    ------
    InputError
        For a file that is not Bundler v0.3, is cut short, has counts that do not match, a
        camera that is neither all zeros nor a camera (f <= 0, R not a rotation), a view
        index out of range, or a list.txt whose length differs from the camera count.
    """
    found = locate(Path(path))
    if found is None:
        raise InputError(path, "not a Bundler file (expected a first line "
                         "'# Bundle file v0.3', or bundle.out in the folder)")
    data = read_bytes(found)
    decode(found, data)  # one message for binary or non-UTF-8 files
    data = data.removeprefix(b"\xef\xbb\xbf")
    t = Tokens.of(found, data)
    header = data.split(b"\n", 1)[0].decode().strip()
    if header != f"# Bundle file {VERSION}":
        raise InputError(found, f"expected '# Bundle file {VERSION}', found {header!r} "
                         "(only Bundler v0.3 files are read)", line=1)
    k = int(t.first[1]) if len(t.per_line) > 1 else len(t)
    while k < len(t) and t.tok[k].startswith(b"#"):  # further comment lines
        k = int(t.first[t.line(k)])
    if k >= len(t) or t.per_line[t.line(k) - 1] != 2:
        n = 0 if k >= len(t) else int(t.per_line[t.line(k) - 1])
        raise t.fail(k, f"expected 2 integers (num_cameras num_points), found {n}")
    ncam = t.integer(k, "num_cameras")
    npts = t.integer(k + 1, "num_points")
    k += 2
    cams = _cameras(t, k, ncam)
    k += 15 * ncam
    values, starts, counts, end = point_block(t, k, npts, 7, (3, 3, -1), "point")
    if end < len(t):
        raise t.fail(end, f"expected the end of the file after {npts} "
                     f"{'point' if npts == 1 else 'points'}, found {t.text(end)!r}")
    notes: list[str] = []
    names, image_dir = _names(found, ncam, notes)

    zero = (cams == 0).all(axis=1)
    kept = np.flatnonzero(~zero)
    if len(kept) == 0:
        raise InputError(found, "no reconstructed camera: "
                         + ("the camera is" if ncam == 1 else f"all {ncam} cameras are")
                         + " all zeros"
                         if ncam else "no camera in the file (num_cameras is 0)", line=2)
    track, base = measurements(values, starts, counts, 7)
    where = measurement_label(track, starts, counts)
    cam = integral(t, values[base], base + k, "a camera index", 0, ncam, where)
    integral(t, values[base + 1], base + k + 1, "a keypoint index", 0, None, where)
    at = (starts[:, None] + np.arange(3, 6)).ravel()
    rgb_i = integral(t, values[at], at + k, "a colour", 0, 256,
                     lambda i: f"point {i // 3}: ").reshape(-1, 3)
    xyz = values[starts[:, None] + np.arange(3)]
    x, y = values[base + 2], values[base + 3]

    keep = ~zero[cam]
    dropped = int((~keep).sum())
    if dropped:
        notes.append(f"{dropped} observations of unreconstructed cameras dropped (Bundler's "
                     "own reader drops them too)")
    index = np.full(ncam, -1, np.int64)
    index[kept] = np.arange(len(kept))
    view = index[cam[keep]]
    track = track[keep]
    xb = np.stack([x[keep], y[keep]], axis=1)

    n = len(kept)
    w, h = derived_sizes(xb, view, n)
    from_files = 0
    if image_dir is not None:
        for j, i in enumerate(kept):
            size = image_size(image_dir / names[i])
            if size is not None:
                w[j], h[j] = size
                from_files += 1
    if from_files < n:
        notes.append("image sizes derived from the keypoints (the file has none)"
                     if from_files == 0 else
                     f"image sizes of {n - from_files} of {n} images derived from the "
                     "keypoints (the others read from the image files)")
    cx, cy = w / 2.0, h / 2.0
    c = cams[kept]
    f, k1, k2 = c[:, 0], c[:, 1], c[:, 2]
    flip = np.array([1.0, -1.0, -1.0])
    rot = c[:, 3:12].reshape(n, 3, 3) * flip[None, :, None]
    tvec = c[:, 12:15] * flip[None, :]
    cam_from_world = np.concatenate([rot, tvec[:, :, None]], axis=2)
    kmat = np.zeros((n, 3, 3))
    kmat[:, 0, 0] = kmat[:, 1, 1] = f
    kmat[:, 0, 2], kmat[:, 1, 2], kmat[:, 2, 2] = cx, cy, 1.0
    obs_xy = np.stack([xb[:, 0] + cx[view], cy[view] - xb[:, 1]], axis=1)
    models = tuple(CameraModel("RADIAL", int(w[j]), int(h[j]),
                               (float(f[j]), float(cx[j]), float(cy[j]), float(k1[j]),
                                float(k2[j])), j + 1) for j in range(n))
    unrec = tuple(Unreconstructed(names[i], "camera parameters all zero (not reconstructed "
                                  "by Bundler)") for i in np.flatnonzero(zero))
    return Scene(
        cameras=kmat @ cam_from_world,
        names=tuple(names[i] for i in kept),
        format=FORMAT,
        path=str(path),
        obs_track=track,
        obs_view=view,
        obs_xy=obs_xy,
        points=xyz,
        point_ids=np.arange(npts, dtype=np.int64),
        camera_models=models,
        cam_from_world=cam_from_world,
        source=ConvertedSource(path=found, variant=VERSION,
                               point_rgb=rgb_i.astype(np.uint8), unreconstructed=unrec,
                               notes=tuple(notes)),
    )


def _cameras(t: Tokens, k: int, ncam: int) -> F64:
    """The (ncam, 15) camera numbers from token ``k``: 5 lines of 3 numbers each."""
    if ncam == 0:
        return np.zeros((0, 15))
    line0 = t.line(k) - 1
    nonempty = np.flatnonzero(t.per_line[line0:]) + line0
    lines = nonempty[:5 * ncam]
    per = t.per_line[lines]
    bad = np.flatnonzero(per != 3)
    if len(bad) or len(lines) < 5 * ncam:
        j = int(bad[0]) if len(bad) else len(lines)
        if j == len(lines):
            raise t.fail(len(t), f"file ends in camera {j // 5} of {ncam} "
                         f"({_CAMERA_ROWS[j % 5]} expected)")
        raise InputError(t.path, f"expected 3 numbers (camera {j // 5}: {_CAMERA_ROWS[j % 5]}),"
                         f" found {int(per[j])}", line=int(lines[j]) + 1)
    cams = t.floats(k, k + 15 * ncam).reshape(ncam, 15)
    zero = (cams == 0).all(axis=1)
    f = cams[:, 0]
    badf = ~zero & (f <= 0)
    if badf.any():
        i = int(np.argmax(badf))
        raise t.fail(k + 15 * i, f"camera {i}: expected a focal length > 0 (or all 15 "
                     f"numbers 0 for a camera not reconstructed), found {t.text(k + 15 * i)}")
    dev, det = rotation_errors(cams[:, 3:12].reshape(ncam, 3, 3))
    badr = ~zero & ((dev > ROTATION_TOLERANCE) | (det <= 0))
    if badr.any():
        i = int(np.argmax(badr))
        raise t.fail(k + 15 * i + 3, f"camera {i}: R is not a rotation (max |R R^T - I| = "
                     f"{dev[i]:.3g}, det R = {det[i]:.6g})")
    return cams
