"""A trained DPC-Net as a corrector: network output -> SE(3) correction, and its loss.

The network's raw output is scaled by the spread of the training targets (so that each
output starts near unit size whatever its units), then read as

- ``pose``: ``xi = [rho; phi]``, loss: the SE(3) geodesic loss (eqs. 2-3, Method II
  backward, eq. 14) weighted by the inverse covariance of the training targets (eqs. 5-6);
- ``rotation``: ``phi``; the correction is ``[[exp(phi^), 0], [0, 1]]``; loss: the SO(3)
  loss (eqs. 17-18);
- ``yaw``: an angle about the camera's y axis; loss: the squared (wrapped) yaw error weighted
  by the inverse variance of the training targets' yaw (the 1-D ``Sigma^-1``, as eqs. 2 and 17).

``dpcnet-residual`` adds the output to a fixed :class:`LinearCorrector` prediction.
Every variant returns the full 6-vector ``xi`` of its correction ``exp(xi^)`` (eq. 4),
so every corrector applies the same way.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from dpclite.learning import losses
from dpclite.learning.baselines import LinearCorrector
from dpclite.learning.dpcnet import DPCNet

KINDS = ("dpcnet", "dpcnet-residual", "constant", "linear")
LOSSES = {"se3": "pose", "so3": "rotation", "yaw": "yaw"}


class NetworkCorrector(nn.Module):
    """DPC-Net with its output scaling (and, for ``dpcnet-residual``, its fixed linear base)."""

    def __init__(self, net: DPCNet, out_scale: np.ndarray, linear: LinearCorrector | None = None):
        super().__init__()
        self.net = net
        self.register_buffer("out_scale", torch.as_tensor(np.asarray(out_scale, dtype=np.float32)))
        self.residual = linear is not None
        if linear is not None:
            self.register_buffer("linear_A", torch.as_tensor(linear.A, dtype=torch.float32))

    @property
    def target(self) -> str:
        return self.net.target

    def output(self, images: torch.Tensor, xi_hat_norm: torch.Tensor, xi_hat: torch.Tensor) -> torch.Tensor:
        """The network's prediction in the target's own coordinates (6, 3 or 1 numbers)."""
        raw = self.net(images, xi_hat_norm if self.residual else None) * self.out_scale
        if self.residual:
            base = torch.cat([xi_hat, torch.ones_like(xi_hat[:, :1])], dim=1) @ self.linear_A
            raw = raw + _project(base, self.target)
        return raw

    def forward(self, images: torch.Tensor, xi_hat_norm: torch.Tensor, xi_hat: torch.Tensor) -> torch.Tensor:
        """``[B, 6]``: the correction ``xi`` (eq. 4) of each sample."""
        return embed(self.output(images, xi_hat_norm, xi_hat), self.target)


def _project(xi: torch.Tensor, target: str) -> torch.Tensor:
    if target == "pose":
        return xi
    if target == "rotation":
        return xi[:, 3:]
    return xi[:, 4:5]


def embed(out: torch.Tensor, target: str) -> torch.Tensor:
    """A target's coordinates as the 6-vector ``xi = [rho; phi]`` of its correction."""
    if target == "pose":
        return out
    zeros = torch.zeros(out.shape[0], 6, dtype=out.dtype, device=out.device)
    if target == "rotation":
        zeros[:, 3:] = out
    else:
        zeros[:, 4] = out[:, 0]
    return zeros


def target_scale(T_targets: np.ndarray, target: str) -> np.ndarray:
    """Spread of the training targets in the target's coordinates (the output scaling)."""
    from dpclite.geometry.lie import se3_log

    xi = np.asarray(se3_log(T_targets, check=False))
    if target == "pose":
        s = xi.std(axis=0)
    elif target == "rotation":
        s = xi[:, 3:].std(axis=0)
    else:
        s = np.atleast_1d(np.asarray(losses.yaw_angle(T_targets)).std())
    return np.where(s > 1e-9, s, 1e-3)


def target_precision(T_targets: np.ndarray, target: str) -> np.ndarray:
    """``Sigma^-1`` of the loss (eq. 2): the inverse covariance of the training targets (eqs. 5-6) in the
    target's coordinates: 6x6 for pose, 3x3 for rotation (eq. 17), 1x1 for yaw (the inverse of the
    targets' yaw variance, :func:`dpclite.learning.losses.yaw_variance`)."""
    if target == "pose":
        return np.linalg.inv(np.asarray(losses.correction_covariance(T_targets), dtype=np.float64))
    if target == "rotation":
        return np.linalg.inv(np.asarray(losses.correction_covariance(T_targets[:, :3, :3]), dtype=np.float64))
    if target == "yaw":
        return np.array([[1.0 / losses.yaw_variance(T_targets)]])
    raise ValueError(f"target must be one of {sorted(set(LOSSES.values()))}, got {target!r}")


def target_coordinates(xi: torch.Tensor, target: str) -> torch.Tensor:
    """The inverse of :func:`embed`: a correction's 6-vector ``xi`` in the target's coordinates (6, 3 or 1)."""
    return _project(xi, target)


def loss_value(out: torch.Tensor, T_target: torch.Tensor, target: str, precision: torch.Tensor | None) -> torch.Tensor:
    """The paper's loss of a batch for the target kind (see the module docstring). ``precision``: the
    target's ``Sigma^-1`` (:func:`target_precision`); for yaw None gives the raw mean squared error."""
    if target == "pose":
        return losses.se3_geodesic_loss(out, T_target, precision)
    if target == "rotation":
        return losses.so3_geodesic_loss(out, T_target[:, :3, :3], precision)
    return losses.yaw_loss(out[:, 0], T_target, precision)
