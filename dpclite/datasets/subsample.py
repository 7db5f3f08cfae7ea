"""``python -m dpclite subsample``: a "subsampled KITTI" a laptop can train on (chapter 3).

The paper trains DPC-Net on RGB stereo images resized to 400 x 120 (its section
"Training") while the stereo VO reads full-resolution grayscale frames. This writes, from
a KITTI odometry root, a subset in the same official layout that every reader of the
course opens like any dataset::

    OUT/sequences/NN/{calib.txt, times.txt, image_0..3/NNNNNN.png}   chosen frames, renumbered
    OUT/poses/NN.txt                                                 sliced ground truth
    OUT/resized/NN/image_2.npy, image_3.npy                          uint8 [N, H, W, 3] (RGB)
    OUT/manifest.json                                                source, ranges, size, counts

Full-resolution PNGs are hard-linked (or copied), never re-encoded. Frames are renumbered
from 000000 and ``times.txt``/``poses/NN.txt`` are sliced to the range so the subset is
self-consistent: when the range does not start at frame 0, poses are re-expressed
relative to its first frame (``T'_0k = T_0a^-1 T_0(a+k)``, line 0 the identity, as KITTI's
``T_0i`` convention wants) and times shifted to start at 0; the manifest keeps the offsets.
With ``--gray`` the cache holds the grayscale pair (cameras 0/1) as uint8 ``[N, H, W]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import sys
import time
from pathlib import Path
from typing import Mapping, TextIO

import numpy as np

from dpclite.cli import parse_frames as parse_frames_text
from dpclite.cli import parse_pair
from dpclite.geometry.trajectory import resolve_frames
from dpclite.datasets.kitti import (COLOUR_CAMERAS, GRAY_CAMERAS, KittiFormatError, KittiFrameError, KittiMissingError, Sequence,
                           list_sequences, normalise_seq_id, write_poses, write_times)

FORMAT = "dpclite-subsampled-kitti"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"
CACHE_FOLDER = "resized"
DEFAULT_SIZE = (400, 120)  # (width, height), the paper's input size
_OWNED = ("sequences", "poses", CACHE_FOLDER, MANIFEST)  # what --force may remove from OUT

Range = tuple[int, int | None]


# --------------------------------------------------------------------------- parsing

def parse_size(text: str) -> tuple[int, int]:
    """``"400x120"`` -> ``(400, 120)`` (width, height), both positive."""
    return parse_pair(text, "WIDTHxHEIGHT", "400x120")


def parse_range(text: str) -> Range:
    """``"a:b"`` -> ``(a, b)``: frames a .. b-1 with Python slice semantics (``dpclite.cli.parse_frames``)."""
    return parse_frames_text(text)


def parse_frames(specs: list[str] | None) -> Range | dict[str, Range] | None:
    """``["0:100"]`` -> one range for every sequence; ``["06=0:100", "01=5:50"]`` -> per sequence."""
    if not specs:
        return None
    if len(specs) == 1 and "=" not in specs[0]:
        return parse_range(specs[0])
    out: dict[str, Range] = {}
    for spec in specs:
        seq, sep, rng = spec.partition("=")
        if not sep:
            raise ValueError(f"with several --frames give each as NN=A:B, got {spec!r}")
        out[normalise_seq_id(seq)] = parse_range(rng)
    return out


# --------------------------------------------------------------------------- progress

class ProgressBar:
    """A plain textual progress bar on a stream (stderr by default), redrawn in place.

    Shows done/total, the elapsed time and an estimate of the time left (from the mean rate
    so far); redrawn when the bar grows or at least every ``interval`` seconds, so a long
    sequence of a full download keeps its estimate fresh without flooding a log file.
    """

    def __init__(self, total: int, label: str, stream: TextIO | None = None, width: int = 30,
                 interval: float = 1.0):
        self.total, self.label, self.width, self.interval = max(int(total), 1), label, width, interval
        self.stream = stream if stream is not None else sys.stderr
        self.done, self._shown, self._start = 0, -1, time.perf_counter()
        self._last_draw = -math.inf
        self._draw()

    def update(self, n: int = 1) -> None:
        self.done = min(self.done + n, self.total)
        self._draw()

    def _draw(self) -> None:
        now = time.perf_counter()
        filled = self.width * self.done // self.total
        if filled == self._shown and self.done < self.total and now - self._last_draw < self.interval:
            return
        self._shown, self._last_draw = filled, now
        bar = "#" * filled + "-" * (self.width - filled)
        elapsed = now - self._start
        left = f", ~{elapsed * (self.total - self.done) / self.done:.0f} s left" if 0 < self.done < self.total else ""
        self.stream.write(f"\r{self.label} [{bar}] {self.done}/{self.total} {elapsed:5.1f} s{left}   ")
        self.stream.flush()

    def close(self) -> None:
        self.done = self.total
        self._shown = -1
        self._draw()
        self.stream.write("\n")
        self.stream.flush()


# --------------------------------------------------------------------------- manifest

def read_manifest(root: str | os.PathLike) -> dict:
    """The manifest of a complete subsample output; raises naming the file when it is not one."""
    path = Path(root) / MANIFEST
    if not path.is_file():
        raise KittiMissingError(f"{path}: missing (not the output of python -m dpclite subsample)")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise KittiFormatError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise KittiFormatError(f"{path}: not a {FORMAT} manifest")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise KittiFormatError(f"{path}: format_version {manifest.get('format_version')!r}, this code reads "
                               f"{FORMAT_VERSION}; rebuild it with python -m dpclite subsample --force")
    if not manifest.get("complete"):
        raise KittiFormatError(f"{path}: the subsample was interrupted; run the same command again")
    return manifest


def load_resized_cache(root: str | os.PathLike, seq_id: int | str, camera: int | None = None,
                       mmap: bool = True) -> np.ndarray:
    """The resized frames of one camera of a subsample output: uint8 ``[N, H, W, 3]`` (RGB) or ``[N, H, W]``.

    ``camera`` defaults to the left camera of the cached pair (2, or 0 with ``--gray``).
    Frame k of the array is frame k of ``OUT/sequences/NN`` (renumbered). With ``mmap`` the
    array is memory-mapped read-only, so a full sequence costs no RAM until read.
    """
    root = Path(root)
    manifest = read_manifest(root)
    seq = normalise_seq_id(seq_id)
    if seq not in manifest["sequences"]:
        raise KittiMissingError(f"{root / MANIFEST}: no sequence {seq} (it holds {', '.join(manifest['sequences'])})")
    cameras = manifest["cache"]["cameras"]
    camera = cameras[0] if camera is None else camera
    entry = manifest["sequences"][seq]["cache"].get(f"image_{camera}")
    if entry is None:
        raise KittiMissingError(f"{root / MANIFEST}: sequence {seq} has no resized cache for camera {camera} "
                                f"(cached: {', '.join(manifest['sequences'][seq]['cache']) or 'none'})")
    path = root / entry["file"]
    if not path.is_file():
        raise KittiMissingError(f"{path}: missing resized cache file listed in the manifest")
    array = np.load(path, mmap_mode="r" if mmap else None)
    if list(array.shape) != entry["shape"] or array.dtype != np.uint8:
        raise KittiFormatError(f"{path}: shape {array.shape} {array.dtype}, the manifest says {entry['shape']} uint8")
    return array


# --------------------------------------------------------------------------- the builder

def _resolve_ranges(root: Path, sequences, frames) -> dict[str, tuple[int, int]]:
    seq_ids = list(dict.fromkeys(normalise_seq_id(s) for s in (sequences or list_sequences(root))))
    if not seq_ids:
        raise KittiMissingError(f"{root / 'sequences'}: no sequences")
    if isinstance(frames, Mapping):
        frames = {normalise_seq_id(k): v for k, v in frames.items()}
        extra = sorted(set(frames) - set(seq_ids))
        if extra:
            raise ValueError(f"frame ranges given for sequences not selected: {', '.join(extra)}")
    ranges = {}
    for seq_id in seq_ids:
        seq = Sequence(root, seq_id)  # raises for an unknown sequence, naming those present
        rng = frames.get(seq_id) if isinstance(frames, Mapping) else frames
        try:
            a, b = resolve_frames(rng, seq.n_frames, f"{seq.path} (frames 000000-{seq.n_frames - 1:06d})")
        except ValueError as err:
            raise KittiFrameError(f"sequence {seq_id}: {err}") from None
        ranges[seq_id] = (int(a), int(b))
    return ranges


def _link_or_copy(src: Path, dst: Path, link: bool, methods: set) -> None:
    if link:
        try:
            os.link(src, dst)
            methods.add("hardlink")
            return
        except OSError:  # another file system, or links not permitted: copy instead
            pass
    shutil.copyfile(src, dst)
    methods.add("copy")


def _without_fingerprint(request) -> dict | None:
    return None if not isinstance(request, dict) else {k: v for k, v in request.items() if k != "source_fingerprint"}


def _source_fingerprint(root: Path, ranges: dict[str, tuple[int, int]]) -> str:
    """Content fingerprint (``dpclite.cache``) of the source files a subsample reads: calib, times,
    poses and the images of the selected frames. A source rebuilt in place is noticed."""
    from dpclite.cache import fingerprint

    files = []
    for s, (a, b) in ranges.items():
        seq = Sequence(root, s)
        files += [seq.path / "calib.txt", seq.path / "times.txt"]
        pose = root / "poses" / f"{s}.txt"
        files += [pose] if pose.is_file() else []
        files += [seq.image_path(i, cam) for cam in seq.cameras for i in range(a, min(b, seq.frames_available(cam)))]
    return fingerprint({"kind": "subsample-source"}, files=files, root=root)


def _prepare_out(out: Path, root: Path, request: dict, force: bool) -> bool:
    """Check what is at OUT; return True when it already holds exactly this subsample."""
    if out.resolve() == root.resolve() or out.resolve() in root.resolve().parents:
        raise ValueError(f"--out {out} would contain the source dataset {root}; choose another folder")
    if not out.exists():
        return False
    if not out.is_dir():
        raise FileExistsError(f"{out}: exists and is not a folder")
    manifest_path = out / MANIFEST
    if not manifest_path.is_file():
        if any(out.iterdir()):
            raise FileExistsError(f"{out}: not empty and not a subsample output (no {MANIFEST}); "
                                  f"refusing to write into it, even with --force")
        return False
    try:
        old = json.loads(manifest_path.read_text())
    except json.JSONDecodeError:
        old = {}
    same = old.get("request") == request
    stale = not same and _without_fingerprint(old.get("request")) == _without_fingerprint(request)
    if stale:  # the same subsample of a source whose files changed since: ours to rebuild
        force = True
    if same and old.get("complete") and all((out / e["file"]).is_file() for s in old["sequences"].values()
                                            for e in s["cache"].values()):
        return True
    if not same and not force:
        raise FileExistsError(f"{out}: holds a different subsample (see {manifest_path}); "
                              f"use --force to replace it, or choose another --out")
    for name in _OWNED:  # same request but interrupted, or --force: rebuild from scratch
        target = out / name
        if target.is_dir():
            shutil.rmtree(target)
        elif target.exists():
            target.unlink()
    return False


def subsample(kitti_root: str | os.PathLike, out: str | os.PathLike, sequences=None,
              frames: Range | Mapping[str, Range] | None = None, size: tuple[int, int] = DEFAULT_SIZE,
              gray: bool = False, link: bool = True, force: bool = False, progress: bool = False,
              stream: TextIO | None = None) -> Path:
    """Write a subsampled KITTI under ``out`` and return ``out`` (see the module docstring).

    ``sequences``: ids (default: all under ``kitti_root``); ``frames``: ``(a, b)`` for every
    sequence or ``{seq: (a, b)}``, frames a..b-1 of the images present (default: all);
    ``size``: (width, height) of the cache; ``gray``: cache cameras 0/1 instead of the RGB
    pair 2/3; ``link``: hard-link the PNGs (falls back to copying), else copy. Running it
    again with the same arguments is a no-op; a different existing output is replaced only
    with ``force``.
    """
    root, out = Path(kitti_root), Path(out)
    width, height = parse_size(f"{size[0]}x{size[1]}")
    ranges = _resolve_ranges(root, sequences, frames)
    cache_cams = GRAY_CAMERAS if gray else COLOUR_CAMERAS
    request = {"format": FORMAT, "format_version": FORMAT_VERSION, "source_root": str(root.resolve()),
               "sequences": {s: list(r) for s, r in ranges.items()}, "size": [width, height],
               "cache_mode": "gray" if gray else "rgb",
               "source_fingerprint": _source_fingerprint(root, ranges)}
    if _prepare_out(out, root, request, force):
        if progress:
            print(f"{out}: already holds this subsample; nothing to do", file=stream or sys.stderr)
        return out

    seqs = {s: Sequence(root, s) for s in ranges}
    for s, (a, b) in ranges.items():  # fail before writing anything
        for cam in cache_cams:
            n = seqs[s].frames_available(cam)
            if n <= a:
                kind = "grayscale" if gray else "colour"
                have = f"frames 000000-{n - 1:06d}" if n else "no images"
                raise KittiFrameError(f"sequence {s}: the {kind} camera {cam} ({seqs[s].path / f'image_{cam}'}) has "
                                      f"{have}, none in the range {a}:{b}" + ("" if gray else "; use --gray or another range"))

    out.mkdir(parents=True, exist_ok=True)
    manifest = {**request, "created_by": "python -m dpclite subsample", "request": request, "complete": False}
    _write_manifest(out, manifest)
    methods: set = set()
    entries = {}
    for index, (s, (a, b)) in enumerate(ranges.items(), start=1):
        seq = seqs[s]
        dst = out / "sequences" / s
        dst.mkdir(parents=True)
        shutil.copyfile(seq.path / "calib.txt", dst / "calib.txt")
        t = seq.times[a:b]
        write_times(dst / "times.txt", t - t[0] if a > 0 else t)
        T_0a = np.eye(4)
        if seq.poses is not None:
            T_0a = seq.poses[a]
            poses = seq.poses[a:b]
            write_poses(out / "poses" / f"{s}.txt", np.linalg.inv(T_0a) @ poses if a > 0 else poses)
        counts = {cam: max(0, min(b, seq.frames_available(cam)) - a) for cam in seq.cameras}
        for cam, n in counts.items():
            if n:
                (dst / f"image_{cam}").mkdir()
        caches = {}
        for cam in cache_cams:
            shape = (counts[cam], height, width) + (() if gray else (3,))
            rel = f"{CACHE_FOLDER}/{s}/image_{cam}.npy"
            (out / rel).parent.mkdir(parents=True, exist_ok=True)
            caches[cam] = (rel, np.lib.format.open_memmap(out / rel, mode="w+", dtype=np.uint8, shape=shape))
        bar = ProgressBar(b - a, f"sequence {s} ({index}/{len(ranges)})", stream) if progress else None
        for k in range(b - a):
            for cam, n in counts.items():
                if k < n:
                    _link_or_copy(seq.image_path(a + k, cam), dst / f"image_{cam}" / f"{k:06d}.png", link, methods)
            for cam, (_, array) in caches.items():
                if k < len(array):
                    array[k] = _resize(seq.image(a + k, cam, gray=gray), width, height)
            if bar:
                bar.update()
        if bar:
            bar.close()
        cache_entries = {}
        for cam, (rel, array) in caches.items():
            array.flush()
            cache_entries[f"image_{cam}"] = {"file": rel, "shape": list(array.shape)}
            del array
        caches.clear()
        entries[s] = {
            "source_frames": [a, b],
            "n_frames": b - a,
            "frames_per_camera": {f"image_{cam}": n for cam, n in counts.items()},
            "source_image_size": list(seq.image_size),
            "poses": seq.poses is not None,
            "poses_rebased": bool(a > 0 and seq.poses is not None),
            "T_0a": T_0a.ravel().tolist(),
            "time_offset_s": float(seq.times[a]) if a > 0 else 0.0,
            "cache": cache_entries,
        }
    manifest.update({
        "complete": True,
        "sequences": entries,
        "cache": {"folder": CACHE_FOLDER, "mode": request["cache_mode"], "cameras": list(cache_cams),
                  "dtype": "uint8", "layout": "[N, H, W]" if gray else "[N, H, W, 3] RGB",
                  "interpolation": "cv2.INTER_AREA"},
        "files": "+".join(sorted(methods)) or "none",
        "renumbering": ("'source_frames' [a, b] are source frames a..b-1, renumbered from 000000; times.txt and poses/NN.txt sliced to the range so the "
                        "subset is self-consistent; when the range starts after frame 0 the poses are re-expressed "
                        "relative to its first frame (T'_0k = T_0a^-1 T_0(a+k), T_0a kept as 'T_0a', row-major "
                        "4x4) and times shifted by 'time_offset_s'"),
    })
    _write_manifest(out, manifest)
    return out


def _write_manifest(out: Path, manifest: dict) -> None:
    """JSON with indent 2, but lists of numbers kept on one line."""
    text = json.dumps(manifest, indent=2)
    text = re.sub(r"\[\s+([-+.\deE,\s]*?)\s+\]", lambda m: "[" + ", ".join(v.strip() for v in m.group(1).split(",")) + "]", text)
    (out / MANIFEST).write_text(text + "\n")


def _resize(image: np.ndarray, width: int, height: int) -> np.ndarray:
    import cv2

    return cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)


# --------------------------------------------------------------------------- CLI

def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = ("example: python -m dpclite subsample --kitti $DPCLITE_KITTI --out data/kitti_small "
                     "--sequences 00 02 05 --frames 0:500 --size 400x120")
    parser.add_argument("--kitti", type=Path, default=None, metavar="ROOT",
                        help="KITTI odometry root holding sequences/ and poses/ (default: $DPCLITE_KITTI)")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder (created; same layout)")
    parser.add_argument("--sequences", nargs="+", metavar="NN", default=None,
                        help="sequences to take, e.g. 00 02 05 (default: all under --kitti)")
    parser.add_argument("--frames", nargs="+", metavar="RANGE", default=None,
                        help="A:B for frames A..B-1 of every sequence (A: or :B allowed), or NN=A:B per sequence "
                             "(default: every frame with images)")
    parser.add_argument("--size", default="400x120", metavar="WxH",
                        help="size of the resized-image cache (default: 400x120, the paper's)")
    parser.add_argument("--gray", action="store_true",
                        help="cache the grayscale pair (cameras 0/1) instead of the RGB pair (2/3)")
    parser.add_argument("--copy", action="store_true", help="copy the PNGs instead of hard-linking them")
    parser.add_argument("--force", action="store_true", help="replace an existing, different subsample in --out")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def main(args: argparse.Namespace) -> int:
    from dpclite.paths import kitti_root

    # bad input raises (KittiFormatError is a ValueError, missing files an OSError): one line, exit 2
    root = args.kitti or kitti_root()
    if root is None:
        raise ValueError("no dataset: give --kitti ROOT or set DPCLITE_KITTI=/path/to/dataset")
    out = subsample(root, args.out, sequences=args.sequences, frames=parse_frames(args.frames),
                    size=parse_size(args.size), gray=args.gray, link=not args.copy, force=args.force,
                    progress=not args.quiet)
    manifest = read_manifest(out)
    print(f"{out}: subsampled KITTI from {manifest['source_root']} (files: {manifest['files']})")
    for s, e in manifest["sequences"].items():
        a, b = e["source_frames"]
        cams = ", ".join(f"{k} {n}" for k, n in e["frames_per_camera"].items())
        cache = ", ".join(f"{k} {v['shape']}" for k, v in e["cache"].items())
        print(f"  {s}: source frames {a}-{b - 1} -> {e['n_frames']} frames ({cams}); cache {cache}")
    return 0
