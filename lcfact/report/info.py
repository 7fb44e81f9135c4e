"""``lcfact info``: what an input holds, without factorizing or triangulating it."""

from __future__ import annotations

from typing import Any

import numpy as np
from rich.console import Group
from rich.table import Table

from lcfact.conventions import VERSION
from lcfact.geometry.factorize import classify
from lcfact.scene import Scene

SCHEMA = "lcfact.info/1"


def info_document(scene: Scene) -> dict[str, Any]:
    """Format, camera classes, images, tracks, observations, track lengths, camera models."""
    kind, _ = classify(scene.cameras)
    lengths = np.bincount(scene.obs_track, minlength=scene.num_tracks)
    hist = np.bincount(lengths) if len(lengths) else np.zeros(0, dtype=np.int64)
    models: list[dict[str, Any]] = []
    if scene.camera_models is not None:
        seen: dict[int, dict[str, Any]] = {}
        for cm in scene.camera_models:
            entry = seen.setdefault(cm.camera_id, {
                "camera_id": cm.camera_id, "model": cm.model, "width": cm.width,
                "height": cm.height, "params": list(cm.params), "images": 0})
            entry["images"] += 1
        models = [seen[k] for k in sorted(seen)]
    extra = getattr(scene.source, "passthrough", None)
    return {
        "schema": SCHEMA,
        "lcfact_version": VERSION,
        "input": {"path": scene.path, "format": scene.format},
        "cameras": {"total": len(scene.cameras),
                    **{k: int(np.sum(kind == k)) for k in ("pinhole", "affine", "general",
                                                            "invalid")}},
        "images": len(scene.cameras),
        "tracks": scene.num_tracks,
        "observations": scene.num_observations,
        "points": scene.points is not None,
        "track_lengths": [{"views": n, "tracks": int(c)} for n, c in enumerate(hist) if c],
        "mean_track_length": float(lengths.mean()) if len(lengths) else None,
        "camera_models": models,
        "rig_frame_files": sorted(extra) if extra else [],
    }


def models_document(path: str, models: list[dict[str, Any]]) -> dict[str, Any]:
    """The info of a folder holding several COLMAP models: one info document per model."""
    return {"schema": SCHEMA, "lcfact_version": VERSION,
            "input": {"path": path, "format": "colmap"}, "models": models}


def _models_table(doc: dict[str, Any]) -> Table:
    t = Table(title=f"lcfact info {doc['input']['path']}: {len(doc['models'])} COLMAP models")
    for col in ("model", "images", "tracks", "observations", "mean track length"):
        t.add_column(col, justify="left" if col == "model" else "right")
    for m in doc["models"]:
        mean = m["mean_track_length"]
        t.add_row(m["input"]["path"], str(m["images"]), str(m["tracks"]),
                  str(m["observations"]), "" if mean is None else f"{mean:.3f}")
    return t


def info_tables(doc: dict[str, Any]) -> Group:
    """Rich tables of an info document (or of a :func:`models_document`)."""
    if "models" in doc:
        return Group(_models_table(doc))
    t = Table(title=f"lcfact info {doc['input']['path']}", show_header=False)
    t.add_row("format", doc["input"]["format"])
    cams = doc["cameras"]
    t.add_row("cameras", f"{cams['total']} ("
              + ", ".join(f"{cams[k]} {k}" for k in ("pinhole", "affine", "general",
                                                     "invalid") if cams[k]) + ")")
    t.add_row("tracks / observations", f"{doc['tracks']} / {doc['observations']}")
    if doc["mean_track_length"] is not None:
        t.add_row("mean track length", f"{doc['mean_track_length']:.3f}")
    t.add_row("3D points in the input", "yes" if doc["points"] else "no")
    if doc["rig_frame_files"]:
        t.add_row("rigs / frames", ", ".join(doc["rig_frame_files"]))
    parts: list[Any] = [t]
    if doc["track_lengths"]:
        h = Table(title="track lengths (views per track)")
        h.add_column("views", justify="right")
        h.add_column("tracks", justify="right")
        for e in doc["track_lengths"]:
            h.add_row(str(e["views"]), str(e["tracks"]))
        parts.append(h)
    if doc["camera_models"]:
        m = Table(title="camera models")
        for col in ("id", "model", "size", "images", "params"):
            m.add_column(col, justify="left" if col in ("model", "params") else "right")
        for e in doc["camera_models"]:
            m.add_row(str(e["camera_id"]), e["model"], f"{e['width']} x {e['height']}",
                      str(e["images"]), " ".join(f"{p:.6g}" for p in e["params"]))
        parts.append(m)
    return Group(*parts)
