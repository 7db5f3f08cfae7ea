"""Chapter 7's positive control on other synthetic worlds: does each network learn the planted yaw on
every world, not only on the course's own?

For each ``--world-seeds`` N (``DPCLITE_WORLD_SEED``, as ``python -m dpclite course --world-seed N``) the
script builds that world (cached under ``data/synthetic/``), runs
:func:`dpclite.learning.positive_control.run` on its fold 0 with chapter 7's settings, and prints the held-out
R^2 of the planted yaw, the shuffled-quads control's R^2 and the share of the plant's segment error removed,
with what fails of chapter 7's checks (:func:`dpclite.learning.positive_control.failed_checks`).

    python benchmarks/positive_control_worlds.py [--world-seeds 3 11] [--epochs 8] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import torch

def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world-seeds", type=int, nargs="+", default=[3, 11])
    parser.add_argument("--epochs", type=int, default=8, help="chapter 7's 8 at the small scale")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    torch.set_num_threads(2)
    from dpclite import experiment, paths
    from dpclite.learning import positive_control

    rows = {}
    for seed in args.world_seeds:
        paths.set_world_seed(seed)
        t0 = time.perf_counter()
        root = experiment.synthetic_root("small")
        fold = experiment.folds(root)[0]
        control = positive_control.run(root, fold.train, fold.val, fold.test[0], scale_rad=0.005, epochs=args.epochs)
        failed = positive_control.failed_checks(control)
        rows[seed] = dict(failed=failed, seconds=time.perf_counter() - t0, load=os.getloadavg()[0],
                          correctors={n: dict(r2=c["r2"]["yaw"], r2_shuffled=(c["r2_shuffled"] or {}).get("yaw"),
                                              removed=c["segment"]["window_ends"], best_epoch=c.get("best_epoch"))
                                      for n, c in control["correctors"].items()})
        print(f"world seed {seed} ({root}, test drive {fold.test[0]}): {rows[seed]['seconds']:.0f} s at load "
              f"{rows[seed]['load']:.1f}")
        for n, c in rows[seed]["correctors"].items():
            sh = "" if c["r2_shuffled"] is None else f", shuffled {c['r2_shuffled']:.3f}"
            print(f"  {n:>9}: R^2 {c['r2']:.3f}{sh}; plant's segment error removed "
                  f"{c['removed']['seg_trans_pct']:+.0f} / {c['removed']['seg_rot_millideg_per_m']:+.0f} %; "
                  f"best epoch {c['best_epoch']}", flush=True)
        print("  all of chapter 7's checks hold" if not failed else "  FAILED: " + "; ".join(failed), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
