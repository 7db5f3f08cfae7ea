"""Where the course keeps its data, and the one scale knob (the scale knob: README, "The scale knob").

Nothing here hard-codes a user's folder: everything resolves from the repository's
``data/`` folder or from environment variables.

- ``DPCLITE_DATA``: the data folder (default: ``data/`` at the repository root).
- ``DPCLITE_KITTI``: the root of a full KITTI odometry download (the folder holding
  ``sequences/`` and ``poses/``); without it the course uses the excerpt or synthetic data.
- ``DPCLITE_SCALE``: ``small`` (default, runs in CI on 2 cores) or ``full`` (paper scale).
- ``DPCLITE_WORLD_SEED``: the seed of the synthetic worlds the course builds (default: the course's
  own, 2018); ``python -m dpclite course --world-seed N`` and ``paper --world-seed N`` set it.

And one rule for the folders the course writes whole (a synthetic dataset, a distorted copy):
:func:`may_build_in`.
"""

from __future__ import annotations

import os
from pathlib import Path

SCALES = ("small", "full")


def repo_root() -> Path:
    """The repository root (the package is installed editable, so it sits beside ``dpclite/``)."""
    return Path(__file__).resolve().parent.parent


def data_dir() -> Path:
    """The course's data folder (``$DPCLITE_DATA`` or ``<repo>/data``), created if missing."""
    env = os.environ.get("DPCLITE_DATA")
    path = Path(env).expanduser() if env else repo_root() / "data"
    path.mkdir(parents=True, exist_ok=True)
    return path


def kitti_excerpt_dir() -> Path | None:
    """The real KITTI excerpt (``data/kitti_excerpt``, linked in by ``.ci/run``), or None."""
    path = data_dir() / "kitti_excerpt"
    return path if (path / "sequences").is_dir() else None


def kitti_root() -> Path | None:
    """A full KITTI odometry download named by ``$DPCLITE_KITTI``, or None.

    Raises FileNotFoundError when the variable is set but does not point at a dataset root.
    """
    env = os.environ.get("DPCLITE_KITTI")
    if not env:
        return None
    path = Path(env).expanduser()
    if not (path / "sequences").is_dir():
        raise FileNotFoundError(
            f"DPCLITE_KITTI={env!r}: expected a KITTI odometry root containing 'sequences/' "
            f"(and 'poses/'), but {path / 'sequences'} is not a folder"
        )
    return path


def scale() -> str:
    """The budget knob: ``small`` (default) or ``full``, from ``$DPCLITE_SCALE``."""
    value = os.environ.get("DPCLITE_SCALE", "small").strip().lower()
    if value not in SCALES:
        raise ValueError(f"DPCLITE_SCALE must be one of {SCALES}, got {value!r}")
    return value


def _int_env(name: str, minimum: int, what: str) -> int | None:
    """``$name`` as an integer >= ``minimum``, or None when unset or empty; a one-line ValueError otherwise."""
    env = os.environ.get(name, "").strip()
    if not env:
        return None
    try:
        value = int(env)
    except ValueError:
        value = minimum - 1
    if value < minimum:
        raise ValueError(f"{name} must be {what}, got {env!r}")
    return value


def world_seed() -> int | None:
    """The synthetic worlds' seed from ``$DPCLITE_WORLD_SEED`` (an integer >= 0), or None (the default world)."""
    return _int_env("DPCLITE_WORLD_SEED", 0, "an integer >= 0")


def set_world_seed(seed: int | None) -> None:
    """Set ``$DPCLITE_WORLD_SEED`` for this process and what it starts (kernels, workers); None leaves it."""
    if seed is None:
        return
    if seed < 0:
        raise ValueError(f"--world-seed must be >= 0, got {seed}")
    os.environ["DPCLITE_WORLD_SEED"] = str(seed)


def is_full_scale() -> bool:
    """True when the paper-scale budget is selected."""
    return scale() == "full"


def workers(tasks: int | None = None) -> int:
    """Processes for work split by sequence (rendering, VO): ``$DPCLITE_WORKERS``, else the
    number of CPU cores (at most 8), and never more than ``tasks``."""
    n = _int_env("DPCLITE_WORKERS", 1, "a positive integer")
    if n is None:
        n = min(os.cpu_count() or 1, 8)
    return max(1, min(n, tasks)) if tasks is not None else n


def may_build_in(folder: Path, marker: str) -> bool:
    """Whether a builder may (re)write ``folder``: it is absent or empty, or it holds the builder's
    ``marker`` (written before its first file, so a half-built folder counts) or its
    ``manifest.json`` (written last). Any other non-empty folder is someone else's."""
    folder = Path(folder)
    if not folder.is_dir() or not any(folder.iterdir()):
        return True
    return (folder / marker).is_file() or (folder / "manifest.json").is_file()
