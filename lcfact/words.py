"""How lcfact words counts in its messages and tables: "1 image", "2 images"."""

from __future__ import annotations


def counted(n: int, noun: str, plural: str | None = None) -> str:
    """``n`` and ``noun``, plural unless ``n`` is 1 (``plural``: default ``noun + "s"``).

    >>> counted(1, "byte"), counted(0, "entry", "entries")
    ('1 byte', '0 entries')
    """
    return f"{n} {noun if n == 1 else plural or noun + 's'}"
