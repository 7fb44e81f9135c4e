"""Rich tables for people (stdout on a terminal); JSON stays the machine interface."""

from __future__ import annotations

import numpy as np
from rich.table import Table

from lcfact.geometry.factorize import Factorization
from lcfact.scene import Scene


def _g(x: float, digits: int = 6) -> str:
    return "" if not np.isfinite(x) else f"{x:.{digits}g}"


def factors_table(scene: Scene, fact: Factorization) -> Table:
    """One row per camera: class, main parameters, residual, status."""
    t = Table(title=f"LC factors of {scene.path} ({scene.format}, {len(fact)} cameras)")
    for col in ("name", "type", "f|rho", "sigma", "tau", "u, v", "alpha", "centre|dir",
                "resid."):
        t.add_column(col, justify="left" if col in ("name", "type") else "right")
    v = fact.values
    for i in range(len(fact)):
        kind = str(fact.kind[i])
        if fact.error[i] is not None:
            t.add_row(scene.names[i], kind, f"[red]{fact.error[i]}[/red]")
            continue
        if kind == "pinhole":
            first = _g(v["f"][i], 5)
            where = " ".join(_g(v[k][i], 4) for k in ("x_s", "y_s", "z_s"))
        else:
            first = _g(v["rho"][i], 5)
            r, th, c = v["r"][i], v["theta"][i], v["c"][i]
            where = " ".join(_g(x, 3) for x in (r * np.cos(th), r * np.sin(th), c))
        t.add_row(
            scene.names[i], kind, first, _g(v["sigma"][i], 4), _g(v["tau"][i], 3),
            f"{_g(v['u'][i], 4)}, {_g(v['v'][i], 4)}", _g(v["alpha"][i], 3), where,
            f"{fact.residual[i]:.0e}",
        )
    return t
