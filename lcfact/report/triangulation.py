"""The ``lcfact.triangulation/1`` report: counts, reprojection statistics, displacement."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rich.console import Group
from rich.table import Table

from lcfact import conventions
from lcfact.conventions import VERSION
from lcfact.geometry.factorize import Factorization
from lcfact.geometry.symmedian import DEGENERATE_COND, STATUSES
from lcfact.kernels.triangulate import Triangulation
from lcfact.report import quantiles
from lcfact.scene import Scene
from lcfact.types import F64

SCHEMA = "lcfact.triangulation/1"
STORED_ERROR_TOL = 1e-6
"""COLMAP's stored per-point ERROR counts as current where it matches lcfact's to this (px)."""


def stats(e: F64, where: NDArray[np.bool_] | None = None) -> dict[str, float | int | None]:
    """mean, rms, median, p90, p99, max and n of the finite entries of ``e`` (pixels).

    ``where`` (same shape) restricts them further. Exact, in bounded memory
    (:func:`lcfact.report.quantiles.summary`).
    """
    s = quantiles.summary(e, where)
    if s is None:
        return {"mean": None, "rms": None, "median": None, "p90": None, "p99": None,
                "max": None, "n": 0}
    return {"mean": s["mean"], "rms": s["rms"], "median": s["p50"], "p90": s["p90"],
            "p99": s["p99"], "max": s["max"], "n": int(s["n"])}


def track_mean(track: NDArray[np.int64], e: F64, num_tracks: int,
               counts: NDArray[np.int64] | None = None) -> F64:
    """Mean error per track (NaN for tracks without observations).

    ``counts``: ``np.bincount(track, minlength=num_tracks)``, if already known.
    """
    if counts is None:
        counts = np.bincount(track, minlength=num_tracks)
    with np.errstate(invalid="ignore", divide="ignore"):
        out: F64 = np.bincount(track, e, num_tracks) / counts
    return out


def track_rms(track: NDArray[np.int64], e: F64, num_tracks: int) -> F64:
    """RMS error per track."""
    return np.sqrt(track_mean(track, e * e, num_tracks))


@dataclass(frozen=True)
class Gates:
    """CI gates (None = not set), checked on the final points (refined if refined).

    Thresholds are pixels, finite and >= 0 (the CLI refuses others before any work).
    """

    max_mean_error: float | None = None
    max_rms_error: float | None = None
    fail_if_worse: float | None = None


GATE_FLAGS = {"max_mean_error": "--max-mean-error", "max_rms_error": "--max-rms-error",
              "fail_if_worse": "--fail-if-worse"}


def _error_sets(tri: Triangulation) -> dict[str, F64]:
    sets = {"symmedian": tri.error}
    if tri.original_error is not None:
        sets = {"original": tri.original_error, **sets}
    if tri.refined_error is not None:
        sets["refined"] = tri.refined_error
    return sets


def evaluate_gates(report: dict[str, Any], gates: Gates,
                   original_error: F64 | None = None) -> list[dict[str, Any]]:
    """Every gate that is set, in a fixed order: name, flag, threshold, value, passed, reason.

    ``value`` is the final points' mean or RMS error (px), or for ``fail_if_worse`` the final
    mean minus the input points' mean over the same observations; ``reason`` says why a gate
    failed (null when it passed). A gate fails when there is nothing to measure: no
    triangulated observation, or (``fail_if_worse``) an input without 3D points.
    ``original_error`` (M,): the input points' errors, whose mean over all observations is
    quoted when nothing was triangulated.
    """
    rep = report["reprojection"]
    name = "refined" if "refined" in rep else "symmedian"
    final = rep[name]
    counts = report["counts"]
    nothing = (f"no triangulated observations ({counts['triangulated']} of "
               f"{counts['tracks']} tracks triangulated; status "
               + ", ".join(f"{k} {v}" for k, v in counts["status"].items() if v) + ")")
    out = []
    for key, what in (("max_mean_error", "mean"), ("max_rms_error", "rms")):
        limit = getattr(gates, key)
        if limit is None:
            continue
        value = final[what]
        flag = GATE_FLAGS[key]
        if value is None:
            reason: str | None = f"{flag} {limit:g}: {nothing}"
        elif value > limit:
            label = "RMS" if what == "rms" else what
            reason = (f"{name} {label} reprojection error {value:.6g} px > {flag} "
                      f"{limit:g} px")
        else:
            reason = None
        out.append({"name": key, "flag": flag, "threshold": limit, "value": value,
                    "passed": reason is None, "reason": reason})
    if gates.fail_if_worse is not None:
        limit = gates.fail_if_worse
        orig = rep.get("original")
        value = None
        if orig is None:
            reason = "--fail-if-worse needs the input's own 3D points, and it has none"
        elif final["mean"] is None or orig["mean"] is None:
            original_all = _nanmean(original_error) if original_error is not None else None
            quoted = "" if original_all is None else \
                f" (the input's points: mean {original_all:.6g} px over their observations)"
            reason = f"--fail-if-worse {limit:g}: {nothing}{quoted}"
        else:
            value = final["mean"] - orig["mean"]
            reason = None if value <= limit else (
                f"{name} mean reprojection error {final['mean']:.6g} px exceeds the original "
                f"points' {orig['mean']:.6g} px by more than {limit:g} px")
        out.append({"name": "fail_if_worse", "flag": "--fail-if-worse", "threshold": limit,
                    "value": value, "passed": reason is None, "reason": reason})
    return out


def build_report(
    scene: Scene,
    fact: Factorization,
    tri: Triangulation,
    *,
    per_image: bool = False,
    worst: int = 0,
) -> dict[str, Any]:
    """The triangulation report as a JSON-ready dict (schema in the README)."""
    track = scene.obs_track
    triangulated = (tri.code == STATUSES.index("ok")) | (tri.code == STATUSES.index(
        "behind_camera"))
    obs_in = triangulated[track]
    sets = _error_sets(tri)
    ok = fact.ok
    cams = {k: int(np.sum(fact.kind == k)) for k in ("pinhole", "affine", "general",
                                                     "invalid")}
    cams["refused"] = int(np.sum((fact.kind != "invalid") & ~ok))
    per_status = np.bincount(tri.code, minlength=len(STATUSES))
    statuses = {s: int(per_status[k]) for k, s in enumerate(STATUSES)}
    reprojection: dict[str, Any] = {k: stats(e, obs_in) for k, e in sets.items()}
    reprojection["observations"] = "observations of triangulated tracks (ok, behind_camera)"
    per_track = np.bincount(track, minlength=scene.num_tracks)
    reprojection["colmap_convention"] = {
        "definition": "mean over points of each point's mean track error "
                      "(COLMAP's mean_reprojection_error)",
        **{k: _nanmean(track_mean(track, e, scene.num_tracks, per_track)[triangulated])
           for k, e in sets.items()},
    }
    if scene.point_errors is not None and tri.original_error is not None:
        mine = track_mean(track, tri.original_error, scene.num_tracks, per_track)
        diff = np.abs(mine - scene.point_errors)
        reprojection["colmap_stored_error"] = {
            "points": int(np.isfinite(diff).sum()),
            "current": int((diff <= STORED_ERROR_TOL).sum()),
            "tolerance_px": STORED_ERROR_TOL,
            "max_abs_diff": _nanmax(diff),
        }
    report: dict[str, Any] = {
        "schema": SCHEMA,
        "lcfact_version": VERSION,
        "input": {"path": scene.path, "format": scene.format},
        "conventions": {
            "pixel_origin": conventions.PIXEL_ORIGIN[scene.format],
            "error": "Euclidean distance in pixels between each observed pixel and the point's "
                     "projection through the full camera model",
            "degenerate_cond": DEGENERATE_COND,
            "front": "camera-frame z > 0 (COLMAP); otherwise the side of each camera's "
                     "principal plane holding the majority of its points",
        },
        "counts": {
            "cameras": cams,
            "images": len(scene.cameras),
            "tracks": scene.num_tracks,
            "observations": scene.num_observations,
            "observations_without_ray": tri.rayless,
            "triangulated": int(triangulated.sum()),
            "skipped": int((~triangulated).sum()),
            "status": statuses,
        },
        "reprojection": reprojection,
        "displacement": _displacement(scene, tri, triangulated),
    }
    report["problems"] = _problems(scene, tri)
    if tri.refined is not None:
        report["refinement"] = _refinement(scene, tri, triangulated)
    if per_image:
        report["per_image"] = _per_image(scene, sets, obs_in)
    if worst:
        report["worst"] = _worst(scene, tri, sets, worst)
    return report


def _problems(scene: Scene, tri: Triangulation) -> list[dict[str, Any]]:
    """Every track whose status is not ``ok``, with the reason."""
    bad = np.flatnonzero(tri.code != STATUSES.index("ok"))
    behind_views: dict[int, list[str]] = {}
    for o in np.flatnonzero(tri.behind):
        behind_views.setdefault(int(scene.obs_track[o]), []).append(
            scene.names[int(scene.obs_view[o])])
    out = []
    for t in bad:
        status = STATUSES[tri.code[t]]
        if status == "too_few_views":
            reason = f"{tri.views[t]} projection line(s); 2 are needed"
        elif status == "degenerate" and tri.zero_baseline[t]:
            reason = "zero baseline: every view of the track has the same centre"
        elif status == "degenerate":
            reason = (f"projection lines nearly parallel: condition number {tri.cond[t]:.3g} "
                      f"> {DEGENERATE_COND:g}")
        else:
            names = behind_views.get(int(t), [])
            reason = f"at or behind camera(s) {', '.join(names)}"
        out.append({"track": int(scene.point_ids[t]), "status": status,
                    "views": int(tri.views[t]), "reason": reason})
    return out


def _nanmean(x: F64) -> float | None:
    x = x[np.isfinite(x)]
    return float(x.mean()) if len(x) else None


def _nanmax(x: F64) -> float | None:
    x = x[np.isfinite(x)]
    return float(x.max()) if len(x) else None


def _displacement(scene: Scene, tri: Triangulation, triangulated: NDArray[np.bool_],
                  ) -> dict[str, Any] | None:
    if scene.points is None:
        return None
    finite: NDArray[np.bool_] = np.asarray(np.isfinite(scene.points).all(axis=1))
    have = triangulated & finite
    extent = 0.0
    if finite.any():
        pts = scene.points if finite.all() else scene.points[finite]
        # column by column: numpy's axis-0 reductions of (T, 3) are 8x slower
        extent = float(np.linalg.norm([np.ptp(pts[:, c]) for c in range(3)]))
    out: dict[str, Any] = {"extent": extent,
                           "extent_definition": "diagonal of the original points' bounding box"}
    for name, xyz in (("symmedian", tri.xyz),
                      ("refined", tri.refined.xyz if tri.refined is not None else None)):
        if xyz is None:
            continue
        d = _distances(xyz, scene.points, have)
        if not len(d):
            out[name] = None
            continue
        top = float(d.max())
        med, p90 = np.percentile(d, [50, 90], overwrite_input=True)

        def rel(v: float) -> float | None:
            return float(v / extent) if extent > 0 else None

        out[name] = {"median": float(med), "p90": float(p90), "max": top,
                     "relative": {"median": rel(med), "p90": rel(p90), "max": rel(top)}}
    return out


def _distances(a: F64, b: F64, rows: NDArray[np.bool_], block: int = 1 << 16) -> F64:
    """``|a[rows] - b[rows]|`` per selected row, in blocks (no (T, 3) temporaries)."""
    out = np.empty(int(rows.sum()))
    at = 0
    for k in range(0, len(rows), block):
        r = rows[k:k + block]
        diff = a[k:k + block][r] - b[k:k + block][r]
        d = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        out[at:at + len(d)] = d
        at += len(d)
    return out


def _refinement(scene: Scene, tri: Triangulation, triangulated: NDArray[np.bool_],
                ) -> dict[str, Any]:
    ref = tri.refined
    assert ref is not None and tri.refined_error is not None
    live = triangulated & np.isfinite(ref.cost)
    out: dict[str, Any] = {
        "method": "Levenberg-Marquardt per point, cameras fixed, full camera model",
        "iterations": ref.iterations,
        "points": int(live.sum()),
        "converged": int((ref.converged & live).sum()),
        "improved": int((live & (ref.cost < ref.cost_start)).sum()),
        "worse_than_start": int((live & (ref.cost > ref.cost_start)).sum()),
    }
    if tri.original_error is not None:
        t = scene.num_tracks
        rms_new = track_rms(scene.obs_track, tri.refined_error, t)
        rms_old = track_rms(scene.obs_track, tri.original_error, t)
        cmp = live & np.isfinite(rms_old)
        not_worse = int((cmp & (rms_new <= rms_old + 1e-9)).sum())
        out["not_worse_than_original"] = {
            "points": not_worse, "of": int(cmp.sum()),
            "fraction": float(not_worse / cmp.sum()) if cmp.any() else None,
            "definition": "track RMS error <= the original point's + 1e-9 px",
        }
    return out


def _per_image(scene: Scene, sets: dict[str, F64], obs_in: NDArray[np.bool_],
               ) -> list[dict[str, Any]]:
    out = []
    order = np.argsort(scene.obs_view, kind="stable")
    bounds = np.searchsorted(scene.obs_view[order], np.arange(len(scene.cameras) + 1))
    for v in range(len(scene.cameras)):
        sel = order[bounds[v]:bounds[v + 1]]
        entry: dict[str, Any] = {"index": v, "name": scene.names[v], "observations": len(sel)}
        for k, e in sets.items():
            entry[k] = stats(e[sel], obs_in[sel])
        out.append(entry)
    return out


def _worst(scene: Scene, tri: Triangulation, sets: dict[str, F64], n: int,
           ) -> list[dict[str, Any]]:
    t = scene.num_tracks
    rms = {k: track_rms(scene.obs_track, e, t) for k, e in sets.items()}
    final = rms["refined"] if "refined" in rms else rms["symmedian"]
    key = np.where(np.isfinite(final), final, -np.inf)
    idx = np.argsort(-key, kind="stable")[:n]
    return [
        {"track": int(scene.point_ids[i]), "views": int(tri.views[i]),
         "status": STATUSES[tri.code[i]], **{f"{k}_rms": float(v[i]) for k, v in rms.items()}}
        for i in idx
    ]


# ----------------------------------------------------------------------------- for people


def _f(x: Any, spec: str = ".4g") -> str:
    return "" if x is None else format(x, spec)


def report_tables(report: dict[str, Any]) -> Group:
    """Rich tables of a report: counts, reprojection, displacement, per image, worst."""
    c = report["counts"]
    parts: list[Any] = []
    counts = Table(title=f"lcfact triangulate {report['input']['path']} "
                         f"({report['input']['format']})", show_header=False)
    cams = ", ".join(f"{v} {k}" for k, v in c["cameras"].items() if v)
    counts.add_row("cameras", cams)
    counts.add_row("tracks / observations", f"{c['tracks']} / {c['observations']}")
    counts.add_row("triangulated", f"{c['triangulated']} ({c['skipped']} skipped)")
    counts.add_row("status", ", ".join(f"{k} {v}" for k, v in c["status"].items()))
    if c["observations_without_ray"]:
        counts.add_row("observations without a ray", str(c["observations_without_ray"]))
    parts.append(counts)
    rep = report["reprojection"]
    t = Table(title="reprojection error (px), observations of triangulated tracks")
    for col in ("points", "mean", "rms", "median", "p90", "p99", "max", "n", "COLMAP mean"):
        t.add_column(col, justify="left" if col == "points" else "right")
    for name in ("original", "symmedian", "refined"):
        if name in rep:
            s = rep[name]
            t.add_row(name, *[_f(s[k]) for k in ("mean", "rms", "median", "p90", "p99",
                                                 "max")], str(s["n"]),
                      _f(rep["colmap_convention"].get(name)))
    parts.append(t)
    if "colmap_stored_error" in rep:
        st = rep["colmap_stored_error"]
        parts.append(f"COLMAP's stored per-point errors: {st['current']} of {st['points']} "
                     f"current (within {st['tolerance_px']:g} px; max difference "
                     f"{_f(st['max_abs_diff'], '.3g')} px)")
    disp = report.get("displacement")
    if disp:
        for name in ("symmedian", "refined"):
            d = disp.get(name)
            if d:
                parts.append(f"displacement from the original points ({name}): median "
                             f"{_f(d['median'])}, p90 {_f(d['p90'])}, max {_f(d['max'])} "
                             f"(max {_f(d['relative']['max'], '.2e')} of the scene extent)")
    ref = report.get("refinement")
    if ref:
        line = (f"refinement: {ref['converged']} of {ref['points']} points converged in "
                f"{ref['iterations']} iterations; {ref['improved']} improved, "
                f"{ref['worse_than_start']} worse than their start")
        if "not_worse_than_original" in ref:
            nw = ref["not_worse_than_original"]
            line += f"; {nw['points']} of {nw['of']} not worse than the original point"
        parts.append(line)
    for g in report.get("gates", []):
        value = "" if g["value"] is None else f" (value {_f(g['value'], '.6g')})"
        parts.append(f"gate {g['flag']} {g['threshold']:g}: "
                     f"{'passed' if g['passed'] else 'FAILED'}{value}")
    if "per_image" in report:
        pi = Table(title="per image (px)")
        for col in ("image", "obs", *[f"{k} mean" for k in ("original", "symmedian",
                                                            "refined") if k in rep]):
            pi.add_column(col, justify="left" if col == "image" else "right")
        for e in report["per_image"]:
            pi.add_row(e["name"], str(e["observations"]),
                       *[_f(e[k]["mean"]) for k in ("original", "symmedian", "refined")
                         if k in e])
        parts.append(pi)
    if "worst" in report:
        w = Table(title="worst tracks (RMS px)")
        keys = [k for k in report["worst"][0] if k.endswith("_rms")] if report["worst"] else []
        for col in ("track", "views", "status", *keys):
            w.add_column(col, justify="right")
        for e in report["worst"]:
            w.add_row(str(e["track"]), str(e["views"]), e["status"], *[_f(e[k]) for k in keys])
        parts.append(w)
    return Group(*parts)
