"""The one place that chooses compiled (numba), numpy or pycolmap for a piece of work.

Every compiled kernel (``lcfact.kernels.numba_*``, installed with ``lcfact[fast]``) has a
numpy twin that gives the same numbers within roundoff. A kernel is used where it saves more
time than it costs to load: :data:`GAIN_US` is how much faster it is per item of work and
:data:`COLD_SECONDS` / :data:`WARM_SECONDS` what loading costs, all measured on this
project's 2-core benchmark machine (``tests/benchmarks/run.py``). ``LCFACT_NO_JIT=1`` turns
every kernel off; a caller's explicit ``jit=True`` or ``False`` overrides both (the tests run
both paths).

Imports nothing of lcfact, so every layer may ask it.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

AVAILABLE = importlib.util.find_spec("numba") is not None
"""Whether numba is installed."""

COLD_SECONDS = 1.0
"""Importing numba and loading the first cached (parallel) kernel in a process."""
WARM_SECONDS = 0.03
"""Loading one more cached kernel once numba is loaded."""

GAIN_US = {
    "factorize": 0.37,
    "symmedian": 0.3,
    "camera_models": 0.15,
    "refine": 2.2,
    "colmap_records": 2.0,
}
"""Microseconds the compiled kernel saves per item: per camera to factorize; per observation
to triangulate, to undistort and reproject, to refine (analytic Jacobians on both paths:
numpy 2.2-2.8 on two cores, compiled 0.3-0.6 per observation, measured in process at 1e5,
3e5 and 1e6 observations); per point record walked in a binary COLMAP file."""


PYCOLMAP_SECONDS = 0.18
"""Importing pycolmap (its C++ extension) in a process."""
PYCOLMAP_GAIN_US = 0.5
"""Microseconds pycolmap's C++ camera models save per observation over the numpy ones
(undistorted once, reprojected twice), where numba does not do the work."""


def pycolmap_pays(observations: int) -> bool:
    """Whether undistorting and reprojecting ``observations`` through pycolmap saves more
    than importing it costs (nothing once it is imported)."""
    load = 0.0 if "pycolmap" in sys.modules else PYCOLMAP_SECONDS
    return observations * PYCOLMAP_GAIN_US * 1e-6 > load


def pays(work: str, size: int) -> bool:
    """Whether the compiled kernel for ``size`` items of ``work`` saves more than it costs to
    load in this process (numba loaded already or not)."""
    load = WARM_SECONDS if "numba" in sys.modules else COLD_SECONDS
    return size * GAIN_US[work] * 1e-6 > load


def cache_dir() -> Path:
    """Where compiled kernels are cached: ``$LCFACT_CACHE_DIR/numba``, else the platform's
    per-user cache folder (``$XDG_CACHE_HOME`` or ``~/.cache`` on Linux,
    ``~/Library/Caches`` on macOS, ``%LOCALAPPDATA%`` on Windows) + ``lcfact/numba``."""
    if os.environ.get("LCFACT_CACHE_DIR"):
        return Path(os.environ["LCFACT_CACHE_DIR"]) / "numba"
    if sys.platform == "win32":
        base = Path(os.environ.get("LOCALAPPDATA") or Path.home() / "AppData" / "Local")
    elif sys.platform == "darwin":
        base = Path.home() / "Library" / "Caches"
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "lcfact" / "numba"


def enabled() -> bool:
    """Whether numba is installed and ``LCFACT_NO_JIT`` is not ``1``."""
    return AVAILABLE and os.environ.get("LCFACT_NO_JIT", "") != "1"


def use_compiled(work: str, size: int, jit: bool | None = None) -> bool:
    """Whether ``size`` items of ``work`` run compiled.

    Parameters
    ----------
    work : str
        A key of :data:`GAIN_US`.
    size : int
    jit : bool, optional
        True or False: the caller's choice (True needs numba installed). None: where it pays.
    """
    if jit is not None:
        return jit and AVAILABLE
    if not enabled():
        return False
    return pays(work, size)
