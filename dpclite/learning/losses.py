"""The correction losses of DPC-Net (paper eqs. 2-3, 5-7, 10, 14, 17-18) and the yaw loss.

Chapter 2 (``notebooks/02_se3_loss_jacobians.ipynb``) derives and checks everything here.

- :func:`correction_covariance`: the empirical covariance of the target corrections in Lie
  algebra coordinates (eqs. 5-6).
- :func:`se3_geodesic_loss` / :func:`so3_geodesic_loss`: the loss
  ``mean_b 0.5 g_b^T Sigma^-1 g_b`` with ``g = log(exp(xi) T*^-1)`` (eqs. 2-3, 17-18), as a
  ``torch.autograd.Function`` whose backward is the analytic chain rule (eq. 7) with either
  Jacobian of ``g``: ``"method2"`` (eq. 14, exact) or ``"method1"`` (eq. 10, exact only at
  ``xi = 0``).
- :func:`se3_error_jacobian` / :func:`so3_error_jacobian`: those Jacobians ``dg/dxi`` as
  matrices, to inspect and compare them.
- :func:`yaw_angle`, :func:`yaw_variance` and :func:`yaw_loss`: the one-degree-of-freedom
  variant (paper, section "Yaw"), its loss weighted by the inverse variance of the training
  targets' yaw like eqs. 2 and 17 by the inverse covariance of eqs. 5-6.

Tangent order is ``[rho; phi]`` (translation first); ``J`` is the left Jacobian (``notebooks/00_notation.md``).
All Lie group operations come from :mod:`dpclite.lie`.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from dpclite.geometry import lie

__all__ = [
    "JACOBIAN_METHODS", "correction_covariance", "se3_geodesic_loss", "so3_geodesic_loss",
    "se3_error", "so3_error", "se3_error_jacobian", "so3_error_jacobian",
    "yaw_angle", "wrap_angle", "yaw_variance", "yaw_loss",
]

JACOBIAN_METHODS = ("method1", "method2")
_SE3_NAMES = ("rho_x", "rho_y", "rho_z", "phi_x", "phi_y", "phi_z")
_SO3_NAMES = ("phi_x", "phi_y", "phi_z")
#: Relative eigenvalue below which a covariance counts as singular (condition number > 1e12).
SINGULAR_RTOL = 1e-12


# --------------------------------------------------------------------------- helpers
def _check_method(jacobian: str) -> str:
    if jacobian not in JACOBIAN_METHODS:
        raise ValueError(
            f"jacobian must be one of {JACOBIAN_METHODS} ('method2' = eq. 14, exact; "
            f"'method1' = eq. 10, exact only at xi = 0), got {jacobian!r}"
        )
    return jacobian


def _like(x, ref: torch.Tensor, name: str) -> torch.Tensor:
    """``x`` (numpy or torch) as a tensor with ``ref``'s dtype and device."""
    if isinstance(x, torch.Tensor):
        return x.to(dtype=ref.dtype, device=ref.device)
    try:
        return torch.as_tensor(np.asarray(x, dtype=np.float64), dtype=ref.dtype, device=ref.device)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name}: expected a torch tensor or numpy array, got {type(x).__name__}") from exc


class _Group:
    """The few Lie operations the loss needs, for SE(3) (dim 6) or SO(3) (dim 3)."""

    def __init__(self, name: str):
        self.name = name
        if name == "se3":
            self.dim, self.mat = 6, 4
            self.exp = lie.se3_exp
            self.log = lambda T: lie.se3_log(T, check=False)  # inputs validated once, in _prepare
            self.check = lie.check_pose
            self.jac, self.inv_jac = lie.se3_left_jacobian, lie.se3_inv_left_jacobian
            self.inv = lie.se3_inv
        else:
            self.dim, self.mat = 3, 3
            self.exp = lie.so3_exp
            self.log = lambda C: lie.so3_log(C, check=False)
            self.check = lie.check_rotation
            self.jac, self.inv_jac = lie.so3_left_jacobian, lie.so3_inv_left_jacobian
            self.inv = lambda C: C.transpose(-1, -2)


_SE3 = _Group("se3")
_SO3 = _Group("so3")


def _prepare(group: _Group, xi, target, precision, func: str, xi_name: str, target_name: str):
    """Validate and convert the loss inputs; returns (xi [B,d], target [B,m,m], precision [d,d])."""
    d, m = group.dim, group.mat
    if not isinstance(xi, torch.Tensor):
        raise TypeError(f"{func}: {xi_name} must be a torch tensor (it receives the gradient), "
                        f"got {type(xi).__name__}")
    if not xi.dtype.is_floating_point:
        raise TypeError(f"{func}: {xi_name} must be float32 or float64, got {xi.dtype}")
    if xi.ndim != 2 or xi.shape[-1] != d or xi.shape[0] == 0:
        raise ValueError(f"{func}: {xi_name} must have shape [B, {d}] with B >= 1, got {list(xi.shape)}")
    target = _like(target, xi, target_name)
    if target.shape != (xi.shape[0], m, m):
        raise ValueError(f"{func}: {target_name} must have shape [B, {m}, {m}] with B = "
                         f"{xi.shape[0]} (the batch of {xi_name}), got {list(target.shape)}")
    group.check(target, name=f"{func}: {target_name}")
    precision = _like(precision, xi, "precision")
    if precision.shape != (d, d):
        raise ValueError(f"{func}: precision (the inverse covariance Sigma^-1) must be "
                         f"{d}x{d}, got {list(precision.shape)}")
    p = precision.detach()
    if not torch.allclose(p, p.transpose(0, 1), rtol=1e-5, atol=1e-8 * float(p.abs().max())):
        raise ValueError(f"{func}: precision must be symmetric (it is an inverse covariance)")
    return xi, target, precision


def _checked_target(group: _Group, target, ref: torch.Tensor, func: str, name: str) -> torch.Tensor:
    target = _like(target, ref, name)
    group.check(target, name=f"{func}: {name}")
    return target


def _error(group: _Group, xi: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """``g = log(exp(xi) T*^-1)`` (eq. 3 / eq. 18), batched."""
    return group.log(group.exp(xi) @ group.inv(target))


def _error_jacobian(group: _Group, xi: torch.Tensor, g: torch.Tensor, target_log: torch.Tensor,
                    method: str) -> torch.Tensor:
    """``dg/dxi`` [B,d,d]: eq. 14 ``J^-1(g) J(xi)`` or eq. 10 ``J^-1(-xi*)``."""
    if method == "method2":
        return group.inv_jac(g) @ group.jac(xi)
    return group.inv_jac(-target_log)


class _GeodesicLoss(torch.autograd.Function):
    """``mean_b 0.5 g_b^T P g_b`` (eq. 2 / 17) with the analytic backward of eq. 7."""

    @staticmethod
    def forward(ctx, xi, target, precision, group, method):
        g = _error(group, xi, target)
        sym = 0.5 * (precision + precision.transpose(0, 1))
        pg = g @ sym  # [B, d]: rows are (P g_b)^T
        loss = 0.5 * (pg * g).sum(-1).mean()
        target_log = group.log(target) if method == "method1" else None
        ctx.group, ctx.method = group, method
        ctx.save_for_backward(xi, g, pg, target_log if target_log is not None else g)
        return loss

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_out):
        xi, g, pg, target_log = ctx.saved_tensors
        batch = xi.shape[0]
        grad_xi = grad_precision = None
        if ctx.needs_input_grad[0]:
            dg_dxi = _error_jacobian(ctx.group, xi, g, target_log, ctx.method)  # [B, d, d]
            # eq. 7: dL/dxi = g^T P dg/dxi, i.e. (dg/dxi)^T P g as a column; mean over the batch.
            grad_xi = (dg_dxi.transpose(-1, -2) @ pg.unsqueeze(-1)).squeeze(-1)
            grad_xi = grad_xi * (grad_out / batch)
        if ctx.needs_input_grad[2]:
            grad_precision = 0.5 * (g.transpose(0, 1) @ g) * (grad_out / batch)
        return grad_xi, None, grad_precision, None, None


# --------------------------------------------------------------------------- covariance
def correction_covariance(T_targets):
    """Sample covariance (``1/(N-1)``) of the target corrections' log coordinates (eqs. 5-6).

    The spread is taken about the mean ``xi*_bar`` of eq. 6 (like ``np.cov``), not the second
    moment about zero, so a biased estimator's mean correction is not counted as spread. It is
    the spread of the *targets*, which eq. 2 uses (as its inverse) to normalise ``g``.

    ``T_targets``: ``[N, 4, 4]`` poses -> 6x6 covariance of ``xi*_i = log(T*_i)`` (order
    ``[rho; phi]``), or ``[N, 3, 3]`` rotations -> 3x3 covariance of ``phi*_i = log(C*_i)``.
    numpy or torch in, the same type (and dtype) back; computed in float64 internally.
    Raises ValueError for fewer than 2 targets or a singular (or numerically singular,
    condition number > 1e12) result, which could not be inverted into the loss's precision.
    """
    func = "correction_covariance"
    is_torch = isinstance(T_targets, torch.Tensor)
    if is_torch:
        out_dtype, device = T_targets.dtype, T_targets.device
        T = T_targets.detach().to(torch.float64)
    else:
        T = np.asarray(T_targets)
        out_dtype = T.dtype if T.dtype in (np.float32, np.float64) else np.float64
        T = T.astype(np.float64)
    if T.ndim != 3 or T.shape[1:] not in ((4, 4), (3, 3)):
        raise ValueError(f"{func}: T_targets must be [N, 4, 4] poses or [N, 3, 3] rotations, "
                         f"got shape {list(T.shape)}")
    n, m = T.shape[0], T.shape[1]
    d, names = (6, _SE3_NAMES) if m == 4 else (3, _SO3_NAMES)
    if n < 2:
        raise ValueError(f"{func}: need at least 2 target corrections for a sample covariance "
                         f"(1/(N-1), eq. 5), got N = {n}; pass more targets (at least {d + 1} "
                         f"for an invertible {d}x{d} covariance)")
    xi = lie.se3_log(T) if m == 4 else lie.so3_log(T)
    xi = xi.cpu().numpy() if is_torch else np.asarray(xi)
    centred = xi - xi.mean(axis=0)
    cov = centred.T @ centred / (n - 1)
    eigval, eigvec = np.linalg.eigh(cov)
    if not eigval[-1] > 0 or eigval[0] <= SINGULAR_RTOL * eigval[-1]:
        if n <= d:
            why = (f"N = {n} targets span at most {n - 1} of the {d} dimensions; pass at least "
                   f"{d + 1} targets, and more varied ones")
        else:
            direction = ", ".join(f"{c:+.2f} {nm}" for c, nm in zip(eigvec[:, 0], names) if abs(c) > 0.1)
            why = (f"the {n} targets (almost) do not vary along the direction [{direction}] "
                   f"(smallest/largest eigenvalue {eigval[0]:.3g}/{eigval[-1]:.3g}); pass more "
                   f"targets, or more varied ones")
        raise ValueError(f"{func}: the {d}x{d} covariance is singular and cannot be inverted into "
                         f"the loss's precision: {why}")
    if is_torch:
        return torch.as_tensor(cov, dtype=out_dtype, device=device)
    return cov.astype(out_dtype)


# --------------------------------------------------------------------------- SE(3) / SO(3) losses
def se3_geodesic_loss(xi_pred: torch.Tensor, T_target, precision, jacobian: str = "method2") -> torch.Tensor:
    """SE(3) correction loss (eqs. 2-3): ``mean_b 0.5 g_b^T Sigma^-1 g_b``, ``g = log(exp(xi) T*^-1)``.

    ``xi_pred`` ``[B, 6]`` (torch, ``[rho; phi]``), ``T_target`` ``[B, 4, 4]`` and ``precision``
    ``Sigma^-1`` ``[6, 6]`` (torch or numpy; cast to ``xi_pred``'s dtype). Returns a scalar.
    The backward is analytic (eq. 7) with ``dg/dxi`` from ``jacobian``: ``"method2"`` (eq. 14,
    ``J^-1(g) J(xi)``, the exact derivative) or ``"method1"`` (eq. 10, ``J^-1(-xi*)``,
    ``xi* = log(T*)``, exact only at ``xi = 0``). ``precision`` may require grad (its gradient
    is ``mean_b 0.5 g_b g_b^T``); it must be symmetric and should be positive definite. The
    backward is first-order only (no double backward). ``g`` must stay below pi in rotation,
    where the log is smooth.
    """
    _check_method(jacobian)
    xi, target, precision = _prepare(_SE3, xi_pred, T_target, precision,
                                     "se3_geodesic_loss", "xi_pred", "T_target")
    return _GeodesicLoss.apply(xi, target, precision, _SE3, jacobian)


def so3_geodesic_loss(phi_pred: torch.Tensor, C_target, precision, jacobian: str = "method2") -> torch.Tensor:
    """SO(3) correction loss (eqs. 17-18): ``mean_b 0.5 g_b^T Sigma^-1 g_b``, ``g = log(exp(phi) C*^-1)``.

    ``phi_pred`` ``[B, 3]`` (torch), ``C_target`` ``[B, 3, 3]``, ``precision`` ``[3, 3]``. The
    backward uses the SO(3) analogues (eqs. 19-20) of eq. 14 (``"method2"``) or eq. 10
    (``"method1"``).
    """
    _check_method(jacobian)
    phi, target, precision = _prepare(_SO3, phi_pred, C_target, precision,
                                      "so3_geodesic_loss", "phi_pred", "C_target")
    return _GeodesicLoss.apply(phi, target, precision, _SO3, jacobian)


def se3_error(xi_pred: torch.Tensor, T_target) -> torch.Tensor:
    """``g(xi) = log(exp(xi) T*^-1)`` (eq. 3), ``[B, 6]``; differentiable by autograd through lie."""
    return _error(_SE3, xi_pred, _checked_target(_SE3, T_target, xi_pred, "se3_error", "T_target"))


def so3_error(phi_pred: torch.Tensor, C_target) -> torch.Tensor:
    """``g(phi) = log(exp(phi) C*^-1)`` (eq. 18), ``[B, 3]``."""
    return _error(_SO3, phi_pred, _checked_target(_SO3, C_target, phi_pred, "so3_error", "C_target"))


def se3_error_jacobian(xi_pred: torch.Tensor, T_target, jacobian: str = "method2") -> torch.Tensor:
    """``dg/dxi`` ``[B, 6, 6]`` as used by the backward: eq. 14 (``"method2"``) or eq. 10 (``"method1"``)."""
    _check_method(jacobian)
    xi = xi_pred.detach()
    target = _checked_target(_SE3, T_target, xi, "se3_error_jacobian", "T_target")
    g = _error(_SE3, xi, target)
    return _error_jacobian(_SE3, xi, g, _SE3.log(target), jacobian)


def so3_error_jacobian(phi_pred: torch.Tensor, C_target, jacobian: str = "method2") -> torch.Tensor:
    """``dg/dphi`` ``[B, 3, 3]``: the SO(3) analogue of eq. 14 or eq. 10."""
    _check_method(jacobian)
    phi = phi_pred.detach()
    target = _checked_target(_SO3, C_target, phi, "so3_error_jacobian", "C_target")
    g = _error(_SO3, phi, target)
    return _error_jacobian(_SO3, phi, g, _SO3.log(target), jacobian)


# --------------------------------------------------------------------------- yaw
def yaw_angle(R):
    """Yaw of a rotation (or of a pose's rotation block), in rad, in (-pi, pi].

    Yaw is the rotation about the camera's y axis (which points down in KITTI; x right,
    z forward). Decompose ``R = R_y(yaw) R_x(pitch) R_z(roll)`` with the elementary
    rotations ``R_y(a) = [[cos a, 0, sin a], [0, 1, 0], [-sin a, 0, cos a]]`` etc.; the third
    column of ``R`` (where ``R`` sends the forward axis z) is then
    ``[sin(yaw) cos(pitch), -sin(pitch), cos(yaw) cos(pitch)]``, so
    ``yaw = atan2(R[0, 2], R[2, 2])``: the heading of the rotated optical axis in the
    horizontal x-z plane. Positive yaw turns z towards +x (to the right, seen from above).
    For a pure yaw rotation ``R_y(a)`` it returns ``a`` (wrapped). Undefined at pitch = +-90 deg.
    ``R``: ``[..., 3, 3]`` or ``[..., 4, 4]``, numpy or torch; returns ``[...]``.
    """
    if R.shape[-2:] not in ((3, 3), (4, 4)):
        raise ValueError(f"yaw_angle: expected [..., 3, 3] rotations or [..., 4, 4] poses, "
                         f"got shape {list(R.shape)}")
    if isinstance(R, torch.Tensor):
        return torch.atan2(R[..., 0, 2], R[..., 2, 2])
    R = np.asarray(R)
    return np.arctan2(R[..., 0, 2], R[..., 2, 2])


def wrap_angle(a):
    """Wrap angles to (-pi, pi] (numpy or torch); the derivative is 1 everywhere it is defined."""
    if isinstance(a, torch.Tensor):
        return math.pi - torch.remainder(math.pi - a, 2 * math.pi)
    return math.pi - np.remainder(math.pi - np.asarray(a), 2 * math.pi)


def yaw_variance(T_targets) -> float:
    """Sample variance (``1/(N-1)``) of the target corrections' yaw about their mean: the 1-D analogue of
    eqs. 5-6, whose inverse weights :func:`yaw_loss` (as eqs. 2 and 17 weight the pose and rotation losses).

    ``T_targets``: ``[N, 4, 4]`` poses or ``[N, 3, 3]`` rotations, numpy or torch; their yaw from
    :func:`yaw_angle`, in float64. The spread is taken about the circular mean and every deviation
    wrapped to (-pi, pi], so targets either side of +-pi count as close. Returns a Python float.
    Raises ValueError for fewer than 2 targets or yaws that do not vary (a variance of at most
    :data:`SINGULAR_RTOL` times the largest squared yaw: equal up to rounding), which could not be
    inverted into the loss's precision.
    """
    func = "yaw_variance"
    if isinstance(T_targets, torch.Tensor):
        T = T_targets.detach().to(torch.float64).cpu().numpy()
    else:
        T = np.asarray(T_targets, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] not in ((4, 4), (3, 3)):
        raise ValueError(f"{func}: T_targets must be [N, 4, 4] poses or [N, 3, 3] rotations, "
                         f"got shape {list(T.shape)}")
    n = T.shape[0]
    if n < 2:
        raise ValueError(f"{func}: need at least 2 target corrections for a sample variance (1/(N-1)), got N = {n}")
    yaw = yaw_angle(T)
    centre = math.atan2(float(np.sin(yaw).mean()), float(np.cos(yaw).mean()))
    dev = wrap_angle(yaw - centre)
    dev = dev - dev.mean()  # the mean of eq. 6 (the circular one is only its starting point)
    var = float(dev @ dev / (n - 1))
    if not (var > 0 and var > SINGULAR_RTOL * float(np.abs(yaw).max()) ** 2):
        raise ValueError(f"{func}: the {n} targets' yaw does not vary (variance {var:.3g} rad^2) and cannot be "
                         f"inverted into the loss's precision; pass more targets, or more varied ones")
    return var


def _yaw_precision(precision, ref: torch.Tensor) -> torch.Tensor:
    """``precision`` (a number, or any array or tensor of one element) as a 0-d tensor like ``ref``."""
    p = _like(precision, ref, "precision")
    if p.numel() != 1:
        raise ValueError(f"yaw_loss: precision (1 / the yaw variance, the 1-D Sigma^-1) must be one number "
                         f"(a scalar, [1] or [1, 1]), got shape {list(p.shape)}")
    p = p.reshape(())
    value = float(p.detach())
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"yaw_loss: precision (1 / the yaw variance) must be a positive finite number, got {value}")
    return p


def yaw_loss(yaw_pred: torch.Tensor, T_target, precision=None) -> torch.Tensor:
    """Weighted mean squared yaw error ``mean_b p wrap(yaw_pred_b - yaw(T*_b))^2`` (paper, section "Yaw").

    ``yaw_pred`` ``[B]`` (torch, rad); ``T_target`` ``[B, 4, 4]`` or ``[B, 3, 3]`` (torch or numpy),
    its yaw from :func:`yaw_angle`. The difference is wrapped to (-pi, pi], so a prediction of
    ``pi - 0.1`` for a target of ``-pi + 0.1`` costs ``0.2^2``, not ``(2 pi - 0.2)^2``.

    ``precision`` ``p``: the inverse of the training targets' yaw variance (:func:`yaw_variance`),
    the 1-D ``Sigma^-1`` with which eqs. 2 and 17 weight the pose and rotation losses (eqs. 5-6);
    a number, or an array or tensor of one element (``[1]``, ``[1, 1]``), positive and finite. It
    makes the loss dimensionless: the untrained network's loss is about ``1 + mean^2 / var``
    whatever the targets' spread, and its gradients are of order 1, where the raw loss of targets
    spread by 2e-4 rad is ~1e-7 rad^2 and the small DPC-Net's gradients are ~1e-8 at most, at
    Adam's epsilon (1e-8): its weights barely move (``tests/test_learning.py``). The factor is
    ``p``, not the ``p / 2`` of eq. 2: the paper's yaw loss is a mean squared error, a constant
    factor apart. ``None`` (the default): ``p = 1``, the raw mean squared error in rad^2.
    """
    if not isinstance(yaw_pred, torch.Tensor) or not yaw_pred.dtype.is_floating_point:
        raise TypeError("yaw_loss: yaw_pred must be a float torch tensor of shape [B]")
    target = _like(T_target, yaw_pred, "T_target")
    if yaw_pred.ndim != 1 or target.ndim != 3 or target.shape[0] != yaw_pred.shape[0] \
            or target.shape[1:] not in ((3, 3), (4, 4)):
        raise ValueError(f"yaw_loss: yaw_pred must be [B] and T_target [B, 4, 4] or [B, 3, 3]; "
                         f"got {list(yaw_pred.shape)} and {list(target.shape)}")
    mse = (wrap_angle(yaw_pred - yaw_angle(target)) ** 2).mean()
    return mse if precision is None else _yaw_precision(precision, yaw_pred) * mse
