"""Builders of tiny KITTI-layout datasets for the tests (no KITTI needed).

Not a test module: the tests reach it through the ``kitti_fake`` fixture of
``tests/conftest.py``, which loads this file by path, so it works under any pytest
import mode (``prepend``, ``append`` or ``importlib``) and from any working directory.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from dpclite.kitti import write_calib, write_poses, write_times

#: Intrinsics shared by the four fake cameras (rectified: one K).
FX, FY, CX, CY = 100.0, 101.0, 16.0, 8.0

#: Optical centres of cameras 0..3 in camera-0 coordinates (m), KITTI-like: camera 1 at +0.5 m,
#: colour camera 2 a few cm to the left with small y/z offsets, camera 3 near camera 1.
CENTRES = {0: [0, 0, 0], 1: [0.5, 0, 0], 2: [-0.06, 0.002, -0.006], 3: [0.47, -0.002, -0.003]}


def random_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random rotations ``[n, 3, 3]`` from QR of Gaussian matrices (det fixed to +1)."""
    q, r = np.linalg.qr(rng.standard_normal((n, 3, 3)))
    q = q * np.sign(np.diagonal(r, axis1=1, axis2=2))[:, None, :]
    q[np.linalg.det(q) < 0, :, 0] *= -1
    return q


def random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random poses ``[n, 4, 4]``: random rotations, translations of tens of metres."""
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = random_rotations(rng, n)
    T[:, :3, 3] = rng.normal(scale=50.0, size=(n, 3))
    return T


def projection(centre) -> np.ndarray:
    """Rectified ``P = K [I | -c]`` of a camera whose optical centre is ``c`` in camera-0 coordinates."""
    K = np.array([[FX, 0, CX], [0, FY, CY], [0, 0, 1.0]])
    return K @ np.hstack([np.eye(3), -np.asarray(centre, float)[:, None]])


def make_dataset(root: Path, rng: np.random.Generator, seq: str = "00", n: int = 5, colour_n: int | None = 3,
                 size=(32, 16), n_listed: int | None = None, poses: bool = True, gray: bool = True) -> Path:
    """Write a tiny KITTI-layout sequence under ``root`` and return ``root``.

    Grayscale pair (cameras 0/1) of ``n`` frames (none with ``gray=False``), colour pair
    (2/3) of ``colour_n`` frames (none with ``colour_n=None``), random images of ``size``
    (w, h). ``times.txt`` and ``poses/SEQ.txt`` list ``n_listed`` frames (default
    ``n + 4``, like the excerpt whose pose files list more frames than have images; pass
    the image count for a full-download-like sequence); no pose file with ``poses=False``.
    """
    w, h = size
    seq_dir = root / "sequences" / seq
    n_listed = n_listed or n + 4
    write_calib(seq_dir / "calib.txt", {**{f"P{c}": projection(CENTRES[c]) for c in range(4)},
                                        "Tr": np.arange(12, dtype=float)})
    write_times(seq_dir / "times.txt", 0.1 * np.arange(n_listed))
    if poses:
        T = np.tile(np.eye(4), (n_listed, 1, 1))
        T[:, 2, 3] = np.arange(n_listed) * 1.0
        T[1:, :3, :3] = random_rotations(rng, n_listed - 1)
        write_poses(root / "poses" / f"{seq}.txt", T)
    cams = ([(0, n), (1, n)] if gray else []) + ([(2, colour_n), (3, colour_n)] if colour_n else [])
    for cam, count in cams:
        (seq_dir / f"image_{cam}").mkdir(parents=True, exist_ok=True)
        for i in range(count):
            shape = (h, w) if cam < 2 else (h, w, 3)
            cv2.imwrite(str(seq_dir / f"image_{cam}" / f"{i:06d}.png"), rng.integers(0, 256, shape, dtype=np.uint8))
    return root
