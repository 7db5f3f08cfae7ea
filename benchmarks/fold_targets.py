"""Not a timing: issue 26's targets over every fold of the course's world (``paper --test all``).

For each experiment (Table I undistorted, Table II distorted) and each leave-one-out fold, this
scores the cached correctors of ``python -m dpclite paper --test all`` on the fold's test drive,
fused by the pose graph (eqs. 21-25), as the tables do, and beside every network the same network
with its image quads shuffled among the test windows (the shuffled-images control: what the
network gives without the images that belong to each window). It prints, per row, the mean over
the test drives of the share of the S-VO's segment errors (eq. 32) removed, the best validation
epoch of each network per fold, and whether each of the issue's targets holds:

- Table I: the pose network removes at least 80 % of what the blind constant removes and at least
  the paper's 40 / 44 %, in translation and rotation;
- Table II: the best network row beats both blind corrections and removes at least 51 / 35 %;
- every network row beats its shuffled-images control;
- no network's best epoch is the untrained one.

Models are read from the model cache (``data/models/``); run ``python -m dpclite paper --test all``
first, or this trains what is missing at the small budget.

    python benchmarks/fold_targets.py [--world-seed N] [--json OUT] [--shuffle-seed 0]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from machine_info import machine_description

from dpclite import experiment, paths
from dpclite.evaluation.metrics import evaluate_trajectory
from dpclite.learning.dataset import load_sequences
from dpclite.paper import CORRECTORS
from dpclite.evaluation.shuffled import COLUMNS as COLS, drive_shares
from dpclite.evaluation.tables import paper_removed_mean

NETWORKS = ("pose", "rotation", "yaw", "residual")


def score_fold(exp: str, root: Path, fold, camera: str, shuffle_seed: int) -> dict:
    """Shares removed on the fold's test drive by every corrector (fused) and every network shuffled."""
    (data,) = load_sequences(root, [fold.test[0]], None, progress=False)
    svo = evaluate_trajectory(data.vo, data.gt)
    got = drive_shares(exp, root, fold, camera, CORRECTORS, shuffle_seed, progress=lambda m: None)
    rows = {name: tuple(v["own"]) for name, v in got.items()}
    rows.update({f"{name} shuffled": tuple(got[name]["shuffled"]) for name in NETWORKS})
    return {"test": fold.test[0], "svo": [svo[c] for c in COLS], "removed": rows,
            "best_epoch": {name: got[name]["best_epoch"] for name in NETWORKS}}


def targets(mean: dict, best: dict, key: str) -> list[tuple[str, bool]]:
    """The issue's targets for one table: ``[(statement, holds)]``."""
    out = []
    ref_pose = paper_removed_mean(key, "pose")  # the paper's DPC-Net (pose) row of this table
    if key == "table1":
        for j, col in enumerate(COLS):
            ref = ref_pose[col]
            out.append((f"pose removes >= 80 % of the constant's {col} share", mean["pose"][j] >= 0.8 * mean["constant"][j]))
            out.append((f"pose removes >= the paper's {ref:.0f} % ({col})", mean["pose"][j] >= ref))
    else:
        nets = ("pose", "rotation", "residual")
        top = max(nets, key=lambda n: sum(mean[n]))
        for j, col in enumerate(COLS):
            ref = ref_pose[col]
            out.append((f"best network ({top}) beats both blind corrections ({col})",
                        mean[top][j] > max(mean["constant"][j], mean["linear"][j])))
            out.append((f"best network ({top}) removes >= the paper's {ref:.0f} % ({col})", mean[top][j] >= ref))
    for n in NETWORKS:
        out.append((f"{n} beats its shuffled-images control (both columns)",
                    all(mean[n][j] > mean[f"{n} shuffled"][j] for j in range(2))))
    for n in NETWORKS:
        out.append((f"{n}: no fold's best epoch is the untrained one", min(best[n]) > 0))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world-seed", type=int, default=None)
    parser.add_argument("--shuffle-seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    paths.set_world_seed(args.world_seed)
    torch.set_num_threads(2)
    print(machine_description())
    t0 = time.perf_counter()
    root = experiment.synthetic_root()
    camera = experiment.camera(root)
    doc = {}
    for exp, key in (("plain", "table1"), ("distorted", "table2")):
        r = root if exp == "plain" else experiment.distorted_root(root)
        folds = [score_fold(exp, r, f, camera, args.shuffle_seed) for f in experiment.folds(r, "all")]
        names = list(folds[0]["removed"])
        mean = {n: [float(np.mean([f["removed"][n][j] for f in folds])) for j in range(2)] for n in names}
        best = {n: [f["best_epoch"][n] for f in folds] for n in NETWORKS}
        print(f"\n{key} ({exp}), {len(folds)} folds, test drives {' '.join(f['test'] for f in folds)}; "
              f"S-VO mean {np.mean([f['svo'][0] for f in folds]):.2f} % / {np.mean([f['svo'][1] for f in folds]):.1f}")
        print(f"{'row (fused)':<20} {'mean removed t / r %':>21}   per drive (t / r)")
        for n in names:
            per = "  ".join(f"{f['removed'][n][0]:+.0f}/{f['removed'][n][1]:+.0f}" for f in folds)
            print(f"{n:<20} {mean[n][0]:+9.1f} / {mean[n][1]:+6.1f}   {per}")
        print("best epochs per fold: " + "; ".join(f"{n} {best[n]}" for n in NETWORKS))
        checks = targets(mean, best, key)
        for text, ok in checks:
            print(f"  [{'holds' if ok else 'FAILS'}] {text}")
        doc[key] = {"folds": folds, "mean_removed": mean, "best_epoch": best,
                    "targets": [{"target": t, "holds": ok} for t, ok in checks]}
    print(f"\n{time.perf_counter() - t0:.0f} s")
    if args.json:
        args.json.write_text(json.dumps(doc, indent=1))


if __name__ == "__main__":
    main()
