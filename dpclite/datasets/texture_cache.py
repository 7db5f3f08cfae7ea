"""The textures of a world, kept on disk between processes (chapter 4).

:func:`dpclite.datasets.sim_render.make_textures` generates every material's texture from the
world's seed in 1-3 s. Every sequence renders in its own process (:mod:`dpclite.parallel`), so
without a cache a dataset of six drives, or the ablation's ten worlds of one seed, would generate
the same textures once per sequence. :func:`textures` generates them once per seed and variant,
writes them to ``data/cache/textures/`` (about 90 MB each), and reads them back in 0.1 s.

The file's name carries a key of what made it: the renderer's source and the numpy and OpenCV
versions (their filters make the pyramids). A file that cannot be read is generated again.
"""

from __future__ import annotations

import hashlib
import os
import zipfile
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from dpclite.datasets import sim_render
from dpclite.datasets.sim_render import Textures, make_textures

_SOURCES = (Path(sim_render.__file__).read_bytes(), np.__version__.encode(), cv2.__version__.encode())


def code_key() -> str:
    """12 hex digits of a SHA-1 of the renderer's source and the numpy and OpenCV versions."""
    h = hashlib.sha1()
    for part in _SOURCES:
        h.update(part)
        h.update(b"\0")
    return h.hexdigest()[:12]


def cache_path(seed: int, extra: bool) -> Path:
    """Where the textures of ``seed`` (and ``extra``, the hard facades) are kept."""
    from dpclite.paths import data_dir

    return data_dir() / "cache" / "textures" / f"{seed}-{int(extra)}-{code_key()}.npz"


def _write(path: Path, tex: Textures) -> None:
    arrays = {"texel": tex.texel, "shapes": tex.shapes}
    for kind, pyramids in (("gray", tex.gray), ("rgb", tex.rgb)):
        for m, levels in enumerate(pyramids):
            for level, img in enumerate(levels):
                arrays[f"{kind}_{m}_{level}"] = img
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        np.savez(f, **arrays)
    os.replace(tmp, path)  # atomic: a process that reads at the same time sees the whole file or none


def _read(path: Path) -> Textures:
    with np.load(path) as z:
        levels: dict[tuple[str, int], list] = {}
        for name in sorted(k for k in z.files if k.startswith(("gray_", "rgb_"))):
            kind, m, level = name.split("_")
            levels.setdefault((kind, int(m)), []).append((int(level), z[name]))
        n = len(z["texel"])
        pyramid = {key: [img for _, img in sorted(v, key=lambda lv: lv[0])] for key, v in levels.items()}
        return Textures([pyramid[("gray", m)] for m in range(n)], [pyramid[("rgb", m)] for m in range(n)],
                        z["texel"], z["shapes"])


@lru_cache(maxsize=4)
def textures(seed: int, extra: bool = False) -> Textures:
    """:func:`make_textures` ``(seed, extra)``, read from the disk cache when there, written to it when not."""
    path = cache_path(seed, extra)
    try:
        return _read(path)
    except (FileNotFoundError, KeyError, ValueError, OSError, zipfile.BadZipFile, EOFError):
        pass
    tex = make_textures(seed, extra)
    try:
        _write(path, tex)
    except OSError:  # a read-only data folder: the textures still work, uncached
        pass
    return tex
