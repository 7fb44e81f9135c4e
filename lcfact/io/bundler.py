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

from pathlib import Path

import numpy as np

from lcfact.errors import InputError
from lcfact.geometry.rotations import rotation_errors
from lcfact.io.converted import ConvertedSource, Unreconstructed
from lcfact.io.imagesize import derived_sizes, image_size
from lcfact.io.text import decode, read_bytes
from lcfact.io.tokens import PointRecords, Tokens, point_block, sniff
from lcfact.scene import CameraModel, Scene
from lcfact.types import F64
from lcfact.words import counted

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
        raise InputError(lst, f"{counted(len(names), 'image')} listed, but {found.name} has "
                         f"{counted(ncam, 'camera')}")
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
    rec = PointRecords.of(t, values, starts, counts, k, ncam, "a camera index",
                          "a keypoint index")
    track, cam, xyz, rgb_i = rec.track, rec.view, rec.xyz, rec.rgb
    x, y = rec.xy[:, 0], rec.xy[:, 1]

    keep = ~zero[cam]
    dropped = int((~keep).sum())
    if dropped:
        notes.append(f"{counted(dropped, 'observation')} of unreconstructed cameras dropped "
                     "(Bundler's own reader drops them too)")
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
                     f"image sizes of {n - from_files} of {counted(n, 'image')} derived from the "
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
