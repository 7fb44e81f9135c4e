"""The ``lcfact.factors/1`` JSON document of a factorization."""

from __future__ import annotations

from typing import Any

import numpy as np

from lcfact import conventions
from lcfact.conventions import VERSION
from lcfact.geometry.factorize import (
    DERIVED_NAMES,
    PARAM_NAMES,
    RANK_TOL,
    Factorization,
    compose,
    conditioning,
    edge_warnings,
)
from lcfact.geometry.factors import build_factors
from lcfact.geometry.krt import by_rq, from_lc
from lcfact.scene import Scene

SCHEMA = "lcfact.factors/1"


def conventions_of(fact: Factorization, scene: Scene) -> dict[str, Any]:
    """The ``conventions`` header: everything needed to read the numbers back."""
    return {
        "mirror": fact.mirror.value,
        "f_sign": fact.f_sign.value,
        "normalization": conventions.NORMALIZATION,
        "angle_unit": conventions.ANGLE_UNIT,
        "pixel_origin": conventions.PIXEL_ORIGIN[scene.format],
        "scale": "P = scale * three2two @ C (C: central or parallel projection)",
        "perm": conventions.PERMUTATIONS,
        "rank_tolerance": RANK_TOL,
    }


def _status(fact: Factorization, i: int) -> str:
    if fact.error[i] is None:
        return "ok"
    return "invalid" if fact.kind[i] == "invalid" else "refused"


def _matrices(fact: Factorization, idx: np.ndarray, kind: str) -> list[dict[str, Any]]:
    vals = {k: fact.values[k][idx] for k in PARAM_NAMES[kind] + ("c",)}
    perm = fact.perm[idx] if kind == "general" else None
    fac = build_factors(kind, vals, perm=perm, mirror=fact.mirror)
    comp = compose(kind, vals, perm=perm, mirror=fact.mirror)
    fac["three2two"], fac["two2three"] = comp.three2two, comp.two2three
    skip = {"central", "d", "u_s", "v_s"}
    return [{k: v[j] for k, v in fac.items() if k not in skip} for j in range(len(idx))]


def _krt(fact: Factorization, scene: Scene, idx: np.ndarray) -> list[dict[str, Any]]:
    vals = {k: fact.values[k][idx] for k in PARAM_NAMES["pinhole"] + ("c",)}
    lc = from_lc(vals, fact.scale[idx], fact.mirror)
    rq = by_rq(scene.cameras[idx])
    out = []
    for j in range(len(idx)):
        out.append({
            "K": lc.K[j], "R": lc.R[j], "t": lc.t[j], "centre": lc.centre[j],
            "scale": lc.scale[j],
            "rq_difference": {
                "K": float(np.linalg.norm(lc.K[j] - rq.K[j]) / np.linalg.norm(rq.K[j])),
                "R": float(np.abs(lc.R[j] - rq.R[j]).max()),
                "centre": float(np.linalg.norm(lc.centre[j] - rq.centre[j])
                                / max(1.0, float(np.linalg.norm(rq.centre[j])))),
            },
        })
    return out


def factors_document(
    scene: Scene,
    fact: Factorization,
    *,
    matrices: bool = False,
    krt: bool = False,
) -> dict[str, Any]:
    """The factors JSON of ``scene`` (see the README for the schema).

    Parameters
    ----------
    scene : Scene
    fact : Factorization
        ``factorize(scene.cameras, ...)``.
    matrices : bool
        Add every factor matrix, ``three2two`` and ``two2three`` per camera.
    krt : bool
        Add K, R, t and the centre of pinhole cameras from the LC factors, and their
        difference to an RQ decomposition.
    """
    cond = conditioning(scene.cameras)
    warnings = edge_warnings(fact.kind, cond)
    cams: list[dict[str, Any]] = []
    for i in range(len(fact)):
        kind = str(fact.kind[i])
        status = _status(fact, i)
        entry: dict[str, Any] = {
            "index": i,
            "name": scene.names[i],
            "type": kind,
            "status": status,
            "P": scene.cameras[i],
            "params": None,
            "derived": None,
            "scale": None,
            "residual": None,
            "image_plane_in_front": None,
            "conditioning": {"p": cond["p"][i], "m": cond["m"][i], "m3": cond["m3"][i]},
            "warnings": warnings[i],
        }
        if status == "ok":
            entry["params"] = fact.params_of(i)
            entry["derived"] = {k: fact.values[k][i] for k in DERIVED_NAMES[kind]}
            entry["scale"] = fact.scale[i]
            entry["residual"] = fact.residual[i]
            if kind == "pinhole":
                entry["image_plane_in_front"] = bool(fact.in_front[i] == 1)
            if kind == "general":
                entry["perm"] = int(fact.perm[i])
        else:
            entry["error"] = fact.error[i]
        cams.append(entry)
    ok = fact.ok
    for kind in ("pinhole", "affine", "general"):
        idx = np.flatnonzero(ok & (fact.kind == kind))
        if not len(idx):
            continue
        if matrices:
            for j, mats in zip(idx, _matrices(fact, idx, kind), strict=False):
                cams[j]["matrices"] = mats
        if krt and kind == "pinhole":
            for j, k in zip(idx, _krt(fact, scene, idx), strict=False):
                cams[j]["krt"] = k
    counts = {k: int(np.sum(fact.kind == k)) for k in ("pinhole", "affine", "general",
                                                       "invalid")}
    counts["refused"] = int(np.sum((fact.kind != "invalid") & ~ok))
    return {
        "schema": SCHEMA,
        "lcfact_version": VERSION,
        "input": {"path": scene.path, "format": scene.format},
        "conventions": conventions_of(fact, scene),
        "summary": {
            "cameras": len(fact),
            "types": counts,
            "warnings": sum(1 for w in warnings if w),
            "max_residual": float(np.max(fact.residual[ok])) if ok.any() else None,
        },
        "cameras": cams,
    }
