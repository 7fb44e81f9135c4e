"""lcfact: LC factorization of linear cameras and symmedian-point triangulation.

The library API (see :mod:`lcfact.api`)::

    import lcfact
    scene = lcfact.read("fixtures/vgg-house")      # Scene: cameras (N, 3, 4), tracks
    f = lcfact.factorize(scene.cameras)            # Factors of N cameras; (3, 4) -> one
    f.kind, f.params["f"], f.scale                 # (N,) each
    P = f.as_matrix()                              # (N, 3, 4), the rebuilt cameras
    triangulation = lcfact.triangulate(scene, f, refine=True)
    rep = lcfact.report(scene, f, triangulation)

``import lcfact`` loads nothing but the conventions: every public name is imported on first
use, and pycolmap, rich and numba only when a step needs them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from lcfact.conventions import VERSION as __version__
from lcfact.conventions import FSign, Mirror

if TYPE_CHECKING:
    from lcfact.api import (
        DERIVED,
        PARAMETERS,
        Factors,
        factorize,
        read,
        read_scene,
        report,
        triangulate,
    )
    from lcfact.geometry.factorize import KINDS, PARAM_NAMES, Composition
    from lcfact.geometry.krt import KRt
    from lcfact.kernels.triangulate import Triangulation
    from lcfact.reports.triangulation import Report
    from lcfact.scene import Scene

_LAZY = {
    "DERIVED": "lcfact.api", "PARAMETERS": "lcfact.api", "Factors": "lcfact.api",
    "factorize": "lcfact.api", "read": "lcfact.api", "read_scene": "lcfact.api",
    "report": "lcfact.api", "triangulate": "lcfact.api",
    "KINDS": "lcfact.geometry.factorize", "PARAM_NAMES": "lcfact.geometry.factorize",
    "Composition": "lcfact.geometry.factorize", "KRt": "lcfact.geometry.krt",
    "Triangulation": "lcfact.kernels.triangulate", "Report": "lcfact.reports.triangulation",
    "Scene": "lcfact.scene",
}
"""The public names, imported on first use: ``import lcfact.cli`` (and ``lcfact --version``)
then loads no numpy until a command needs it."""


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module 'lcfact' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(_LAZY[name]), name)
    globals()[name] = value  # once: later lookups find it directly
    return value


__all__ = [
    "DERIVED",
    "KINDS",
    "PARAMETERS",
    "PARAM_NAMES",
    "Composition",
    "FSign",
    "Factors",
    "KRt",
    "Mirror",
    "Report",
    "Scene",
    "Triangulation",
    "__version__",
    "factorize",
    "read",
    "read_scene",
    "report",
    "triangulate",
]
