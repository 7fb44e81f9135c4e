"""Deterministic JSON and atomic file writes."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from lcfact.errors import LcfactError


def plain(value: Any) -> Any:
    """numpy scalars/arrays -> Python; NaN/inf -> None (JSON has no NaN)."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        f = float(value)
        return f if math.isfinite(f) else None
    return value


def dumps(doc: Any) -> str:
    """JSON text with sorted keys, shortest round-trip floats and a final newline.

    The same document always gives the same bytes; NaN and infinities become ``null``.
    """
    return json.dumps(plain(doc), indent=2, sort_keys=True, allow_nan=False) + "\n"


def write_atomic(path: str | Path, write: Callable[[Path], object]) -> None:
    """Write a file through ``write(tmp_path)`` into a temp file, then rename it over ``path``.

    A failure at any point leaves an existing ``path`` untouched and no temp file behind.
    A symlink is followed (its target is replaced); a special file (``/dev/null``, a FIFO) is
    written in place, never replaced.
    """
    target = Path(path).resolve()
    if target.exists() and not target.is_file():
        write(target)
        return
    directory = target.parent if str(target.parent) else Path(".")
    if not directory.is_dir():
        raise LcfactError(f"{target}: the folder {directory} does not exist")
    import tempfile  # only where a file is written (a small run's start-up: 6 ms)

    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=directory)
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, _mode_for(target))
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _mode_for(target: Path) -> int:
    """An existing file's mode, else what a plain open() would give (0o666 less the umask)."""
    try:
        return target.stat().st_mode & 0o7777
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def write_text_atomic(path: str | Path, text: str) -> None:
    """:func:`write_atomic` for a text file."""
    write_atomic(path, lambda p: p.write_text(text, encoding="utf-8"))
