"""White-space separated tokens of a text file with their lines, and the variable-length point
records of the Bundler and NVM formats, parsed with numpy.

Shared by :mod:`lcfact.io.bundler` and :mod:`lcfact.io.nvm`: both list points as a fixed head
of numbers ending with a measurement count, then four numbers per measurement.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lcfact.errors import InputError
from lcfact.types import F64, I64

_WHITESPACE = np.zeros(256, dtype=bool)
_WHITESPACE[list(b" \t\n\r\x0b\x0c")] = True  # exactly bytes.split()'s white space


@dataclass(frozen=True)
class Tokens:
    """The white-space separated tokens of a text file, with the line each is on.

    Attributes
    ----------
    path : Path
    tok : list of bytes
        ``data.split()``.
    per_line : ndarray of int, shape (L,)
        Tokens on each line (lines end at ``\\n``).
    first : ndarray of int, shape (L + 1,)
        Index of the first token of each line (``first[L]`` = number of tokens).
    """

    path: Path
    tok: list[bytes]
    per_line: I64
    first: I64

    @classmethod
    def of(cls, path: Path, data: bytes) -> Tokens:
        """Tokenize ``data`` (vectorized: no Python loop per token or line)."""
        b = np.frombuffer(data, dtype=np.uint8)
        ws = _WHITESPACE[b]
        starts = np.flatnonzero(~ws & np.concatenate(([True], ws[:-1])))
        newlines = np.flatnonzero(b == 10)
        line = np.searchsorted(newlines, starts)
        per_line = np.bincount(line, minlength=len(newlines) + 1).astype(np.int64)
        first = np.concatenate(([0], np.cumsum(per_line))).astype(np.int64)
        tok = data.split()
        assert len(tok) == len(starts)
        return cls(path, tok, per_line, first)

    def __len__(self) -> int:
        return len(self.tok)

    def line(self, k: int) -> int:
        """1-based line of token ``k`` (the last line for ``k`` past the end)."""
        k = min(k, len(self.tok) - 1) if self.tok else 0
        return int(np.searchsorted(self.first, k, side="right"))

    def text(self, k: int) -> str:
        """Token ``k`` as text."""
        return self.tok[k].decode("utf-8", "replace")

    def fail(self, k: int, message: str) -> InputError:
        """An :class:`InputError` at the line of token ``k``."""
        return InputError(self.path, message, line=self.line(k))

    def floats(self, a: int, b: int, what: str = "a number") -> F64:
        """Tokens ``a..b-1`` as finite floats; the first bad one is named with its line."""
        try:
            out: F64 = np.array(self.tok[a:b], dtype=np.float64)
        except ValueError:
            out = np.zeros(0)
            for k in range(a, b):
                try:
                    float(self.tok[k])
                except ValueError:
                    raise self.fail(k, f"expected {what}, found {self.text(k)!r}") from None
        bad = ~np.isfinite(out)
        if bad.any():
            k = a + int(np.argmax(bad))
            raise self.fail(k, f"expected a finite number, found {self.text(k)!r}")
        return out

    def integer(self, k: int, what: str, low: int = 0) -> int:
        """Token ``k`` as an integer >= ``low``."""
        if k >= len(self.tok):
            raise self.fail(k, f"file ends where {what} was expected")
        try:
            value = int(self.tok[k])
        except ValueError:
            raise self.fail(k, f"expected {what}, found {self.text(k)!r}") from None
        if value < low:
            raise self.fail(k, f"expected {what} >= {low}, found {value}")
        return value


def integral(tokens: Tokens, values: F64, at: I64, what: str, low: int,
             high: int | None = None, where: Callable[[int], str] | None = None) -> I64:
    """``values`` (read as floats) as integers in ``low..high-1``; token ``at[i]`` and
    ``where(i)`` (e.g. ``"point 3, measurement 1: "``) name entry i in the message."""
    out = values.astype(np.int64)
    bad = (out != values) | (out < low)
    if high is not None:
        bad |= out >= high
    if bad.any():
        i = int(np.argmax(bad))
        k = int(at[i])
        prefix = "" if where is None else where(i)
        if out[i] != values[i]:
            raise tokens.fail(k, f"{prefix}expected {what} (an integer), found "
                              f"{tokens.text(k)!r}")
        rng = f">= {low}" if high is None else f"in {low}..{high - 1}"
        raise tokens.fail(k, f"{prefix}expected {what} {rng}, found {tokens.text(k)}")
    return out


def measurement_label(track: I64, starts: I64, counts: I64) -> Callable[[int], str]:
    """``where`` for :func:`integral` over measurements: ``"point P, measurement J: "``."""
    before = np.cumsum(counts) - counts

    def where(i: int) -> str:
        p = int(track[i])
        return f"point {p}, measurement {i - int(before[p])}: "
    return where


def point_block(tokens: Tokens, start: int, count: int, head: int, layout: tuple[int, ...],
                what: str) -> tuple[F64, I64, I64, int]:
    """Parse ``count`` variable-length point records starting at token ``start``.

    Each record is ``head`` numbers, the last of them the number ``n`` of measurements, then
    ``4 n`` numbers. The records are found with numpy when they lie on lines as ``layout``
    says (tokens per line of one record, ``-1`` for the line holding the measurement
    count and the measurements): one line (NVM) or three (Bundler). Otherwise (any other
    white space) a walk over the records finds them, one step per record.

    Returns
    -------
    values : ndarray, shape (K,)
        The block's tokens as floats.
    starts : ndarray of int, shape (count,)
        Offset of each record in ``values``.
    counts : ndarray of int, shape (count,)
        Measurements of each record.
    end : int
        Token index after the block.
    """
    if count == 0:
        return np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64), start
    fast = _block_by_lines(tokens, start, count, head, layout)
    if fast is not None:
        return fast
    n = len(tokens) - start
    starts = np.empty(count, np.int64)
    counts = np.empty(count, np.int64)
    pos = 0
    for p in range(count):  # records are found one after the other
        if pos + head > n:
            raise tokens.fail(start + pos, f"file ends in {what} {p} of {count}")
        k = start + pos + head - 1
        try:
            c = float(tokens.tok[k])
        except ValueError:
            c = -1.0
        if not (math.isfinite(c) and c >= 0 and c == int(c)):
            raise tokens.fail(k, f"expected the number of measurements of {what} {p} "
                              f"(an integer >= 0), found {tokens.text(k)!r}")
        if pos + head + 4 * c > n:  # compared as a float: a huge count is never converted
            left = (n - pos - head) // 4
            raise tokens.fail(k, f"{what} {p} of {count} announces {tokens.text(k)} "
                              f"measurements; the file ends after {left} of them")
        starts[p], counts[p] = pos, int(c)
        pos += head + 4 * int(c)
    return tokens.floats(start, start + pos), starts, counts, start + pos


def _block_by_lines(tokens: Tokens, start: int, count: int, head: int,
                    layout: tuple[int, ...]) -> tuple[F64, I64, I64, int] | None:
    """:func:`point_block` for records on lines as ``layout`` says, or None."""
    line0 = tokens.line(start) - 1
    if tokens.first[line0] != start:
        return None
    nonempty = np.flatnonzero(tokens.per_line[line0:]) + line0
    lines = nonempty[:count * len(layout)]
    if len(lines) != count * len(layout):
        return None
    per = tokens.per_line[lines].reshape(count, len(layout))
    var = layout.index(-1)
    for j, n in enumerate(layout):
        if n >= 0 and not (per[:, j] == n).all():
            return None
    end = int(tokens.first[lines[-1]] + tokens.per_line[lines[-1]])
    try:
        values = np.array(tokens.tok[start:end], dtype=np.float64)
    except ValueError:
        return None
    if not np.isfinite(values).all():
        return None
    rel = tokens.first[lines].reshape(count, len(layout)) - start
    starts = rel[:, 0]
    c = values[starts + head - 1]
    if not ((c >= 0) & (c <= len(values)) & (c == np.round(c))).all():
        return None  # the walk names the bad count
    counts = c.astype(np.int64)
    per_head = per[:, :var].sum(axis=1)
    if not ((per[:, var] == head - per_head + 4 * counts).all()):
        return None
    return values, starts.astype(np.int64), counts, end


def measurements(values: F64, starts: I64, counts: I64, head: int) -> tuple[I64, I64]:
    """(track of each measurement (M,), offset of its first number in ``values`` (M,))."""
    m = int(counts.sum())
    track = np.repeat(np.arange(len(counts), dtype=np.int64), counts)
    before = (np.cumsum(counts) - counts).astype(np.int64)
    j = np.arange(m, dtype=np.int64) - np.repeat(before, counts)
    base = np.repeat(starts + head, counts) + 4 * j
    return track, base


def sniff(path: Path, magic: bytes) -> bool:
    """Whether the file ``path`` starts with ``magic`` (after a UTF-8 byte-order mark and
    white space); reads at most 4 KiB, never raises."""
    try:
        if not path.is_file():
            return False
        with path.open("rb") as f:
            head = f.read(4096)
    except OSError:
        return False
    return head.removeprefix(b"\xef\xbb\xbf").lstrip().startswith(magic)


@dataclass(frozen=True)
class PointRecords:
    """Point records of the layout Bundler and NVM share: ``x y z r g b n``, then per
    measurement ``view key mx my``.

    Attributes
    ----------
    track, view : ndarray of int, shape (M,)
        Each measurement's point (0..T-1) and view index.
    xyz : ndarray, shape (T, 3)
    rgb : ndarray of int, shape (T, 3)
    xy : ndarray, shape (M, 2)
        The measurements as the file writes them.
    """

    track: I64
    view: I64
    xyz: F64
    rgb: I64
    xy: F64

    @classmethod
    def of(cls, tokens: Tokens, values: F64, starts: I64, counts: I64, at: int, views: int,
           view_word: str, key_word: str) -> PointRecords:
        """Decode the records of :func:`point_block`'s ``values``, ``starts`` and ``counts``
        (its block starting at token ``at``); view indices in ``0..views-1``, colours in
        0..255, keys >= 0, each checked with the token named (``view_word``: e.g. "a camera
        index")."""
        track, base = measurements(values, starts, counts, 7)
        where = measurement_label(track, starts, counts)
        view = integral(tokens, values[base], base + at, view_word, 0, views, where)
        integral(tokens, values[base + 1], base + at + 1, key_word, 0, None, where)
        col = (starts[:, None] + np.arange(3, 6)).ravel()
        rgb = integral(tokens, values[col], col + at, "a colour", 0, 256,
                       lambda i: f"point {i // 3}: ").reshape(-1, 3)
        xyz = values[starts[:, None] + np.arange(3)]
        return cls(track, view, xyz, rgb, np.stack([values[base + 2], values[base + 3]],
                                                   axis=1))

