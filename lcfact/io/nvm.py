"""VisualSfM NVM v3 (``.nvm``), converted to COLMAP's conventions.

The file (VisualSfM's documentation, http://ccwu.me/vsfm/doc.html#nvm; Multicore bundle
adjustment's ``LoadNVM``, ``pba/src/pba/util.h``)::

    NVM_V3 [FixedK fx cx fy cy]          # or NVM_V3_R9T (rotation matrix, translation)
    <Model 1> <Model 2> ...              # models: <cameras> then <points>
    <empty model of the unregistered images>   # cameras > 0, 0 points
    0                                    # end of the models
    <PLY section>                        # comments and PLY file indices (not read)

    <num cameras>
    <name> <f> <qw qx qy qz> <camera centre cx cy cz> <r> 0     # one line per camera
    <num points>
    <x y z> <r g b> <n> <image index> <feature index> <mx> <my> ...  # one line per point

A camera is ``X_cam = R (X - C)`` looking down +z with y down; a measurement ``m`` is in
pixels relative to the image centre; VisualSfM's reprojection error is
``m (1 + r |m|^2 / f^2) - f (X_cam.x, X_cam.y) / X_cam.z`` (the radial term corrects the
measurement: ``SetNormalizedMeasurementDistortion`` in PBA's ``DataInterface.h`` stores
``r / f^2``; the residual of its ``distortion_type == -1``). No COLMAP model distorts the
measurement, so the scene keeps the undistorted keypoints ``centre + m (1 + r |m|^2 / f^2)``
with a ``PINHOLE`` camera ``f, f, w/2, h/2``: the same errors, exactly. Spaces in names are
written as ``"``.

Several models: model 0 is read (as ``LoadNVM`` does); the images of the others are listed as
not reconstructed, with their model, and a note says so. ``docs/conventions.md`` §11.2 has
the sources of each convention.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lcfact.errors import InputError
from lcfact.geometry.rotations import rotation_errors, rotation_from_quaternion
from lcfact.io.converted import ConvertedSource, Unreconstructed
from lcfact.io.imagesize import derived_sizes, image_size
from lcfact.io.text import decode, read_bytes
from lcfact.io.tokens import PointRecords, Tokens, point_block, sniff
from lcfact.scene import CameraModel, Scene
from lcfact.types import F64, I64
from lcfact.words import counted

FORMAT = "nvm"
MAGIC = b"NVM_V3"
VARIANTS = ("NVM_V3", "NVM_V3_R9T")
ROTATION_TOLERANCE = 1e-5
UNDISTORTED_NOTE = ("keypoints undistorted with VisualSfM's measurement-side radial term; "
                    "the cameras are PINHOLE")


def locate(path: Path) -> Path | None:
    """The NVM file: ``path`` itself if it starts with ``NVM_V3``, or the only ``*.nvm``
    file (any case: ``.NVM`` too) in the folder ``path`` that does; None otherwise (never
    raises)."""
    p = Path(path)
    try:
        if p.is_dir():
            found = [f for f in sorted(p.iterdir())
                     if f.suffix.lower() == ".nvm" and sniff(f, MAGIC)]
            return found[0] if len(found) == 1 else None
    except OSError:
        return None
    return p if sniff(p, MAGIC) else None


def files(found: Path) -> tuple[Path, ...]:
    """The NVM file (the images are read only for their sizes, when present)."""
    return (found,)


class _Model:
    """One model's cameras (raw numbers) and point block."""

    def __init__(self, names: list[str], cams: F64, cam_tok: int, values: F64, starts: I64,
                 counts: I64, point_tok: int) -> None:
        self.names, self.cams, self.cam_tok = names, cams, cam_tok
        self.values, self.starts, self.counts, self.point_tok = values, starts, counts, point_tok


def read(path: str | Path) -> Scene:
    """Read an NVM v3 file (or a folder holding one ``*.nvm``) as a COLMAP scene.

    Raises
    ------
    InputError
        For a file that is not NVM v3, is cut short, has counts that do not match, a camera
        line of the wrong length, a focal length <= 0, a zero quaternion, a measurement
        naming a camera beyond the model's, or a model 0 without points.
    """
    found = locate(Path(path))
    if found is None:
        raise InputError(path, "not an NVM file (expected a first line starting with "
                         "NVM_V3, or one *.nvm file in the folder)")
    data = read_bytes(found)
    decode(found, data)
    data = data.removeprefix(b"\xef\xbb\xbf")
    t = Tokens.of(found, data)
    variant = t.text(0)
    if variant not in VARIANTS:
        raise t.fail(0, f"expected {' or '.join(VARIANTS)}, found {variant!r}")
    r9t = variant == "NVM_V3_R9T"
    k = int(t.per_line[0])  # the header line: NVM_V3 [FixedK fx cx fy cy]
    fixed: F64 | None = None
    if k > 1:
        if t.tok[1] != b"FixedK" or k != 6:
            raise t.fail(0, f"expected '{variant}' or '{variant} FixedK fx cx fy cy' on the "
                         f"header line, found {k - 1} more fields")
        fixed = t.floats(2, 6)
        if fixed[0] <= 0 or fixed[2] <= 0:
            raise t.fail(1, f"expected FixedK focal lengths > 0, found fx {fixed[0]:g}, "
                         f"fy {fixed[2]:g}")
    models: list[_Model] = []
    while k < len(t):
        ncam = t.integer(k, "the number of cameras of a model")
        if ncam == 0:
            break  # the end of the models; the PLY section follows
        model, k = _model(t, k + 1, ncam, r9t, len(models))
        models.append(model)
    if not models:
        raise t.fail(k, "no model in the file (expected the number of cameras of model 0)")
    m0 = models[0]
    if len(m0.starts) == 0:
        raise t.fail(m0.point_tok, f"model 0 has no points: its {counted(len(m0.names), 'image')} "
                     "are VisualSfM's unregistered images (no model is reconstructed)")
    notes: list[str] = []
    unrec: list[Unreconstructed] = []
    if len(models) > 1:
        sizes = ", ".join(f"model {i}: {len(m.names)} images, {len(m.starts)} points"
                          for i, m in enumerate(models))
        notes.append(f"{len(models)} models in the file ({sizes}); model 0 is read")
        for i, m in enumerate(models[1:], start=1):
            reason = ("not registered (VisualSfM's model of unregistered images)"
                      if len(m.starts) == 0 else
                      f"in model {i} of the file, not model 0 (the one read)")
            unrec.extend(Unreconstructed(name, reason) for name in m.names)
    return _scene(path, found, t, variant, fixed, m0, notes, unrec)


def _model(t: Tokens, k: int, ncam: int, r9t: bool, index: int) -> tuple[_Model, int]:
    """Model ``index`` from token ``k`` (after its camera count); and the token after it."""
    width = 16 if r9t else 11
    fields = ("name f R(9) tx ty tz r 0" if r9t else "name f qw qx qy qz cx cy cz r 0")
    names = []
    for i in range(ncam):
        a = k + i * width
        if a >= len(t):
            raise t.fail(a, f"file ends in camera {i} of {ncam} (model {index})")
        line = t.line(a)
        on_line = int(t.per_line[line - 1])
        if t.first[line - 1] != a or on_line != width:
            raise t.fail(a, f"expected {width} fields (camera {i}: {fields}), found "
                         f"{on_line}")
        names.append(t.text(a).replace('"', " "))
    cams = np.zeros((ncam, width - 1))
    for i in range(ncam):
        a = k + i * width
        cams[i] = t.floats(a + 1, a + width)
    if index == 0:  # the model read (the others give only their image names)
        _check_cameras(t, k, cams, width, r9t)
    k += ncam * width
    npts = t.integer(k, f"the number of points of model {index}")
    values, starts, counts, end = point_block(t, k + 1, npts, 7, (-1,), "point")
    return _Model(names, cams, k - ncam * width, values, starts, counts, k + 1), end


def _check_cameras(t: Tokens, k: int, cams: F64, width: int, r9t: bool) -> None:
    """The cameras of the model read: last field 0, f > 0, a quaternion or a rotation."""
    ncam = len(cams)
    for i in range(ncam):
        a = k + i * width
        if cams[i, -1] != 0:
            raise t.fail(a + width - 1, f"expected 0 as the last field of camera {i}, found "
                         f"{t.text(a + width - 1)}")
        if cams[i, 0] <= 0:
            raise t.fail(a + 1, f"camera {i}: expected a focal length > 0, found "
                         f"{t.text(a + 1)}")
        if not r9t and not np.any(cams[i, 1:5]):
            raise t.fail(a + 2, f"camera {i}: the quaternion is zero")
    if r9t and ncam:
        dev, det = rotation_errors(cams[:, 1:10].reshape(ncam, 3, 3))
        bad = (dev > ROTATION_TOLERANCE) | (det <= 0)
        if bad.any():
            i = int(np.argmax(bad))
            raise t.fail(k + i * width + 2, f"camera {i}: R is not a rotation (max |R R^T - "
                         f"I| = {dev[i]:.3g}, det R = {det[i]:.6g})")


def _scene(path: str | Path, found: Path, t: Tokens, variant: str, fixed: F64 | None,
           m: _Model, notes: list[str], unrec: list[Unreconstructed]) -> Scene:
    n = len(m.names)
    values, starts, counts, k = m.values, m.starts, m.counts, m.point_tok
    rec = PointRecords.of(t, values, starts, counts, k, n, "an image index",
                          "a feature index")
    track, view, xyz, rgb, meas = rec.track, rec.view, rec.xyz, rec.rgb, rec.xy
    if len(meas) >= 10 and (meas >= 0).all():
        notes.append("every measurement is >= 0: the file may hold absolute pixels (as "
                     "COLMAP's ExportNVM writes them) instead of offsets from the image "
                     "centre; then the errors are off by the principal point")

    c = m.cams
    f = c[:, 0]
    if variant == "NVM_V3_R9T":
        rot = c[:, 1:10].reshape(n, 3, 3)
        tvec = c[:, 10:13]
        radial = c[:, 13]
    else:
        rot = rotation_from_quaternion(c[:, 1:5])
        tvec = -(rot @ c[:, 5:8, None])[:, :, 0]
        radial = c[:, 8]
    cam_from_world = np.concatenate([rot, tvec[:, :, None]], axis=2)
    k_radial = radial / (f * f)
    u = meas * (1.0 + k_radial[view] * (meas * meas).sum(axis=1))[:, None]
    if (radial != 0).any():
        notes.append(UNDISTORTED_NOTE)

    fx = fy = 1.0  # y of the square-pixel measurements scaled by fy / fx (FixedK)
    w = np.zeros(n, np.int64)
    h = np.zeros(n, np.int64)
    known = np.zeros(n, bool)
    for i, name in enumerate(m.names):
        size = image_size(found.parent / name)
        if size is not None:
            w[i], h[i] = size
            known[i] = True
    if fixed is None:
        dw, dh = derived_sizes(meas, view, n)
        w = np.where(known, w, dw)
        h = np.where(known, h, dh)
        cx, cy = w / 2.0, h / 2.0
    else:
        fx, pcx, fy, pcy = (float(v) for v in fixed)
        # pixel centres at integers in VisualSfM's calibration (as OpenMVS's K), +0.5 in
        # COLMAP's frame; the errors do not depend on it
        cx, cy = np.full(n, pcx + 0.5), np.full(n, pcy + 0.5)
        obs = np.stack([cx[view] + u[:, 0], cy[view] + u[:, 1] * fy / fx], axis=1)
        dw, dh = derived_sizes(obs, view, n, cx.copy(), cy.copy())
        w = np.where(known, w, dw)
        h = np.where(known, h, dh)
        notes.append(f"FixedK calibration: fx {fx:g} cx {pcx:g} fy {fy:g} cy {pcy:g} "
                     "(measurements relative to (cx, cy); y scaled by fy/fx)")
        if np.abs(f - fx).max() > 1e-9 * fx:
            notes.append("FixedK fx differs from the cameras' focal lengths (up to "
                         f"{np.abs(f - fx).max():.3g} px); the cameras' are used")
    if not known.all():
        notes.append("image sizes derived from the keypoints (the file has none)"
                     if not known.any() else
                     f"image sizes of {int((~known).sum())} of {counted(n, 'image')} derived "
                     "from the keypoints (the others read from the image files)")
    obs_xy = np.stack([cx[view] + u[:, 0], cy[view] + u[:, 1] * fy / fx], axis=1)
    fy_all = f * fy / fx
    shared = fixed is not None and bool((f == f[0]).all())
    models = tuple(CameraModel("PINHOLE", int(w[i]), int(h[i]),
                               (float(f[i]), float(fy_all[i]), float(cx[i]), float(cy[i])),
                               1 if shared and (w == w[0]).all() and (h == h[0]).all()
                               else i + 1) for i in range(n))
    kmat = np.zeros((n, 3, 3))
    kmat[:, 0, 0], kmat[:, 1, 1] = f, fy_all
    kmat[:, 0, 2], kmat[:, 1, 2], kmat[:, 2, 2] = cx, cy, 1.0
    return Scene(
        cameras=kmat @ cam_from_world,
        names=tuple(m.names),
        format=FORMAT,
        path=str(path),
        obs_track=track,
        obs_view=view,
        obs_xy=obs_xy,
        points=xyz,
        point_ids=np.arange(len(starts), dtype=np.int64),
        camera_models=models,
        cam_from_world=cam_from_world,
        source=ConvertedSource(path=found, variant=variant + (" FixedK" if fixed is not None
                                                              else ""),
                               point_rgb=rgb.astype(np.uint8), unreconstructed=tuple(unrec),
                               notes=tuple(notes)),
    )
