"""Benchmark of the default experiment's data: build the kitti-preset synthetic dataset, a
radially distorted copy (``python -m dpclite distort``) and the S-VO over every sequence.

Each stage is timed once (wall clock, seconds) into a fresh folder, so nothing is read from
a cache; the VO writes its cache into that folder too. Rendering and the VO use one process
per core (``DPCLITE_WORKERS`` sets the number). Prints the machine and the disk it writes to
first: on a shared machine other jobs slow every number down. The goal is about 5 minutes for all three on the 2-core
course machine.

    python benchmarks/dataset_bench.py [--preset kitti] [--sequences N] [--frames N] [--scene-shadow X] [--out DIR] [--keep]
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from machine_info import cpu_times, disk_description, machine_description, steal_description

from dpclite import kitti
from dpclite.datasets.distortion import distort_dataset
from dpclite.evaluation import metrics
from dpclite.sim import load_manifest, synthetic_dataset
from dpclite.paths import workers
from dpclite.vo import run_vo_many


def vo_stage(root: Path, label: str) -> float:
    """Run the S-VO over every sequence of ``root`` (one process per core), print each drive's segment
    errors, and return the seconds it took."""
    t0 = time.perf_counter()
    seqs = [kitti.Sequence(root, sid) for sid in kitti.list_sequences(root)]
    errors = []
    for seq, res in zip(seqs, run_vo_many(seqs, camera="gray")):
        ev = metrics.evaluate_trajectory(res.poses, seq.poses)
        errors.append((ev["seg_trans_pct"], ev["seg_rot_millideg_per_m"]))
        print(f"  {label} {seq.seq_id}: {metrics.trajectory_distances(seq.poses)[-1]:6.0f} m, "
              f"segment errors {ev['seg_trans_pct']:.2f} % and {ev['seg_rot_millideg_per_m']:.1f} millideg/m", flush=True)
    t_vo = time.perf_counter() - t0
    mean_t, mean_r = (metrics.finite_mean(e) for e in zip(*errors))
    print(f"  {label} mean over the sequences: {mean_t:.2f} % and {mean_r:.1f} millideg/m")
    print(f"{label:13s}: {t_vo:7.1f} s ({workers(len(seqs))} processes)", flush=True)
    return t_vo


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="kitti", choices=("clean", "kitti"))
    parser.add_argument("--sequences", type=int, default=None, help="override the preset's number of sequences")
    parser.add_argument("--frames", type=int, default=None, help="override the preset's frames per sequence")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--scene-shadow", type=float, default=None,
                        help="add the scene's shadows (simulate --scene-shadow; in no preset)")
    parser.add_argument("--out", default=None, help="folder for the datasets (default: a temporary one)")
    parser.add_argument("--keep", action="store_true", help="keep the datasets")
    args = parser.parse_args()
    print(machine_description(), f"| OpenCV {cv2.__version__}, numpy {np.__version__} | {workers()} worker processes")
    over = {k: v for k, v in (("n_sequences", args.sequences), ("n_frames", args.frames), ("seed", args.seed),
                              ("scene_shadow", args.scene_shadow)) if v is not None}
    base = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="dpclite-dataset-bench-"))
    base.mkdir(parents=True, exist_ok=True)
    print(disk_description(base))
    os.environ["DPCLITE_DATA"] = str(base / "data")  # fresh caches: nothing is read from an earlier run
    start = cpu_times()
    try:
        t0 = time.perf_counter()
        root = synthetic_dataset("small", preset=args.preset, root=base / "sim", force=True, **over)
        t_build = time.perf_counter() - t0
        manifest = load_manifest(root)
        n_frames = sum(s["n_frames"] for s in manifest["sequences"].values())
        print(f"build  : {t_build:7.1f} s  ({len(manifest['sequences'])} sequences, {n_frames} stereo frames, "
              f"{n_frames / t_build:.1f} frames/s)", flush=True)
        t0 = time.perf_counter()
        distort_dataset(root, base / "sim-distorted", force=True)
        t_dist = time.perf_counter() - t0
        print(f"distort: {t_dist:7.1f} s", flush=True)
        t_vo = vo_stage(root, "vo") + vo_stage(base / "sim-distorted", "vo distorted")
        total = t_build + t_dist + t_vo
        print(f"total  : {total:7.1f} s ({total / 60:.1f} min; goal about 5 min): build {t_build:.0f} s, distort "
              f"{t_dist:.0f} s, S-VO over both {t_vo:.0f} s")
        print(machine_description())
        print(steal_description(start))
    finally:
        if not args.keep and not args.out:
            shutil.rmtree(base, ignore_errors=True)


if __name__ == "__main__":
    main()
