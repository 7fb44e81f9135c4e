"""The refusal rules for outputs: no output may land on what the run reads.

Checked before any work: an output file (``-o``, ``--report``, ``--ply``, ``--p3d``,
``--plot``) that resolves (through ``..``, trailing slashes, symlinks, or a hard link to the
same inode) to a file the run reads is refused; so is a model folder (``--output``) that is,
or holds, a folder or file the run reads. A COLMAP model is written into a new or empty
folder, or over lcfact's own earlier output (its :data:`MARKER` file and model files, nothing
else); any other non-empty folder needs ``--overwrite``, which replaces it whole.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

from lcfact.errors import UsageError
from lcfact.io.colmap.format import MODEL_FILES

MARKER = ".lcfact-model.json"
"""The file lcfact writes into every COLMAP model folder it writes (schema and version)."""



def _identity(p: Path) -> tuple[int, int] | None:
    try:
        st = p.stat()
    except OSError:
        return None
    return st.st_dev, st.st_ino


def _inside(p: Path, folder: Path) -> bool:
    return p == folder or folder in p.parents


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
    folder : (str, str or None)
        The option and value of a model-folder output, if any.
    overwrite : bool
        Whether a non-empty folder that lcfact did not write may be replaced.

    Raises
    ------
    UsageError
        Naming the option, its value and the input it would destroy.
    """
    inputs = {p.resolve(): p for p in input_files}
    inodes = {i: p for p in input_files if (i := _identity(p)) is not None}
    folders = {d.resolve(): d for d in input_folders}
    seen: dict[Path, str] = {}
    for option, value in files.items():
        if value is None or value == "-":
            continue
        target = Path(value).resolve()
        where = f"{option} {value}"
        identity = _identity(target)
        hit = inputs.get(target) or (inodes.get(identity) if identity else None)
        if hit is not None:
            raise UsageError(f"{where}: is an input of this run ({hit}); choose another file")
        if target.is_dir():
            raise UsageError(f"{where}: is a folder; expected a file name")
        if not target.parent.is_dir():
            raise UsageError(f"{where}: the folder {Path(value).parent} does not exist")
        if target in seen:
            raise UsageError(f"{where}: also named by {seen[target]}")
        seen[target] = option
    option, value = folder
    if value is None:
        return
    target = Path(value).resolve()
    where = f"{option} {value}"
    for d in folders:
        if _inside(d, target):
            what = "is" if d == target else "holds"
            raise UsageError(f"{where}: {what} the folder this run reads ({folders[d]}); choose "
                             "another folder")
    for p in inputs:
        if _inside(p, target):
            raise UsageError(f"{where}: holds an input of this run ({inputs[p]}); choose "
                             "another folder")
    if target.exists() and not target.is_dir():
        raise UsageError(f"{where}: exists and is not a folder")
    if not target.parent.is_dir():
        raise UsageError(f"{where}: the folder {Path(value).parent} does not exist")
    if target.is_dir() and not overwrite and not _own_output(target) \
            and any(os.scandir(target)):
        raise UsageError(f"{where}: the folder holds files that are not an lcfact model; "
                         "choose a new folder, or pass --overwrite to replace it whole")


def _own_output(d: Path) -> bool:
    """A folder lcfact wrote that holds nothing else: its marker and model files only."""
    names = {e.name for e in os.scandir(d)}
    return MARKER in names and names <= {MARKER, *MODEL_FILES}
