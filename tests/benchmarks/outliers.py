"""Real models with injected outliers, written with pycolmap (independent of lcfact)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pycolmap


def corrupt(model: Path, out: Path, seed: int, share: float = 0.05) -> set[tuple[int, int]]:
    """Move ``share`` of the observations, in tracks of >= 4 views and at most a third of
    any track, by 15-100 px in a random direction; write the model to ``out``.

    Returns
    -------
    set of (point id, track element index)
        The moved observations.
    """
    rng = np.random.default_rng(seed)
    rec = pycolmap.Reconstruction(str(model))
    target = int(share * rec.compute_num_observations())
    candidates = [(pid, k) for pid in sorted(rec.points3D)
                  for k in rng.permutation(rec.points3D[pid].track.length())[
                      :rec.points3D[pid].track.length() // 3]
                  if rec.points3D[pid].track.length() >= 4]
    chosen = [candidates[i] for i in rng.permutation(len(candidates))[:target]]
    if len(chosen) < target:
        raise ValueError(f"{model}: only {len(chosen)} observations can move, {target} asked")
    for pid, k in chosen:
        el = rec.points3D[pid].track.elements[int(k)]
        angle, size = rng.uniform(0, 2 * np.pi), rng.uniform(15, 100)
        p2d = rec.images[el.image_id].points2D[el.point2D_idx]
        p2d.xy = p2d.xy + size * np.array([np.cos(angle), np.sin(angle)])
    out.mkdir(parents=True, exist_ok=True)
    rec.write(str(out))
    return {(int(pid), int(k)) for pid, k in chosen}
