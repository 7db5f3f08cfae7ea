"""Benchmark of DPC-Net (figure 2) on this CPU: training speed of the ``small`` preset and a
forward pass of the ``paper`` preset, with the memory each needs.

- ``small``: samples per second of the training loop of ``dpclite.learning.train`` (image
  quads built and normalised by ``CorrectionDataset``, forward, the SE(3) loss of eqs. 2-3
  with its Method II backward (eq. 14), Adam step) on random frames at the preset's input size;
  the median over ``--repeats`` timed epochs of ``--samples`` samples each;
- ``paper``: the median time of a forward pass of batch 1 at 120 x 400 (about 196 M
  parameters), without gradients;
- each part runs in its own child process, which reports its peak resident memory
  (``resource.getrusage(RUSAGE_SELF).ru_maxrss``), so the two numbers do not mix.

Prints the machine first: on a shared machine other jobs slow every number down.

    python benchmarks/train_bench.py [--samples 256] [--batch-size 16] [--repeats 3] [--threads 2]
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time

from machine_info import machine_description


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def bench_small(args) -> dict:
    import numpy as np
    import torch
    from torch.utils.data import DataLoader

    from dpclite.geometry.lie import se3_exp
    from dpclite.learning.corrector import NetworkCorrector, loss_value
    from dpclite.learning.dataset import CorrectionDataset, Normalisation
    from dpclite.learning.dpcnet import PRESETS, DPCNet, n_parameters
    from dpclite.learning.targets import correction_samples
    from dpclite.geometry.trajectory import poses_from_relative

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    h, w = PRESETS["small"].input_size
    m = args.samples + 4
    steps = se3_exp(np.column_stack([rng.normal(0, 0.01, (m - 1, 2)), np.ones(m - 1), rng.normal(0, 0.002, (m - 1, 3))]))
    gt = poses_from_relative(steps)
    vo_steps = steps.copy()
    vo_steps[:, :3, 3] *= 1.03
    samples = correction_samples(gt, poses_from_relative(vo_steps), dps=(4,), windows="all", seq_id="00")
    frames = {"00": rng.integers(0, 256, (m, 2, h, w, 3), dtype=np.uint8)}
    norm = Normalisation.fit([frames["00"]], samples, mono=False)
    ds = CorrectionDataset(samples, frames, norm)
    net = DPCNet("small", 6, "pose")
    model = NetworkCorrector(net, samples.xi_target.std(axis=0))
    precision = torch.as_tensor(np.linalg.inv(np.cov(samples.xi_target.T) + 1e-9 * np.eye(6)), dtype=torch.float32)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    model.train()

    def epoch() -> float:
        t0 = time.perf_counter()
        for x, xi_n, xi, T, _ in DataLoader(ds, batch_size=args.batch_size, shuffle=True, num_workers=0):
            loss = loss_value(model.output(x, xi_n, xi), T, "pose", precision)
            opt.zero_grad()
            loss.backward()
            opt.step()
        return len(ds) / (time.perf_counter() - t0)

    epoch()  # warm-up
    rates = [epoch() for _ in range(args.repeats)]
    return dict(part="small", input=f"{h}x{w}", parameters=n_parameters(net), batch_size=args.batch_size,
                samples_per_s=statistics.median(rates), all_samples_per_s=rates, peak_rss_mib=peak_rss_mib())


def bench_paper(args) -> dict:
    import torch

    from dpclite.learning.dpcnet import DPCNet, n_parameters

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    net = DPCNet("paper", 6, "pose").eval()
    x = torch.randn(1, 2, 6, *net.input_size)
    times = []
    with torch.no_grad():
        net(x)  # warm-up
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            net(x)
            times.append(time.perf_counter() - t0)
    h, w = net.input_size
    return dict(part="paper", input=f"{h}x{w}", parameters=n_parameters(net), forward_s=statistics.median(times),
                all_forward_s=times, peak_rss_mib=peak_rss_mib())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=256, help="training samples per timed epoch (small)")
    parser.add_argument("--batch-size", type=int, default=16, help="batch size of the small preset's training")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2, help="torch threads (2 on the course machine)")
    parser.add_argument("--part", choices=("small", "paper"), default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.part:  # child process: one part, one JSON line
        print(json.dumps(bench_small(args) if args.part == "small" else bench_paper(args)))
        return
    import torch

    print(machine_description(), f"| torch {torch.__version__}, {args.threads} threads")
    for part in ("small", "paper"):
        cmd = [sys.executable, __file__, "--part", part, "--samples", str(args.samples),
               "--batch-size", str(args.batch_size), "--repeats", str(args.repeats), "--threads", str(args.threads)]
        res = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.strip().splitlines()[-1])
        if part == "small":
            print(f"small  ({res['input']}, {res['parameters'] / 1e6:.2f} M parameters): training "
                  f"{res['samples_per_s']:.1f} samples/s (median of {args.repeats} epochs of {args.samples} samples, "
                  f"batch {res['batch_size']}; all: {', '.join(f'{r:.1f}' for r in res['all_samples_per_s'])}), "
                  f"peak RSS {res['peak_rss_mib']:.0f} MiB")
        else:
            print(f"paper  ({res['input']}, {res['parameters'] / 1e6:.1f} M parameters): forward pass of batch 1 "
                  f"{res['forward_s'] * 1e3:.0f} ms (median of {args.repeats}), peak RSS {res['peak_rss_mib']:.0f} MiB")


if __name__ == "__main__":
    main()
