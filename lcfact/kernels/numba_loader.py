"""numba, imported with its compiled-kernel cache in a per-user cache folder.

numba caches compiled kernels beside their source by default, which a read-only install (a
system ``pip install``, a container image) cannot write. Every ``numba_*`` module imports
numba from here, so the cache goes to :func:`lcfact.kernels.dispatch.cache_dir` unless the
user set ``NUMBA_CACHE_DIR``. Each of them calls :func:`announce` as it is imported, which
tells the progress shown that its kernels are being compiled when none is cached yet.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from lcfact.kernels.dispatch import cache_dir
from lcfact.progress import note

os.environ.setdefault("NUMBA_CACHE_DIR", str(cache_dir()))

import numba  # noqa: E402  (after its cache folder is set)
from numba import prange  # noqa: E402

__all__ = ["announce", "numba", "prange"]


def cached(module_file: str) -> bool:
    """Whether numba's cache holds an index of the kernels of ``module_file`` written since
    the file last changed (numba's own cache path: the source folder's name and the SHA-1 of
    its absolute path, ``numba.core.caching._CacheLocator.get_suitable_cache_subpath``)."""
    source = Path(os.path.abspath(module_file))
    folder = str(source.parent)
    sub = f"{source.parent.name}_{hashlib.sha1(folder.encode()).hexdigest()}"
    changed = source.stat().st_mtime
    return any(index.stat().st_mtime >= changed
               for index in (_cache() / sub).glob(f"{source.stem}.*.nbi"))


def _cache() -> Path:
    """The cache folder numba uses (read from its configuration, as it was at import)."""
    return Path(numba.config.CACHE_DIR)  # type: ignore[attr-defined]


def announce(module_file: str) -> None:
    """Tell the progress shown that the kernels of ``module_file`` compile now (none cached:
    the first run on this machine, or after an upgrade), which takes seconds once."""
    if not cached(module_file):
        note(f"compiling the numba kernels of {Path(module_file).stem} for this CPU "
             f"(once: later runs load them from {_cache()})")
