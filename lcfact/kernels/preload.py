"""Loading numba on a thread while a run reads its input, where the run's compiled work will
pay for it: the 0.6 s of importing numba and building its registries overlaps the reading
instead of following it.
"""

from __future__ import annotations

import contextvars
import sys
import threading
from collections.abc import Mapping

from lcfact.kernels import dispatch


def start(work: Mapping[str, int]) -> bool:
    """Start loading numba on a thread if the compiled kernels for ``work`` (``{work:
    items}``, estimated before reading) pay for it (:func:`lcfact.kernels.dispatch.worth_loading`)
    and it is neither loaded nor loading; whether it started.

    Steps that decide while it loads take the numpy path (:func:`dispatch.numba_loaded`);
    the first that imports a compiled kernel waits for the load to end. A load that fails
    is left to fail again, with its message, where a kernel is imported."""
    if not dispatch.enabled() or "numba" in sys.modules or dispatch.loading() or \
            not dispatch.worth_loading(work):
        return False
    thread = threading.Thread(target=contextvars.copy_context().run, args=(_load,),
                              name="lcfact: loading numba")
    thread.start()
    dispatch.loading_on(thread)
    return True


def _load() -> None:
    try:
        from lcfact.kernels import numba_loader

        numba_loader.warm()
    except Exception:  # noqa: S110  (raised again where a kernel is imported)
        pass


def finish() -> None:
    """Load numba now: wait for the thread loading it, or load it in this thread."""
    thread = dispatch.loading_thread()
    if thread is not None:
        thread.join()
    from lcfact.kernels import numba_loader

    numba_loader.warm()
