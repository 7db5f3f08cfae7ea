"""Trained correctors on disk: one file format for ``train`` (which writes it) and ``correct`` (which reads it).

A checkpoint (``MODEL.pt``) is a dict saved with ``torch.save``: ``format`` (:data:`CHECKPOINT_FORMAT`),
``version`` (:data:`CHECKPOINT_VERSION`), the corrector's ``kind`` (``constant``, ``linear``, ``dpcnet``,
``dpcnet-residual``) and ``target`` (pose, rotation, yaw), its weights or least-squares state, the
image normalisation, the loss's ``covariance`` (the Sigma of eqs. 2-3, 17-18 or the yaw variance) and
the training history. :class:`LoadedCorrector` turns one back into a corrector that predicts the
window corrections ``xi`` of eq. 4. :mod:`dpclite.learning.train` and :mod:`dpclite.learning.correct`
both import this module; neither imports the other.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

CHECKPOINT_FORMAT = "dpclite-corrector"
CHECKPOINT_VERSION = 1


def save_checkpoint(path: Path, payload: dict) -> None:
    """Write atomically: a crash leaves the previous file whole."""
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
    torch.save(payload, tmp)
    tmp.replace(path)


def load_checkpoint(path: Path) -> dict:
    import torch

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such model file")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # a truncated or foreign file
        raise ValueError(f"{path}: not a readable model file ({type(err).__name__}: {err})") from None
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not a dpclite model (made by python -m dpclite train)")
    if payload.get("version") != CHECKPOINT_VERSION:
        raise ValueError(f"{path}: model format version {payload.get('version')}, this code reads {CHECKPOINT_VERSION}")
    return payload



class LoadedCorrector:
    """A corrector read from ``MODEL.pt`` (any kind), predicting ``xi`` ``[N, 6]`` for samples."""

    def __init__(self, payload: dict, source: str = "model"):
        self.payload = payload
        self.source = source
        self.kind = payload["kind"]
        self.target = payload.get("target", "pose")
        self.camera = payload.get("camera")
        self.size = None if payload.get("size") is None else tuple(payload["size"])
        self._blind = None
        self._model = None
        if self.kind in ("constant", "linear"):
            from dpclite.learning.baselines import BLIND

            self._blind = BLIND[self.kind].from_state(payload["state"])

    @property
    def sees_images(self) -> bool:
        return self._blind is None

    def _network(self):
        if self._model is None:
            import torch

            from dpclite.learning.baselines import LinearCorrector
            from dpclite.learning.corrector import NetworkCorrector
            from dpclite.learning.dpcnet import from_config

            p = self.payload
            linear = None if p.get("linear") is None else LinearCorrector.from_state(p["linear"])
            model = NetworkCorrector(from_config(p["net_config"]), np.asarray(p["out_scale"]), linear)
            model.load_state_dict(p["state"])
            model.eval()
            self._model = model
            self._torch = torch
        return self._model

    def loss_precision(self) -> np.ndarray:
        """``Sigma^-1`` of the model's loss, from the training targets' ``Sigma`` stored with it (``covariance``):
        6x6 (pose), 3x3 (rotation) or 1x1 (yaw: the inverse of the targets' yaw variance)."""
        cov = self.payload.get("covariance")
        if cov is None:
            raise ValueError(f"{self.source}: no loss covariance stored with the model (a yaw model trained before "
                             f"the yaw loss was weighted); retrain it")
        return np.linalg.inv(np.asarray(cov, dtype=np.float64))

    def loss(self, samples, frames: dict | None = None) -> float:
        """The model's training loss (eqs. 2-3, 17-18, or the weighted yaw loss) on ``samples``, weighted as in
        training (:meth:`loss_precision`); the model in evaluation mode, as training's validation loss."""
        import torch

        from dpclite.learning.corrector import loss_value, target_coordinates

        xi = torch.as_tensor(self.predict(samples, frames), dtype=torch.float64)
        T = torch.as_tensor(samples.T_target, dtype=torch.float64)
        P = torch.as_tensor(self.loss_precision(), dtype=torch.float64)
        return float(loss_value(target_coordinates(xi, self.target), T, self.target, P))

    def predict(self, samples, frames: dict | None = None, batch_size: int = 128,
                shuffle_images: np.random.Generator | None = None) -> np.ndarray:
        """``xi`` ``[N, 6]`` (float64) of every sample. ``frames``: seq id -> resized frames (networks only).

        ``shuffle_images``: a generator to permute the image quads among the samples (the
        control that shows whether a network uses its images).
        """
        if self._blind is not None:
            return self._blind.predict(samples.xi_vo)
        from dpclite.learning.dataset import CorrectionDataset, Normalisation

        if frames is None:
            raise ValueError(f"{self.source}: a {self.kind} model needs the sequence's images")
        model = self._network()
        torch = self._torch
        norm = Normalisation.from_state(self.payload["normalisation"])
        ds = CorrectionDataset(samples, frames, norm, mono=self.payload.get("mono", False))
        order = np.arange(len(ds)) if shuffle_images is None else shuffle_images.permutation(len(ds))
        out = []
        with torch.no_grad():
            for a in range(0, len(ds), batch_size):
                idx = range(a, min(a + batch_size, len(ds)))
                x = torch.stack([ds[int(order[k])][0] for k in idx])
                xi_n = ds.xi_hat_norm[list(idx)]
                xi = ds.xi_hat[list(idx)]
                out.append(model(x, xi_n, xi).double().numpy())
        return np.concatenate(out) if out else np.zeros((0, 6))


def load_corrector(path) -> LoadedCorrector:
    """The corrector saved at ``path`` (any kind)."""
    return LoadedCorrector(load_checkpoint(Path(path)), str(path))
