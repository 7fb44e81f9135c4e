"""lcfact's own factors JSON (``lcfact.factors/2``, and ``/1`` as earlier versions wrote it),
read back into the images' projections rebuilt from their factors."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from lcfact.conventions import FACTORS_SCHEMA, FACTORS_SCHEMAS, Mirror
from lcfact.errors import InputError
from lcfact.geometry.factorize import KINDS, PARAM_NAMES, rebuild
from lcfact.scene import Scene

FORMAT = "factors"


def _num(path: str | Path, where: str, value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(path, f"{what}: expected a number, found {json.dumps(value)}",
                         record=where)
    if not math.isfinite(value):
        raise InputError(path, f"{what}: expected a finite number", record=where)
    return float(value)


def _matrix(path: str | Path, where: str, value: Any) -> list[list[float]]:
    if (not isinstance(value, list) or len(value) != 3
            or any(not isinstance(r, list) or len(r) != 4 for r in value)):
        raise InputError(path, "P: expected a 3x4 array of numbers", record=where)
    return [[_num(path, where, x, "P") for x in row] for row in value]


def parse(path: str | Path, text: str) -> Scene:
    """Parse a factors document; projections with factors are rebuilt from their parameters.

    Projections without factors (status ``invalid`` or ``refused``) keep their stored ``P``.

    Raises
    ------
    InputError
        JSON syntax errors with their line; schema errors with the image's position.
    """
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(path, f"invalid JSON: {exc.msg} (column {exc.colno})",
                         line=exc.lineno) from None
    if not isinstance(doc, dict) or doc.get("schema") not in FACTORS_SCHEMAS:
        found = doc.get("schema") if isinstance(doc, dict) else type(doc).__name__
        raise InputError(path, f"expected a JSON document with schema {FACTORS_SCHEMA!r} (or "
                         f"{FACTORS_SCHEMAS[0]!r}), found {json.dumps(found)}")
    version_1 = doc["schema"] == FACTORS_SCHEMAS[0]
    key, class_key, entry = ("cameras", "type", "camera") if version_1 else (
        "images", "class", "image")
    conv = doc.get("conventions") or {}
    try:
        mirror = Mirror(conv.get("mirror", "plus"))
    except ValueError:
        raise InputError(path, f"conventions.mirror: expected 'plus' or 'minus', found "
                         f"{json.dumps(conv.get('mirror'))}") from None
    cams = doc.get(key)
    if not isinstance(cams, list):
        raise InputError(path, f"expected a list under {key!r}")
    n = len(cams)
    out = np.zeros((n, 3, 4))
    names: list[str] = []
    groups: dict[str, list[tuple[int, dict[str, float], float, int]]] = {}
    for i, cam in enumerate(cams):
        where = f"{entry} {i}"
        if not isinstance(cam, dict):
            raise InputError(path, "expected an object", record=where)
        names.append(str(cam.get("name", i)))
        kind = cam.get(class_key)
        if kind not in KINDS:
            raise InputError(path, f"{class_key}: expected one of {', '.join(KINDS)}, found "
                             f"{json.dumps(kind)}", record=where)
        if cam.get("status", "ok") != "ok" or kind == "invalid":
            out[i] = _matrix(path, where, cam.get("P"))
            continue
        params = cam.get("params")
        if not isinstance(params, dict):
            raise InputError(path, "params: expected an object", record=where)
        expected = PARAM_NAMES[kind]
        missing = [k for k in expected if k not in params]
        extra = [k for k in params if k not in expected]
        if missing or extra:
            what = f"missing {', '.join(missing)}" if missing else f"unknown {', '.join(extra)}"
            raise InputError(path, f"params of a {kind} {entry}: {what}", record=where)
        vals = {k: _num(path, where, params[k], f"params.{k}") for k in expected}
        derived = cam.get("derived") or {}
        vals["c"] = _num(path, where, derived.get("c"), "derived.c")
        scale = _num(path, where, cam.get("scale"), "scale")
        perm = 0
        if kind == "general":
            given = cam.get("perm")
            if given not in (0, 1, 2):
                raise InputError(path, f"perm: expected 0, 1 or 2, found {json.dumps(given)}",
                                 record=where)
            perm = int(given)
        groups.setdefault(kind, []).append((i, vals, scale, perm))
    for kind, items in groups.items():
        idx = np.array([it[0] for it in items])
        values = {k: np.array([it[1][k] for it in items]) for k in PARAM_NAMES[kind] + ("c",)}
        out[idx] = rebuild(kind, values, np.array([it[2] for it in items]),
                           perm=np.array([it[3] for it in items], dtype=np.int64),
                           mirror=mirror)
    return Scene(cameras=out, names=tuple(names), format=FORMAT, path=str(path))
