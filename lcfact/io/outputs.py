"""The refusal rules for outputs: no output may land on what the run reads.

Checked before any work: an output file (``-o``, ``--report``, ``--ply``, ``--p3d``,
``--plot``) that resolves (through ``..``, trailing slashes, symlinks, or a hard link to the
same inode) to a file the run reads, standard input included, is refused, and so are two
outputs naming one file. A model folder (``--output``) is refused when it is, or holds, a
folder or file the run reads, another output file, or the current folder. A COLMAP model is
written into a new or empty folder, or over lcfact's own earlier output (its :data:`MARKER`
file and model files, nothing else); any other non-empty folder needs ``--overwrite``, which
replaces it whole.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path

from lcfact.conventions import MODEL_SCHEMA
from lcfact.errors import UsageError
from lcfact.io.colmap.format import MODEL_FILES

MARKER = ".lcfact-model.json"
"""The file lcfact writes into every COLMAP model folder it writes (schema and version)."""


def _identity(p: Path) -> tuple[int, int] | None:
    try:
        st = p.stat()
    except (OSError, RuntimeError):
        return None
    return st.st_dev, st.st_ino


def _inside(p: Path, folder: Path) -> bool:
    return p == folder or folder in p.parents


def resolved(option: str, value: str) -> Path:
    """``value`` with ``..``, symlinks and trailing slashes resolved; a usage error for a path
    that cannot be resolved (a symlink loop, a name too long)."""
    try:
        path = Path(value).resolve()
        path.exists()  # raises for names the system refuses
    except (OSError, RuntimeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise UsageError(f"{option} {value}: {reason}") from None
    return path


def check_outputs(
    input_files: tuple[Path, ...],
    input_folders: tuple[Path, ...],
    files: Mapping[str, str | None],
    folder: tuple[str, str | None] = ("--output", None),
    *,
    overwrite: bool = False,
) -> None:
    """Refuse outputs that would write over the input, before any work is done.

    Parameters
    ----------
    input_files, input_folders : tuple of Path
        What the run reads (:func:`lcfact.io.input_paths`).
    files : mapping of str to str or None
        Output files by option name (``{"--report": "r.json"}``); None where not given.
        ``-o -`` is standard output; for the other options ``-`` is a file name.
    folder : (str, str or None)
        The option and value of a model-folder output, if any.
    overwrite : bool
        Whether a non-empty folder that lcfact did not write may be replaced.

    Raises
    ------
    UsageError
        Naming the option, its value and the input it would destroy.
    """
    inputs = {resolved("INPUT", str(p)): p for p in input_files}
    inodes = {i: p for p in input_files if (i := _identity(p)) is not None}
    folders = {resolved("INPUT", str(d)): d for d in input_folders}
    option, value = folder
    model = resolved(option, value) if value is not None else None
    seen: dict[Path, str] = {}
    for option, value in files.items():
        if value is None or (value == "-" and option == "-o"):
            continue
        target = resolved(option, value)
        where = f"{option} {value}"
        identity = _identity(target)
        hit = inputs.get(target) or (inodes.get(identity) if identity else None)
        if hit is not None:
            raise UsageError(f"{where}: is an input of this run ({_shown(hit)}); choose another "
                             "file")
        if target.is_dir():
            raise UsageError(f"{where}: is a folder; expected a file name")
        if model is not None and _inside(target, model):
            raise UsageError(f"{folder[0]} {folder[1]}: would hold the file of {option} "
                             f"({target.name}); write it outside the model folder")
        if not target.parent.is_dir():
            raise UsageError(f"{where}: the folder {Path(value).parent} does not exist")
        if target in seen:
            raise UsageError(f"{where}: also named by {seen[target]}")
        seen[target] = option
    option, value = folder
    if value is None or model is None:
        return
    target = model
    where = f"{option} {value}"
    if value == "-":
        raise UsageError(f"{where}: a COLMAP model is a folder; standard output cannot hold "
                         "it")
    for d in folders:
        if _inside(d, target):
            what = "is" if d == target else "holds"
            raise UsageError(f"{where}: {what} the folder this run reads ({folders[d]}); choose "
                             "another folder")
    for p in inputs:
        if _inside(p, target):
            raise UsageError(f"{where}: holds an input of this run ({inputs[p]}); choose "
                             "another folder")
    if _inside(Path.cwd().resolve(), target):
        raise UsageError(f"{where}: is the current folder or one of its parents; choose "
                         "another folder")
    if target.exists() and not target.is_dir():
        raise UsageError(f"{where}: exists and is not a folder")
    # missing parents are created, as ``mkdir -p`` (``-o sparse/0``); one that is a file is not
    above = next((a for a in target.parents if a.exists()), None)
    if above is not None and not above.is_dir():
        raise UsageError(f"{where}: {_shown(above)} is a file, not a folder")
    if target.is_dir() and not overwrite and not _own_output(target) \
            and any(os.scandir(target)):
        raise UsageError(f"{where}: the folder holds files that are not an lcfact model; "
                         "choose a new folder, or pass --overwrite to replace it whole")


def _shown(p: Path) -> str:
    return "standard input" if str(p) == STDIN_PATH else str(p)


STDIN_PATH = "/dev/stdin"
"""Standard input as a path: where it is a file, outputs must not land on it either."""


def _own_output(d: Path) -> bool:
    """A folder lcfact wrote that holds nothing else: its marker and model files only."""
    names = {e.name for e in os.scandir(d)}
    if MARKER not in names or not names <= {MARKER, *MODEL_FILES}:
        return False
    try:
        marker = json.loads((d / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(marker, dict) and marker.get("schema") == MODEL_SCHEMA
