"""How long work tells its progress: the :class:`Step` protocol, a :class:`Quiet` one, and
the progress a command shows (:func:`shown`), which deep code tells a note (:func:`note`)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Protocol

BYTES = "bytes"
"""The unit of a step that counts bytes (reading files): drawn in MiB."""


class Step(Protocol):
    """Progress: ``step(name, total)`` starts a step (of ``total`` items where known, in
    ``unit``: items, or :data:`BYTES`), ``step.advance(n)`` counts ``n`` more of them done,
    ``step.note(text)`` tells something the user waits for (``reports.render.Steps`` draws
    it)."""

    def __call__(self, name: str, total: int | None = None, unit: str = "") -> None: ...

    def advance(self, n: int = 1) -> None: ...

    def note(self, text: str) -> None: ...


class Quiet:
    """No progress (stderr is not a terminal, or a library caller passed none)."""

    def __call__(self, name: str, total: int | None = None, unit: str = "") -> None:
        """Start a step (nothing shown)."""

    def advance(self, n: int = 1) -> None:
        """Count a step's items (nothing shown)."""

    def note(self, text: str) -> None:
        """Tell something (nothing shown)."""


_SHOWN: ContextVar[Step | None] = ContextVar("lcfact_progress", default=None)


@contextmanager
def shown(step: Step) -> Iterator[Step]:
    """Make ``step`` the progress a command shows while the block runs: what :func:`note`
    tells goes there."""
    token = _SHOWN.set(step)
    try:
        yield step
    finally:
        _SHOWN.reset(token)


def note(text: str) -> None:
    """Tell ``text`` to the progress shown (nothing outside :func:`shown`): for what code far
    from the command makes the user wait for, such as compiling kernels on a first run."""
    step = _SHOWN.get()
    if step is not None:
        step.note(text)
