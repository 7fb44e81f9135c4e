"""The compiled twin (numba) of the binary COLMAP reader's keypoint gathering, record walk
and point parsing.

The keypoints that observe a point are counted, then gathered, image by image, the work of
the numpy code of :func:`lcfact.io.colmap.stream._images`. A record's size depends on its
track length, so finding record starts is one sequential pass; compiled it costs nothing
next to reading the file, in Python it is a loop per point
(:func:`lcfact.io.colmap.stream.record_starts` picks). The records are then parsed and
checked against the keypoints in one compiled pass, the same work as the block-wise numpy
code of :func:`lcfact.io.colmap.stream._points`. The tests run both paths.
"""

from __future__ import annotations

import numpy as np

from lcfact.kernels.native import helper, kernel


@kernel("u1[:] i8 i8[:]! i8[:]!", serial=True, over=2)
def walk(start: int, n: int, data: np.ndarray, header: int, starts: np.ndarray,
         out: np.ndarray) -> None:
    """Fill ``starts`` (n,) with record offsets from byte 8 of ``data`` (uint8), records
    ``start`` (0: the walk is one pass) to ``n``.

    Sets ``out`` (2,) to the records walked and the offset after the last (on a stop: of
    the record whose header does not fit or whose track is longer than the rest of the
    file)."""
    size = len(data)
    pos = 8
    out[0] = n
    for k in range(start, n):
        if pos + header > size:
            out[0] = k
            break
        starts[k] = pos
        length = np.int64(0)
        for b in range(8):
            length |= np.int64(data[pos + header - 8 + b]) << (8 * b)
        if length < 0 or length > (size - pos) // 8:
            out[0] = k
            break
        pos += header + 8 * int(length)
    out[1] = pos


@helper()
def _u64(data: np.ndarray, at: int) -> np.uint64:
    out = np.uint64(0)
    for b in range(8):
        out |= np.uint64(data[at + b]) << np.uint64(8 * b)
    return out


@helper()
def _f64(data: np.ndarray, at: int) -> float:
    bits: float = np.uint64(_u64(data, at)).view(np.float64)
    return bits


@helper()
def _u32(data: np.ndarray, at: int) -> np.int64:
    return (np.int64(data[at]) | (np.int64(data[at + 1]) << 8)
            | (np.int64(data[at + 2]) << 16) | (np.int64(data[at + 3]) << 24))


@kernel("u1[:] i8[:] i8[:] i8[:] i8[:] i8[:] i8[:] i8[:] i8[:] i4[:] u4[:] f8[:,:] f8[:,:]! "
        "u1[:,:]! f8[:]! i8[:]! f8[:,:]! b1[:]! b1[:]!", over=1)
def parse_points(k0: int, k1: int, data: np.ndarray, starts: np.ndarray, layout: np.ndarray,
                 point_table: np.ndarray, lengths: np.ndarray, track_first: np.ndarray,
                 image_table: np.ndarray, file_pos: np.ndarray, kp_first: np.ndarray,
                 slot: np.ndarray, pid: np.ndarray, xy_in: np.ndarray, xyz: np.ndarray,
                 rgb: np.ndarray, err: np.ndarray, obs_image: np.ndarray, obs_xy: np.ndarray,
                 seen: np.ndarray, bad: np.ndarray) -> None:
    """The loop of :func:`lcfact.io.colmap.stream._points`, one record per iteration.

    ``layout`` (5,): byte offsets of xyz, rgb, error and track length in a record, and its
    head size (:mod:`lcfact.io.colmap.format`). ``point_table``/``image_table``: dense
    id -> index tables (the count where absent); sets ``bad[0]`` where a record disagrees
    with the keypoints (the caller falls back)."""
    at_xyz, at_rgb, at_error, at_length, header = (layout[0], layout[1], layout[2],
                                                   layout[3], layout[4])
    for k in range(k0, k1):
        s = starts[k]
        point = _u64(data, s)
        t = point_table[point] if point < np.uint64(len(point_table)) else len(lengths)
        if t >= len(lengths):
            bad[0] = True
            continue
        n = lengths[t]
        if _u64(data, s + at_length) != np.uint64(n):
            bad[0] = True
            continue
        for c in range(3):
            xyz[t, c] = _f64(data, s + at_xyz + 8 * c)
            rgb[t, c] = data[s + at_rgb + c]
        err[t] = _f64(data, s + at_error)
        dst = track_first[t]
        for j in range(n):
            e = s + header + 8 * j
            img = _u32(data, e)
            idx = _u32(data, e + 4)
            v = image_table[img] if img < len(image_table) else len(file_pos)
            if v >= len(file_pos):
                bad[0] = True
                break
            f = file_pos[v]
            first = kp_first[f]
            if idx >= kp_first[f + 1] - first:
                bad[0] = True
                break
            r = slot[first + idx]
            if r < 0 or np.uint64(pid[r]) != point:
                bad[0] = True
                break
            seen[r] = True
            obs_image[dst + j] = v
            obs_xy[dst + j, 0] = xy_in[r, 0]
            obs_xy[dst + j, 1] = xy_in[r, 1]


@kernel("u1[:] i8[:] i8[:] i8[:] u8[:] i8[:]!", returns="i8", over=2)
def count_observing(i0: int, i1: int, data: np.ndarray, layout: np.ndarray, kp_pos: np.ndarray,
                    kp_first: np.ndarray, ids: np.ndarray, count: np.ndarray) -> int:
    """The keypoints of images ``i0..i1`` that observe a point, counted into ``count``.

    ``layout`` (4,): a keypoint's size and the byte offsets of its x, y and point id;
    ``kp_pos``: where each image's keypoints start in ``data``; ``kp_first`` (+1): each
    image's first keypoint; ``ids`` (2,): the id of no point and the largest id the caller
    takes. Returns how many observing keypoints have a larger one (the caller falls back)."""
    size, at_id = layout[0], layout[3]
    big = 0
    for i in range(i0, i1):
        pos = kp_pos[i]
        c = 0
        for j in range(kp_first[i + 1] - kp_first[i]):
            point = _u64(data, pos + size * j + at_id)
            if point != ids[0]:
                c += 1
                if point > ids[1]:
                    big += 1
        count[i] = c
    return big


@kernel("u1[:] i8[:] i8[:] i8[:] u8[:] i8[:] f8[:,:]! u4[:]! i4[:]!", over=2)
def gather_observing(i0: int, i1: int, data: np.ndarray, layout: np.ndarray,
                     kp_pos: np.ndarray, kp_first: np.ndarray, ids: np.ndarray,
                     obs_first: np.ndarray, xy: np.ndarray, pid: np.ndarray,
                     slot: np.ndarray) -> None:
    """The observing keypoints of images ``i0..i1`` (as :func:`count_observing` takes them)
    into ``xy`` and ``pid`` from each image's ``obs_first``, and every keypoint's row there
    (-1: it observes nothing) into ``slot``, in file order."""
    size, at_x, at_y, at_id = layout[0], layout[1], layout[2], layout[3]
    for i in range(i0, i1):
        pos, k0, m = kp_pos[i], kp_first[i], obs_first[i]
        for j in range(kp_first[i + 1] - k0):
            at = pos + size * j
            point = _u64(data, at + at_id)
            if point == ids[0]:
                slot[k0 + j] = -1
                continue
            slot[k0 + j] = m
            xy[m, 0] = _f64(data, at + at_x)
            xy[m, 1] = _f64(data, at + at_y)
            pid[m] = point
            m += 1
