"""The paper's experiments in miniature: which data, which folds, which dp.

One place decides what the learning chapters and ``python -m dpclite paper`` run on, so
that they agree and a change of world is one edit:

- the dataset: the course's synthetic world of the ``kitti`` preset (:data:`PRESET`, chapter 6:
  its S-VO errs like S-VOs on real KITTI) at the current scale (``DPCLITE_SCALE``), or a
  KITTI download (``DPCLITE_KITTI`` / ``--kitti``) with the paper's folds;
- its radially distorted copy (eq. 29, figure 4) for the second experiment (Table II);
- the folds: test sequences, one validation sequence, the rest for training (on KITTI:
  test 00, 02, 05; validation the next sequence; training the rest of 00, 02, 05-10);
- the window lengths: dp in {3, 4, 5} for training and 4 for testing, {2, 3, 4} and 3
  on distorted images (paper, section "Training & Testing");
- the images the networks see (:func:`camera`: colour when every sequence has them, else gray);
- the training budget per scale (:data:`EPOCHS`, :data:`MAX_SAMPLES`, the network preset) and the one model cache
  (``data/models/``) that the chapters and ``paper`` share, so a model trained by one is
  reused by the other.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

PAPER_TEST = ("00", "02", "05")
PAPER_SEQUENCES = ("00", "02", "05", "06", "07", "08", "09", "10")  # the 'residential' ones the paper keeps
DP = {"plain": ((3, 4, 5), 4), "distorted": ((2, 3, 4), 3)}
EPOCHS = {"small": 4, "full": 30}  # full: the paper's 30 epochs; small: what fits the chapter's CPU budget
#: Training windows drawn afresh each epoch (None: all of them, as the paper). The small world's four
#: training sequences hold about 15 000 windows at dp 3-5; 3000 an epoch keeps a network near half a minute.
MAX_SAMPLES = {"small": 3000, "full": None}
PRESET = "kitti"  # the synthetic world of the experiments (dpclite.datasets.sim_effects.PRESETS)


@dataclass(frozen=True)
class Fold:
    """Training, validation and test sequences of one experiment."""

    train: tuple[str, ...]
    val: str
    test: tuple[str, ...]


def synthetic_root(scale: str | None = None) -> Path:
    """The synthetic dataset of the experiments: the :data:`PRESET` (``kitti``) world of chapter 6
    (built on first use, cached under ``data/synthetic/``)."""
    from dpclite.datasets import sim

    return sim.synthetic_dataset(scale, preset=PRESET, progress=True)


def camera(root: Path) -> str:
    """``colour`` when every sequence of ``root`` has the colour pair (cameras 2 and 3), else ``gray``
    (the ``kitti``-preset world renders the gray pair only; so does the excerpt, but for 10 frames)."""
    from dpclite.datasets.kitti import Sequence, list_sequences
    from dpclite.learning.images import CAMERA_PAIRS

    has = [min(Sequence(root, s).frames_available(c) for c in CAMERA_PAIRS["colour"]) > 0 for s in list_sequences(root)]
    return "colour" if has and all(has) else "gray"


def distorted_root(root: Path) -> Path:
    """The radially distorted copy of ``root`` (eq. 29), beside it as ``<name>-distorted`` (cached)."""
    from dpclite.datasets.distortion import distort_dataset

    root = Path(root)
    return distort_dataset(root, root.parent / f"{root.name}-distorted")


def folds(root: Path, test: str | Sequence[str] | None = None) -> list[Fold]:
    """The experiment's folds on the sequences of ``root``: one per test sequence.

    ``test``: the test sequence(s), each in its own fold (default: the paper's 00, 02 and 05 on
    a KITTI download, the last sequence otherwise; ``"all"``: every sequence once, leave-one-out). On a KITTI download (it has the paper's
    residential sequences :data:`PAPER_SEQUENCES`) a test sequence is one of those, validation
    the next of them, training the others. On a smaller dataset (the synthetic world, a
    subsample) validation is the sequence before the test one (cyclic: the last before the
    first), training the rest. Unknown or repeated test sequences raise ValueError.
    """
    from dpclite.datasets.kitti import list_sequences

    seqs = list_sequences(root)
    if len(seqs) < 3:
        raise ValueError(f"{root}: {len(seqs)} sequence(s); the experiment needs at least 3 (train, validation, test)")
    kitti = set(PAPER_SEQUENCES) <= set(seqs)
    pool = PAPER_SEQUENCES if kitti else tuple(seqs)
    tests = (PAPER_TEST if kitti else (seqs[-1],)) if test is None else ((test,) if isinstance(test, str) else tuple(test))
    if tests == ("all",):
        tests = pool
    if not tests:
        raise ValueError(f"{root}: the experiment needs at least one test sequence")
    if "all" in tests:
        raise ValueError(f"{root}: test sequences {' '.join(tests)}: 'all' stands alone (every sequence once)")
    for t in tests:
        if tests.count(t) > 1:
            raise ValueError(f"{root}: test sequence {t} given twice")
        if t not in pool:
            what = "the paper's residential sequences" if kitti else "its sequences"
            raise ValueError(f"{root}: no test sequence {t} among {what} ({', '.join(pool)})")
    out = []
    for t in tests:
        k = pool.index(t)
        val = pool[(k + 1) % len(pool)] if kitti else pool[k - 1]  # KITTI: 02 validates fold 00, as before
        out.append(Fold(tuple(s for s in pool if s not in (t, val)), val, (t,)))
    return out


def network_preset(scale: str | None = None) -> str:
    """The DPC-Net preset of a scale: the paper's network at ``full``, the small one otherwise."""
    from dpclite.paths import scale as current_scale

    return "paper" if (scale or current_scale()) == "full" else "small"


def train_config(model: str, loss: str = "se3", exp: str = "plain", camera: str = "colour",
                 epochs: int | None = None, seed: int = 0, scale: str | None = None, augment: str = "none",
                 max_samples: int | None = None, trim: float | None = None):
    """The :class:`dpclite.learning.train.TrainConfig` of a corrector in experiment ``exp``
    (``plain`` or ``distorted``: its dp of :data:`DP`) at the current scale (``DPCLITE_SCALE``).
    ``max_samples``: at most this many training windows an epoch (a fresh random draw each epoch;
    default :data:`MAX_SAMPLES` of the scale)."""
    from dpclite.learning.train import TrainConfig
    from dpclite.paths import scale as current_scale

    if exp not in DP:
        raise ValueError(f"experiment must be one of {sorted(DP)}, got {exp!r}")
    scale = scale or current_scale()
    dps, test_dp = DP[exp]
    return TrainConfig(model=model, loss=loss, dps=tuple(dps), val_dp=test_dp, preset=network_preset(scale),
                       epochs=EPOCHS[scale] if epochs is None else int(epochs), camera=camera, seed=seed,
                       augment=augment, max_samples_per_epoch=MAX_SAMPLES[scale] if max_samples is None else max_samples,
                       trim=trim)


def models_dir() -> Path:
    """Where trained correctors are cached (``data/models/``), shared by the chapters and ``paper``."""
    from dpclite.paths import data_dir

    return data_dir() / "models"


def vo_identity() -> dict:
    """The S-VO whose output the training targets are made of (eq. 1): its parameters and its
    ``CACHE_VERSION``, what keys the S-VO's own cache. Part of a model's key, so that a model trained on
    another S-VO's output is not reused."""
    from dpclite.odometry.vo import CACHE_VERSION, VOParams

    return {"params": VOParams().to_dict(), "version": CACHE_VERSION}


def corrector_path(root: Path, fold: Fold, config) -> Path:
    """Where :func:`trained_corrector` keeps the model of ``config`` trained on ``fold`` of ``root``:
    ``data/models/``, named by a key of the configuration, the fold, the data's content, the S-VO
    (:func:`vo_identity`) and what training makes of them (:func:`dpclite.learning.train.model_version`:
    bumped when the same configuration and data train another model, so that an older cached one is not
    reused)."""
    from dataclasses import asdict

    from dpclite.cache import dataset_files, fingerprint
    from dpclite.learning.train import model_version

    seqs = list(fold.train) + [fold.val]
    config_key = asdict(config)
    if config_key.get("trim") is None:  # added later: models trained before it keep their keys
        config_key.pop("trim", None)
    what = {"kind": "corrector", "config": config_key, "train": list(fold.train), "val": fold.val,
            "vo": vo_identity()}
    version = model_version(config)
    if version != 1:  # added later: the models whose training has not changed since keep their keys
        what["model_version"] = version
    key = fingerprint(what, files=dataset_files(root, seqs), root=root)
    return models_dir() / f"{config.model}-{config.loss}-{config.camera}-{key[:16]}.pt"


def corrector_state(path: Path) -> str:
    """What the model cache holds at ``path`` (:func:`corrector_path`): ``final`` (trained; training
    removes its ``.pt.last`` once the model is final), ``interrupted`` (a resumable ``.pt.last`` is
    there) or ``absent`` (nothing usable: train afresh)."""
    from dpclite.learning.train import load_checkpoint

    last = Path(str(path) + ".last")
    if last.is_file():
        try:
            return "interrupted" if "last_state" in load_checkpoint(last) else "absent"
        except (ValueError, OSError):  # a damaged file from a killed run
            return "absent"
    return "final" if Path(path).is_file() else "absent"


def trained_corrector(root: Path, fold: Fold, config, progress=print) -> Path:
    """The checkpoint of ``config`` (a :class:`dpclite.learning.train.TrainConfig`) trained on ``fold``
    of ``root``: read from ``data/models/`` when a model of the same configuration was trained on
    data of the same content (:mod:`dpclite.cache`), trained and stored otherwise. A run that was
    interrupted (its ``.pt.last`` is there) is resumed from its last epoch."""
    from dpclite.learning.train import save_checkpoint, train_from_data

    path = corrector_path(root, fold, config)
    state = corrector_state(path)
    if state == "final":
        return path
    resume = state == "interrupted"  # only networks write a .last: the blind correctors fit in a second
    t0 = time.perf_counter()
    progress(f"{'resuming' if resume else 'training'} {config.model} ({config.loss}) on {', '.join(fold.train)} "
             f"(validation {fold.val}) of {root}")
    payload = train_from_data(root, fold.train, [fold.val], config, out=path, resume=resume, progress=progress)
    save_checkpoint(path, payload)
    Path(str(path) + ".last").unlink(missing_ok=True)
    progress(f"trained {config.model} ({config.loss}) in {time.perf_counter() - t0:.0f} s -> {path}")
    return path
