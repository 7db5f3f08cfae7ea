"""The network's input frames: every image of a sequence resized once and cached on its content.

DPC-Net sees small images (120 x 400 in the paper, smaller in the CPU default). Decoding
full-size PNGs every epoch would dominate training, so each sequence's frames are resized
once (``cv2.INTER_AREA``) into one ``uint8`` array and stored under
``data/cache/resized/``, keyed on the bytes of the source PNGs and the size
(:mod:`dpclite.cache`): a dataset rebuilt in place gets new frames, a copied one keeps them.

A ``subsample`` output already holds such a cache (its ``resized/`` folder, written with
its ``--size``); when its size and cameras match, it is used as is.

Camera pairs: ``"gray"`` is cameras 0/1 (one channel each), ``"colour"`` cameras 2/3 (RGB).
The array has shape ``[M, 2, H, W, C]`` (frame, left/right, height, width, channel).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from dpclite.cache import fingerprint
from dpclite.cli import parse_pair

CAMERA_PAIRS = {"gray": (0, 1), "colour": (2, 3)}
RESIZED_VERSION = 1


def parse_hw(text: str) -> tuple[int, int]:
    """``"48x160"`` (H x W, as the paper writes 120 x 400) -> ``(48, 160)``; at least 8 pixels each."""
    return parse_pair(text, "HxW (height x width)", "120x400", minimum=8, flag="--size")


def _from_subsample(root: Path, seq_id: str, cams: tuple[int, int], hw: tuple[int, int]) -> np.ndarray | None:
    manifest_path = root / "manifest.json"
    if not manifest_path.is_file():
        return None
    from dpclite.datasets.subsample import load_resized_cache, read_manifest

    try:
        manifest = read_manifest(root)
    except ValueError:
        return None
    w, h = manifest.get("size", [0, 0])
    if (h, w) != tuple(hw) or list(cams) != list(manifest["cache"]["cameras"]):
        return None
    left, right = (np.asarray(load_resized_cache(root, seq_id, c, mmap=False)) for c in cams)
    out = np.stack([left, right], axis=1)
    return out[..., None] if out.ndim == 4 else out


def resized_frames(seq, camera: str = "colour", size: tuple[int, int] = (120, 400), progress: bool = False) -> np.ndarray:
    """All frames of ``seq`` (a :class:`dpclite.kitti.Sequence`) of the ``camera`` pair, resized to
    ``size = (H, W)``: uint8 ``[M, 2, H, W, C]`` (C = 3 RGB for colour, 1 for gray).

    M is the number of frames with images of both cameras. Cached (see the module docstring).
    """
    import cv2

    if camera not in CAMERA_PAIRS:
        raise ValueError(f"camera must be one of {sorted(CAMERA_PAIRS)}, got {camera!r}")
    cams = CAMERA_PAIRS[camera]
    h, w = size
    cached = _from_subsample(Path(seq.root), seq.seq_id, cams, size)
    if cached is not None:
        return cached
    m = min(seq.frames_available(c) for c in cams)
    if m == 0:
        raise FileNotFoundError(f"{seq.path}: no {camera} images (cameras {cams[0]}/{cams[1]})")
    files = [seq.image_path(i, c) for i in range(m) for c in cams]
    key = fingerprint({"kind": "resized", "size": [h, w], "camera": camera, "version": RESIZED_VERSION}, files=files)
    from dpclite.paths import data_dir

    path = data_dir() / "cache" / "resized" / f"{seq.seq_id}_{camera}_{h}x{w}_{key[:16]}.npy"
    if path.is_file():
        return np.load(path)
    channels = 3 if camera == "colour" else 1
    out = np.empty((m, 2, h, w, channels), dtype=np.uint8)
    for i in range(m):
        for k, c in enumerate(cams):
            img = seq.image(i, c)  # RGB for the colour cameras, one channel for the gray ones
            small = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
            out[i, k] = small.reshape(h, w, channels)
        if progress and (i % 100 == 0 or i == m - 1):
            print(f"resizing {seq.seq_id} {camera}: frame {i + 1}/{m}", file=sys.stderr, flush=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npy")
    np.save(tmp, out)
    tmp.replace(path)
    return out
