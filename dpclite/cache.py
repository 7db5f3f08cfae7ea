"""Content fingerprints: the one key every cache of the course is stored under.

A cache (a synthetic dataset, a distorted copy, a subsample, a VO run, and later the
network's resized images and models) is valid exactly when the *content* of what it was
made from is unchanged. Paths are not content: a dataset rebuilt in place (``simulate
--force``, ``distort --force``, ``subsample --force``) keeps its paths and changes its
files, and a copied dataset changes its paths and keeps its files. So every cache key
here is a SHA-1 of

- the bytes of every input file (an image, ``calib.txt``, a pose file), and
- the JSON of every parameter that changes the result (plus a version number that a
  module bumps when its output changes for the same inputs).

Hashing bytes costs about a second per GB; to keep repeated look-ups instant, each
file's digest is remembered under ``data/cache/digests.json``, keyed on the file's
path, size, modification time and inode: a file rewritten in place gets a new
modification time and is hashed again. A file modified in the last two seconds is
never remembered (file systems stamp times coarsely, so a quick second rewrite of the
same size could otherwise keep its stamp: git's "racy" case).
"""

from __future__ import annotations

import hashlib
import json
import os
import stat
import threading
import time
from pathlib import Path
from typing import Iterable

_MEMO: dict[str, str] | None = None
_MEMO_DIRTY = False
_LOCK = threading.Lock()
_MEMO_MAX = 200_000  # entries kept in digests.json (about 30 MB); older ones are dropped first


def _memo_path() -> Path:
    from dpclite.paths import data_dir

    return data_dir() / "cache" / "digests.json"


def _memo() -> dict[str, str]:
    global _MEMO
    if _MEMO is None:
        try:
            _MEMO = json.loads(_memo_path().read_text())
            if not isinstance(_MEMO, dict):
                _MEMO = {}
        except (OSError, ValueError):
            _MEMO = {}
    return _MEMO


RACY_NS = 2_000_000_000  # files younger than this are hashed every time


def _key_of(resolved: str, st: os.stat_result) -> str | None:
    if time.time_ns() - st.st_mtime_ns < RACY_NS:
        return None
    return f"{resolved}|{st.st_size}|{st.st_mtime_ns}|{st.st_ino}"


def file_digest(path: str | os.PathLike) -> str:
    """SHA-1 of a file's bytes (hex), remembered on its path, size, mtime and inode."""
    path = Path(path)
    return _digest(os.fspath(path), str(path.resolve()))


def _digest(path: str, resolved: str) -> str:
    """:func:`file_digest` of ``path`` whose resolved form is known: one ``stat`` for a remembered file."""
    global _MEMO_DIRTY
    try:
        st = os.stat(path)
    except OSError:
        st = None
    if st is None or not stat.S_ISREG(st.st_mode):
        raise FileNotFoundError(f"{path}: missing (cannot fingerprint it)")
    key = _key_of(resolved, st)
    if key is not None:
        with _LOCK:
            known = _memo().get(key)
        if known is not None:
            return known
    h = hashlib.sha1()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    digest = h.hexdigest()
    if key is not None:
        with _LOCK:
            _memo()[key] = digest
            _MEMO_DIRTY = True
    return digest


def save_memo() -> None:
    """Write the remembered digests to ``data/cache/digests.json`` (atomically)."""
    global _MEMO_DIRTY
    with _LOCK:
        if not _MEMO_DIRTY or _MEMO is None:
            return
        memo = _MEMO
        if len(memo) > _MEMO_MAX:
            memo = dict(list(memo.items())[-_MEMO_MAX:])
        path = _memo_path()
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(memo))
        tmp.replace(path)
        _MEMO_DIRTY = False


def _json(value) -> str:
    try:
        return json.dumps(value, sort_keys=True, default=_default)
    except TypeError as err:
        raise TypeError(f"fingerprint: cannot key a cache on {value!r}: {err}") from None


def _default(value):
    import numpy as np  # only when a caller passes numpy values

    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        raise TypeError("pass paths through files=, not as parameters")
    raise TypeError(f"{type(value).__name__} is not JSON")


def fingerprint(params=None, files: Iterable[str | os.PathLike] = (), root: str | os.PathLike | None = None) -> str:
    """The cache key of a result: SHA-1 (hex) of ``params`` (JSON) and the bytes of ``files``.

    ``files`` are hashed in the order given, each under its name relative to ``root``
    (when given) so that a copied dataset keeps its key; without ``root`` only the
    contents and their order count.
    """
    h = hashlib.sha1(_json(params).encode())
    base = None if root is None else str(Path(root).resolve())
    resolve = _folder_resolver()
    paths, names = [], []
    for f in files:
        p = os.fspath(f if isinstance(f, Path) else Path(f))  # Path's normal form, not rebuilt when given
        full = resolve(p)
        paths.append((p, full))
        names.append(_relative(full, base, f) if base is not None else "")
    for name, digest in zip(names, _digests(paths)):
        h.update(f"\0{name}\0{digest}".encode())
    save_memo()
    return h.hexdigest()


def _digests(paths: list[tuple[str, str]]) -> list[str]:
    """:func:`_digest` of each ``(path, resolved)``, in order. Many files are hashed on one
    thread per core (hashlib and file reads release the GIL): a freshly built dataset's thousands of
    images are read and hashed in a fraction of the time; the digests are the same."""
    threads = min(os.cpu_count() or 1, 8)
    if len(paths) < 64 or threads < 2:
        return [_digest(p, full) for p, full in paths]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(threads) as pool:
        return list(pool.map(lambda pair: _digest(*pair), paths, chunksize=32))


def _folder_resolver():
    """``str(Path(p).resolve())`` for many files, each folder resolved once: a dataset's thousands of
    images share a few folders, and resolving every path anew (a ``stat`` per path component) was most
    of the time of a cache look-up. Lives for one :func:`fingerprint` call, so nothing goes stale."""
    folders: dict[str, str] = {}

    def resolve(p: str) -> str:
        if os.path.islink(p):  # a linked file resolves to wherever it points
            return str(Path(p).resolve())
        head, tail = os.path.split(p)
        folder = folders.get(head)
        if folder is None:
            folder = folders[head] = str(Path(head or ".").resolve())
        return os.path.join(folder, tail)

    return resolve


def _relative(full: str, base: str, original) -> str:
    """``str(Path(full).relative_to(base))`` for resolved paths (a ValueError outside ``base``)."""
    if full == base:
        return "."
    prefix = base if base.endswith(os.sep) else base + os.sep
    if not full.startswith(prefix):
        raise ValueError(f"{original}: resolves to {full}, outside the dataset root {base}")
    return full[len(prefix):]


def dataset_files(root: str | os.PathLike, seq_ids: Iterable[str]) -> list[Path]:
    """Every file of the listed sequences of a KITTI-layout dataset (images, calib, times) and their pose files."""
    root = Path(root)
    out: list[Path] = []
    for seq_id in seq_ids:
        folder = root / "sequences" / seq_id
        if not folder.is_dir():
            raise FileNotFoundError(f"{folder}: missing sequence folder")
        found = []  # (path components below the folder, path): the order of sorted Paths, cheaper
        for dirpath, _, filenames in os.walk(folder):  # linked folders are listed, not entered (as rglob)
            below = tuple(Path(dirpath).relative_to(folder).parts)
            found.extend((below + (n,), os.path.join(dirpath, n)) for n in filenames
                         if os.path.isfile(os.path.join(dirpath, n)))
        out.extend(Path(full) for _, full in sorted(found))
        pose = root / "poses" / f"{seq_id}.txt"
        if pose.is_file():
            out.append(pose)
    return out
