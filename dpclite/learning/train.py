"""``python -m dpclite train``: fit a corrector (DPC-Net or a blind one) on training sequences.

Training as in the paper (section "Training & Testing"): samples at every start frame for
each dp of ``--dp`` (3 4 5; 2 3 4 on distorted images), Adam (the paper: learning rate
1e-4, batch 64, 30 epochs; the small preset's default: rate 1e-3, batch 16, 8 epochs, so that
its few hundred samples still give a few hundred optimiser steps), and the
kept model is the epoch with the lowest loss on the validation sequence (non-overlapping
windows at the test dp). Every loss is weighted by the inverse spread of the training targets
in its own coordinates: the SE(3) loss by their 6x6 covariance (eqs. 2, 5-6), the SO(3) loss
by that of their rotations (eq. 17), the yaw loss by their yaw variance (the 1-D Sigma);
that Sigma is stored with the model (``covariance``: 6x6, 3x3 or 1x1), so that a loaded model
reports the loss it was trained with (:meth:`dpclite.learning.checkpoint.LoadedCorrector.loss`).

Checkpoints (``--out MODEL.pt``) hold the weights of the best epoch, the preset, the
covariance, the normalisations, a fingerprint of the training data, the epoch reached and
the history; they are written atomically (a temporary file renamed over the old one), and
``--resume`` continues an interrupted run from the last epoch written (``MODEL.pt.last``).
Fixed seeds give the same model; the GPU is used when present, the same code on the CPU.
A NaN or infinite loss stops training with a message naming the epoch and batch and
leaves the checkpoint as it was.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dpclite.learning.checkpoint import (CHECKPOINT_FORMAT, CHECKPOINT_VERSION, LoadedCorrector,
                                         load_checkpoint, save_checkpoint)

NETWORKS = ("dpcnet", "dpcnet-residual")


class TrainingError(ValueError):
    """Training cannot go on (a non-finite loss, too few samples): the message says where."""


@dataclass
class TrainConfig:
    model: str = "dpcnet"              # dpcnet | dpcnet-residual | constant | linear
    loss: str = "se3"                  # se3 | so3 | yaw
    dps: tuple[int, ...] = (3, 4, 5)
    val_dp: int | None = None          # default: the middle of dps (4 for 3 4 5, 3 for 2 3 4)
    preset: str = "small"
    epochs: int = 8
    batch_size: int | None = None      # default: 64 for the paper preset (the paper's), 16 for small
    lr: float | None = None            # default: 1e-4 for the paper preset, 1e-3 for small
    size: tuple[int, int] | None = None  # (H, W); default the preset's input size
    camera: str = "colour"
    seed: int = 0
    weight_decay: float = 0.0
    max_samples_per_epoch: int | None = None
    augment: str = "none"              # none | mirror (each training sample also seen by the mirrored rig)
    trim: float | None = None          # beyond the paper: train without the windows of gross VO failures,
                                       # targets beyond this many robust std devs (targets.gross_failure_free)
    extra: dict = field(default_factory=dict)

    def resolved_val_dp(self) -> int:
        return int(self.val_dp if self.val_dp is not None else sorted(self.dps)[len(self.dps) // 2])

    def resolved_batch_size(self) -> int:
        """More, smaller steps for the small preset: its few hundred samples give ~40 steps an epoch at 64."""
        return int(self.batch_size if self.batch_size is not None else (64 if self.preset == "paper" else 16))

    def resolved_lr(self) -> float:
        return float(self.lr if self.lr is not None else (1e-4 if self.preset == "paper" else 1e-3))


def model_version(config: "TrainConfig") -> int:
    """What training makes of one configuration and data, as a number that changes when that does (part of the
    model cache's key, :func:`dpclite.experiment.corrector_path`). 2: the rotation and yaw networks, since the
    trunk's last 3x3 block keeps 6 channels for every target (:data:`dpclite.learning.dpcnet.ARCHITECTURE_VERSION`)
    and the yaw loss is weighted by the inverse yaw variance (one rule for both: the residual rotation network,
    which neither change touched, is keyed anew too). 1: the pose networks and the blind correctors, unchanged."""
    return 2 if config.model in NETWORKS and config.loss in ("so3", "yaw") else 1


def _device():
    import torch

    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def data_fingerprint(samples, frames: dict) -> str:
    """A hash of the training targets and the frames' bytes (what the model was fitted to)."""
    h = hashlib.sha1()
    for arr in (samples.T_target, samples.T_vo, samples.start, samples.dp):
        h.update(np.ascontiguousarray(arr).tobytes())
    for k in sorted(frames):
        h.update(k.encode())
        h.update(np.ascontiguousarray(frames[k][:, :, ::4, ::4]).tobytes())
    return h.hexdigest()


def residual_covariance(xi_pred: np.ndarray, T_target: np.ndarray) -> np.ndarray | None:
    """``E[g g^T]`` of the corrected residuals ``g = log(exp(xi^) T*^-1)`` (eq. 3) over validation
    samples: the pose graph's Sigma_c (eq. 24). None with fewer than 7 samples (not invertible)."""
    from dpclite.geometry.lie import se3_exp, se3_inv, se3_log

    if len(xi_pred) < 7:
        return None
    g = np.asarray(se3_log(np.asarray(se3_exp(xi_pred)) @ se3_inv(T_target), check=False))
    return (g.T @ g / len(g)).tolist()


def vo_error_covariance(data: list) -> list:
    """Covariance (second moment) of the VO's frame-to-frame errors ``log(T_{i,i+1} That_{i,i+1}^-1)``
    over training sequences: the alternative Sigma_v of the pose graph (eq. 23)."""
    from dpclite.learning.targets import CorrectionSamples

    s = CorrectionSamples.concatenate([d.samples((1,), "all") for d in data])
    return (s.xi_target.T @ s.xi_target / len(s)).tolist()


def fit_blind(kind: str, train_samples, config: TrainConfig, val_samples=None) -> dict:
    """Fit ``constant`` or ``linear``: a checkpoint payload."""
    from dpclite.learning.baselines import BLIND
    from dpclite.learning.targets import target_covariance

    corrector = BLIND[kind]().fit(train_samples)
    resid = None if val_samples is None else residual_covariance(corrector.predict(val_samples.xi_vo),
                                                                 val_samples.T_target)
    return dict(format=CHECKPOINT_FORMAT, version=CHECKPOINT_VERSION, kind=kind, target="pose",
                state=corrector.state(), config=config_dict(config), n_train=len(train_samples),
                residual_covariance=resid,
                covariance=target_covariance(train_samples).tolist())


def training_samples(train_data: list, config: TrainConfig):
    """Every window of ``config.dps`` of the training sequences (eq. 1's targets), less those of gross VO
    failures when ``config.trim`` is set (:func:`dpclite.learning.targets.gross_failure_free`)."""
    from dpclite.learning.targets import CorrectionSamples, gross_failure_free

    train = CorrectionSamples.concatenate([d.samples(config.dps, "all") for d in train_data])
    if config.trim is None:
        return train
    return train.subset(gross_failure_free(train, float(config.trim)))


def fit_blind_from_data(train_data: list, val_data: list, config: TrainConfig) -> dict:
    """Fit ``config.model`` (``constant`` or ``linear``) on loaded sequences: the checkpoint payload,
    with the validation residual covariance (Sigma_c) and the VO's training error spread (Sigma_v)."""
    from dpclite.learning.targets import CorrectionSamples

    train = training_samples(train_data, config)
    val = CorrectionSamples.concatenate([d.samples((config.resolved_val_dp(),), "nonoverlapping") for d in val_data])
    payload = fit_blind(config.model, train, config, val)
    payload["vo_error_covariance"] = vo_error_covariance(train_data)
    return payload


def config_dict(config: TrainConfig) -> dict:
    d = dict(config.__dict__)
    d["dps"] = list(config.dps)
    d["size"] = None if config.size is None else list(config.size)
    return d


def train_network(train_data: list, val_data: list, config: TrainConfig, out: Path | None = None,
                  resume: bool = False, progress=print) -> dict:
    """Train DPC-Net (``dpcnet`` or ``dpcnet-residual``) and return the best epoch's checkpoint payload.

    ``train_data``/``val_data``: lists of :class:`dpclite.learning.dataset.SequenceData`.
    ``out``: where to write the checkpoint after every epoch (best weights; ``out.last``
    holds the last epoch's full state for ``--resume``).
    """
    import torch
    from torch.utils.data import DataLoader

    from dpclite.learning.baselines import LinearCorrector
    from dpclite.learning.corrector import LOSSES, NetworkCorrector, loss_value, target_precision, target_scale
    from dpclite.learning.dataset import AUGMENTATIONS, CorrectionDataset, Normalisation
    from dpclite.learning.dpcnet import DPCNet
    from dpclite.learning.targets import CorrectionSamples

    if config.loss not in LOSSES:
        raise ValueError(f"--loss must be one of {sorted(LOSSES)}, got {config.loss!r}")
    if config.augment not in AUGMENTATIONS:
        raise ValueError(f"--augment must be one of {', '.join(AUGMENTATIONS)}, got {config.augment!r}")
    target = LOSSES[config.loss]
    mono = target != "pose"  # the paper's rotation and yaw variants see the left images only
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    train = training_samples(train_data, config)
    val = CorrectionSamples.concatenate([d.samples((config.resolved_val_dp(),), "nonoverlapping") for d in val_data])
    if len(train) < 8 or len(val) < 1:
        raise TrainingError(f"too few samples: {len(train)} for training, {len(val)} for validation "
                            f"(dp {list(config.dps)}, validation dp {config.resolved_val_dp()})")
    frames = {d.seq_id: d.frames for d in train_data + val_data}
    if len({f.shape[1:] for f in frames.values()}) != 1:
        raise ValueError("all sequences must have frames of the same size and camera")
    size = tuple(next(iter(frames.values())).shape[2:4])
    channels = next(iter(frames.values())).shape[-1] * (1 if mono else 2)
    norm = Normalisation.fit([d.frames for d in train_data], train, mono)
    linear = LinearCorrector().fit(train) if config.model == "dpcnet-residual" else None
    if linear is not None:  # the network scales to what the linear corrector leaves
        resid = train.T_target @ np.linalg.inv(_exp_xi(linear.predict(train.xi_vo)))
        scale = target_scale(resid, target)
    else:
        scale = target_scale(train.T_target, target)
    precision_np = target_precision(train.T_target, target)  # Sigma^-1: 6x6, 3x3 or (yaw) 1x1
    covariance = np.linalg.inv(precision_np)
    net = DPCNet(config.preset, channels, target, residual_dim=6 if linear is not None else 0, input_size=size)
    model = NetworkCorrector(net, scale, linear)
    device = _device()
    model.to(device)
    precision = torch.as_tensor(precision_np, dtype=torch.float32, device=device)
    optimiser = torch.optim.Adam(model.parameters(), lr=config.resolved_lr(), weight_decay=config.weight_decay)
    fingerprint = data_fingerprint(train, frames)
    history: list[dict] = []
    start_epoch, best = 0, None
    last_path = None if out is None else Path(str(out) + ".last")
    if resume:
        if last_path is None or not last_path.is_file():
            raise FileNotFoundError(f"--resume: no interrupted run at {last_path}")
        last = load_checkpoint(last_path)
        if last.get("data_fingerprint") != fingerprint:
            raise ValueError(f"--resume: {last_path} was trained on other data (fingerprint differs)")
        model.load_state_dict(last["last_state"])
        optimiser.load_state_dict(last["optimiser"])
        torch.set_rng_state(last["torch_rng"])
        rng = np.random.default_rng()
        rng.bit_generator.state = last["numpy_rng"]
        history, start_epoch, best = last["history"], last["epoch"], last.get("best")
    train_set = CorrectionDataset(train, frames, norm, mono, mirror=config.augment == "mirror")
    val_set = CorrectionDataset(val, frames, norm, mono)
    val_loader = DataLoader(val_set, batch_size=config.resolved_batch_size(), shuffle=False, num_workers=0)

    def run_epoch(loader, training: bool, epoch: int) -> float:
        model.train(training)
        total, count = 0.0, 0
        for batch, (x, xi_n, xi_raw, T, idx) in enumerate(loader):
            x, xi_n, xi_raw, T = x.to(device), xi_n.to(device), xi_raw.to(device), T.to(device)
            with torch.set_grad_enabled(training):
                out = model.output(x, xi_n, xi_raw)
                loss = loss_value(out, T, target, precision)
            value = float(loss.detach())
            if not math.isfinite(value):
                raise TrainingError(f"epoch {epoch + 1}, {'training' if training else 'validation'} batch "
                                    f"{batch + 1}: the loss is {value}; stopped, checkpoint left as it was")
            if training:
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
            total += value * len(idx)
            count += len(idx)
        return total / max(count, 1)

    t_start = time.perf_counter()
    if start_epoch == 0 and best is None:  # the untrained model: the identity (or the linear) correction
        v0 = run_epoch(val_loader, False, -1)
        history.append(dict(epoch=0, train_loss=None, val_loss=v0, seconds=0.0, samples_per_s=None))
        best = dict(epoch=0, val_loss=v0, state={k: v.detach().cpu().clone() for k, v in model.state_dict().items()})
        progress(f"epoch 0 (untrained): validation loss {v0:.4g}")
    for epoch in range(start_epoch, config.epochs):
        t0 = time.perf_counter()
        n = len(train_set)
        order = rng.permutation(n)
        if config.max_samples_per_epoch:
            order = order[: config.max_samples_per_epoch]
        loader = DataLoader(torch.utils.data.Subset(train_set, order.tolist()), batch_size=config.resolved_batch_size(),
                            shuffle=False, num_workers=0)
        tr = run_epoch(loader, True, epoch)
        va = run_epoch(val_loader, False, epoch)
        dt = time.perf_counter() - t0
        history.append(dict(epoch=epoch + 1, train_loss=tr, val_loss=va, seconds=dt, samples_per_s=len(order) / dt))
        if va < best["val_loss"]:
            best = dict(epoch=epoch + 1, val_loss=va,
                        state={k: v.detach().cpu().clone() for k, v in model.state_dict().items()})
        left = (config.epochs - epoch - 1) * (time.perf_counter() - t_start) / (epoch + 1 - start_epoch)
        progress(f"epoch {epoch + 1}/{config.epochs}: train loss {tr:.4g}, validation loss {va:.4g}, "
                 f"{len(order) / dt:.0f} samples/s, {dt:.1f} s, about {left:.0f} s left"
                 + ("  (best)" if best["epoch"] == epoch + 1 else ""))
        payload = _payload(config, target, model, best, norm, scale, linear, covariance, fingerprint, history,
                           epoch + 1, len(train), len(val))
        if out is not None:
            save_checkpoint(out, payload)
            save_checkpoint(last_path, {**payload, "last_state": model.state_dict(), "optimiser": optimiser.state_dict(),
                                        "torch_rng": torch.get_rng_state(), "numpy_rng": rng.bit_generator.state,
                                        "best": best})
    final = _payload(config, target, model, best, norm, scale, linear, covariance, fingerprint, history,
                     config.epochs, len(train), len(val))
    final["residual_covariance"] = residual_covariance(LoadedCorrector(final).predict(val, frames), val.T_target)
    final["vo_error_covariance"] = vo_error_covariance(train_data)
    if out is not None:
        save_checkpoint(out, final)
    return final


def _exp_xi(xi: np.ndarray) -> np.ndarray:
    from dpclite.geometry.lie import se3_exp

    return np.asarray(se3_exp(xi))


def _payload(config, target, model, best, norm, scale, linear, covariance, fingerprint, history, epoch,
             n_train, n_val) -> dict:
    return dict(format=CHECKPOINT_FORMAT, version=CHECKPOINT_VERSION, kind=config.model, target=target,
                config=config_dict(config), net_config=model.net.config(), state=best["state"],
                best_epoch=best["epoch"], best_val_loss=best["val_loss"], normalisation=norm.state(),
                out_scale=np.asarray(scale).tolist(), linear=None if linear is None else linear.state(),
                covariance=None if covariance is None else covariance.tolist(), data_fingerprint=fingerprint,
                history=history, epoch=epoch, n_train=n_train, n_val=n_val,
                camera=config.camera, size=list(model.net.input_size), mono=target != "pose")


# --------------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, type=Path, help="dataset root (KITTI layout: sequences/, poses/)")
    parser.add_argument("--train", required=True, nargs="+", metavar="NN", help="training sequences")
    parser.add_argument("--val", required=True, metavar="NN", help="validation sequence (picks the best epoch)")
    parser.add_argument("--model", default="dpcnet", choices=["dpcnet", "dpcnet-residual", "constant", "linear"])
    parser.add_argument("--loss", default="se3", choices=["se3", "so3", "yaw"],
                        help="se3: pose (eqs. 2-3), so3: rotation (eqs. 17-18), yaw: yaw angle")
    parser.add_argument("--dp", type=int, nargs="+", default=[3, 4, 5], help="training window lengths (default 3 4 5)")
    parser.add_argument("--val-dp", type=int, default=None, help="validation window length (default: the middle --dp)")
    parser.add_argument("--preset", default="small", choices=["small", "paper"])
    parser.add_argument("--epochs", type=int, default=None, help="default 8 (small scale) or 30 (full scale, the paper)")
    parser.add_argument("--batch-size", type=int, default=None, help="default 16 (small preset) or 64 (paper preset, the paper's)")
    parser.add_argument("--lr", type=float, default=None, help="Adam learning rate (default 1e-3 small, 1e-4 paper)")
    parser.add_argument("--size", default=None, help="network input HxW (default: the preset's, 32x96 or 120x400)")
    parser.add_argument("--camera", default="colour", choices=["gray", "colour"], help="images the network sees")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--augment", default="none", choices=["none", "mirror"],
                        help="mirror: also train on every sample seen by the mirrored rig (cameras swapped, images "
                             "flipped, motion and target mirrored); doubles an epoch")
    parser.add_argument("--max-samples", type=int, default=None, metavar="N",
                        help="at most N training windows per epoch (a fresh random draw each epoch; default all)")
    parser.add_argument("--trim", type=float, default=None, metavar="K",
                        help="beyond the paper: leave out of training the windows of gross VO failures, whose target "
                             "lies more than K robust standard deviations from the median in a component "
                             "(default: keep every window, as the paper)")
    parser.add_argument("--resume", action="store_true", help="continue the interrupted run of --out")
    parser.add_argument("--out", required=True, type=Path, metavar="MODEL.pt")


def main(args: argparse.Namespace) -> int:
    from dpclite import paths
    from dpclite.cli import require_positive, require_trim
    from dpclite.learning.images import parse_hw

    require_positive("--epochs", args.epochs)
    require_positive("--max-samples", args.max_samples)
    require_trim(args.trim)
    if any(dp < 1 for dp in args.dp):
        raise ValueError(f"--dp values must be >= 1, got {args.dp}")
    epochs = args.epochs or (30 if paths.is_full_scale() else 8)
    config = TrainConfig(model=args.model, loss=args.loss, dps=tuple(args.dp), val_dp=args.val_dp, preset=args.preset,
                         epochs=epochs, batch_size=args.batch_size, lr=args.lr, camera=args.camera, seed=args.seed,
                         augment=args.augment, max_samples_per_epoch=args.max_samples, trim=args.trim,
                         size=None if args.size is None else parse_hw(args.size))
    t0 = time.perf_counter()
    payload = train_from_data(args.data, args.train, [args.val], config, out=args.out, resume=args.resume,
                              progress=lambda m: print(m, file=sys.stderr, flush=True))
    if args.model in ("constant", "linear"):
        save_checkpoint(args.out, payload)
        print(f"{args.out}: {args.model} corrector fitted on {payload['n_train']} samples "
              f"({time.perf_counter() - t0:.1f} s)")
    else:
        print(f"{args.out}: {args.model} ({payload['target']}), best epoch {payload['best_epoch']} of "
              f"{payload['epoch']} (validation loss {payload['best_val_loss']:.4g}), {time.perf_counter() - t0:.0f} s")
    return 0


def train_from_data(root, train_ids, val_ids, config: TrainConfig, out: Path | None = None, resume: bool = False,
                    progress=print) -> dict:
    """Load the sequences (VO and resized frames cached) and fit ``config.model``."""
    from dpclite.datasets.kitti import normalise_seq_id
    from dpclite.learning.dataset import load_sequences
    from dpclite.learning.dpcnet import PRESETS

    train_ids = [normalise_seq_id(s) for s in train_ids]
    val_ids = [normalise_seq_id(s) for s in val_ids]
    overlap = sorted(set(train_ids) & set(val_ids))
    if overlap:
        raise ValueError(f"sequence(s) {', '.join(overlap)} are both in --train and --val")
    size = config.size or PRESETS[config.preset].input_size
    camera = None if config.model in ("constant", "linear") else config.camera
    progress(f"loading {len(train_ids) + len(val_ids)} sequence(s) from {root} (S-VO and resized frames, cached)")
    loaded = load_sequences(root, train_ids + val_ids, camera, size, progress=False)
    train_data, val_data = loaded[:len(train_ids)], loaded[len(train_ids):]
    if config.model in ("constant", "linear"):
        return fit_blind_from_data(train_data, val_data, config)
    return train_network(train_data, val_data, config, out=out, resume=resume, progress=progress)
