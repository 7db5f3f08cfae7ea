"""The paper's experiments in miniature: which data, which folds, which dp.

One place decides what the learning chapters and ``python -m dpclite paper`` run on, so
that they agree and a change of world is one edit:

- the dataset: the course's synthetic world at the current scale (``DPCLITE_SCALE``), or a
  KITTI download (``DPCLITE_KITTI`` / ``--kitti``) with the paper's folds;
- its radially distorted copy (eq. 29, figure 4) for the second experiment (Table II);
- the folds: test sequences, one validation sequence, the rest for training (on KITTI:
  test 00, 02, 05; validation the next sequence; training the rest of 00, 02, 05-10);
- the window lengths: dp in {3, 4, 5} for training and 4 for testing, {2, 3, 4} and 3
  on distorted images (paper, section "Training & Testing").
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

PAPER_TEST = ("00", "02", "05")
PAPER_SEQUENCES = ("00", "02", "05", "06", "07", "08", "09", "10")  # the 'residential' ones the paper keeps
DP = {"plain": ((3, 4, 5), 4), "distorted": ((2, 3, 4), 3)}


@dataclass(frozen=True)
class Fold:
    """Training, validation and test sequences of one experiment."""

    train: tuple[str, ...]
    val: str
    test: tuple[str, ...]


def synthetic_root(scale: str | None = None) -> Path:
    """The synthetic dataset of the experiments (built on first use, cached under ``data/synthetic/``)."""
    from dpclite.datasets.sim import synthetic_dataset

    return synthetic_dataset(scale, progress=True)


def distorted_root(root: Path) -> Path:
    """The radially distorted copy of ``root`` (eq. 29), beside it as ``<name>-distorted`` (cached)."""
    from dpclite.datasets.distortion import distort_dataset

    root = Path(root)
    return distort_dataset(root, root.parent / f"{root.name}-distorted")


def folds(root: Path, test: str | None = None) -> list[Fold]:
    """The experiment's folds on the sequences of ``root``.

    A KITTI download (it has the paper's test sequences 00, 02 and 05 among eight or more
    sequences): one fold per test sequence, validation the next sequence, training the
    other residential ones. A smaller dataset (the synthetic world, a subsample): one fold
    with the last sequence for test, the one before for validation, the rest for training.
    """
    from dpclite.datasets.kitti import list_sequences

    seqs = list_sequences(root)
    if len(seqs) < 3:
        raise ValueError(f"{root}: {len(seqs)} sequence(s); the experiment needs at least 3 (train, validation, test)")
    if set(PAPER_SEQUENCES) <= set(seqs):
        out = []
        for t in PAPER_TEST if test is None else (test,):
            k = PAPER_SEQUENCES.index(t)
            val = PAPER_SEQUENCES[(k + 1) % len(PAPER_SEQUENCES)]  # each fold on its own: 02 validates fold 00
            train = tuple(s for s in PAPER_SEQUENCES if s not in (t, val))
            out.append(Fold(train, val, (t,)))
        return out
    return [Fold(tuple(seqs[:-2]), seqs[-2], (seqs[-1],))]


def models_dir() -> Path:
    """Where trained correctors are cached (``data/models/``), shared by the chapters and ``paper``."""
    from dpclite.paths import data_dir

    return data_dir() / "models"


def trained_corrector(root: Path, fold: Fold, config, progress=print) -> Path:
    """The checkpoint of ``config`` (a :class:`dpclite.learning.train.TrainConfig`) trained on ``fold``
    of ``root``: read from ``data/models/`` when a model of the same configuration was trained on
    data of the same content (:mod:`dpclite.cache`), trained and stored otherwise."""
    from dataclasses import asdict

    from dpclite.cache import dataset_files, fingerprint
    from dpclite.learning.train import save_checkpoint, train_from_data

    seqs = list(fold.train) + [fold.val]
    key = fingerprint({"kind": "corrector", "config": asdict(config), "train": list(fold.train), "val": fold.val},
                      files=dataset_files(root, seqs), root=root)
    name = f"{config.model}-{config.loss}-{config.camera}-{key[:16]}.pt"
    path = models_dir() / name
    if path.is_file():
        return path
    t0 = time.perf_counter()
    progress(f"training {config.model} ({config.loss}) on {', '.join(fold.train)} (validation {fold.val}) of {root}")
    payload = train_from_data(root, fold.train, [fold.val], config, out=path, progress=progress)
    save_checkpoint(path, payload)
    Path(str(path) + ".last").unlink(missing_ok=True)
    progress(f"trained {config.model} ({config.loss}) in {time.perf_counter() - t0:.0f} s -> {path}")
    return path
