"""Loading the compiled kernels before a run reads its input, where the run's compiled work
(its reading included) will pay for them together.
"""

from __future__ import annotations

from collections.abc import Mapping

from lcfact.kernels import dispatch


def now(work: Mapping[str, int]) -> bool:
    """Load the compiled kernels' library now if the kernels for ``work`` (``{work: items}``,
    estimated before reading) pay for it together and it is not loaded; whether it is loaded
    then. From then on each step pays for its own kernel only
    (:func:`lcfact.kernels.dispatch.load_seconds`). Where the kernels do not load, nothing
    is compiled (:func:`lcfact.kernels.dispatch.broken` says why)."""
    if not dispatch.enabled() or dispatch.kernels_loaded() or \
            not dispatch.worth_loading(work):
        return dispatch.kernels_loaded()
    return dispatch.usable()
