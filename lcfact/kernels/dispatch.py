"""The one place that chooses compiled, numpy or pycolmap for a piece of work.

Every compiled kernel (``lcfact.kernels.numba_*``, compiled by numba once per install and
loaded without it: :mod:`lcfact.kernels.native`; numba is a dependency, but lcfact also
runs without it, numpy only) has a numpy twin that gives the same numbers within roundoff. A
kernel is used where it saves more time than it costs to load: :data:`GAIN_US` is how much
faster it is per item of work and :data:`COLD_SECONDS` / :data:`WARM_SECONDS` what loading
costs, all measured on this project's 2-core benchmark machine (``tests/benchmarks/``); a
run of several steps weighs them together (:func:`worth_loading`). ``LCFACT_NO_JIT=1``
turns every kernel off; a caller's explicit ``jit=True`` or ``False`` overrides both (the
tests run both paths).

Imports nothing of lcfact at its import (the kernels' loader, only once a kernel pays), so
every layer may ask it.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from collections.abc import Mapping

AVAILABLE = sys.platform != "win32" and importlib.util.find_spec("numba") is not None
"""Whether the compiled kernels can be had: numba installed (it compiles them; llvmlite,
which loads them, comes with it), not on Windows (the loader finds the C library's and
Python's functions the compiled code calls through ``dlopen``, which Windows lacks)."""

COLD_SECONDS = 0.023
"""Loading the compiled kernels' library in a process: opening llvmlite's C library, making
an LLVM execution engine, reading the cached object code, and the first kernel's linking
(:mod:`lcfact.kernels.native`; 18-27 ms measured, imports included)."""
WARM_SECONDS = 0.001
"""Adding one more kernel's object code to the loaded library (0.7 ms measured)."""

GAIN_US = {
    "factorize": 0.37,
    "symmedian": 0.07,
    "camera_models": 0.15,
    "angles": 0.13,
    "refine": 0.75,
    "colmap_records": 0.5,
    "colmap_keypoints": 0.08,
    "decimals": 0.027,
}
"""Microseconds the compiled kernel saves per item, the smallest gain measured in process on
the benchmark corpus (1e5-2e6 observations, one camera per image or shared, SIMPLE_RADIAL,
OPENCV, FULL_OPENCV, OPENCV_FISHEYE; numpy on two cores against the compiled kernel loaded):
per camera to factorize; per observation to triangulate symmedian points (0.07-0.16), for
each pass of undistortion or reprojection (0.11-0.55), for the triangulation angles
(0.13-0.14) and to refine (analytic Jacobians on both paths, Gauss-Newton steps in inverse
depth: numpy 1.00-1.60, compiled 0.145-0.253 per observation from 1e5,
``refine-rate-2026-12-17-b.md``); per point record of a binary COLMAP file (0.47-0.5); per
keypoint of its images.bin (numpy 100 ns, compiled 10; 2e6 keypoints); per character of a
text COLMAP model's keypoint and point lines (0.027-0.043: numpy 36-52 ns, compiled 9, on the
1e6-observation text model's images.txt and points3D.txt)."""


FIXED_GAIN_SECONDS = {"refine": 0.006}
"""Seconds the compiled kernel saves whatever the size, where its numpy twin has a cost of
its own per run: the numpy refinement's iterations over the shrinking set of points not yet
converged (what refining adds to a triangulation in process, ``refine-rate-2026-12-17-b.md``:
1e4 observations, numpy 17.4 ms, compiled 1.7; 1e5 OPENCV, 159 and 14.5)."""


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
    load in this process (the library loaded already or not)."""
    return worth_loading({work: size})


def worth_loading(work: Mapping[str, int]) -> bool:
    """Whether compiled kernels for these items of work (``{work: size}``), together, save
    more than loading them costs in this process: the library, unless it is loaded already,
    and each kernel.

    A run that will do several steps asks this once for all of them: where it pays, it
    loads the library first (:func:`lcfact.kernels.preload.now`, before reading its input)
    and each step then pays for its own kernel only (:func:`pays`)."""
    gain = sum(GAIN_US[k] * n * 1e-6 + (FIXED_GAIN_SECONDS.get(k, 0.0) if n else 0.0)
               for k, n in work.items())
    return gain > load_seconds(len(work))


def load_seconds(kernels: int) -> float:
    """What loading ``kernels`` compiled kernels costs in this process now (seconds): each
    kernel, and the library unless it is loaded."""
    return WARM_SECONDS * kernels + (0.0 if kernels_loaded() else COLD_SECONDS)


def kernels_loaded() -> bool:
    """Whether the compiled kernels' library is loaded in this process."""
    native = sys.modules.get("lcfact.kernels.native")
    return native is not None and bool(native.loaded())


def enabled() -> bool:
    """Whether numba is installed and ``LCFACT_NO_JIT`` is not ``1``."""
    return AVAILABLE and os.environ.get("LCFACT_NO_JIT", "") != "1"


def usable() -> bool:
    """Whether the compiled kernels load in this process (loading them, building them first
    where this machine's cache has none): asked once a step's compiled kernel pays, so that
    where they do not, the numpy paths do the work (:func:`broken` says why)."""
    from lcfact.kernels import native

    return native.usable()


def broken() -> str | None:
    """Why the compiled kernels did not load in this process, if they did not."""
    native = sys.modules.get("lcfact.kernels.native")
    return None if native is None else native.broken()


def use_compiled(work: str, size: int, jit: bool | None = None) -> bool:
    """Whether ``size`` items of ``work`` run compiled.

    Parameters
    ----------
    work : str
        A key of :data:`GAIN_US`.
    size : int
    jit : bool, optional
        True or False: the caller's choice (True: compiled where they can be had, compiling
        them first where this machine's cache has none; RuntimeError where they cannot be
        built or loaded). None: where it pays.

    Raises
    ------
    RuntimeError
        With ``jit=True``, if the compiled kernels do not load.
    """
    if jit:
        if AVAILABLE and not usable():
            raise RuntimeError(f"jit=True, but the compiled kernels do not load ({broken()})")
        return AVAILABLE
    if jit is not None:
        return False
    return enabled() and pays(work, size) and usable()
