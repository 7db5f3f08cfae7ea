"""Benchmark: batched SO(3)/SE(3) exp, log and left Jacobians, and the SE(3) loss.

Times ``dpclite.lie`` on a batch of 1e5 elements (numpy and torch, float32 and float64)
and the forward+backward pass of ``dpclite.losses.se3_geodesic_loss`` (eqs. 2-3) on a
batch of 64 with each Jacobian ("method1", eq. 10; "method2", eq. 14), beside plain
autograd through ``dpclite.lie`` as a baseline. Prints medians (and minima) over repeats
and the machine; timings on a shared machine are noisy, so compare ratios within one run.

Run: ``python benchmarks/lie_bench.py`` (about a minute) or ``--quick`` (a few seconds).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np
import torch

from machine_info import cpu_name

from dpclite import lie

FUNCTIONS = [
    ("so3_exp", 3), ("so3_log", "R"), ("so3_left_jacobian", 3),
    ("se3_exp", 6), ("se3_log", "T"), ("se3_left_jacobian", 6), ("se3_inv_left_jacobian", 6),
]




def timings(fn, repeats: int) -> tuple[float, float]:
    """(median, min) wall time of ``fn()`` in seconds over ``repeats`` calls after a warm-up.
    The minimum is the least disturbed by other jobs on a shared machine."""
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), min(times)


def lie_inputs(rng: np.random.Generator, n: int) -> dict:
    xi = rng.normal(size=(n, 6))
    xi[:, 3:] *= rng.uniform(0, np.pi, size=(n, 1)) / np.linalg.norm(xi[:, 3:], axis=1, keepdims=True)
    return {3: xi[:, 3:].copy(), 6: xi, "R": lie.so3_exp(xi[:, 3:]), "T": lie.se3_exp(xi)}


def bench_lie(n: int, repeats: int, rng: np.random.Generator) -> list[dict]:
    data = lie_inputs(rng, n)
    rows = []
    for backend in ("numpy", "torch"):
        for dtype in ("float32", "float64"):
            for name, kind in FUNCTIONS:
                x = data[kind].astype(dtype)
                if backend == "torch":
                    x = torch.from_numpy(x)
                fn = getattr(lie, name)
                variants = [(name, lambda: fn(x))]
                if name.endswith("_log"):  # the rotation check costs a little; show both
                    variants.append((name + "(check=False)", lambda: fn(x, check=False)))
                for label, call in variants:
                    with torch.no_grad():
                        t, t_min = timings(call, repeats)
                    rows.append({"backend": backend, "dtype": dtype, "function": label,
                                 "ms": 1e3 * t, "ms_min": 1e3 * t_min, "Melem_per_s": n / t / 1e6})
    return rows


def bench_loss(batch: int, repeats: int, iterations: int, rng: np.random.Generator) -> list[dict]:
    try:
        from dpclite.losses import se3_geodesic_loss
    except ImportError as err:  # written by another engineer; the benchmark still runs without it
        print(f"loss benchmark skipped: dpclite.losses.se3_geodesic_loss is not available ({err})")
        return []
    rows = []
    for dtype in (torch.float32, torch.float64):
        target_xi = rng.normal(scale=0.3, size=(batch, 6))
        T_target = lie.se3_exp(torch.tensor(target_xi, dtype=dtype))
        A = rng.normal(size=(6, 6))
        precision = torch.tensor(A @ A.T + 6 * np.eye(6), dtype=dtype)
        xi0 = torch.tensor(rng.normal(scale=0.1, size=(batch, 6)), dtype=dtype)

        def autograd_loss(xi):
            g = lie.se3_log(lie.se3_exp(xi) @ lie.se3_inv(T_target), check=False)
            return torch.einsum("bi,ij,bj->b", g, precision, g).mean()

        methods = [("method1", lambda xi: se3_geodesic_loss(xi, T_target, precision, jacobian="method1")),
                   ("method2", lambda xi: se3_geodesic_loss(xi, T_target, precision, jacobian="method2")),
                   ("autograd through lie (baseline)", autograd_loss)]
        for label, loss_fn in methods:
            def step():
                for _ in range(iterations):
                    xi = xi0.clone().requires_grad_(True)
                    loss_fn(xi).backward()

            t, t_min = timings(step, repeats)
            rows.append({"dtype": str(dtype).replace("torch.", ""), "loss": label,
                         "us_per_batch": 1e6 * t / iterations, "us_min": 1e6 * t_min / iterations})
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small batch and few repeats (smoke test)")
    parser.add_argument("--batch", type=int, default=None, help="Lie batch size (default 100000; quick 10000)")
    parser.add_argument("--repeats", type=int, default=None, help="timed repeats (default 7; quick 3)")
    args = parser.parse_args(argv)
    n = args.batch or (10_000 if args.quick else 100_000)
    repeats = args.repeats or (3 if args.quick else 7)
    iterations = 20 if args.quick else 100
    torch.set_num_threads(2)
    rng = np.random.default_rng(0)

    print(f"machine: {platform.platform()} | {cpu_name()} | os.cpu_count() = {os.cpu_count()} | "
          f"torch threads = {torch.get_num_threads()}")
    print(f"python {platform.python_version()}, numpy {np.__version__}, torch {torch.__version__}")
    print("note: the machine may be shared; timings are medians but still noisy\n")

    print(f"dpclite.lie on a batch of {n} (median of {repeats}):")
    print(f"{'backend':8s} {'dtype':8s} {'function':28s} {'median ms':>10s} {'min ms':>9s} {'Melem/s':>8s}")
    for r in bench_lie(n, repeats, rng):
        print(f"{r['backend']:8s} {r['dtype']:8s} {r['function']:28s} {r['ms']:10.2f} {r['ms_min']:9.2f} "
              f"{r['Melem_per_s']:8.2f}")

    rows = bench_loss(64, repeats, iterations, rng)
    if rows:
        print(f"\nse3_geodesic_loss forward+backward, batch of 64 (median of {repeats} x {iterations}):")
        print(f"{'dtype':8s} {'loss':34s} {'median us':>10s} {'min us':>8s}")
        for r in rows:
            print(f"{r['dtype']:8s} {r['loss']:34s} {r['us_per_batch']:10.0f} {r['us_min']:8.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
