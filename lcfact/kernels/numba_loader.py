"""numba, imported with its compiled-kernel cache in a per-user cache folder.

numba caches compiled kernels beside their source by default, which a read-only install (a
system ``pip install``, a container image) cannot write. Every ``numba_*`` module imports
numba from here, so the cache goes to :func:`lcfact.kernels.dispatch.cache_dir` unless the
user set ``NUMBA_CACHE_DIR``.
"""

from __future__ import annotations

import os

from lcfact.kernels.dispatch import cache_dir

os.environ.setdefault("NUMBA_CACHE_DIR", str(cache_dir()))

import numba  # noqa: E402  (after its cache folder is set)
from numba import prange  # noqa: E402

__all__ = ["numba", "prange"]
