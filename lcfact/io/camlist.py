"""Camera-list text files: 3x4 blocks or one camera per line (also a single VGG ``.P``).

Two layouts, never mixed in one file:

* blocks: three lines of four numbers per camera, blocks optionally separated by blank lines
  and optionally preceded by a ``# name`` line (the last comment line before a block names it);
* lines: twelve numbers per line (row-major), optionally after a name token.

Cameras without a name are called by their 0-based index; a file holding one unnamed camera
names it after the file (``house.000`` for ``house.000.P``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lcfact.errors import InputError
from lcfact.io.text import STDIN, lines, number, numbers
from lcfact.scene import Scene
from lcfact.words import counted

FORMAT = "camlist"


def parse(path: str | Path, text: str, *, max_cameras: int | None = None) -> Scene:
    """Parse camera-list text; see the module docstring for the layouts.

    Parameters
    ----------
    path : str or Path
        Used in messages and for the default name of a single camera.
    text : str
    max_cameras : int, optional
        Refuse (at the line where it starts) a camera beyond this many.

    Returns
    -------
    Scene
        Cameras only (no observations).

    Raises
    ------
    InputError
        With the line of the first problem: wrong count, non-number, non-finite number,
        a block cut short, mixed layouts, or no camera at all.
    """
    layout: str | None = None
    layout_line = 0
    mats: list[list[list[float]]] = []
    names: list[str | None] = []
    pending_name: str | None = None
    block: list[list[float]] = []
    block_start = 0

    def close_block(at: int, why: str) -> None:
        if block:
            raise InputError(
                path,
                f"3x4 matrix cut short: {len(block)} of 3 rows (block started at line "
                f"{block_start}) before {why}",
                line=at,
            )

    for lineno, line in lines(text):
        if not line:
            close_block(lineno, "a blank line")
            continue
        if line.startswith("#"):
            close_block(lineno, "a comment line")
            pending_name = line[1:].strip() or None
            continue
        tokens = line.split()
        if max_cameras is not None and len(mats) >= max_cameras and not block:
            raise InputError(path, f"expected {max_cameras} 3x4 matrix, found another",
                             line=lineno)
        # 13 tokens: a name (which may look like a number, e.g. "001") and 12 numbers
        kind = {4: "block", 12: "line", 13: "line"}.get(len(tokens))
        if kind is None:
            expected = {
                "block": "4 numbers (one row of a 3x4 matrix)",
                "line": "12 numbers (one camera, row-major), optionally after a name",
                None: "4 numbers (a matrix row) or 12 numbers (a whole camera)",
            }[layout]
            raise InputError(path, f"expected {expected}, found {counted(len(tokens), 'token')}",
                             line=lineno)
        if layout is None:
            layout, layout_line = kind, lineno
        elif kind != layout:
            raise InputError(
                path,
                f"mixed layouts: {len(tokens)} tokens here, but line {layout_line} started "
                f"a file of {'3x4 blocks' if layout == 'block' else 'one camera per line'}",
                line=lineno,
            )
        if kind == "line":
            name = None
            if len(tokens) == 13:
                name, tokens = tokens[0], tokens[1:]
            vals = numbers(path, lineno, tokens)
            mats.append([vals[0:4], vals[4:8], vals[8:12]])
            names.append(name if name is not None else pending_name)
            pending_name = None
            continue
        if not block:
            block_start = lineno
        block.append([number(path, lineno, t) for t in tokens])
        if len(block) == 3:
            mats.append(block)
            names.append(pending_name)
            pending_name = None
            block = []
    close_block(len(text.splitlines()), "the end of the file")
    if not mats:
        raise InputError(path, "no camera found (expected 3x4 matrices or lines of 12 numbers)")
    default = Path(str(path)).name.removesuffix(".P").removesuffix(".txt")
    if str(path) == STDIN:
        default = "stdin"
    final = [
        n if n is not None else (default if len(mats) == 1 else str(i))
        for i, n in enumerate(names)
    ]
    return Scene(
        cameras=np.array(mats, dtype=np.float64),
        names=tuple(final),
        format=FORMAT,
        path=str(path),
    )
