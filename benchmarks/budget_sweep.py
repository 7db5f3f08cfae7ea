"""How many training samples the small budget needs, read on the validation drive only.

Trains each corrector of ``--models`` (pose ``dpcnet:se3``, rotation ``dpcnet:so3``, yaw ``dpcnet:yaw``)
on fold 0 of the course's world (``plain``) and of its distorted copy (``distorted``) for ``--epochs``
epochs of ``--windows`` windows each, at each learning rate of ``--lrs``, and prints the validation
loss after every epoch as a share of the untrained network's (epoch 0). The budget is the fewest
epochs after which the curve gains less than ``--flat`` of the untrained loss. The test drive is never
read. Models are cached under ``data/models/`` like every other corrector. Accuracy does not depend on
the machine's load; the time does, so the seconds printed are only a budget where the load is low.

    python benchmarks/budget_sweep.py [--models dpcnet:se3 dpcnet:yaw] [--exps plain distorted]
        [--epochs 12] [--windows 3000] [--lrs 1e-3] [--flat 0.01] [--json OUT]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time

import torch

from dpclite import experiment
from dpclite.learning.checkpoint import load_checkpoint


def curve(payload: dict) -> list[float]:
    """The validation loss after each epoch, divided by the untrained network's (epoch 0)."""
    history = payload["history"]
    v0 = history[0]["val_loss"]
    return [h["val_loss"] / v0 for h in history]


def enough_epochs(shares: list[float], flat: float) -> int:
    """The fewest epochs after which no later epoch lowers the validation share by more than ``flat``."""
    best_later = [min(shares[k:]) for k in range(len(shares))]
    for k, share in enumerate(shares):
        if share - best_later[k] <= flat:
            return k
    return len(shares) - 1


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="+", default=["dpcnet:se3", "dpcnet:yaw"])
    parser.add_argument("--exps", nargs="+", default=["plain", "distorted"], choices=("plain", "distorted"))
    parser.add_argument("--epochs", type=int, default=12)
    parser.add_argument("--windows", type=int, default=experiment.MAX_SAMPLES["small"])
    parser.add_argument("--lrs", type=float, nargs="+", default=[1e-3])
    parser.add_argument("--flat", type=float, default=0.01, help="a gain below this share of the untrained loss is flat")
    parser.add_argument("--json", default=None, help="write the curves here")
    args = parser.parse_args()
    torch.set_num_threads(2)

    root = experiment.synthetic_root("small")
    roots = {"plain": root, "distorted": experiment.distorted_root(root)}
    print(f"load average {os.getloadavg()[0]:.2f} at start; world {root}")
    rows = []
    for exp in args.exps:
        fold = experiment.folds(roots[exp])[0]
        for spec in args.models:
            model, loss = spec.split(":")
            for lr in args.lrs:
                config = experiment.train_config(model, loss, exp, camera=experiment.camera(roots[exp]),
                                                 epochs=args.epochs, scale="small", max_samples=args.windows)
                config = dataclasses.replace(config, lr=lr)
                t0 = time.perf_counter()
                path = experiment.trained_corrector(roots[exp], fold, config, progress=lambda *_: None)
                payload = load_checkpoint(path)
                shares = curve(payload)
                rows.append(dict(exp=exp, model=spec, lr=lr, shares=shares, best_epoch=payload["best_epoch"],
                                 enough=enough_epochs(shares, args.flat), seconds=time.perf_counter() - t0,
                                 load=os.getloadavg()[0]))
                r = rows[-1]
                print(f"{exp:9s} {spec:11s} lr {lr:g}: validation loss / untrained by epoch "
                      + " ".join(f"{s:.3f}" for s in shares)
                      + f" | best epoch {r['best_epoch']}, flat after {r['enough']} | {r['seconds']:.0f} s "
                        f"at load {r['load']:.1f}", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
