"""The one place that chooses compiled (numba) or numpy for a piece of work.

Every compiled kernel (``lcfact.kernels.numba_*``, installed with ``lcfact[fast]``) has a
numpy twin that gives the same numbers within roundoff. Loading numba and a cached kernel
costs about 0.5 s per process, so a kernel is used only for work large enough to pay for it:
:data:`MINIMUM` says from which size, measured on this project's benchmark machine. Until
numba is loaded in the process, the work must be :data:`COLD_FACTOR` times larger.
``LCFACT_NO_JIT=1`` turns every kernel off; a caller's explicit ``jit=True`` or ``False``
overrides both (the tests run both paths).

Imports nothing of lcfact, so every layer may ask it.
"""

from __future__ import annotations

import importlib.util
import os
import sys

AVAILABLE = importlib.util.find_spec("numba") is not None
"""Whether numba is installed."""

COLD_FACTOR = 50
"""How much larger the work must be while numba is not yet loaded in this process."""

MINIMUM = {
    "factorize": 20_000,
    "symmedian": 200_000,
    "camera_models": 200_000,
    "refine": 20_000,
    "colmap_records": 4_000,
}
"""Size of the work (cameras to factorize; observations to triangulate, to undistort and
reproject, to refine; point records to walk in a binary COLMAP file) from which each compiled
kernel pays for itself in a process that has numba loaded. Refinement pays early: the numpy
path takes about seven projections an iteration, the kernel one analytic Jacobian."""


def enabled() -> bool:
    """Whether numba is installed and ``LCFACT_NO_JIT`` is not ``1``."""
    return AVAILABLE and os.environ.get("LCFACT_NO_JIT", "") != "1"


def use_compiled(work: str, size: int, jit: bool | None = None) -> bool:
    """Whether ``work`` (a key of :data:`MINIMUM`) of ``size`` items runs compiled.

    Parameters
    ----------
    work : str
    size : int
    jit : bool, optional
        True or False: the caller's choice (True needs numba installed). None: where it pays.
    """
    if jit is not None:
        return jit and AVAILABLE
    if not enabled():
        return False
    return size >= MINIMUM[work] * (1 if "numba" in sys.modules else COLD_FACTOR)
