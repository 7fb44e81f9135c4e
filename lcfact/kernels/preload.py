"""Loading numba on a thread while a run reads its input, where the run's compiled work will
pay for it: the 0.6 s of importing numba and building its registries overlaps the reading
instead of following it.
"""

from __future__ import annotations

import contextlib
import contextvars
import sys
import threading
from collections.abc import Mapping

from lcfact.kernels import dispatch


def start(work: Mapping[str, int]) -> bool:
    """Start loading numba on a thread if the compiled kernels for ``work`` (``{work:
    items}``, estimated before reading) pay for it (:func:`lcfact.kernels.dispatch.worth_loading`)
    and it is neither loaded nor loading; whether it started.

    From then on every step decides as if numba were loaded, counting its own kernel only
    (:func:`lcfact.kernels.dispatch.load_seconds`), however far the thread has got, so the
    same input takes the same paths run after run; a step whose kernel pays waits for the
    thread to finish (:func:`lcfact.kernels.dispatch.wait_for_loading`). Where numba does not
    import, nothing is compiled (:func:`lcfact.kernels.dispatch.broken` says why)."""
    if not dispatch.enabled() or "numba" in sys.modules or \
            dispatch.loading_thread() is not None or not dispatch.worth_loading(work):
        return False
    # a daemon: an error or an interrupt before the steps that wait for it ends the process
    # at once, without waiting for the load
    thread = threading.Thread(target=contextvars.copy_context().run, args=(_load,),
                              name="lcfact: loading numba", daemon=True)
    dispatch.loading_on(thread)
    thread.start()
    return True


def now(work: Mapping[str, int]) -> bool:
    """Load numba in this thread, now, if the compiled kernels for ``work`` pay for it and it
    is not loaded; whether it loaded. For the run that reads a text model first: its
    reading holds the GIL, and a thread loading numba beside it slowed the reading of 10^6
    observations by 1 s (``corpus-2026-12-16-f.md``), where loading first costs only the load."""
    if not dispatch.enabled() or dispatch.numba_loaded() or not dispatch.worth_loading(work):
        return False
    finish()
    return dispatch.usable()


def _load() -> None:
    if not dispatch.usable():  # a numba that does not import: dispatch.broken() says why
        return
    from lcfact.kernels import numba_loader

    with contextlib.suppress(Exception):  # finish() warms it again, where it is raised
        numba_loader.warm()


def finish() -> None:
    """Load numba now (wait for the thread loading it, or load it in this thread), unless it
    does not import: then the steps run in numpy (:func:`lcfact.kernels.dispatch.usable`)."""
    dispatch.wait_for_loading()
    if dispatch.usable():
        from lcfact.kernels import numba_loader

        numba_loader.warm()
