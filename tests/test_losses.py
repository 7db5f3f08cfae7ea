"""Tests for dpclite.losses: the correction losses (eqs. 2-3, 5-7, 10, 14, 17-18) and the yaw loss."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from dpclite import lie
from dpclite.losses import (
    correction_covariance,
    se3_error,
    se3_error_jacobian,
    se3_geodesic_loss,
    so3_error_jacobian,
    so3_geodesic_loss,
    wrap_angle,
    yaw_angle,
    yaw_loss,
)

torch.set_num_threads(2)
F64 = torch.float64


# --------------------------------------------------------------------------- fixtures / helpers
def random_directions(rng, n, dim=3):
    v = rng.normal(size=(n, dim))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def random_se3_vectors(rng, n, max_angle=1.0, max_trans=1.0):
    """xi = [rho; phi] with |phi| uniform in [0, max_angle] rad and |rho| in [0, max_trans] m."""
    rho = random_directions(rng, n) * rng.uniform(0, max_trans, size=(n, 1))
    phi = random_directions(rng, n) * rng.uniform(0, max_angle, size=(n, 1))
    return np.concatenate([rho, phi], axis=1)


def random_spd(rng, dim):
    """A random symmetric positive-definite matrix with condition number around 10."""
    q, _ = np.linalg.qr(rng.normal(size=(dim, dim)))
    return q @ np.diag(rng.uniform(0.5, 5.0, size=dim)) @ q.T


def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def central_difference_grad(loss_fn, x, h=1e-6):
    """Central finite differences of a scalar function of a [B, d] float64 tensor."""
    grad = torch.zeros_like(x)
    with torch.no_grad():
        for b in range(x.shape[0]):
            for k in range(x.shape[1]):
                xp, xm = x.clone(), x.clone()
                xp[b, k] += h
                xm[b, k] -= h
                grad[b, k] = (loss_fn(xp) - loss_fn(xm)) / (2 * h)
    return grad


def analytic_grad(loss_fn, x):
    x = x.clone().requires_grad_(True)
    loss_fn(x).backward()
    return x.grad


# --------------------------------------------------------------------------- SE(3) gradient (eq. 14)
@pytest.mark.parametrize("max_size", [1e-3, 0.3, 1.0])
def test_se3_method2_gradient_matches_central_differences(rng, max_size):
    targets = torch.as_tensor(lie.se3_exp(random_se3_vectors(rng, 6, max_size, max_size)))
    xi = torch.as_tensor(random_se3_vectors(rng, 6, max_size, max_size))
    precision = torch.as_tensor(random_spd(rng, 6))

    def loss_fn(x):
        return se3_geodesic_loss(x, targets, precision, jacobian="method2")

    fd = central_difference_grad(loss_fn, xi)
    an = analytic_grad(loss_fn, xi)
    assert torch.max(torch.abs(an - fd)) < 1e-8
    assert torch.max(torch.abs(an)) > 1e-4 * max_size  # a real, non-trivial gradient was compared


def test_so3_method2_gradient_matches_central_differences(rng):
    targets = torch.as_tensor(lie.so3_exp(random_directions(rng, 6) * rng.uniform(0, 1, (6, 1))))
    phi = torch.as_tensor(random_directions(rng, 6) * rng.uniform(0, 1, (6, 1)))
    precision = torch.as_tensor(random_spd(rng, 3))

    def loss_fn(x):
        return so3_geodesic_loss(x, targets, precision)

    fd = central_difference_grad(loss_fn, phi)
    an = analytic_grad(loss_fn, phi)
    assert torch.max(torch.abs(an - fd)) < 1e-8
    assert torch.max(torch.abs(an)) > 1e-3


def test_method2_equals_autograd_through_lie(rng):
    """Eq. 14 against torch autograd through lie.se3_exp / se3_log: an independent derivative."""
    targets = torch.as_tensor(lie.se3_exp(random_se3_vectors(rng, 5)))
    xi = torch.as_tensor(random_se3_vectors(rng, 5))
    analytic = se3_error_jacobian(xi, targets, "method2")
    for b in range(5):
        auto = torch.autograd.functional.jacobian(lambda x: se3_error(x[None], targets[b:b + 1])[0], xi[b])
        assert torch.max(torch.abs(analytic[b] - auto)) < 1e-10


@pytest.mark.parametrize("group", [pytest.param("se3", marks=pytest.mark.slow), "so3"])
def test_gradcheck_passes_for_method2(rng, group):
    if group == "se3":
        targets = torch.as_tensor(lie.se3_exp(random_se3_vectors(rng, 4)))
        x = torch.as_tensor(random_se3_vectors(rng, 4)).requires_grad_(True)
        fn = se3_geodesic_loss
    else:
        targets = torch.as_tensor(lie.so3_exp(random_directions(rng, 4) * rng.uniform(0, 1, (4, 1))))
        x = torch.as_tensor(random_directions(rng, 4) * rng.uniform(0, 1, (4, 1))).requires_grad_(True)
        fn = so3_geodesic_loss
    # gradcheck perturbs one entry at a time, so pass the precision as L L^T (symmetric by construction)
    factor = torch.as_tensor(np.linalg.cholesky(random_spd(rng, x.shape[1]))).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda a, L: fn(a, targets, L @ L.T, jacobian="method2"), (x, factor),
                                    eps=1e-6, atol=1e-8, rtol=1e-6)


def test_gradcheck_rejects_method1_away_from_zero(rng):
    """The same check flags eq. 10 when xi is not small: gradcheck can fail."""
    targets = torch.as_tensor(lie.se3_exp(random_se3_vectors(rng, 4, 1.0, 1.0)))
    x = torch.as_tensor(random_se3_vectors(rng, 4, 1.0, 1.0)).requires_grad_(True)
    precision = torch.eye(6, dtype=F64)
    ok = torch.autograd.gradcheck(lambda a: se3_geodesic_loss(a, targets, precision, jacobian="method1"),
                                  (x,), eps=1e-6, atol=1e-8, rtol=1e-6, raise_exception=False)
    assert not ok


# --------------------------------------------------------------------------- Method I vs Method II
@pytest.mark.parametrize("group", ["se3", "so3"])
def test_method1_equals_method2_at_zero_and_departs_as_prediction_grows(rng, group):
    """Eq. 10 is eq. 14 at xi = 0 (eqs. 15-16); away from 0 they differ, more as |xi| grows.

    The predictions xi = s u move along a direction u that is not parallel to the target's xi*
    (along xi* itself everything commutes and the SO(3) gradients happen to coincide).
    """
    if group == "se3":
        xi_star = torch.tensor([[0.6, -0.3, 0.8, 0.4, -0.5, 0.3]], dtype=F64)
        direction = torch.tensor([[-0.2, 0.5, 0.1, 0.3, 0.2, -0.4]], dtype=F64)
        targets = lie.se3_exp(xi_star)
        jac, loss_fn, dim = se3_error_jacobian, se3_geodesic_loss, 6
    else:
        xi_star = torch.tensor([[0.4, -0.5, 0.3]], dtype=F64)
        direction = torch.tensor([[0.3, 0.2, -0.4]], dtype=F64)
        targets = lie.so3_exp(xi_star)
        jac, loss_fn, dim = so3_error_jacobian, so3_geodesic_loss, 3
    precision = torch.as_tensor(random_spd(rng, dim))
    jac_diffs, grad_diffs = [], []
    for s in [0.0, 0.25, 0.5, 1.0, 2.0]:
        xi = s * direction
        jac_diffs.append(float(torch.linalg.matrix_norm(jac(xi, targets, "method1") - jac(xi, targets, "method2"))))
        g1 = analytic_grad(lambda x: loss_fn(x, targets, precision, jacobian="method1"), xi)
        g2 = analytic_grad(lambda x: loss_fn(x, targets, precision, jacobian="method2"), xi)
        grad_diffs.append(float(torch.linalg.vector_norm(g1 - g2) / torch.linalg.vector_norm(g2)))
    assert jac_diffs[0] < 1e-12 and grad_diffs[0] < 1e-12
    assert all(b > a for a, b in zip(jac_diffs, jac_diffs[1:])), jac_diffs
    assert all(b > a for a, b in zip(grad_diffs, grad_diffs[1:])), grad_diffs
    assert jac_diffs[-1] > 0.05 and grad_diffs[-1] > 0.02, (jac_diffs, grad_diffs)


def test_bad_jacobian_name_lists_choices(rng):
    T = torch.as_tensor(lie.se3_exp(random_se3_vectors(rng, 2)))
    with pytest.raises(ValueError, match="method1.*method2"):
        se3_geodesic_loss(torch.zeros(2, 6, dtype=F64), T, torch.eye(6, dtype=F64), jacobian="method3")
    with pytest.raises(ValueError, match="method1.*method2"):
        so3_geodesic_loss(torch.zeros(2, 3, dtype=F64), T[:, :3, :3], torch.eye(3, dtype=F64), jacobian="exact")


def test_bad_shapes_raise(rng):
    T = torch.as_tensor(lie.se3_exp(random_se3_vectors(rng, 3)))
    with pytest.raises(ValueError, match="xi_pred"):
        se3_geodesic_loss(torch.zeros(3, 3, dtype=F64), T, torch.eye(6, dtype=F64))
    with pytest.raises(ValueError, match="T_target"):
        se3_geodesic_loss(torch.zeros(2, 6, dtype=F64), T, torch.eye(6, dtype=F64))
    with pytest.raises(ValueError, match="precision"):
        se3_geodesic_loss(torch.zeros(3, 6, dtype=F64), T, torch.eye(3, dtype=F64))
    with pytest.raises(ValueError, match="symmetric"):
        se3_geodesic_loss(torch.zeros(3, 6, dtype=F64), T, torch.eye(6, dtype=F64) + torch.diag(torch.ones(5, dtype=F64), 1))
    scaled = T.clone()
    scaled[:, :3, :3] *= 1.1  # not a rotation block: the target is checked, with its name
    with pytest.raises(ValueError, match="T_target.*not a rotation"):
        se3_geodesic_loss(torch.zeros(3, 6, dtype=F64), scaled, torch.eye(6, dtype=F64))
    with pytest.raises(ValueError, match="C_target.*not a rotation"):
        so3_geodesic_loss(torch.zeros(3, 3, dtype=F64), scaled[:, :3, :3], torch.eye(3, dtype=F64))


# --------------------------------------------------------------------------- loss values
@pytest.mark.parametrize("dtype, tol", [(torch.float64, 1e-20), (torch.float32, 1e-9)])
def test_loss_is_zero_at_the_target_and_positive_elsewhere(rng, dtype, tol):
    xi_star = torch.as_tensor(random_se3_vectors(rng, 8), dtype=dtype)
    targets = lie.se3_exp(xi_star)
    precision = torch.as_tensor(random_spd(rng, 6), dtype=dtype)
    x = xi_star.clone().requires_grad_(True)
    loss = se3_geodesic_loss(x, targets, precision)
    loss.backward()
    assert loss.dtype == dtype and loss.ndim == 0
    assert float(loss.detach()) < tol
    assert float(x.grad.abs().max()) < math.sqrt(tol) * 10
    assert float(se3_geodesic_loss(xi_star + 0.01, targets, precision)) > 1e3 * tol
    phi_star = xi_star[:, 3:]
    assert float(so3_geodesic_loss(phi_star, lie.so3_exp(phi_star), precision[3:, 3:])) < tol


def _wedge6(xi):
    """4x4 se(3) matrices of [B, 6] vectors, written out here (independent of dpclite.lie)."""
    rho, phi = xi[:, :3], xi[:, 3:]
    X = torch.zeros(xi.shape[0], 4, 4, dtype=xi.dtype)
    X[:, 0, 1], X[:, 0, 2], X[:, 1, 2] = -phi[:, 2], phi[:, 1], -phi[:, 0]
    X[:, 1, 0], X[:, 2, 0], X[:, 2, 1] = phi[:, 2], -phi[:, 1], phi[:, 0]
    X[:, :3, 3] = rho
    return X


def test_loss_value_for_a_known_error(rng):
    """Eq. 2-3 on targets built so that g is known: T* = exp(-g^) exp(xi^) (torch's matrix_exp)."""
    xi = torch.as_tensor(random_se3_vectors(rng, 7))
    g = torch.as_tensor(random_se3_vectors(rng, 7))  # rotations below 1 rad: log is unambiguous
    targets = torch.linalg.matrix_exp(-_wedge6(g)) @ torch.linalg.matrix_exp(_wedge6(xi))
    P = torch.as_tensor(random_spd(rng, 6))
    expected = 0.5 * torch.einsum("bi,ij,bj->b", g, P, g).mean()
    assert abs(float(se3_geodesic_loss(xi, targets, P)) - float(expected)) < 1e-12 * float(expected)


def test_float32_matches_float64_and_numpy_targets_accepted(rng):
    xi_star = random_se3_vectors(rng, 8)
    targets_np = np.asarray(lie.se3_exp(xi_star))
    xi = random_se3_vectors(rng, 8)
    P = random_spd(rng, 6)
    l64 = se3_geodesic_loss(torch.as_tensor(xi), targets_np, P)
    x32 = torch.as_tensor(xi, dtype=torch.float32).requires_grad_(True)
    l32 = se3_geodesic_loss(x32, targets_np, P)
    l32.backward()
    g64 = analytic_grad(lambda x: se3_geodesic_loss(x, targets_np, P), torch.as_tensor(xi))
    assert l32.dtype == torch.float32 and x32.grad.dtype == torch.float32
    assert abs(float(l32.detach()) - float(l64)) < 1e-5 * max(1.0, float(l64))
    assert torch.max(torch.abs(x32.grad.double() - g64)) < 1e-5
    with pytest.raises(TypeError, match="xi_pred"):
        se3_geodesic_loss(xi, targets_np, P)


# --------------------------------------------------------------------------- covariance (eqs. 5-6)
@pytest.mark.parametrize("as_torch", [False, True])
def test_covariance_matches_numpy_cov_about_the_mean(rng, as_torch):
    """Eqs. 5-6 against np.cov of the generating vectors (log(exp(xi)) = xi), with a non-zero mean."""
    mix = rng.normal(size=(6, 6)) * [0.2, 0.05, 0.3, 0.01, 0.02, 0.005]  # correlated, mixed scales
    mean = np.array([0.3, -0.1, 0.5, 0.02, 0.05, -0.01])                  # biased corrections
    xi = mean + rng.normal(size=(50, 6)) @ mix.T
    T = lie.se3_exp(xi)
    ref = np.cov(xi, rowvar=False)
    cov = np.asarray(correction_covariance(torch.as_tensor(T) if as_torch else T))
    assert isinstance(correction_covariance(torch.as_tensor(T) if as_torch else T), torch.Tensor) == as_torch
    assert np.max(np.abs(cov - ref)) < 1e-12 * np.max(np.abs(ref))
    # not the second moment about zero (which would count the mean as spread)
    assert np.max(np.abs(cov - xi.T @ xi / (50 - 1))) > 0.1 * np.max(np.abs(ref))
    rot = lie.so3_exp(xi[:, 3:])
    cov3 = correction_covariance(torch.as_tensor(rot) if as_torch else rot)
    assert cov3.shape == (3, 3)
    ref3 = np.cov(xi[:, 3:], rowvar=False)
    assert np.max(np.abs(np.asarray(cov3) - ref3)) < 1e-12 * np.max(np.abs(ref3))


def test_covariance_recovers_the_generating_covariance(rng):
    """Many biased samples xi = mu + A z: Sigma -> A A^T within 5 standard errors per entry."""
    n = 4000
    A = rng.normal(size=(6, 6)) * [[0.05], [0.02], [0.1], [0.005], [0.01], [0.003]]
    mu = np.array([0.02, 0.0, 0.08, 0.0, 0.004, 0.001])
    xi = mu + rng.normal(size=(n, 6)) @ A.T
    cov = correction_covariance(lie.se3_exp(xi))
    c = xi - xi.mean(0)
    se = np.std(c[:, :, None] * c[:, None, :], axis=0) / math.sqrt(n)
    assert np.all(np.abs(cov - A @ A.T) < 5 * se)


def test_covariance_keeps_float32():
    xi = np.random.default_rng(1).normal(size=(20, 6)) * 0.1
    cov = correction_covariance(torch.as_tensor(lie.se3_exp(xi), dtype=torch.float32))
    assert cov.dtype == torch.float32 and cov.shape == (6, 6)
    assert torch.max(torch.abs(cov.double() - torch.as_tensor(np.cov(xi.T)))) < 1e-6


def test_covariance_error_cases(rng):
    T = lie.se3_exp(random_se3_vectors(rng, 10))
    with pytest.raises(ValueError, match="at least 2"):
        correction_covariance(T[:1])
    with pytest.raises(ValueError, match="singular.*at least 7"):
        correction_covariance(T[:5])
    with pytest.raises(ValueError, match="singular"):
        correction_covariance(np.repeat(T[:1], 20, axis=0))
    planar = np.zeros((30, 6))  # yaw-only corrections: no variation along rho_y, phi_x, phi_z
    planar[:, [0, 2, 4]] = rng.normal(size=(30, 3)) * 0.1
    with pytest.raises(ValueError, match="singular.*direction.*more varied"):
        correction_covariance(lie.se3_exp(planar))
    with pytest.raises(ValueError, match=r"\[N, 4, 4\]"):
        correction_covariance(np.zeros((5, 3, 4)))
    assert correction_covariance(T).shape == (6, 6)  # the good case does not raise


# --------------------------------------------------------------------------- yaw
def test_yaw_angle_of_pure_yaw_rotations():
    angles = np.linspace(-math.pi + 1e-3, math.pi, 37)
    R = np.stack([rot_y(a) for a in angles])
    assert np.max(np.abs(yaw_angle(R) - angles)) < 1e-12
    T = np.tile(np.eye(4), (37, 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = 5.0
    assert torch.max(torch.abs(yaw_angle(torch.as_tensor(T)) - torch.as_tensor(angles))) < 1e-12


def test_yaw_angle_ignores_pitch_and_roll(rng):
    for _ in range(20):
        yaw, pitch, roll = rng.uniform(-3, 3), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3)
        R = rot_y(yaw) @ rot_x(pitch) @ rot_z(roll)
        assert abs(yaw_angle(R) - yaw) < 1e-12


def test_yaw_loss_known_values_and_wrapping():
    angles = torch.tensor([0.1, -0.3, 0.5, 2.0], dtype=F64)
    T = torch.as_tensor(np.stack([rot_y(float(a)) for a in angles]))
    pred = torch.zeros(4, dtype=F64, requires_grad=True)
    loss = yaw_loss(pred, T)
    assert abs(float(loss.detach()) - float((angles ** 2).mean())) < 1e-14
    loss.backward()
    assert torch.max(torch.abs(pred.grad - 2 * (0 - angles) / 4)) < 1e-14
    wrapped = yaw_loss(torch.tensor([math.pi - 0.1], dtype=F64), np.stack([rot_y(-math.pi + 0.1)]))
    assert abs(float(wrapped) - 0.2 ** 2) < 1e-12
    four_by_four = np.tile(np.eye(4), (1, 1, 1))
    four_by_four[0, :3, :3] = rot_y(0.7)
    assert abs(float(yaw_loss(torch.tensor([0.2]), four_by_four)) - 0.25) < 1e-6
    with pytest.raises(ValueError, match="yaw_pred"):
        yaw_loss(torch.zeros(2), T)


def test_yaw_loss_gradient_matches_finite_differences_across_the_seam(rng):
    """Autograd of the wrapped yaw loss vs central differences, including pairs either side of +-pi."""
    yaws = np.concatenate([rng.uniform(-3, 3, 6), [-math.pi + 0.02, math.pi - 0.03]])
    C = np.stack([rot_y(a) @ rot_x(rng.uniform(-0.3, 0.3)) for a in yaws])
    pred = torch.as_tensor(np.concatenate([rng.uniform(-3, 3, 6), [math.pi - 0.01, -math.pi + 0.01]]))
    x = pred.clone().requires_grad_(True)
    yaw_loss(x, C).backward()
    h = 1e-6
    fd = torch.stack([(yaw_loss(pred + h * e, C) - yaw_loss(pred - h * e, C)) / (2 * h)
                      for e in torch.eye(8, dtype=F64)])
    assert torch.max(torch.abs(x.grad - fd)) < 1e-8
    # across the seam the wrapped errors are small, -0.03 and +0.04 rad: gradient 2 * err / B
    assert torch.max(torch.abs(x.grad[6:] - torch.tensor([-0.03, 0.04], dtype=F64) * 2 / 8)) < 1e-9


def test_yaw_loss_is_weighted_by_its_precision():
    """``precision`` (1 / the training targets' yaw variance, the 1-D Sigma^-1 of eqs. 2 and 17) scales
    the loss and its gradient; without it the loss is the plain mean squared error in rad^2."""
    angles = torch.tensor([1e-4, -3e-4, 2e-4], dtype=F64)
    T = np.stack([rot_y(float(a)) for a in angles])
    pred = torch.zeros(3, dtype=F64)
    plain = float(yaw_loss(pred, T))
    assert abs(plain - float((angles ** 2).mean())) < 1e-9 * plain
    var = 4e-8
    for p in (1 / var, np.float64(1 / var), torch.tensor(1 / var), np.array([1 / var]), np.array([[1 / var]]),
              torch.tensor([[1 / var]], dtype=torch.float32)):
        x = pred.clone().requires_grad_(True)
        loss = yaw_loss(x, T, precision=p)
        assert abs(float(loss.detach()) - plain / var) < 1e-6 * plain / var, p
        loss.backward()
        assert torch.max(torch.abs(x.grad - 2 * (0 - angles) / 3 / var)) < 1e-6 * float(angles.abs().max()) / var
    for bad in (0.0, -1.0, float("nan"), float("inf"), np.ones(2), np.eye(2)):
        with pytest.raises(ValueError, match="precision"):
            yaw_loss(pred, T, precision=bad)


def test_yaw_variance_is_the_sample_variance_of_the_targets_yaw(rng):
    from dpclite.learning.losses import yaw_variance

    yaws = rng.normal(0.01, 2e-4, 50)
    T = np.tile(np.eye(4), (50, 1, 1))
    T[:, :3, :3] = np.stack([rot_y(a) @ rot_x(rng.normal(0, 1e-3)) for a in yaws])
    var = yaw_variance(T)
    assert isinstance(var, float) and abs(var - np.var(yaws, ddof=1)) < 1e-9 * var
    assert abs(yaw_variance(T[:, :3, :3]) - var) < 1e-15 and abs(yaw_variance(torch.as_tensor(T)) - var) < 1e-15
    # about their (circular) mean: targets either side of +-pi are 0.02 rad apart, not 2 pi
    seam = np.stack([rot_y(math.pi - 0.01), rot_y(-math.pi + 0.01)])
    assert abs(yaw_variance(seam) - 0.02 ** 2 / 2) < 1e-12
    with pytest.raises(ValueError, match="at least 2"):
        yaw_variance(T[:1])
    with pytest.raises(ValueError, match="does not vary"):
        yaw_variance(np.tile(rot_y(0.3), (5, 1, 1)))


def test_the_weighted_yaw_loss_learns_a_yaw_target_of_a_fraction_of_a_milliradian(rng):
    """Targets of spread 2e-4 rad: the raw mean squared error is ~4e-8 rad^2 and its gradients scale with it
    (~1e-7 for this linear model, ~1e-8 and less in DPC-Net, at Adam's epsilon of 1e-8: see the slow test in
    test_learning.py); weighted by the inverse variance (what training uses, ``target_precision``) the loss
    starts near 1, its gradient is of order 1, and a few hundred Adam steps fit the target."""
    from dpclite.learning.corrector import loss_value, target_precision, target_scale

    torch.manual_seed(0)
    n, k = 256, 8
    feats = torch.as_tensor(rng.normal(size=(n, k)))
    z = feats @ torch.as_tensor(rng.normal(size=k)) + 0.3 * torch.as_tensor(rng.normal(size=n))
    yaws = 2e-4 * ((z - z.mean()) / z.std()).numpy() + 1e-4
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = np.stack([rot_y(a) for a in yaws])
    precision = target_precision(T, "yaw")
    assert np.allclose(precision, 1 / np.var(yaws, ddof=1), rtol=1e-9)
    scale = torch.as_tensor(target_scale(T, "yaw"), dtype=torch.float32)
    Tt = torch.as_tensor(T, dtype=torch.float32)
    P = torch.as_tensor(precision, dtype=torch.float32)

    def model():  # a linear model with the network's output scaling (NetworkCorrector), starting at zero
        lin = torch.nn.Linear(k, 1)
        torch.nn.init.zeros_(lin.weight)
        torch.nn.init.zeros_(lin.bias)
        return lin

    def grad_size(lin, P_):
        lin.zero_grad()
        loss_value(lin(feats.float()) * scale, Tt, "yaw", P_).backward()
        return max(float(p.grad.abs().max()) for p in lin.parameters())

    lin = model()
    weighted, plain = grad_size(lin, P), grad_size(lin, None)
    assert 1e-2 < weighted < 1e2 and plain < 1e-6, (weighted, plain)
    opt = torch.optim.Adam(lin.parameters(), lr=1e-2)
    for _ in range(300):
        idx = torch.as_tensor(rng.choice(n, 32, replace=False))
        loss = loss_value(lin(feats[idx].float()) * scale, Tt[idx], "yaw", P)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        pred = (lin(feats.float()) * scale)[:, 0].double().numpy()
    r2 = 1 - np.mean((pred - yaws) ** 2) / np.var(yaws)
    assert r2 > 0.5, r2
    assert float(loss_value(torch.as_tensor(pred[:, None]), T, "yaw", precision)) < 0.5  # it starts near 1


def test_wrap_angle_range():
    a = torch.linspace(-10, 10, 2001, dtype=F64)
    w = wrap_angle(a)
    assert float(w.min()) > -math.pi and float(w.max()) <= math.pi
    assert torch.max(torch.abs(torch.sin(w) - torch.sin(a))) < 1e-12
    assert torch.max(torch.abs(torch.cos(w) - torch.cos(a))) < 1e-12
    assert float(wrap_angle(torch.tensor(math.pi, dtype=F64))) == pytest.approx(math.pi)
    assert float(wrap_angle(torch.tensor(-math.pi, dtype=F64))) == pytest.approx(math.pi)
