"""The one place that chooses compiled (numba), numpy or pycolmap for a piece of work.

Every compiled kernel (``lcfact.kernels.numba_*``; numba is a dependency, but lcfact also
runs without it, numpy only) has a numpy twin that gives the same numbers within roundoff. A
kernel is used where it saves more time than it costs to load: :data:`GAIN_US` is how much
faster it is per item of work and :data:`COLD_SECONDS` / :data:`WARM_SECONDS` what loading
costs, all measured on this project's 2-core benchmark machine (``tests/benchmarks/``); a
run of several steps weighs them together (:func:`worth_loading`). ``LCFACT_NO_JIT=1``
turns every kernel off; a caller's explicit ``jit=True`` or ``False`` overrides both (the
tests run both paths).

Imports nothing of lcfact, so every layer may ask it.
"""

from __future__ import annotations

import functools
import importlib.util
import os
import sys
import threading
from collections.abc import Mapping
from pathlib import Path
from typing import Any

AVAILABLE = importlib.util.find_spec("numba") is not None
"""Whether numba is installed."""

COLD_SECONDS = 0.66
"""Importing numba (0.30 s) and warming it (0.36 s: its typing and target registries and its
threading layer, which the first parallel kernel of a process builds;
``lcfact.kernels.numba_loader.warm``)."""
SCIPY_SECONDS = 0.2
"""What warming numba costs more where scipy is installed but not imported: numba then
imports ``scipy.linalg`` to find a BLAS (``numba.np.linalg.ensure_blas``)."""
WARM_SECONDS = 0.03
"""Loading one cached kernel once numba is warm."""

GAIN_US = {
    "factorize": 0.37,
    "symmedian": 0.07,
    "camera_models": 0.15,
    "angles": 0.13,
    "refine": 1.6,
    "colmap_records": 0.5,
    "decimals": 0.027,
}
"""Microseconds the compiled kernel saves per item, the smallest gain measured in process on
the benchmark corpus (1e5-2e6 observations, one camera per image or shared, SIMPLE_RADIAL,
OPENCV, FULL_OPENCV, OPENCV_FISHEYE; numpy on two cores against the compiled kernel loaded):
per camera to factorize; per observation to triangulate symmedian points (0.07-0.16), for
each pass of undistortion or reprojection (0.11-0.55), for the triangulation angles
(0.13-0.14) and to refine (analytic Jacobians on both paths: numpy 2.0-2.7, compiled 0.2-0.5
per observation); per point record of a binary COLMAP file (0.47-0.5); per character of a
text COLMAP model's keypoint and point lines (0.027-0.043: numpy 36-52 ns, compiled 9, on
the 1e6-observation text model's images.txt and points3D.txt)."""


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
    return worth_loading({work: size})


def worth_loading(work: Mapping[str, int]) -> bool:
    """Whether compiled kernels for these items of work (``{work: size}``), together, save
    more than loading them costs in this process: importing and warming numba, unless it is
    loaded already, and each kernel.

    A run that will do several steps asks this once for all of them: where it pays, it
    loads numba first (:func:`lcfact.kernels.preload.finish`; before reading a text model:
    :func:`lcfact.kernels.preload.now`; on a thread while reading a binary one:
    :func:`lcfact.kernels.preload.start`) and each step then pays for its own kernel only
    (:func:`pays`)."""
    return sum(GAIN_US[k] * n for k, n in work.items()) * 1e-6 > load_seconds(len(work))


def load_seconds(kernels: int) -> float:
    """What loading ``kernels`` compiled kernels costs in this process now (seconds): each
    kernel alone once numba is loaded, or once a thread loads it (the run paid for loading
    numba when it started the thread, so every step decides the same however far the thread
    has got: the same input takes the same paths run after run)."""
    if numba_loaded() or _loading is not None:
        return WARM_SECONDS * kernels
    return COLD_SECONDS + _scipy_seconds() + WARM_SECONDS * kernels


_loading: threading.Thread | None = None
"""The thread started to load numba while the input is read (:mod:`lcfact.kernels.preload`)."""
_joined = False
"""Whether that thread has been waited for (:func:`loaded_by`)."""


def numba_loaded() -> bool:
    """Whether numba is imported in this process, counting a load started on a thread only
    once it has been waited for (:func:`load_seconds` counts that thread from its start)."""
    return "numba" in sys.modules and (_loading is None or _joined)


def loading_thread() -> threading.Thread | None:
    """The thread started to load numba and not yet waited for, if any."""
    return _loading if not _joined else None


def loading_on(thread: threading.Thread) -> None:
    """Tell that ``thread`` loads numba now."""
    global _loading, _joined
    _loading, _joined = thread, False


def loaded_by(thread: threading.Thread) -> None:
    """Tell that ``thread``, which loaded numba, has been waited for."""
    global _joined
    _joined = thread is _loading


@functools.cache
def _scipy_installed() -> bool:
    return importlib.util.find_spec("scipy") is not None


def _scipy_seconds() -> float:
    """:data:`SCIPY_SECONDS` where numba's first load will import scipy, else 0."""
    return SCIPY_SECONDS if _scipy_installed() and "scipy.linalg" not in sys.modules else 0.0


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


_broken: str | None = None
"""Why numba did not import in this process (then every step runs in numpy)."""


def import_numba() -> Any:
    """numba, imported with its kernel cache in :func:`cache_dir` (unless ``NUMBA_CACHE_DIR``
    is set); an installed numba that does not import (one built for another numpy, say)
    raises ImportError, and :func:`usable` says no from then on."""
    global _broken
    os.environ.setdefault("NUMBA_CACHE_DIR", str(cache_dir()))
    try:
        import numba
    except Exception as exc:  # numba's own checks raise ImportError; a broken build, others
        _broken = f"{type(exc).__name__}: {exc}"
        raise ImportError(_broken) from exc
    return numba


def usable() -> bool:
    """Whether numba imports in this process (importing it, if no step has yet): asked once
    a step's compiled kernel pays, so that a numba that does not import leaves the numpy
    paths to do the work (:func:`broken` says why)."""
    if _broken is not None:
        return False
    try:
        import_numba()
    except ImportError:
        return False
    return True


def broken() -> str | None:
    """Why numba did not import in this process, if it did not."""
    return _broken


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
        if jit and AVAILABLE:
            wait_for_loading()
        return jit and AVAILABLE
    if not enabled() or not pays(work, size):
        return False
    wait_for_loading()
    return usable()


def wait_for_loading() -> None:
    """Wait for the thread loading numba, if one is (:mod:`lcfact.kernels.preload`): a step
    runs no compiled kernel beside it, as the thread launches numba's threading layer, which
    two threads may not launch at once (the workqueue layer aborts the process)."""
    thread = loading_thread()
    if thread is not None:
        thread.join()
        loaded_by(thread)
