"""lcfact: LC factorization of linear cameras and symmedian-point triangulation.

The library API (see :mod:`lcfact.api`)::

    import lcfact
    scene = lcfact.read("fixtures/vgg-house")      # Scene: cameras (N, 3, 4), tracks
    f = lcfact.factorize(scene.cameras)            # Factors of N cameras; (3, 4) -> one
    f.kind, f.params["f"], f.scale                 # (N,) each
    P = f.as_matrix()                              # (N, 3, 4), the rebuilt cameras
    tri = lcfact.triangulate(scene, f, refine=True)
    rep = lcfact.report(scene, f, tri)

``import lcfact`` loads numpy, the maths and the report objects only: the readers,
pycolmap, rich and numba are imported when first needed.
"""

from __future__ import annotations

import sys
import types
from typing import Any


class _Package(types.ModuleType):
    """The package's module type: keeps ``lcfact.report`` the function.

    Importing the subpackage ``lcfact.report`` (the report layer) would otherwise rebind the
    package attribute ``report`` to it, replacing :func:`lcfact.report`. The subpackage
    stays importable by name (``from lcfact.report import plots``, ``sys.modules``).
    """

    def __setattr__(self, name: str, value: Any) -> None:
        if name == "report" and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package

from lcfact.api import (  # noqa: E402 (after the module type is set)
    DERIVED,
    PARAMETERS,
    Factors,
    factorize,
    read,
    read_scene,
    report,
    triangulate,
)
from lcfact.conventions import VERSION as __version__  # noqa: E402
from lcfact.conventions import FSign, Mirror  # noqa: E402
from lcfact.geometry.factorize import KINDS, PARAM_NAMES, Composition  # noqa: E402
from lcfact.geometry.krt import KRt  # noqa: E402
from lcfact.kernels.triangulate import Triangulation  # noqa: E402
from lcfact.report.triangulation import Report  # noqa: E402
from lcfact.scene import Scene  # noqa: E402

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
