"""numba, imported with its compiled-kernel cache in a per-user cache folder.

numba caches compiled kernels beside their source by default, which a read-only install (a
system ``pip install``, a container image) cannot write. Every ``numba_*`` module imports
numba from here, so the cache goes to :func:`lcfact.kernels.dispatch.cache_dir` unless the
user set ``NUMBA_CACHE_DIR``. Each of them calls :func:`announce` before a kernel's first call,
which tells the progress shown that the kernel compiles now when it is not cached yet.
"""

from __future__ import annotations

import hashlib
import inspect
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from lcfact.kernels.dispatch import import_numba
from lcfact.progress import note

import_numba()  # its cache folder set first; raises ImportError where numba does not import

import numba  # noqa: E402
from numba import prange  # noqa: E402

if not numba.config.CACHE_DIR:  # type: ignore[attr-defined]
    # numba was imported before lcfact, without NUMBA_CACHE_DIR: it would cache beside the
    # source; the kernels are decorated after this, so they take the per-user folder
    numba.config.CACHE_DIR = os.environ["NUMBA_CACHE_DIR"]  # type: ignore[attr-defined]

__all__ = ["announce", "numba", "prange", "warm"]


def cached(kernel: Any) -> bool:
    """Whether numba's cache holds an index of ``kernel`` (a ``@numba.njit(cache=True)``
    dispatcher) written since its source file last changed. The index is where numba puts
    it: the source folder's name and the SHA-1 of its absolute path
    (``numba.core.caching._CacheLocator.get_suitable_cache_subpath``), then
    ``<module>.<function>-<first line>.pyXY.nbi``."""
    func = kernel.py_func
    source = Path(os.path.abspath(inspect.getsourcefile(func) or ""))
    sub = f"{source.parent.name}_{hashlib.sha1(str(source.parent).encode()).hexdigest()}"
    index = (_cache() / sub / f"{source.stem}.{func.__qualname__}-"
             f"{func.__code__.co_firstlineno}.py{sys.version_info[0]}{sys.version_info[1]}.nbi")
    return index.is_file() and index.stat().st_mtime >= source.stat().st_mtime


def _cache() -> Path:
    """The cache folder numba uses (read from its configuration, as it was at import)."""
    return Path(numba.config.CACHE_DIR)  # type: ignore[attr-defined]


_TOLD: set[str] = set()
"""The modules whose compiling this process has told."""


def announce(kernel: Any) -> None:
    """Before a kernel's first call in this process: tell the progress shown that it
    compiles now when numba's cache does not hold it (the first run on this machine, after an
    upgrade, or the first run that needs this kernel), which takes seconds, once."""
    if kernel.signatures or cached(kernel):  # loaded already, or loads from the cache
        return
    module = Path(inspect.getsourcefile(kernel.py_func) or "").stem
    if module not in _TOLD:
        _TOLD.add(module)
        note(f"compiling the numba kernels of {module} for this CPU (once: later runs load "
             f"them from {_cache()})")


@numba.njit(parallel=True, cache=True)
def _first(x: np.ndarray) -> float:
    total = 0.0
    for i in prange(len(x)):
        total += x[i]
    return total


def warm() -> None:
    """Build numba's typing and target registries and start its threading layer now (0.4 s,
    once per process: the first parallel kernel loaded pays it), with a kernel of a few
    lines."""
    _first(np.ones(2))
