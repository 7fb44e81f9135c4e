"""Readers: every input format -> one :class:`~lcfact.scene.Scene`.

Detection order: a COLMAP model folder (or its parent, or one of its files); a VGG data set
(folder or file prefix); a file of one of the converted formats (:data:`CONVERTED`, each
recognised by its content, or a folder holding it under its usual name); a factors JSON
(``.json`` or text starting with ``{``); otherwise a camera-list text file. ``-`` reads a
camera list or factors JSON from standard input.

Each converted format is one module with the same shape: ``FORMAT`` (its name), ``locate(path)
-> Path | None`` (the format's file: ``path`` itself when its content is of the format, or the
file under its usual name in the folder ``path``), ``files(found) -> tuple[Path, ...]`` (every
file reading ``found`` reads) and ``read(path) -> Scene`` (converted to COLMAP's conventions,
with a :class:`~lcfact.io.converted.ConvertedSource`).
"""

from __future__ import annotations

import os
import stat
import sys
from pathlib import Path
from types import ModuleType

import numpy as np

from lcfact.conventions import INPUT_FORMATS
from lcfact.errors import InputError, LcfactError
from lcfact.io import bundler, camlist, colmap, factors_json, nvm, openmvg, transforms, vgg
from lcfact.io.colmap.format import BYTES_PER_OBSERVATION
from lcfact.io.outputs import STDIN_PATH
from lcfact.io.text import STDIN, decode, read_bytes
from lcfact.progress import BYTES, Quiet, Step
from lcfact.scene import Scene

FORMATS = INPUT_FORMATS

CONVERTED: tuple[ModuleType, ...] = (bundler, nvm, openmvg, transforms)
"""The readers that convert another format to COLMAP's conventions, in detection order."""


def _converted(path: Path) -> tuple[ModuleType, Path] | None:
    """The converted format ``path`` is (or holds), and its file."""
    for module in CONVERTED:
        found = module.locate(path)
        if found is not None:
            return module, found
    return None


def _looks_like_json(text: str) -> bool:
    return text.lstrip().startswith("{")


def detect(path: str | Path) -> str:
    """The format of ``path`` (one of :data:`FORMATS`), without parsing it fully.

    Raises
    ------
    InputError
        For a missing path or an input none of the readers recognises.
    """
    if not str(path):
        raise LcfactError("the input is an empty path: give a file, a folder, a VGG prefix "
                          "or - (standard input)")
    p = Path(path)
    if str(path) == STDIN:
        return "camlist"
    if colmap.locate(p) is not None:
        return "colmap"
    if vgg.locate(p) is not None:
        return "vgg"
    converted = _converted(p)
    if converted is not None:
        return str(converted[0].FORMAT)
    if p.is_dir():
        for module, name in _usual_files(p):
            size = name.stat().st_size
            raise InputError(name, f"named as {_KINDS[module.FORMAT]} file, but "
                             + ("empty" if not size else "its content is not one"))
        raise InputError(path, "unrecognised input folder: tried colmap (cameras, images, "
                         "points3D .bin/.txt, also in 0/ or sparse/), vgg (*.P files, also in "
                         "2D/ or 3D/), bundler (bundle.out, bundle/bundle.out), nvm (one *.nvm), "
                         "openmvg (sfm_data.json, also in reconstruction_sequential/, "
                         "reconstruction_global/ or reconstruction/), transforms "
                         "(transforms.json)")
    if not p.exists():
        raise InputError(path, "no such file or directory")
    if p.suffix == ".json":
        return "factors"
    return "camlist"


_KINDS = {"bundler": "a Bundler", "nvm": "a VisualSfM NVM", "openmvg": "an OpenMVG sfm_data",
          "transforms": "an instant-ngp / nerfstudio transforms.json"}
"""How messages name the converted formats."""


def _usual_files(folder: Path) -> list[tuple[ModuleType, Path]]:
    """The files of ``folder`` named as a converted format's (bundle.out, *.nvm,
    sfm_data.json, transforms.json, ...)."""
    named = [(bundler, folder / n) for n in bundler.USUAL_NAMES]
    named += [(openmvg, folder / n) for n in openmvg.USUAL_NAMES]
    named += [(transforms, folder / transforms.USUAL_NAME)]
    named += [(nvm, f) for f in sorted(folder.glob("*")) if f.suffix.lower() == ".nvm"]
    return [(m, f) for m, f in named if f.is_file()]


def input_paths(path: str | Path, fmt: str | None = None) -> tuple[tuple[Path, ...],
                                                                  tuple[Path, ...]]:
    """What reading ``path`` as ``fmt`` (or as detected) reads, before reading it.

    Returns
    -------
    files : tuple of Path
        Every file the reader reads (none for standard input).
    folders : tuple of Path
        The folders the input lives in: a COLMAP model folder, the folders of a VGG data set.

    Raises
    ------
    InputError
        As :func:`detect` (a missing path, an unrecognised input, several models).
    """
    if str(path) == STDIN:  # where standard input is a file, that file is read
        stdin_is_file = sys.stdin is not None and _regular(0)
        return ((Path(STDIN_PATH),) if stdin_is_file else ()), ()
    fmt = fmt or detect(path)
    if fmt == "colmap":
        d = colmap.locate(path)
        if d is not None:
            return colmap.model_part_files(d), (d,)
    if fmt == "vgg":
        found = vgg.locate(path)
        if found is not None:
            files = (*found.p_files.values(), *found.corners.values(),
                     *(f for f in (found.nview, found.p3d) if f is not None))
            return files, tuple(dict.fromkeys(f.parent for f in files))
    for module in CONVERTED:
        if fmt == module.FORMAT:
            found = module.locate(Path(path))
            if found is not None:
                return tuple(module.files(found)), ()
    return (Path(path),), ()


def estimated_observations(path: str | Path, fmt: str | None = None) -> tuple[int, int]:
    """About how many observations reading ``path`` will give, from the sizes of its files
    (COLMAP models: the points3D file, :data:`~lcfact.io.colmap.format.BYTES_PER_OBSERVATION`),
    and the bytes of text it will parse (a COLMAP text model's images.txt and points3D.txt);
    0 for other inputs, or where nothing is known (standard input, an unreadable path)."""
    observations = text = 0
    try:
        files, _ = input_paths(path, fmt)
        for f in files:
            if f.stem == "points3D" and f.suffix in BYTES_PER_OBSERVATION:
                observations = f.stat().st_size // BYTES_PER_OBSERVATION[f.suffix]
            if f.suffix == ".txt" and f.stem in ("images", "points3D"):
                text += f.stat().st_size
    except (LcfactError, OSError):  # the reading that follows says what is wrong
        pass
    return observations, text


def _regular(fd: int) -> bool:
    try:
        return stat.S_ISREG(os.fstat(fd).st_mode)
    except OSError:
        return False


def read_scene(path: str | Path, fmt: str | None = None, step: Step | None = None) -> Scene:
    """Read ``path`` as ``fmt``, or as the detected format.

    Parameters
    ----------
    path : str or Path
        File, folder, VGG prefix, or ``-`` for standard input.
    fmt : str, optional
        One of :data:`FORMATS`.
    step : Step, optional
        Told the step "reading" with the size of the files read (bytes), and each file's
        size as it is read.
    """
    if fmt is not None and fmt not in FORMATS:
        raise InputError(path, f"unknown format {fmt!r}; expected one of {', '.join(FORMATS)}")
    tally = _Tally(step or Quiet())
    files = input_paths(path, fmt)[0] if str(path) != STDIN else ()
    tally("reading", sum(f.stat().st_size for f in files if f.is_file()) or None, BYTES)
    scene = _read(path, fmt, tally)
    tally.finish()
    bad = ~np.isfinite(scene.cameras).all(axis=(1, 2))
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError(path, f"camera {i} ({scene.names[i]}) has non-finite entries")
    if not np.isfinite(scene.obs_xy).all():
        raise InputError(path, "an observation has non-finite coordinates")
    return scene


class _Tally:
    """A step that remembers what was counted, so that the bytes a reader does not count
    file by file are counted when it is done."""

    def __init__(self, step: Step) -> None:
        self.step, self.total, self.done = step, 0, 0

    def __call__(self, name: str, total: int | None = None, unit: str = "") -> None:
        """Start the step (remembering its total)."""
        self.total = total or 0
        self.step(name, total, unit)

    def advance(self, n: int = 1) -> None:
        """Count ``n`` more (remembered)."""
        self.done += n
        self.step.advance(n)

    def note(self, text: str) -> None:
        """Pass a note on."""
        self.step.note(text)

    def finish(self) -> None:
        """Count what is left of the total."""
        if self.total > self.done:
            self.advance(self.total - self.done)


def _read(path: str | Path, fmt: str | None, step: Step) -> Scene:
    detected = fmt is None
    fmt = fmt or detect(path)
    if fmt == "colmap":
        return colmap.read(path, step)
    if fmt == "vgg":
        return vgg.read(path)
    for module in CONVERTED:
        if fmt == module.FORMAT:
            return module.read(path)  # type: ignore[no-any-return]
    data = read_bytes(path)
    if detected and not data.strip():
        raise InputError(path, "empty file: nothing to read (tried " + ", ".join(FORMATS) + ")")
    try:
        text = decode(path, data)
    except InputError as exc:
        if detected:
            raise InputError(path, f"unrecognised format: {exc.message}; tried "
                             f"{', '.join(FORMATS)}", record=exc.record) from None
        raise
    if fmt == "factors" or (detected and _looks_like_json(text)):
        return factors_json.parse(path, text)
    return camlist.parse(path, text)
