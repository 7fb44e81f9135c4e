"""Synthetic COLMAP models of a given size, written with lcfact's own writer.

    python tests/benchmarks/synth.py OUT_DIR --observations 1000000 [--model SIMPLE_RADIAL]

Images sit on a ring looking at a cloud of points; each point is seen by a random run of
consecutive images (2-8, mean ~4.3), observations carry 0.5 px Gaussian noise and go through
the camera model (distortion included), so re-triangulation is a realistic workload.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from lcfact import camera_models
from lcfact.readers.colmap import ColmapModel
from lcfact.writers import write_colmap


def _qvec(r: np.ndarray) -> np.ndarray:
    """(w, x, y, z) of rotation matrices (N,3,3), via scipy."""
    from scipy.spatial.transform import Rotation

    xyzw = Rotation.from_matrix(r).as_quat()
    return np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)


def make_model(observations: int, model: str = "SIMPLE_RADIAL", seed: int = 0) -> ColmapModel:
    """A ColmapModel with about ``observations`` observations."""
    rng = np.random.default_rng(seed)
    n_img = max(20, int(np.sqrt(observations) / 4))
    ang = np.linspace(0, 2 * np.pi, n_img, endpoint=False)
    centre = np.stack([20 * np.cos(ang), 20 * np.sin(ang), 2 * np.sin(3 * ang)], axis=1)
    z = -centre / np.linalg.norm(centre, axis=1, keepdims=True)
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    rot = np.stack([x, np.cross(z, x), z], axis=1)
    tvec = -np.einsum("nij,nj->ni", rot, centre)
    lengths = rng.integers(2, 9, size=observations)  # 2..8 views per track
    n_pts = int(np.searchsorted(np.cumsum(lengths), observations)) + 1
    lengths = lengths[:n_pts]
    pts = rng.normal(0, 3, (n_pts, 3))
    first = rng.integers(0, n_img, n_pts)
    owner = np.repeat(np.arange(n_pts), lengths)
    offs = np.arange(len(owner)) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    img = (first[owner] + offs) % n_img
    info = camera_models.model_by_name(model)
    assert info is not None
    params = {"SIMPLE_PINHOLE": [1200.0, 960, 540], "PINHOLE": [1200.0, 1190, 960, 540],
              "SIMPLE_RADIAL": [1200.0, 960, 540, -0.05],
              "RADIAL": [1200.0, 960, 540, -0.05, 0.01],
              "OPENCV": [1200.0, 1190, 960, 540, -0.05, 0.01, 1e-4, -1e-4]}[model]
    from lcfact.scene import CameraModel

    cm = CameraModel(model, 1920, 1080, tuple(params), 1)
    xc = np.einsum("mij,mj->mi", rot[img], pts[owner]) + tvec[img]
    xy = camera_models.project(cm, xc) + rng.normal(0, 0.5, (len(owner), 2))
    # keypoints grouped by image; the track elements point at them
    order = np.lexsort((owner, img))
    counts = np.bincount(img, minlength=n_img)
    kp_offsets = np.concatenate([[0], np.cumsum(counts)])
    p2d_idx = np.empty(len(owner), dtype=np.int64)
    p2d_idx[order] = np.arange(len(owner)) - kp_offsets[img[order]]
    return ColmapModel(
        camera_id=np.array([1]), camera_model=np.array([info.model_id]),
        camera_width=np.array([1920]), camera_height=np.array([1080]),
        camera_params=(np.array(params),),
        image_id=np.arange(1, n_img + 1), image_camera_id=np.ones(n_img, dtype=np.int64),
        image_qvec=_qvec(rot), image_tvec=tvec,
        image_name=tuple(f"{i:06d}.jpg" for i in range(n_img)),
        p2d_offsets=kp_offsets, p2d_xy=xy[order], p2d_point_id=owner[order] + 1,
        point_id=np.arange(1, n_pts + 1), point_xyz=pts,
        point_rgb=rng.integers(0, 256, (n_pts, 3)).astype(np.uint8),
        point_error=np.zeros(n_pts),
        track_offsets=np.concatenate([[0], np.cumsum(lengths)]),
        track_image_id=img + 1, track_p2d_idx=p2d_idx, passthrough={}, binary=True,
    )


def write_model(path: str | Path, observations: int, model: str = "SIMPLE_RADIAL") -> Path:
    """Write a synthetic binary model to ``path`` (its points are the noise-free ones)."""
    m = make_model(observations, model)
    write_colmap(m, m.point_xyz, m.point_error, path, binary=True)
    return Path(path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("--observations", type=int, default=1_000_000)
    ap.add_argument("--model", default="SIMPLE_RADIAL")
    args = ap.parse_args()
    write_model(args.out, args.observations, args.model)


if __name__ == "__main__":
    main()
