"""Benchmark: segment errors (eq. 32) of a 4541-frame trajectory (the length of KITTI 00).

Target: under 1 s on the 2-core course machine, with a segment start every 10 frames (the
KITTI devkit's step) and at every frame (step 1, the authors' code: ten times the segments).
Prints the median of repeats and the machine. Run: ``python benchmarks/metrics_bench.py [--repeats 7]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np

from machine_info import cpu_name

from dpclite.evaluation import metrics
from dpclite.geometry import lie


def synthetic_drive(rng: np.random.Generator, n: int = 4541) -> tuple[np.ndarray, np.ndarray]:
    """A smooth ~4.5 km drive (about 1 m per frame) and a drifting estimate of it."""
    yaw = np.convolve(rng.normal(0, 0.02, n + 40), np.ones(40) / 40, mode="valid")[:n]
    phi = np.zeros((n, 3))
    phi[:, 1] = yaw
    rho = np.zeros((n, 3))
    rho[:, 2] = 1.0 + 0.2 * np.sin(np.arange(n) / 60.0)
    steps = lie.se3_exp(np.concatenate([rho, phi], axis=1))
    noise = lie.se3_exp(np.concatenate([rng.normal(0, 0.01, (n, 3)), rng.normal(0, 0.001, (n, 3))], axis=1))
    gt, est = [np.eye(4)], [np.eye(4)]
    for i in range(1, n):
        gt.append(gt[-1] @ steps[i])
        est.append(est[-1] @ steps[i] @ noise[i])
    return np.array(est), np.array(gt)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--frames", type=int, default=4541)
    args = parser.parse_args()
    est, gt = synthetic_drive(np.random.default_rng(0), args.frames)
    metrics.segment_errors(est, gt)  # warm-up
    times = {"segment_errors, step 10": [], "segment_errors, step 1": [], "evaluate_trajectory": []}
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        seg = metrics.segment_errors(est, gt)
        times["segment_errors, step 10"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        seg1 = metrics.segment_errors(est, gt, step=1)
        times["segment_errors, step 1"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        metrics.evaluate_trajectory(est, gt)
        times["evaluate_trajectory"].append(time.perf_counter() - t0)
    print(f"machine: {platform.node()} | {cpu_name()} | "
          f"{os.cpu_count()} CPUs visible | Python {platform.python_version()} | numpy {np.__version__}")
    print(f"trajectory: {args.frames} frames, {metrics.trajectory_distances(gt)[-1]:.0f} m, "
          f"{seg['n_segments']} segments at step 10, {seg1['n_segments']} at step 1")
    for name, ts in times.items():
        print(f"{name:24s} median {statistics.median(ts):.3f} s over {args.repeats} repeats "
              f"(min {min(ts):.3f}, max {max(ts):.3f})")


if __name__ == "__main__":
    main()
