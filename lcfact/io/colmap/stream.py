"""Streaming reader of binary COLMAP models straight into a :class:`~lcfact.scene.Scene`.

Memory stays a small multiple of the observation arrays: the files are memory-mapped and
walked in blocks whose pages are released once parsed, only keypoints that observe a 3D point
are kept, and the full keypoint tables of :class:`~lcfact.io.colmap.parse.ColmapModel` are
never built. No Python loop runs per keypoint or per point (one runs per image).

It handles models whose every track is consistent with the keypoints that reference it, in
any record order. Anything else (a damaged or inconsistent file) raises :class:`Fallback`,
and :mod:`lcfact.io.colmap.parse` parses the model with its exact whole-file parser instead,
which names the first problem.
"""

from __future__ import annotations

import mmap
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from lcfact.io.colmap.format import (
    IMAGE_HEADER,
    INVALID_ID,
    KEYPOINT,
    MAX_ID32,
    POINT_ERROR,
    POINT_HEADER,
    POINT_LENGTH,
    POINT_RGB,
    POINT_XYZ,
)
from lcfact.kernels import dispatch
from lcfact.types import F64, I64

LAYOUT = (POINT_XYZ, POINT_RGB, POINT_ERROR, POINT_LENGTH, POINT_HEADER)
"""Offsets the compiled parser reads a point3D record with."""
BLOCK_POINTS = 1 << 16
"""Point records parsed per block."""
RELEASE_BYTES = 1 << 25
"""Mapped file pages are released in steps of this many parsed bytes."""
KEYPOINT_BATCH = 1 << 20
"""Keypoints gathered per batch of whole images."""

class Fallback(Exception):  # noqa: N818 - a signal, not an error
    """The model is not in the layout this reader handles; use the whole-file parser."""


@dataclass(frozen=True)
class Arrays:
    """What a binary model holds for triangulation (images sorted by id).

    Attributes
    ----------
    image_id, image_camera_id : ndarray of int, shape (I,)
    image_qvec : ndarray, shape (I, 4)
    image_tvec : ndarray, shape (I, 3)
    image_name : tuple of str
    point_id : ndarray of int, shape (T,)
        Ascending.
    point_xyz : ndarray, shape (T, 3)
    point_rgb : ndarray of uint8, shape (T, 3)
    point_error : ndarray, shape (T,)
    obs_track : ndarray of int, shape (M,)
        Point index of each observation, in the order of the points' tracks.
    obs_image : ndarray of int, shape (M,)
        Index into the image arrays.
    obs_xy : ndarray, shape (M, 2)
    """

    image_id: I64
    image_camera_id: I64
    image_qvec: F64
    image_tvec: F64
    image_name: tuple[str, ...]
    point_id: I64
    point_xyz: F64
    point_rgb: NDArray[np.uint8]
    point_error: F64
    obs_track: I64
    obs_image: I64
    obs_xy: F64


class Mapped:
    """A read-only memory map with unaligned little-endian views and page release."""

    def __init__(self, path: Path) -> None:
        with open(path, "rb") as f:
            try:
                self.mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
            except (ValueError, OSError):  # empty file, or not mappable
                raise Fallback from None
        self.size = len(self.mm)
        self.released = 0

    def view(self, dtype: str) -> np.ndarray:
        """``view(d)[k]`` is the value of type ``d`` starting at byte k."""
        item = np.dtype(dtype).itemsize
        n = max(self.size - item + 1, 0)
        return np.ndarray(shape=(n,), dtype=dtype, buffer=self.mm, strides=(1,))

    def release(self, upto: int, force: bool = False) -> None:
        """Drop the mapped pages before byte ``upto`` (they stay in the page cache)."""
        start = self.released - self.released % mmap.PAGESIZE
        if upto - start >= RELEASE_BYTES or (force and upto > start):
            if hasattr(mmap, "MADV_DONTNEED"):  # not on Windows: the OS pages out itself
                self.mm.madvise(mmap.MADV_DONTNEED, start, upto - start)
            self.released = upto


def _images(path: Path, jit: bool | None = None,
            ) -> tuple[list[tuple[int, tuple[float, ...], int, str]], I64, F64,
                       NDArray[np.uint32], np.ndarray]:
    """Image headers, keypoint offsets (I + 1,), and the keypoints that observe a point.

    Returns the headers (id, qvec + tvec, camera id, name), each image's first keypoint in
    the file's keypoint numbering, the observing keypoints' pixels (M, 2) and point ids (M,
    uint32: larger ids fall back) in file order, and ``slot`` (K,): each keypoint's row
    among them, or -1. ``jit``: gather them compiled; default: where it pays.
    """
    f = Mapped(path)
    mm = f.mm
    if f.size < 8:
        raise Fallback
    (n_images,) = struct.unpack_from("<Q", mm, 0)
    if n_images > (f.size - 8) // (IMAGE_HEADER.size + 9):
        raise Fallback
    # the headers, one by one (few); the keypoint blocks are only located here
    heads = []
    kp_pos = np.empty(n_images, dtype=np.int64)
    kp_first = np.zeros(n_images + 1, dtype=np.int64)
    pos = 8
    for i in range(n_images):
        if pos + IMAGE_HEADER.size > f.size:
            raise Fallback
        vals = IMAGE_HEADER.unpack_from(mm, pos)
        end = mm.find(b"\0", pos + IMAGE_HEADER.size)
        if end < 0 or end + 9 > f.size:
            raise Fallback
        name = mm[pos + IMAGE_HEADER.size:end].decode("utf-8", errors="replace")
        (n,) = struct.unpack_from("<Q", mm, end + 1)
        pos = end + 9
        if n > (f.size - pos) // KEYPOINT.itemsize:
            raise Fallback
        heads.append((int(vals[0]), vals[1:8], int(vals[8]), name))
        kp_pos[i] = pos
        kp_first[i + 1] = kp_first[i] + n
        pos += n * KEYPOINT.itemsize
    if pos != f.size:
        raise Fallback
    # the keypoints, gathered in batches of whole images (temporaries stay bounded)
    k = int(kp_first[-1])
    xy = np.empty((k, 2))
    pid = np.empty(k, dtype=np.uint32)  # ids beyond 32 bits: the exact parser
    slot = np.empty(k, dtype=np.int32 if k < 2**31 else np.int64)
    if slot.dtype == np.int32 and dispatch.use_compiled("colmap_keypoints", k, jit):
        m = _gather_compiled(f, kp_pos, kp_first, xy, pid, slot)
        return heads, kp_first, xy[:m], pid[:m], slot
    f8, u8 = f.view("<f8"), f.view("<u8")
    m, a = 0, 0
    while a < n_images:
        b = _batch_end(kp_first, a)
        k0, k1 = int(kp_first[a]), int(kp_first[b])
        sizes = np.diff(kp_first[a:b + 1])
        at = np.repeat(kp_pos[a:b] - KEYPOINT.itemsize * (kp_first[a:b] - k0), sizes) \
            + KEYPOINT.itemsize * np.arange(k1 - k0)
        ids = u8[at + 16]
        observes = ids != INVALID_ID
        nv = int(observes.sum())
        if nv and int(ids[observes].max()) > MAX_ID32:
            raise Fallback
        slot[k0:k1] = np.where(observes, np.cumsum(observes) - 1 + m, -1)
        seen = at[observes]
        xy[m:m + nv, 0], xy[m:m + nv, 1] = f8[seen], f8[seen + 8]
        pid[m:m + nv] = ids[observes]
        m += nv
        a = b
        f.release(int(kp_pos[b - 1]) + KEYPOINT.itemsize * int(sizes[-1]))
    f.release(f.size, force=True)
    return heads, kp_first, xy[:m], pid[:m], slot


def _batch_end(kp_first: I64, a: int) -> int:
    """The image after a batch of whole images from image ``a``: about KEYPOINT_BATCH
    keypoints, at least one image."""
    b = int(np.searchsorted(kp_first, kp_first[a] + KEYPOINT_BATCH, side="right")) - 1
    return min(max(b, a + 1), len(kp_first) - 1)


def _gather_compiled(f: Mapped, kp_pos: I64, kp_first: I64, xy: F64,
                     pid: NDArray[np.uint32], slot: np.ndarray) -> int:
    """:func:`_images`' gathering, compiled (:mod:`lcfact.kernels.numba_colmap_records`):
    the observing keypoints counted, then gathered, batch by batch; how many observe.

    Raises
    ------
    Fallback
        If a point id does not fit 32 bits.
    """
    from lcfact.kernels.numba_colmap_records import count_observing, gather_observing

    data = np.frombuffer(f.mm, dtype=np.uint8)
    fields = KEYPOINT.fields
    assert fields is not None
    layout = np.array([KEYPOINT.itemsize, *(fields[name][1] for name in ("x", "y", "id"))],
                      dtype=np.int64)
    ids = np.array([INVALID_ID, MAX_ID32], dtype=np.uint64)
    count = np.empty(len(kp_pos), dtype=np.int64)
    m, a = 0, 0
    while a < len(kp_pos):
        b = _batch_end(kp_first, a)
        if count_observing(b - a, data, layout, kp_pos[a:b], kp_first[a:b + 1], ids,
                           count[a:b]):
            raise Fallback
        obs_first = m + np.concatenate([[0], np.cumsum(count[a:b])])
        gather_observing(b - a, data, layout, kp_pos[a:b], kp_first[a:b + 1], ids,
                         obs_first[:-1], xy, pid, slot)
        m, a = int(obs_first[-1]), b
        f.release(int(kp_pos[b - 1]) + KEYPOINT.itemsize * int(kp_first[b] - kp_first[b - 1]))
    del data
    f.release(f.size, force=True)
    return m


def _lengths_by_id(pid: NDArray[np.uint32]) -> tuple[I64, I64] | None:
    """Ascending point ids referenced by keypoints and how many reference each."""
    if not len(pid):
        return None
    top = int(pid.max())
    if top < 8 * len(pid) + 1024:  # dense ids: a histogram, no sort
        counts = np.bincount(pid.astype(np.int64))
        ids = np.flatnonzero(counts)
        return ids, counts[ids]
    ids, counts = np.unique(pid, return_counts=True)
    return ids.astype(np.int64), counts.astype(np.int64)


def walk_records(buf: bytes | mmap.mmap, n: int, jit: bool | None = None,
                 ) -> tuple[I64, int, int]:
    """Offsets of ``n`` point3D records from byte 8 of ``buf``: one sequential walk,
    compiled where it pays.

    Returns
    -------
    starts : ndarray of int, shape (n,)
        Valid for the records walked.
    walked : int
        Records walked: fewer than ``n`` where a header does not fit or a track is longer
        than the rest of the file.
    end : int
        Offset after the last record walked (of the failing record, on a stop); beyond the
        file if the last track runs past its end.
    """
    starts = np.empty(n, dtype=np.int64)
    if dispatch.use_compiled("colmap_records", n, jit):
        from lcfact.kernels.numba_colmap_records import walk

        out = np.zeros(2, dtype=np.int64)
        walk(n, np.frombuffer(buf, dtype=np.uint8), POINT_HEADER, starts, out)
        return starts, int(out[0]), int(out[1])
    length_at = struct.Struct("<Q").unpack_from
    size, end = len(buf), 8
    for k in range(n):
        if end + POINT_HEADER > size:
            return starts, k, end
        starts[k] = end
        (length,) = length_at(buf, end + POINT_HEADER - 8)
        if length > (size - end) // 8:
            return starts, k, end
        end += POINT_HEADER + 8 * length
    return starts, n, end


def predicted_starts(buf: bytes | mmap.mmap, n: int, lengths: I64 | None) -> I64 | None:
    """Offsets of the ``n`` point3D records from predicted track lengths, if the file agrees.

    COLMAP writes points sorted by id, and each point's track length is the number of
    keypoints referencing it (``lengths``, by ascending id); where every predicted record
    header carries exactly that length (checked vectorized) and the records end at the end
    of the file, the offsets are known without walking the file.
    """
    if lengths is None or len(lengths) != n:
        return None
    starts = 8 + np.concatenate([[0], np.cumsum(POINT_HEADER + 8 * lengths)])
    if starts[-1] != len(buf):
        return None
    starts = starts[:-1]
    # the u8 at every byte offset, without a copy (the lengths are not 8-byte aligned)
    at_byte = np.ndarray(shape=(max(len(buf) - 7, 0),), dtype="<u8", buffer=buf, strides=(1,))
    return starts if np.array_equal(at_byte[starts + POINT_LENGTH], lengths) else None


def record_starts(f: Mapped, n: int, jit: bool | None = None,
                  lengths: I64 | None = None) -> I64:
    """Offsets of the ``n`` point3D records of a mapped file: predicted from the track
    ``lengths`` by ascending id where the file agrees (:func:`predicted_starts`), else walked
    (:func:`walk_records`).

    Raises
    ------
    Fallback
        If a record runs past the end of the file or the records do not end with it.
    """
    predicted = predicted_starts(f.mm, n, lengths)
    if predicted is not None:
        return predicted
    starts, walked, end = walk_records(f.mm, n, jit)
    if walked != n or end != f.size:
        raise Fallback
    return starts


def _points(path: Path, ids: I64, lengths: I64, image_id: I64, kp_first: I64,
            slot: np.ndarray, pid: NDArray[np.uint32], xy_in: F64,
            jit: bool | None = None) -> tuple[F64, NDArray[np.uint8], F64, I64, F64]:
    """Point records and the observations, checked against the keypoints.

    ``ids``/``lengths``: the point ids the keypoints reference (ascending) and how many
    reference each. Returns xyz (T, 3), rgb (T, 3), error (T,) by ascending id, and the image
    index (M,) and pixel (M, 2) of each observation, point by point in track order.
    ``jit``: use the compiled parser (default: where it pays and the ids are dense).
    """
    f = Mapped(path)
    n_points = len(ids)
    if f.size < 8 or struct.unpack_from("<Q", f.mm, 0)[0] != n_points:
        raise Fallback
    use_jit = dispatch.use_compiled("colmap_records", n_points, jit)
    starts = record_starts(f, n_points, use_jit, lengths)
    u1, u4, u8, f8 = f.view("u1"), f.view("<u4"), f.view("<u8"), f.view("<f8")
    m = int(lengths.sum())
    xyz = np.empty((n_points, 3))
    rgb = np.empty((n_points, 3), dtype=np.uint8)
    err = np.empty(n_points)
    obs_image = np.empty(m, dtype=np.int64)
    obs_xy = np.empty((m, 2))
    seen = np.zeros(m, dtype=bool)
    order = np.argsort(image_id, kind="stable")  # images by id, as the Scene has them
    sorted_id = image_id[order]
    if (np.diff(sorted_id) == 0).any():
        raise Fallback
    track_first = np.concatenate([[0], np.cumsum(lengths)])
    point_index, image_index = IdIndex(ids), IdIndex(sorted_id)
    if use_jit and point_index.table is not None and image_index.table is not None and \
            slot.dtype == np.int32:  # 2^31 keypoints or more: the numpy path
        from lcfact.kernels.numba_colmap_records import parse_points

        bad = np.zeros(1, dtype=bool)
        layout = np.array(LAYOUT, dtype=np.int64)
        data = np.frombuffer(f.mm, dtype=np.uint8)
        for a in range(0, n_points, 4 * BLOCK_POINTS):  # blocks: pages are released
            b = min(a + 4 * BLOCK_POINTS, n_points)
            parse_points(b - a, data, starts[a:b], layout, point_index.table, lengths,
                         track_first, image_index.table, order, kp_first, slot, pid, xy_in,
                         xyz, rgb, err, obs_image, obs_xy, seen, bad)
            f.release(int(starts[b]) if b < n_points else f.size, force=True)
        del data
        if bad[0] or not seen.all():
            raise Fallback
        return xyz, rgb, err, obs_image, obs_xy
    pixels, pixels_in = obs_xy.view(np.complex128)[:, 0], xy_in.view(np.complex128)[:, 0]
    for a in range(0, n_points, BLOCK_POINTS):
        b = min(a + BLOCK_POINTS, n_points)
        s = starts[a:b]
        at_id = point_index(u8[s].astype(np.int64))  # where COLMAP sorted them: a..b
        if (at_id == n_points).any():
            raise Fallback
        ln = lengths[at_id]
        if not np.array_equal(u8[s + POINT_LENGTH], ln.astype(np.uint64)):
            raise Fallback
        for c in range(3):
            xyz[at_id, c] = f8[s + POINT_XYZ + 8 * c]
            rgb[at_id, c] = u1[s + POINT_RGB + c]
        err[at_id] = f8[s + POINT_ERROR]
        rank = np.arange(int(ln.sum())) - np.repeat(np.cumsum(ln) - ln, ln)
        at = np.repeat(s + POINT_HEADER, ln) + 8 * rank
        dst = np.repeat(track_first[at_id], ln) + rank
        img = u4[at].astype(np.int64)
        idx = u4[at + 4].astype(np.int64)
        view = image_index(img)
        if (view == len(sorted_id)).any():
            raise Fallback
        at_file = order[view]
        first = kp_first[at_file]
        if (idx >= kp_first[at_file + 1] - first).any():
            raise Fallback
        row = slot[first + idx].astype(np.int64)
        owner = np.repeat(ids[at_id], ln)
        if (row < 0).any() or not np.array_equal(pid[row].astype(np.int64), owner):
            raise Fallback
        seen[row] = True
        obs_image[dst] = view
        pixels[dst] = pixels_in[row]  # rows as one 16-byte item
        f.release(int(starts[b]) if b < n_points else f.size, force=b == n_points)
    # every keypoint that references a point is in a track, and every track element points
    # at its own keypoint: the two sides describe the same observations
    if not seen.all():
        raise Fallback
    return xyz, rgb, err, obs_image, obs_xy


class IdIndex:
    """Positions of ids in an ascending id array: ``IdIndex(ids)(query)``.

    Dense ids (the usual case) get a lookup table, built once; others a binary search.
    Absent ids map to ``len(ids)``.
    """

    def __init__(self, sorted_ids: I64) -> None:
        self.ids = sorted_ids
        n = len(sorted_ids)
        self.table: I64 | None = None
        if n and sorted_ids[0] >= 0 and sorted_ids[-1] < 8 * n + 1024:
            self.table = np.full(int(sorted_ids[-1]) + 1, n, dtype=np.int64)
            self.table[sorted_ids] = np.arange(n)

    def __call__(self, query: I64) -> I64:
        n = len(self.ids)
        if self.table is not None and (not len(query) or (
                query.min() >= 0 and query.max() < len(self.table))):
            out: I64 = self.table[query]
            return out
        pos = np.searchsorted(self.ids, query)
        found = pos < n
        found[found] = self.ids[pos[found]] == query[found]
        return np.where(found, pos, n)


def index_of(sorted_ids: I64, query: I64) -> I64:
    """Position of each ``query`` id in ``sorted_ids`` (len(sorted_ids) where absent)."""
    return IdIndex(sorted_ids)(query)


def read_arrays(images: Path, points: Path, jit: bool | None = None) -> Arrays:
    """Images and observations of a binary model; see the module docstring.

    ``jit``: gather the keypoints, walk and parse the point records compiled; default: where
    it pays.

    Raises
    ------
    Fallback
        Where the files are not as COLMAP writes them (the caller parses them exactly).
    """
    heads, kp_first, xy, pid, slot = _images(images, jit)
    found = _lengths_by_id(pid)
    if found is None:
        raise Fallback
    ids, lengths = found
    image_id = np.array([h[0] for h in heads], dtype=np.int64)
    xyz, rgb, err, obs_image, obs_xy = _points(points, ids, lengths, image_id, kp_first,
                                               slot, pid, xy, jit)
    del xy, pid, slot
    if not (np.isfinite(xyz).all() and np.isfinite(err).all()):
        raise Fallback
    order = np.argsort(image_id, kind="stable")
    heads = [heads[k] for k in order]
    pose = np.array([h[1] for h in heads], dtype=np.float64).reshape(-1, 7)
    return Arrays(
        image_id=image_id[order],
        image_camera_id=np.array([h[2] for h in heads], dtype=np.int64),
        image_qvec=pose[:, :4],
        image_tvec=pose[:, 4:],
        image_name=tuple(h[3] for h in heads),
        point_id=ids,
        point_xyz=xyz,
        point_rgb=rgb,
        point_error=err,
        obs_track=np.repeat(np.arange(len(ids)), lengths),
        obs_image=obs_image,
        obs_xy=obs_xy,
    )
