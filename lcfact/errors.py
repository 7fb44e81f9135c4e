"""The error hierarchy. The CLI maps these to ``Error: ...`` and exit status 2 in one place."""

from __future__ import annotations

from pathlib import Path


class LcfactError(Exception):
    """Base class of every error lcfact raises on purpose."""


class InputError(LcfactError):
    """Unusable input: a file that cannot be read, parsed or validated.

    Parameters
    ----------
    path : str or Path
        The file (``-`` for standard input).
    message : str
        What was found and what was expected.
    line : int, optional
        1-based line number for text files.
    record : str, optional
        Position in a binary file, e.g. ``"byte 120"`` or ``"image 3"``.
    """

    def __init__(
        self,
        path: str | Path,
        message: str,
        *,
        line: int | None = None,
        record: str | None = None,
    ) -> None:
        self.path = str(path)
        self.line = line
        self.record = record
        self.message = message
        where = self.path
        if line is not None:
            where += f":{line}"
        elif record is not None:
            where += f": {record}"
        super().__init__(f"{where}: {message}")


class UsageError(LcfactError):
    """A request that cannot be honoured (bad option combination, missing extra)."""
