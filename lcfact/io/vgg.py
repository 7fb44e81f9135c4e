"""Oxford VGG multi-view files: ``.P`` cameras, ``.corners``, ``nview-corners``, ``p3d``.

Three layouts are found, from a directory or from a file prefix (``DIR/house``):

* original: ``3D/house.000.P``, ``2D/house.000.corners``, ``2D/house.nview-corners``,
  ``3D/house.p3d``;
* flat: the same files in one folder;
* numbered (tutorial copies): ``2D/001.P`` or ``3D/001.P``, ``2D/001.corners``,
  ``2D/nview-corners``, ``3D/p3d``.

Views are ordered by their number; column k of ``nview-corners`` is the k-th view. Missing
entries are ``*`` or ``-1``. Only the ``.P`` files are required.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lcfact.errors import InputError
from lcfact.io import camlist
from lcfact.io.text import integer, lines, read_text, table
from lcfact.scene import Scene
from lcfact.words import counted

FORMAT = "vgg"

_PATTERNS = {
    "P": re.compile(r"^(?:(?P<stem>.+)\.)?(?P<num>\d+)\.P$"),
    "corners": re.compile(r"^(?:(?P<stem>.+)\.)?(?P<num>\d+)\.corners$"),
    "nview": re.compile(r"^(?:(?P<stem>.+)\.)?nview-corners$"),
    "p3d": re.compile(r"^(?:(?P<stem>.+)\.)?p3d$"),
}


@dataclass(frozen=True)
class VggFiles:
    """The files of one VGG data set; ``views`` maps view number -> name (sorted)."""

    stem: str
    p_files: dict[int, Path]
    corners: dict[int, Path]
    nview: Path | None
    p3d: Path | None


def _search_dirs(root: Path) -> list[Path]:
    dirs = [root, root / "2D", root / "3D"]
    if root.name in ("2D", "3D"):
        dirs += [root.parent, root.parent / "2D", root.parent / "3D"]
    return list(dict.fromkeys(d for d in dirs if d.is_dir()))


def _scan(root: Path) -> dict[str, dict[str, list[tuple[str, Path]]]]:
    """stem -> kind -> [(number or "", path)] for every VGG-looking file near ``root``."""
    found: dict[str, dict[str, list[tuple[str, Path]]]] = {}
    for d in _search_dirs(root):
        for entry in sorted(d.iterdir()):
            if not entry.is_file():
                continue
            for kind, pat in _PATTERNS.items():
                m = pat.match(entry.name)
                if m:
                    stem = m.group("stem") or ""
                    num = m.groupdict().get("num") or ""
                    found.setdefault(stem, {}).setdefault(kind, []).append((num, entry))
    return found


def locate(path: str | Path) -> VggFiles | None:
    """Find a VGG data set from a directory or a file prefix; None if there is none.

    Raises
    ------
    InputError
        If a directory holds several data sets (then a prefix is needed), or the same view
        number twice.
    """
    p = Path(path)
    if p.is_dir():
        root, stem = p, None
    elif not p.exists() and p.parent.is_dir():
        root, stem = p.parent, p.name.rstrip(".")
    else:
        return None
    found = _scan(root)
    if stem is not None:
        found = {s: v for s, v in found.items() if s == stem}
    with_cams = sorted(s for s, v in found.items() if "P" in v)
    if not with_cams:
        return None
    if len(with_cams) > 1:
        names = ", ".join(s or "(numbered)" for s in with_cams)
        example = found[with_cams[-1]]["P"][0][1].parent / (with_cams[-1] or "")
        raise InputError(
            path,
            f"several VGG data sets here ({names}); give a file prefix such as {example}",
        )
    chosen = with_cams[0]
    files = found[chosen]

    def numbered(kind: str) -> dict[int, Path]:
        out: dict[int, Path] = {}
        for num, f in files.get(kind, []):
            if int(num) in out:
                raise InputError(f, f"view {int(num)} also given by {out[int(num)]}")
            out[int(num)] = f
        return dict(sorted(out.items()))

    def single(kind: str) -> Path | None:
        entries = files.get(kind, [])
        if len(entries) > 1:
            raise InputError(entries[1][1], f"a second {kind} file besides {entries[0][1]}")
        return entries[0][1] if entries else None

    return VggFiles(
        stem=chosen,
        p_files=numbered("P"),
        corners=numbered("corners"),
        nview=single("nview"),
        p3d=single("p3d"),
    )


def _missing_p_files(files: VggFiles) -> list[str]:
    """The ``.P`` files a data set lacks: view numbers between its first and last camera,
    or with a ``.corners`` file, that have no ``.P`` file (named as the others are)."""
    numbers = set(files.p_files) | set(files.corners)
    if not files.p_files:
        return []
    sample = next(iter(files.p_files.values())).name  # e.g. house.000.P: the number's width
    width = len(sample.split(".")[-2])
    prefix = f"{files.stem}." if files.stem else ""
    return [f"{prefix}{n:0{width}d}.P" for n in range(min(numbers), max(numbers) + 1)
            if n not in files.p_files]


def _parse_nview(path: Path, text: str, nviews: int,
                 missing: list[str]) -> list[tuple[int, list[int]]]:
    """(line, entries) per row; -1 marks a missing entry (``*`` or ``-1``). ``missing``: the
    ``.P`` files the data set lacks, named when a row has more entries than images."""
    rows = []
    for lineno, line in lines(text):
        if not line or line.startswith("#"):
            continue
        tokens = line.split()
        if len(tokens) != nviews:
            lacking = (f": no camera file {', '.join(missing)}" if missing
                       and len(tokens) > nviews else "")
            raise InputError(
                path,
                f"expected {counted(nviews, 'entry', 'entries')} (one per image with a .P "
                f"file), found {len(tokens)}{lacking}",
                line=lineno,
            )
        entries = []
        for t in tokens:
            if t == "*":
                entries.append(-1)
                continue
            k = integer(path, lineno, t, "a corner index or '*'")
            if k >= 2**40:
                raise InputError(path, f"corner index {t} is too large", line=lineno)
            if k < -1:
                raise InputError(
                    path,
                    f"expected a corner index >= 0, or '*' or -1 for a missing entry, "
                    f"found {t!r}",
                    line=lineno,
                )
            entries.append(k)
        rows.append((lineno, entries))
    return rows


def without_tracks(path: str | Path) -> str | None:
    """Why a VGG data set has no points although it has ``.corners`` files (no
    ``nview-corners`` file, which holds the tracks); None otherwise."""
    files = locate(path)
    if files is None or files.nview is not None or not files.corners:
        return None
    return (f"{len(files.corners)} .corners files are there, but no nview-corners file (the "
            "tracks that link the corners into points)")


def read(path: str | Path) -> Scene:
    """Read a VGG data set; see the module docstring for the layouts.

    Raises
    ------
    InputError
        If no ``.P`` file is found, or any file is malformed (with its line).
    """
    files = locate(path)
    if files is None:
        raise InputError(path, "no VGG camera files (*.P) found")
    views = list(files.p_files)
    prefix = f"{files.stem}." if files.stem else ""
    names = tuple(f"{prefix}{files.p_files[v].name.split('.')[-2]}" for v in views)
    cams = []
    for v in views:
        f = files.p_files[v]
        cams.append(camlist.parse(f, read_text(f), max_cameras=1).cameras[0])
    points = None
    if files.p3d is not None:
        points = np.array(table(files.p3d, read_text(files.p3d), 3, "x y z"),
                          dtype=np.float64).reshape(-1, 3)
    track = view = np.zeros(0, dtype=np.int64)
    xy = np.zeros((0, 2))
    num_tracks = 0 if points is None else len(points)
    if files.nview is not None:
        rows = _parse_nview(files.nview, read_text(files.nview), len(views),
                            _missing_p_files(files))
        entries = np.array([e for _, e in rows], dtype=np.int64).reshape(-1, len(views))
        line_of = np.array([ln for ln, _ in rows], dtype=np.int64)
        track, view = np.nonzero(entries >= 0)  # row-major: grouped by track
        index = entries[track, view]
        xy = np.empty((len(track), 2))
        for k in np.unique(view):
            cf = files.corners.get(views[k])
            sel = view == k
            if cf is None:
                raise InputError(
                    files.nview,
                    f"image {views[k]} ({names[k]}) has corners here but no .corners file "
                    "was found",
                    line=int(line_of[track[sel][0]]),
                )
            pts = np.array(table(cf, read_text(cf), 2, "x y"), dtype=np.float64)
            bad = index[sel] >= len(pts)
            if bad.any():
                first = np.flatnonzero(sel)[np.argmax(bad)]
                raise InputError(
                    files.nview,
                    f"corner index {index[first]} is beyond {cf.name} "
                    f"({counted(len(pts), 'corner')})",
                    line=int(line_of[track[first]]),
                )
            xy[sel] = pts.reshape(-1, 2)[index[sel]]
        if points is not None and len(points) != len(rows):
            raise InputError(
                files.p3d or path,
                f"{counted(len(points), 'point')}, but {files.nview.name} has "
                f"{counted(len(rows), 'track')} (one "
                "per point)",
            )
        num_tracks = len(rows)
    return Scene(
        cameras=np.array(cams, dtype=np.float64).reshape(-1, 3, 4),
        names=names,
        format=FORMAT,
        path=str(path),
        obs_track=track.astype(np.int64),
        obs_view=view.astype(np.int64),
        obs_xy=xy,
        points=points,
        point_ids=np.arange(num_tracks, dtype=np.int64),
    )
