"""Synthetic binary COLMAP models of a given size, written as a stream (10^8 observations fit).

    python tests/benchmarks/synth.py OUT_DIR --observations 1000000 [--model SIMPLE_RADIAL]

Images sit on a ring looking at a cloud of points. Points come in groups, one per image: a
point of group g is seen by a run of 2-8 consecutive images starting at image g (mean 5), so
image v's keypoints are the points of groups v, v-1, ..., v-7 whose run reaches v, and
every image and every group can be generated on its own (deterministically, from a seed per
group). Observations carry 0.5 px Gaussian noise and go through the camera model (distortion
included), so re-triangulation is a realistic workload. Memory is bounded by one image's or
one group's data; points are written in id order, tracks image by image.
"""

from __future__ import annotations

import argparse
import struct
from pathlib import Path

import numpy as np

from lcfact.geometry import camera_models
from lcfact.io.colmap.write import point_records
from lcfact.kernels import pycolmap
from lcfact.scene import CameraModel

MAX_RUN = 8
PARAMS = {"SIMPLE_PINHOLE": [1200.0, 960, 540], "PINHOLE": [1200.0, 1190, 960, 540],
          "SIMPLE_RADIAL": [1200.0, 960, 540, -0.05],
          "RADIAL": [1200.0, 960, 540, -0.05, 0.01],
          "OPENCV": [1200.0, 1190, 960, 540, -0.05, 0.01, 1e-4, -1e-4],
          "OPENCV_FISHEYE": [1200.0, 1190, 960, 540, 0.02, -0.01, 0.003, -0.001],
          "FULL_OPENCV": [1200.0, 1190, 960, 540, -0.05, 0.01, 1e-4, -1e-4, 0.002, -0.001,
                          0.0005, 0.0001],
          "SIMPLE_RADIAL_FISHEYE": [1200.0, 960, 540, 0.02],
          "RADIAL_FISHEYE": [1200.0, 960, 540, 0.02, -0.01],
          "SIMPLE_FISHEYE": [1200.0, 960, 540], "FISHEYE": [1200.0, 1190, 960, 540],
          "FOV": [1200.0, 1190, 960, 540, 0.9],
          "THIN_PRISM_FISHEYE": [1200.0, 1190, 960, 540, 0.02, -0.01, 1e-4, -1e-4, 0.003, -0.001,
                                 2e-4, -1e-4],
          "RAD_TAN_THIN_PRISM_FISHEYE": [1200.0, 1190, 960, 540, 0.02, -0.01, 0.003, -0.001,
                                         2e-4, -1e-4, 1e-4, -1e-4, 2e-4, -1e-4, 1e-4, 5e-5],
          "SIMPLE_DIVISION": [1200.0, 960, 540, -0.05],
          "DIVISION": [1200.0, 1190, 960, 540, -0.05],
          "EUCM": [1200.0, 1190, 960, 540, 0.6, 1.1]}


def _qvec(r: np.ndarray) -> np.ndarray:
    """(w, x, y, z) of rotation matrices (N,3,3), via scipy."""
    from scipy.spatial.transform import Rotation

    xyzw = Rotation.from_matrix(r).as_quat()
    return np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)


class _Layout:
    """Ring of images, point groups and where each group's observations sit."""

    def __init__(self, observations: int, seed: int, images: int | None = None) -> None:
        self.seed = seed
        self.n_img = images or max(20, int(np.sqrt(observations) / 4))
        ang = np.linspace(0, 2 * np.pi, self.n_img, endpoint=False)
        centre = np.stack([20 * np.cos(ang), 20 * np.sin(ang), 2 * np.sin(3 * ang)], axis=1)
        z = -centre / np.linalg.norm(centre, axis=1, keepdims=True)
        x = np.cross([0.0, 0.0, 1.0], z)
        x /= np.linalg.norm(x, axis=1, keepdims=True)
        self.rot = np.stack([x, np.cross(z, x), z], axis=1)
        self.tvec = -np.einsum("nij,nj->ni", self.rot, centre)
        n_pts = max(self.n_img, observations // 5)
        self.group_size = np.full(self.n_img, n_pts // self.n_img)
        self.group_size[: n_pts % self.n_img] += 1
        self.first_id = np.concatenate([[1], 1 + np.cumsum(self.group_size)])
        # seen[g, d]: points of group g whose run covers image g + d
        self.seen = np.array([(self.group(g)[1][:, None] > np.arange(MAX_RUN)).sum(axis=0)
                              for g in range(self.n_img)])
        # offset[v, d]: first keypoint of image v that group v - d fills
        self.offset = np.zeros((self.n_img, MAX_RUN + 1), dtype=np.int64)
        for d in range(MAX_RUN):
            self.offset[:, d + 1] = self.offset[:, d] + self.seen[(np.arange(self.n_img) - d)
                                                                  % self.n_img, d]

    def group(self, g: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points (P, 3), run lengths (P,) and colours (P, 3) of group g."""
        rng = np.random.default_rng([self.seed, g])
        n = int(self.group_size[g])
        return (rng.normal(0, 3, (n, 3)), rng.integers(2, MAX_RUN + 1, n),
                rng.integers(0, 256, (n, 3)).astype(np.uint8))


def _cameras(cm: CameraModel, n: int) -> list[CameraModel]:
    """``n`` cameras like ``cm`` with focal lengths 1 % apart (ids 1..n)."""
    scale = np.linspace(0.99, 1.01, n) if n > 1 else np.ones(1)
    focal = camera_models.model_by_name(cm.model)
    assert focal is not None
    out = []
    for k in range(n):
        params = list(cm.params)
        for i in focal.focal_idxs:
            params[i] *= float(scale[k])
        out.append(CameraModel(cm.model, cm.width, cm.height, tuple(params), k + 1))
    return out


def _write_images(path: Path, lay: _Layout, cams: list[CameraModel]) -> None:
    qvec = _qvec(lay.rot)
    kp = np.dtype([("x", "<f8"), ("y", "<f8"), ("id", "<u8")])
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", lay.n_img))
        for v in range(lay.n_img):
            blocks = []
            for d in range(MAX_RUN):
                g = (v - d) % lay.n_img
                xyz, run, _ = lay.group(g)
                sel = np.flatnonzero(run > d)
                xc = xyz[sel] @ lay.rot[v].T + lay.tvec[v]
                noise = np.random.default_rng([lay.seed, g, d, 1]).normal(0, 0.5, (len(sel), 2))
                b = np.zeros(len(sel), dtype=kp)
                cm = cams[v % len(cams)]
                xy = pycolmap.project(cm, xc) + noise
                b["x"], b["y"], b["id"] = xy[:, 0], xy[:, 1], lay.first_id[g] + sel
                blocks.append(b)
            keypoints = np.concatenate(blocks)
            assert len(keypoints) == lay.offset[v, -1]
            f.write(struct.pack("<I7dI", v + 1, *qvec[v], *lay.tvec[v],
                                cams[v % len(cams)].camera_id))
            f.write(f"{v:06d}.jpg".encode() + b"\0" + struct.pack("<Q", len(keypoints)))
            f.write(keypoints.tobytes())


def _write_points(path: Path, lay: _Layout) -> int:
    track_dtype = np.dtype([("image", "<u4"), ("idx", "<u4")])
    total = 0
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", int(lay.group_size.sum())))
        for g in range(lay.n_img):
            xyz, run, rgb = lay.group(g)
            # rank of each point among its group's points that reach image g + d
            ranks = np.cumsum(run[:, None] > np.arange(MAX_RUN), axis=0) - 1
            owner = np.repeat(np.arange(len(run)), run)
            d = np.arange(len(owner)) - np.repeat(np.cumsum(run) - run, run)
            image = (g + d) % lay.n_img
            track = np.zeros(len(owner), dtype=track_dtype)
            track["image"] = image + 1
            track["idx"] = lay.offset[image, d] + ranks[owner, d]
            f.write(point_records(lay.first_id[g] + np.arange(len(run)), xyz, rgb,
                                  np.zeros(len(run)), run, track))
            total += len(owner)
    return total


def write_model(path: str | Path, observations: int, model: str = "SIMPLE_RADIAL",
                seed: int = 0, *, per_image: bool = False, images: int | None = None) -> Path:
    """Write a synthetic binary model with about ``observations`` observations to ``path``
    (its points are the noise-free ones); returns ``path``.

    ``per_image``: one camera per image (COLMAP's default), else one shared camera.
    ``images``: how many images (default: about sqrt(observations) / 4, at least 20)."""
    out = Path(path)
    out.mkdir(parents=True, exist_ok=True)
    info = camera_models.model_by_name(model)
    assert info is not None
    params = PARAMS[model]
    lay = _Layout(observations, seed, images)
    cams = _cameras(CameraModel(model, 1920, 1080, tuple(params), 1),
                    lay.n_img if per_image else 1)
    (out / "cameras.bin").write_bytes(struct.pack("<Q", len(cams)) + b"".join(
        struct.pack("<IiQQ", cm.camera_id, info.model_id, 1920, 1080)
        + np.asarray(cm.params, "<f8").tobytes() for cm in cams))
    _write_images(out / "images.bin", lay, cams)
    _write_points(out / "points3D.bin", lay)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("--observations", type=int, default=1_000_000)
    ap.add_argument("--model", default="SIMPLE_RADIAL", choices=sorted(PARAMS))
    ap.add_argument("--per-image", action="store_true",
                    help="one camera per image (COLMAP's default), not one shared camera")
    ap.add_argument("--images", type=int, default=None, help="number of images")
    args = ap.parse_args()
    write_model(args.out, args.observations, args.model, per_image=args.per_image,
                images=args.images)


if __name__ == "__main__":
    main()
