"""How long work tells its progress: the :class:`Step` protocol and a :class:`Quiet` one."""

from __future__ import annotations

from typing import Protocol


class Step(Protocol):
    """Progress: ``step(name, total)`` starts a step (of ``total`` items where known),
    ``step.advance(n)`` counts ``n`` more of them done (``reports.render.Steps`` draws it)."""

    def __call__(self, name: str, total: int | None = None) -> None: ...

    def advance(self, n: int = 1) -> None: ...


class Quiet:
    """No progress (stderr is not a terminal, or a library caller passed none)."""

    def __call__(self, name: str, total: int | None = None) -> None:
        """Start a step (nothing shown)."""

    def advance(self, n: int = 1) -> None:
        """Count a step's items (nothing shown)."""
