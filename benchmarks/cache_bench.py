"""Benchmark: a cache look-up over a whole dataset (``dpclite.cache.dataset_files`` and ``fingerprint``).

Every cached result of the course (a VO run, the resized frames, a trained model) is found by the
SHA-1 of the files it was made from, and each file's digest is remembered on its path and stamp
(``data/cache/digests.json``), so a warm look-up hashes nothing: it lists the files, stats them and
resolves their paths. A model's key covers its training and validation sequences, about 13 000 files
on the default ``kitti``-preset world, and ``paper`` looks up twelve models. Prints the files per
second of a cold look-up (every file hashed) and the median of warm ones, and the machine.

    python benchmarks/cache_bench.py [--data ROOT] [--sequences 00 01 ...] [--repeats 5]

Without ``--data`` it times a generated dataset of 2 x 400 small files per sequence in a temporary
folder (the layout of a KITTI sequence: ``image_0``, ``image_1``, ``calib.txt``, ``times.txt``).
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from machine_info import disk_description, machine_description

from dpclite import cache


def generated_dataset(base: Path, n_sequences: int = 3, n_frames: int = 400) -> tuple[Path, list[str]]:
    root = base / "dataset"
    ids = [f"{k:02d}" for k in range(n_sequences)]
    for s in ids:
        seq = root / "sequences" / s
        for cam in ("image_0", "image_1"):
            (seq / cam).mkdir(parents=True)
            for i in range(n_frames):
                (seq / cam / f"{i:06d}.png").write_bytes(os.urandom(2048))
        (seq / "calib.txt").write_text("P0: 1 0 0 0 0 1 0 0 0 0 1 0\n")
        (seq / "times.txt").write_text("".join(f"{0.1 * i:.6e}\n" for i in range(n_frames)))
    (root / "poses").mkdir()
    for s in ids:
        (root / "poses" / f"{s}.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n" * n_frames)
    return root, ids


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=None, help="a KITTI-layout dataset (default: a generated one)")
    parser.add_argument("--sequences", nargs="+", default=None, help="sequences of --data (default: all)")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(machine_description())
    with tempfile.TemporaryDirectory(prefix="dpclite-cache-bench-") as tmp:
        os.environ["DPCLITE_DATA"] = str(Path(tmp) / "data")  # an empty digest memo: the first look-up is cold
        if args.data is None:
            root, ids = generated_dataset(Path(tmp))
            time.sleep(2.1)  # older than the memo's racy window, so the digests are remembered
        else:
            from dpclite.datasets.kitti import list_sequences

            root, ids = args.data, args.sequences or list_sequences(args.data)
        print(disk_description(root))

        def look_up() -> tuple[float, int]:
            t0 = time.perf_counter()
            files = cache.dataset_files(root, ids)
            cache.fingerprint({"kind": "bench"}, files=files, root=root)
            return time.perf_counter() - t0, len(files)

        cold, n = look_up()
        warm = [look_up()[0] for _ in range(args.repeats)]
    med = statistics.median(warm)
    print(f"{n} files of {len(ids)} sequence(s): cold {cold:.2f} s ({n / cold:.0f} files/s, every file hashed), "
          f"warm median {med:.3f} s of {args.repeats} ({n / med:.0f} files/s)")


if __name__ == "__main__":
    main()
