"""The ``lcfact.factors/2`` JSON document of a factorization: one entry per image (its 3x4
projection), by LC class."""

from __future__ import annotations

from typing import Any

import numpy as np

from lcfact import conventions
from lcfact.conventions import FACTORS_SCHEMA, VERSION
from lcfact.geometry.factorize import (
    DERIVED_NAMES,
    PARAM_NAMES,
    RANK_TOL,
    Factorization,
    class_counts,
    compose,
    conditioning,
    edge_warnings,
)
from lcfact.geometry.factors import build_factors
from lcfact.geometry.krt import by_rq, from_lc
from lcfact.scene import Scene


def conventions_of(factors: Factorization, scene: Scene) -> dict[str, Any]:
    """The ``conventions`` header: everything needed to read the numbers back."""
    return {
        "mirror": factors.mirror.value,
        "f_sign": factors.f_sign.value,
        "normalization": conventions.NORMALIZATION,
        "angle_unit": conventions.ANGLE_UNIT,
        "pixel_origin": conventions.PIXEL_ORIGIN[scene.format],
        "scale": "P = scale * three2two @ C (C: central or parallel projection)",
        "perm": conventions.PERMUTATIONS,
        "rank_tolerance": RANK_TOL,
    }


def _status(factors: Factorization, i: int) -> str:
    if factors.error[i] is None:
        return "ok"
    return "invalid" if factors.kind[i] == "invalid" else "refused"


def _matrices(factors: Factorization, idx: np.ndarray, kind: str) -> list[dict[str, Any]]:
    vals = {k: factors.values[k][idx] for k in PARAM_NAMES[kind] + ("c",)}
    perm = factors.perm[idx] if kind == "general" else None
    fac = build_factors(kind, vals, perm=perm, mirror=factors.mirror)
    comp = compose(kind, vals, perm=perm, mirror=factors.mirror)
    fac["three2two"], fac["two2three"] = comp.three2two, comp.two2three
    skip = {"central", "d", "u_s", "v_s"}
    return [{k: v[j] for k, v in fac.items() if k not in skip} for j in range(len(idx))]


def _krt(factors: Factorization, scene: Scene, idx: np.ndarray) -> list[dict[str, Any]]:
    vals = {k: factors.values[k][idx] for k in PARAM_NAMES["pinhole"] + ("c",)}
    lc = from_lc(vals, factors.scale[idx], factors.mirror)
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
    factors: Factorization,
    *,
    matrices: bool = False,
    krt: bool = False,
) -> dict[str, Any]:
    """The factors JSON of ``scene`` (see the README for the schema).

    Parameters
    ----------
    scene : Scene
    factors : Factorization
        ``factorize(scene.cameras, ...)``.
    matrices : bool
        Add every factor matrix, ``three2two`` and ``two2three`` per camera.
    krt : bool
        Add K, R, t and the centre of pinhole cameras from the LC factors, and their
        difference to an RQ decomposition.
    """
    cond = conditioning(scene.cameras)
    warnings = edge_warnings(factors.kind, cond)
    cameras: list[dict[str, Any]] = []
    for i in range(len(factors)):
        kind = str(factors.kind[i])
        status = _status(factors, i)
        entry: dict[str, Any] = {
            "index": i,
            "name": scene.names[i],
            "class": kind,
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
            entry["params"] = factors.params_of(i)
            entry["derived"] = {k: factors.values[k][i] for k in DERIVED_NAMES[kind]}
            entry["scale"] = factors.scale[i]
            entry["residual"] = factors.residual[i]
            if kind == "pinhole":
                entry["image_plane_in_front"] = bool(factors.in_front[i] == 1)
            if kind == "general":
                entry["perm"] = int(factors.perm[i])
        else:
            entry["error"] = factors.error[i]
        cameras.append(entry)
    ok = factors.ok
    for kind in ("pinhole", "affine", "general"):
        idx = np.flatnonzero(ok & (factors.kind == kind))
        if not len(idx):
            continue
        if matrices:
            for j, mats in zip(idx, _matrices(factors, idx, kind), strict=False):
                cameras[j]["matrices"] = mats
        if krt and kind == "pinhole":
            for j, k in zip(idx, _krt(factors, scene, idx), strict=False):
                cameras[j]["krt"] = k
    counts = class_counts(factors.kind, ok)
    return {
        "schema": FACTORS_SCHEMA,
        "lcfact_version": VERSION,
        "input": {"path": scene.path, "format": scene.format},
        "conventions": conventions_of(factors, scene),
        "summary": {
            "images": len(factors),
            "classes": counts,
            "warnings": sum(1 for w in warnings if w),
            "max_residual": float(np.max(factors.residual[ok])) if ok.any() else None,
        },
        "images": cameras,
    }
