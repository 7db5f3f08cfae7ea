"""Benchmark of the pose-graph relaxation (paper eqs. 21-25, figure 3): a whole sequence.

Fuses a synthetic drive as long as KITTI 00 (4541 frames) with dp = 4 (the paper's test
setting): 1135 windows, all relaxed in one batched Gauss-Newton / Levenberg-Marquardt solve
by ``dpclite.fusion.posegraph.fuse_trajectory``. The VO is the true motion with a left
perturbation drawn from a per-frame covariance (eq. 23's model), the corrections are the
exact targets of eq. 1 perturbed by the correction covariance (eq. 24's model). Reports the
median wall time over repeats (target: under 10 s on the 2-core course machine), the
iterations, and, as a sanity check, the mean translation error of ``T_{i,i+j}`` inside the
windows for the VO, the unfused replacement and the fusion. Prints the machine first.

    python benchmarks/posegraph_bench.py [--frames 4541] [--dp 4] [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from machine_info import machine_description

from dpclite.fusion.posegraph import fuse_trajectory, replace_trajectory
from dpclite.geometry.lie import se3_exp, se3_inv, se3_log
from dpclite.geometry.trajectory import poses_from_relative


def drive(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` car-like motions ``T_{i,i+1}``: about 1 m forward (camera z), small turns (yaw about y)."""
    xi = np.zeros((n, 6))
    xi[:, 2] = 1.0 + 0.1 * rng.normal(size=n)
    xi[:, :2] = 0.05 * rng.normal(size=(n, 2))
    xi[:, 3:] = 0.005 * rng.normal(size=(n, 3))
    xi[:, 4] += 0.03 * rng.normal(size=n)
    return se3_exp(xi)


def window_errors(P: np.ndarray, G: np.ndarray, dp: int) -> np.ndarray:
    """Translation error (m) of ``T_{i,i+j}``, window starts ``i = 0, dp, ...``, ``j = 1..dp``."""
    def within(Q):
        m = (len(Q) - 1) // dp
        start = np.linalg.inv(Q[:m * dp:dp])[:, None]
        return start @ np.stack([Q[j:m * dp + j:dp] for j in range(1, dp + 1)], axis=1)
    return np.linalg.norm(within(P)[..., :3, 3] - within(G)[..., :3, 3], axis=-1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=4541, help="sequence length (KITTI 00: 4541)")
    parser.add_argument("--dp", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=2018)
    args = parser.parse_args()
    print(machine_description(), f"| numpy {np.__version__}")

    rng = np.random.default_rng(args.seed)
    n, dp = args.frames - 1, args.dp
    n_win = n // dp
    truth = drive(rng, n)
    # per-frame VO covariances (2 cm, 0.3 deg, scaled by 0.5..2 per frame), [rho; phi]
    base = np.diag([0.02, 0.02, 0.02, 0.005, 0.005, 0.005]) ** 2
    sigma_v = base * rng.uniform(0.5, 2.0, size=(n, 1, 1))
    eps = np.einsum("nij,nj->ni", np.linalg.cholesky(sigma_v), rng.normal(size=(n, 6)))
    vo_rel = se3_exp(eps) @ truth
    G, vo = poses_from_relative(truth), poses_from_relative(vo_rel)
    # corrections: eq. 1's target xi of each window, with noise of the correction covariance
    sigma_c = 0.25 * base
    ends_true = np.linalg.inv(G[:n_win * dp:dp]) @ G[dp:n_win * dp + 1:dp]
    ends_vo = np.linalg.inv(vo[:n_win * dp:dp]) @ vo[dp:n_win * dp + 1:dp]
    xi = se3_log(ends_true @ se3_inv(ends_vo))
    xi_noisy = xi + rng.normal(size=xi.shape) @ np.linalg.cholesky(sigma_c).T

    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        fused, res = fuse_trajectory(vo, xi_noisy, dp, sigma_v, sigma_c, return_result=True)
        times.append(time.perf_counter() - t0)
    t_rep = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        replaced = replace_trajectory(vo, xi_noisy, dp)
        t_rep.append(time.perf_counter() - t0)

    it = res.iterations
    print(f"{args.frames} frames, dp = {dp}: {n_win} windows, {n - n_win * dp} trailing VO motions")
    print(f"fuse_trajectory:    median {statistics.median(times):.3f} s (min {min(times):.3f} s, "
          f"{args.repeats} repeats); target < 10 s")
    print(f"replace_trajectory: median {statistics.median(t_rep):.3f} s")
    print(f"iterations per window: median {np.median(it):.0f}, max {it.max()}; "
          f"rejected steps {res.rejected.sum()}; converged {res.converged.sum()}/{n_win}; "
          f"cost {res.initial_cost.mean():.2f} -> {res.final_cost.mean():.2f} (mean per window)")
    for name, P in (("VO", vo), ("replaced", replaced), ("fused", fused)):
        e = window_errors(P, G, dp)
        cols = ", ".join(f"j={j + 1}: {e[:, j].mean() * 100:.2f}" for j in range(dp))
        print(f"mean translation error of T_(i,i+j) (cm), {name:>8}: {cols}")


if __name__ == "__main__":
    main()
