"""Reading text inputs with positions: one place for file access and number parsing."""

from __future__ import annotations

import math
import sys
from collections.abc import Iterator
from pathlib import Path

from lcfact.errors import InputError

STDIN = "-"


def read_bytes(path: str | Path) -> bytes:
    """All bytes of a file or of standard input (``-``), with one-line errors."""
    if str(path) == STDIN:
        if sys.stdin is None:  # closed when Python started (``<&-``)
            raise InputError(path, "standard input is closed")
        try:
            return sys.stdin.buffer.read()
        except OSError as exc:
            raise InputError(path, f"cannot read: {exc.strerror or exc}") from None
    p = Path(path)
    try:
        return p.read_bytes()
    except FileNotFoundError:
        raise InputError(path, "no such file or directory") from None
    except IsADirectoryError:
        raise InputError(path, "is a directory, expected a file") from None
    except PermissionError:
        raise InputError(path, "permission denied") from None
    except OSError as exc:
        raise InputError(path, f"cannot read: {exc.strerror or exc}") from None


def decode(path: str | Path, data: bytes) -> str:
    """Bytes as text; a NUL byte or invalid UTF-8 means a binary file."""
    nul = data.find(b"\0")
    if nul >= 0:
        raise InputError(path, "not a text file (found a NUL byte)", record=f"byte {nul}")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(path, "not a UTF-8 text file (invalid byte)",
                         record=f"byte {exc.start}") from None


def read_text(path: str | Path) -> str:
    """A text file or standard input, decoded; see :func:`read_bytes`."""
    return decode(path, read_bytes(path))


def lines(text: str) -> Iterator[tuple[int, str]]:
    """(1-based line number, line without surrounding white space)."""
    for number, line in enumerate(text.splitlines(), start=1):
        yield number, line.strip()


def number(path: str | Path, line: int, token: str, what: str = "a number") -> float:
    """Parse one finite float, or raise an :class:`InputError` naming the token."""
    try:
        value = float(token)
    except ValueError:
        raise InputError(path, f"expected {what}, found {token!r}", line=line) from None
    if not math.isfinite(value):
        raise InputError(
            path, f"expected a finite number, found {token!r}", line=line
        )
    return value


def numbers(path: str | Path, line: int, tokens: list[str]) -> list[float]:
    """Parse every token with :func:`number`."""
    return [number(path, line, t) for t in tokens]


def integer(path: str | Path, line: int, token: str, what: str = "an integer") -> int:
    """Parse one integer token, or raise an :class:`InputError` naming it."""
    try:
        return int(token)
    except ValueError:
        raise InputError(path, f"expected {what}, found {token!r}", line=line) from None


def table(path: str | Path, text: str, ncols: int, what: str) -> list[list[float]]:
    """Rows of exactly ``ncols`` finite numbers; blank lines and ``#`` comments skipped."""
    rows = []
    for lineno, line in lines(text):
        if not line or line.startswith("#"):
            continue
        tokens = line.split()
        if len(tokens) != ncols:
            raise InputError(
                path,
                f"expected {ncols} numbers ({what}), found {len(tokens)}",
                line=lineno,
            )
        rows.append(numbers(path, lineno, tokens))
    return rows
