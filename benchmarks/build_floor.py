"""What bounds the default dataset's build: the CPU time each stereo frame costs, stage by stage.

Issue 25 asks that building the default data (six `kitti`-preset drives, their distorted copy, the
S-VO over both) stays within 5 minutes on an idle 2-core machine. ``dataset_bench.py`` times the
build itself; this script measures why it takes what it takes. It renders each drive (by default
every one, in full: about ten minutes; ``--drives`` and ``--frames`` take fewer) in memory, one drive
at a time (one process, one thread), writes it as the dataset does, distorts it
(:mod:`dpclite.datasets.distortion`) and runs the S-VO over both copies, timing each stage and the
S-VO's parts (KLT tracking, detection, RANSAC, the Gauss-Newton refinement, the covariance). Then it
prints the floor: the frames of the whole default dataset times the mean cost of a frame timed,
spread over the worker processes, against the 300-second goal. The drives differ (over every frame,
56-73 ms a stereo frame), so one drive alone is a poor floor. The floor leaves out process start-up,
the last drive of a stage running alone and what processes side by side cost each other (shared
caches and memory), so a build takes longer than it.

    python benchmarks/build_floor.py [--frames N] [--drives 0 1 ...] [--seed N]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")  # as each worker process of the build runs

import cv2
import numpy as np

from machine_info import cpu_times, machine_description, steal_description

from dpclite import kitti
from dpclite.datasets import distortion, sim
from dpclite.odometry import stereo_features, vo
from dpclite.odometry.stereo_camera import StereoCamera
from dpclite.paths import workers

GOAL_S = 300.0
VO_PARTS = {  # module, function, label: the S-VO's parts (nested calls are inside their callers)
    "klt": (stereo_features, "_klt", "KLT (4 calls a frame)"),
    "detect": (stereo_features, "detect", "keypoint detection"),
    "ransac": (vo, "ransac", "3-point RANSAC"),
    "gauss_newton": (vo, "gauss_newton", "Gauss-Newton refinement"),
    "motion_covariance": (vo, "motion_covariance", "covariance"),
}


def timed(fn, totals: dict, key: str):
    """``fn`` wrapped so that its wall time adds up in ``totals[key]``."""
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            totals[key] = totals.get(key, 0.0) + time.perf_counter() - t0
    return wrapper


def run_vo(cam: StereoCamera, pairs: list) -> tuple[float, dict]:
    """Seconds per frame of the S-VO over ``pairs``, and of each of its parts (:data:`VO_PARTS`)."""
    parts: dict = {}
    originals = {key: getattr(mod, name) for key, (mod, name, _) in VO_PARTS.items()}
    try:
        for key, (mod, name, _) in VO_PARTS.items():
            setattr(mod, name, timed(originals[key], parts, key))
        estimator = vo.StereoVO(cam, vo.VOParams())
        t0 = time.perf_counter()
        for left, right in pairs:
            estimator.step(left, right)
        total = time.perf_counter() - t0
    finally:
        for key, (mod, name, _) in VO_PARTS.items():
            setattr(mod, name, originals[key])
    return total / len(pairs), {k: v / len(pairs) for k, v in parts.items()}


STAGES = ("render", "write", "distort", "vo", "vo_distorted")
LABELS = {"render": "render", "write": "PNG writing", "distort": "distortion", "vo": "S-VO",
          "vo_distorted": "S-VO, distorted"}


def drive_cost(params, drive: int, world, frames: int | None) -> tuple[int, dict, dict]:
    """``(frames timed, seconds per stereo frame by stage, by S-VO part)`` of one drive, one process."""
    n = len(world.drive.poses) if frames is None else min(frames, len(world.drive.poses))
    list(sim.iter_frames(params, drive, world, stop=2))  # textures and caches warm
    cost = {}
    t0 = time.perf_counter()
    images = [im for _, im in sim.iter_frames(params, drive, world, stop=n)]
    cost["render"] = (time.perf_counter() - t0) / n
    with tempfile.TemporaryDirectory(prefix="dpclite-build-floor-") as tmp:
        t0 = time.perf_counter()
        for i, pair in enumerate(images):
            for k, img in pair.items():
                kitti.write_png(Path(tmp) / f"{k}_{i:06d}.png", img, params.png_compression)
        cost["write"] = (time.perf_counter() - t0) / n
    P_nominal, (W, H) = sim.render_setup(params)[3:]
    P_written = sim.written_projections(P_nominal, params)
    model = distortion.for_camera(P_written[0][:, :3], (W, H))
    t0 = time.perf_counter()
    distorted = [{k: model.apply(img) for k, img in pair.items()} for pair in images]
    cost["distort"] = (time.perf_counter() - t0) / n
    cam = StereoCamera.from_projections(P_written[0], P_written[1])
    cost["vo"], parts = run_vo(cam, [(f[0], f[1]) for f in images])
    cost["vo_distorted"], _ = run_vo(cam, [(f[0], f[1]) for f in distorted])
    return n, cost, parts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=None, help="the first N frames of each drive (default: all)")
    parser.add_argument("--drives", type=int, nargs="+", default=None,
                        help="which drives of the default dataset (default: every one; drives differ by a third in cost)")
    parser.add_argument("--seed", type=int, default=None, help="world seed (default: the preset's)")
    args = parser.parse_args()
    if args.frames is not None and args.frames < 10:
        parser.error(f"--frames must be at least 10, got {args.frames}")
    cv2.setNumThreads(1)
    start = cpu_times()
    print(machine_description(), f"| OpenCV {cv2.__version__}, numpy {np.__version__} | one thread")
    params = sim.scale_params("small", preset="kitti")
    if args.seed is not None:
        params = dataclasses.replace(params, seed=args.seed)
    drives = args.drives if args.drives is not None else list(range(params.n_sequences))
    bad = [d for d in drives if not 0 <= d < params.n_sequences]
    if bad:
        parser.error(f"--drives: the default dataset has drives 0-{params.n_sequences - 1}, got {bad}")

    worlds = [sim.build_world(params, i) for i in range(params.n_sequences)]
    ms = 1e3
    timed_frames, sums, part_sums = 0, dict.fromkeys(STAGES, 0.0), {}
    print(f"\nms per stereo frame (one process), by drive{'' if args.frames is None else f' (first {args.frames} frames)'}:")
    print("  drive  frames " + "".join(f"{LABELS[k]:>17s}" for k in STAGES) + "      all", flush=True)
    for drive in drives:
        n, cost, parts = drive_cost(params, drive, worlds[drive], args.frames)
        timed_frames += n
        for k in STAGES:
            sums[k] += n * cost[k]
        for k, v in parts.items():
            part_sums[k] = part_sums.get(k, 0.0) + n * v
        print(f"  {drive:5d}  {n:6d} " + "".join(f"{cost[k] * ms:17.1f}" for k in STAGES)
              + f"{sum(cost.values()) * ms:9.1f}", flush=True)
    mean = {k: v / timed_frames for k, v in sums.items()}
    print(f"\nmean over the {timed_frames} frames timed:")
    for k in STAGES:
        print(f"  {LABELS[k]:18s}{mean[k] * ms:6.1f}")
        if k == "vo":
            for key, (_, _, label) in VO_PARTS.items():
                print(f"    {label:26s}{part_sums.get(key, 0.0) / timed_frames * ms:6.1f}")
    per_frame = sum(mean.values())
    print(f"  all               {per_frame * ms:6.1f}")

    total_frames = sum(len(w.drive.poses) for w in worlds)
    n_workers = workers(params.n_sequences)
    floor = total_frames * per_frame / n_workers
    budget = GOAL_S * n_workers / total_frames
    print(f"\nthe default dataset: {params.n_sequences} drives, {total_frames} stereo frames, {n_workers} processes")
    print(f"  floor: {total_frames} x {per_frame * ms:.1f} ms / {n_workers} = {floor:.0f} s "
          f"(goal {GOAL_S:.0f} s: at most {budget * ms:.1f} ms a frame)")
    print(machine_description())
    print(steal_description(start))


if __name__ == "__main__":
    main()
