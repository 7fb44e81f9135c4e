"""Helpers shared by the benchmark scripts."""

from __future__ import annotations

import time
from collections.abc import Callable


def best_of(fn: Callable[[], object], repeat: int) -> float:
    """Wall seconds of the fastest of ``repeat`` calls of ``fn``."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def anchor_rates(scene, geom, xy, subset: int, repeat: int) -> dict[str, tuple[int, float]]:
    """The triangulation anchors on one model: (observations used, best seconds) each.

    ``pycolmap`` per track and a per-track numpy loop on the first ``subset`` tracks;
    ``cv2.triangulatePoints`` on every track's first two views, batched per view pair.
    """
    import cv2
    import numpy as np
    import pycolmap

    from lcfact.geometry.rays import rays

    track, view = scene.obs_track, scene.obs_view
    order = np.argsort(track, kind="stable")
    bounds = np.searchsorted(track[order], np.arange(scene.num_tracks + 1))
    sub = min(subset, scene.num_tracks)
    tracks = [order[bounds[t]:bounds[t + 1]] for t in range(sub)]
    used = order[:bounds[sub]]
    sub_obs = len(used)
    rt = scene.cam_from_world
    k_inv = np.linalg.inv(scene.cameras[:, :, :3] @ np.linalg.inv(rt[:, :, :3]))
    bearing = np.zeros((len(track), 3))
    bearing[used] = np.einsum("mij,mj->mi", k_inv[view[used]],
                              np.hstack([xy[used], np.ones((sub_obs, 1))]))
    cams_list = [rt[v] for v in range(len(rt))]
    x_all, w_all = np.zeros((len(track), 3)), np.zeros((len(track), 3))
    x_all[used], w_all[used] = rays(geom, view[used], xy[used])

    def colmap_loop() -> None:
        for obs in tracks:
            pycolmap.triangulate_multi_view_point([cams_list[v] for v in view[obs]],
                                                  bearing[obs])

    def numpy_loop() -> None:
        for obs in tracks:
            w = w_all[obs]
            a = len(obs) * np.eye(3) - w.T @ w
            b = x_all[obs].sum(0) - w.T @ np.einsum("ij,ij->i", w, x_all[obs])
            np.linalg.solve(a, b)

    first, second = order[bounds[:-1]], order[bounds[:-1] + 1]
    pair = view[first] * len(rt) + view[second]
    groups = [(p, np.flatnonzero(pair == p)) for p in np.unique(pair)]

    def cv_pairs() -> None:
        for p, tr in groups:
            v1, v2 = divmod(int(p), len(rt))
            cv2.triangulatePoints(scene.cameras[v1], scene.cameras[v2],
                                  xy[first[tr]].T.copy(), xy[second[tr]].T.copy())

    return {
        "pycolmap.triangulate_multi_view_point / track": (sub_obs, best_of(colmap_loop, 1)),
        "per-track numpy loop": (sub_obs, best_of(numpy_loop, 1)),
        "cv2.triangulatePoints, first two views": (2 * scene.num_tracks,
                                                   best_of(cv_pairs, repeat)),
    }
