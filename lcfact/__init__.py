"""lcfact: LC factorization of linear cameras and symmedian-point triangulation.

The library API::

    from lcfact import factorize, rebuild, read_scene
    fact = factorize(P)                     # P: (..., 3, 4)
    P2 = rebuild("pinhole", fact.values, fact.scale)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from lcfact.conventions import VERSION as __version__  # noqa: E402
from lcfact.geometry.factorize import (  # noqa: E402
    KINDS,
    PARAM_NAMES,
    Factorization,
    FSign,
    Mirror,
    classify,
    compose,
    rebuild,
)
from lcfact.kernels.factorize import factorize  # noqa: E402

__all__ = [
    "KINDS",
    "PARAM_NAMES",
    "FSign",
    "Factorization",
    "Mirror",
    "__version__",
    "classify",
    "compose",
    "factorize",
    "read_scene",
    "rebuild",
]


if TYPE_CHECKING:
    from lcfact.scene import Scene


def read_scene(path: str, fmt: str | None = None) -> Scene:
    """Read any supported input; see :func:`lcfact.io.read_scene`.

    Imported lazily so that ``import lcfact`` does not load pycolmap.
    """
    from lcfact.io import read_scene as _read

    return _read(path, fmt)
