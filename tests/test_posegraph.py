"""Tests of the pose-graph relaxation (paper eqs. 21-25, figure 3): dpclite.fusion.posegraph."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from dpclite.fusion.posegraph import (chained_variance_factor, error_autocorrelation, fuse_trajectory,
                                      pose_error, pose_error_jacobians, relax_window, replace_trajectory)
from dpclite.geometry.lie import se3_exp, se3_inv, se3_log
from dpclite.geometry.trajectory import poses_from_relative, relative_from_poses

SIGMA_V = np.diag([0.02, 0.02, 0.02, 0.005, 0.005, 0.005]) ** 2  # 2 cm, 0.3 deg per frame


def random_poses(rng, n, rot=0.3, trans=1.0):
    xi = np.concatenate([rng.normal(scale=trans, size=(n, 3)), rng.normal(scale=rot, size=(n, 3))], axis=1)
    return se3_exp(xi)


def driving_motions(rng, n):
    """Frame-to-frame motions of a car-like drive: about 1 m forward (z), small turns."""
    xi = np.zeros((n, 6))
    xi[:, 2] = 1.0 + 0.1 * rng.normal(size=n)
    xi[:, :2] = 0.05 * rng.normal(size=(n, 2))
    xi[:, 3:] = 0.01 * rng.normal(size=(n, 3))
    xi[:, 4] += 0.03 * rng.normal(size=n)  # yaw about the camera's y axis
    return se3_exp(xi)


def noisy(rng, motions, sigma):
    """VO measurements ``exp(eps^) T`` with ``eps ~ N(0, sigma)`` (the error model of eq. 23)."""
    eps = rng.multivariate_normal(np.zeros(6), sigma, size=motions.shape[:-2])
    return se3_exp(eps) @ motions


def compose(relative):
    out = np.broadcast_to(np.eye(4), relative.shape[:-3] + (4, 4)).copy()
    for k in range(relative.shape[-3]):
        out = out @ relative[..., k, :, :]
    return out


# --------------------------------------------------------------------------- eq. 25 Jacobians


def test_error_jacobians_match_central_differences(rng):
    That, T1, T2 = random_poses(rng, 4), random_poses(rng, 4), random_poses(rng, 4)
    e, J1, J2 = pose_error_jacobians(That, T1, T2)
    assert np.allclose(e, pose_error(That, T1, T2), atol=1e-14)
    assert np.abs(e[..., 3:]).max() > 0.3  # far from the identity, where J(e) != I matters
    h = 1e-6
    for j in range(6):
        dj = np.zeros(6)
        dj[j] = h
        P, M = se3_exp(dj), se3_exp(-dj)
        fd1 = (pose_error(That, P @ T1, T2) - pose_error(That, M @ T1, T2)) / (2 * h)
        fd2 = (pose_error(That, T1, P @ T2) - pose_error(That, T1, M @ T2)) / (2 * h)
        assert np.allclose(J1[..., :, j], fd1, atol=1e-7), j
        assert np.allclose(J2[..., :, j], fd2, atol=1e-7), j


# --------------------------------------------------------------------------- one window


def window_cost(relative, That, Tc, sigma_v, sigma_c):
    """O_t (eq. 22) of relaxed motions ``[..., dp, 4, 4]``, written independently of the solver:
    ``T_{k+1} T_k^-1 = T_{k,k+1}^-1`` and ``T_dp T_0^-1 = T_{0,dp}^-1``."""
    ev = se3_log(That @ se3_inv(relative))
    ec = se3_log(Tc @ se3_inv(compose(relative)))
    return (np.einsum("...ki,ij,...kj->...", ev, np.linalg.inv(sigma_v), ev)
            + np.einsum("...i,ij,...j->...", ec, np.linalg.inv(sigma_c), ec))


def test_cost_never_increases_and_ends_at_a_stationary_point(rng):
    dp, W = 4, 6
    That = random_poses(rng, W * dp, rot=0.2).reshape(W, dp, 4, 4)
    xi = np.concatenate([rng.normal(scale=2.0, size=(W, 3)), rng.normal(scale=0.8, size=(W, 3))], axis=1)
    sigma_c = np.diag([0.05, 0.05, 0.05, 0.01, 0.01, 0.01]) ** 2
    res = relax_window(That, xi, SIGMA_V, sigma_c)
    hist = res.cost_history
    assert np.all(np.diff(hist, axis=0) <= 0.0)
    assert np.all(res.converged)
    # lower than the VO (the start) and than replacing the window's last motion (eq. 22)
    Tc = se3_exp(xi) @ compose(That)
    for w in range(W):
        rep = relative_from_poses(replace_trajectory(That[w], xi[w][None], dp, relative=True))
        assert hist[-1, w] < min(hist[0, w], window_cost(rep, That[w], Tc[w], SIGMA_V, sigma_c))
    # the reported cost is eq. 22, and no left perturbation of any pose lowers it
    for w in range(2):
        c0 = window_cost(res.relative[w], That[w], Tc[w], SIGMA_V, sigma_c)
        assert c0 == pytest.approx(hist[-1, w], rel=1e-9)
        g_start = cost_gradient(That[w], That[w], Tc[w], sigma_c)
        g_end = cost_gradient(res.relative[w], That[w], Tc[w], sigma_c)
        assert np.abs(g_end).max() < 1e-6 * np.abs(g_start).max()


def cost_gradient(relative, That, Tc, sigma_c, h=1e-6):
    """Central differences of O_t over left perturbations of T_k = T_{0k}^-1, k = 1..dp."""
    dp = len(relative)
    P = poses_from_relative(relative)
    batch = np.repeat(relative[None], 2 * 6 * dp, axis=0).reshape(dp, 6, 2, dp, 4, 4)
    for k in range(1, dp + 1):
        for j in range(6):
            for i, s in enumerate((1, -1)):
                dj = np.zeros(6)
                dj[j] = s * h
                Q = se3_inv(se3_exp(dj) @ se3_inv(P[k]))  # perturbed T_{0k}
                batch[k - 1, j, i, k - 1] = se3_inv(P[k - 1]) @ Q
                if k < dp:
                    batch[k - 1, j, i, k] = se3_inv(Q) @ P[k + 1]
    cost = window_cost(batch, That, Tc, SIGMA_V, sigma_c)
    return (cost[..., 0] - cost[..., 1]) / (2 * h)


def test_no_correction_edge_or_infinite_sigma_c_gives_the_vo(rng):
    dp = 5
    That = random_poses(rng, dp, rot=0.1)
    res = relax_window(That, None, SIGMA_V)
    assert np.allclose(res.relative, That, atol=1e-12)
    assert res.iterations <= 1 and res.converged
    xi = np.array([0.3, -0.2, 0.5, 0.05, -0.1, 0.08])
    res = relax_window(That, xi, SIGMA_V, 1e12 * np.eye(6))
    assert np.abs(res.relative - That).max() < 1e-9


def test_zero_sigma_c_puts_the_window_end_on_the_corrected_pose(rng):
    dp = 4
    That = random_poses(rng, dp, rot=0.1)
    xi = np.array([0.3, -0.2, 0.5, 0.05, -0.1, 0.08])
    res = relax_window(That, xi, SIGMA_V, 1e-12 * np.eye(6))
    target = se3_exp(xi) @ compose(That)
    assert np.abs(compose(res.relative) - target).max() < 1e-8
    assert np.abs(compose(That) - target).max() > 0.3  # the VO was far from it
    # the same correction given as the 4x4 matrix exp(xi^)
    res4 = relax_window(That, se3_exp(xi), SIGMA_V, 1e-12 * np.eye(6))
    assert np.allclose(res4.relative, res.relative, atol=1e-12)


def test_agreeing_vo_and_correction_converge_at_once(rng):
    That = random_poses(rng, 3, rot=0.2)
    res = relax_window(That, np.zeros(6), SIGMA_V, SIGMA_V)
    assert res.iterations <= 1 and res.converged
    assert np.all(res.cost_history < 1e-20)
    assert np.allclose(res.relative, That, atol=1e-12)


@pytest.mark.parametrize("ratio", [1.0, 3.0])
def test_dp1_is_the_information_weighted_geodesic_interpolation(rng, ratio):
    """dp = 1, isotropic covariances, a rotation-only correction: the minimiser of
    a |log X|^2 + b |log(C X)|^2 is X = C^(-t) with t = b / (a + b), so the relaxed motion is
    exp((t xi)^) That_01 (exact: both errors stay parallel to xi)."""
    That = random_poses(rng, 1, rot=0.3)
    xi = np.array([0.0, 0.0, 0.0, 0.2, -0.4, 0.1])
    s2 = 0.01 ** 2
    res = relax_window(That, xi, s2 * np.eye(6), s2 / ratio * np.eye(6))
    t = ratio / (1.0 + ratio)
    assert np.abs(res.relative[0] - se3_exp(t * xi) @ That[0]).max() < 1e-10


def test_fusion_with_an_exact_correction_beats_the_vo_and_the_replacement(rng):
    dp, W = 4, 150
    truth = driving_motions(rng, W * dp)
    That = noisy(rng, truth, SIGMA_V)
    xi = se3_log(compose(truth.reshape(W, dp, 4, 4)) @ se3_inv(compose(That.reshape(W, dp, 4, 4))))  # eq. 1
    sigma_c = 1e-4 * SIGMA_V
    fused = fuse_trajectory(That, xi, dp, SIGMA_V, sigma_c, relative=True)
    replaced = replace_trajectory(That, xi, dp, relative=True)
    G = poses_from_relative(truth)

    def errors(P):  # translation error of T_{i,i+j}, j = 1..dp, for each window start i
        def within(Q):
            start = np.linalg.inv(Q[:-1:dp])[:, None]
            return start @ np.stack([Q[j:len(Q) - dp + j:dp] for j in range(1, dp + 1)], axis=1)
        return np.linalg.norm(within(P)[..., :3, 3] - within(G)[..., :3, 3], axis=-1)

    e_vo, e_fused, e_rep = errors(poses_from_relative(That)), errors(fused), errors(replaced)
    assert e_fused.shape == (W, dp)
    assert e_fused[:, -1].mean() < 0.01 * e_vo[:, -1].mean()  # the end follows the exact correction
    # inside the window, pinned at both ends (a bridge) instead of drifting from one
    assert e_fused[:, :-1].mean() < 0.8 * e_vo[:, :-1].mean()
    assert e_fused[:, :-1].mean() < 0.8 * e_rep[:, :-1].mean()


# --------------------------------------------------------------------------- whole trajectories


def test_fuse_trajectory_windows_chaining_and_trailing_motions(rng):
    N, dp = 12, 4  # 11 motions: two windows of 4, then 3 VO motions
    rel = driving_motions(rng, N - 1)
    vo = poses_from_relative(rel)
    xi = np.array([[0.1, 0.0, -0.2, 0.0, 0.02, 0.0], [-0.1, 0.05, 0.1, 0.01, -0.02, 0.0]])
    fused = fuse_trajectory(vo, xi, dp, SIGMA_V, 1e-12 * np.eye(6))
    assert fused.shape == (N, 4, 4)
    assert np.array_equal(fused[0], np.eye(4))
    frel = relative_from_poses(fused)
    assert np.allclose(frel[8:], rel[8:], atol=1e-12)
    T04 = se3_exp(xi[0]) @ compose(rel[:4])
    T48 = se3_exp(xi[1]) @ compose(rel[4:8])
    assert np.abs(fused[4] - T04).max() < 1e-7
    assert np.abs(fused[8] - T04 @ T48).max() < 1e-7
    # the same from relative motions, with per-motion covariances and 4x4 corrections
    again = fuse_trajectory(rel, se3_exp(xi), dp, np.broadcast_to(SIGMA_V, (N - 1, 6, 6)),
                            1e-12 * np.eye(6), relative=True)
    assert np.allclose(again, fused, atol=1e-12)
    # the unfused scheme: same window ends, VO inside
    rep = replace_trajectory(vo, xi, dp)
    assert rep.shape == (N, 4, 4) and np.array_equal(rep[0], np.eye(4))
    assert np.abs(rep[4] - T04).max() < 1e-12 and np.abs(rep[8] - T04 @ T48).max() < 1e-12
    assert np.allclose(rep[1:4], vo[1:4], atol=1e-12)
    assert np.allclose(rep[5:8], T04 @ poses_from_relative(rel[4:7])[1:], atol=1e-12)
    assert np.allclose(relative_from_poses(rep)[8:], rel[8:], atol=1e-12)
    assert np.abs(fused[5:8] - rep[5:8]).max() > 1e-3  # fusion moves the inner frames too


def test_fuse_trajectory_shorter_than_a_window_keeps_the_vo(rng):
    rel = driving_motions(rng, 3)
    vo = poses_from_relative(rel)
    out, res = fuse_trajectory(vo, np.zeros((0, 6)), 4, SIGMA_V, SIGMA_V, return_result=True)
    assert res is None and np.allclose(out, vo, atol=1e-12)


def test_importing_posegraph_leaves_torch_out():
    code = "import sys, dpclite.fusion.posegraph; assert 'torch' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


# --------------------------------------------------------------------------- bad inputs


def _bad_pd():
    s = SIGMA_V.copy()
    s[0, 0] = -1e-4
    return s


def _asym():
    s = SIGMA_V.copy()
    s[0, 1] = 1e-5
    return s


BAD_TRAJECTORY_INPUTS = [
    (dict(vo=np.zeros((9, 3, 4))), "vo"),
    (dict(vo=np.ones((9, 4, 4))), "vo"),
    (dict(corrections=np.zeros((3, 6))), "corrections"),
    (dict(corrections=np.zeros((2, 5))), "corrections"),
    (dict(corrections=np.full((2, 6), np.nan)), "corrections"),
    (dict(dp=0), "dp"),
    (dict(dp=2.0), "dp"),
]
BAD_COVARIANCES = [
    (dict(sigma_v=_bad_pd()), "sigma_v"),
    (dict(sigma_v=_asym()), "sigma_v"),
    (dict(sigma_v=np.eye(5)), "sigma_v"),
    (dict(sigma_v=np.broadcast_to(SIGMA_V, (7, 6, 6))), "sigma_v"),
    (dict(sigma_v=np.full((6, 6), np.nan)), "sigma_v"),
    (dict(sigma_c=np.zeros((6, 6))), "sigma_c"),
    (dict(sigma_c=np.broadcast_to(SIGMA_V, (3, 6, 6))), "sigma_c"),
]


def _trajectory_args(rng, **kwargs):
    args = dict(vo=poses_from_relative(driving_motions(rng, 8)), corrections=np.zeros((2, 6)), dp=4,
                sigma_v=SIGMA_V, sigma_c=SIGMA_V)
    args.update(kwargs)
    return args


@pytest.mark.parametrize("kwargs, name", BAD_TRAJECTORY_INPUTS + BAD_COVARIANCES)
def test_fuse_trajectory_bad_inputs_raise_value_error_naming_the_argument(rng, kwargs, name):
    with pytest.raises(ValueError, match=name):
        fuse_trajectory(**_trajectory_args(rng, **kwargs))


@pytest.mark.parametrize("kwargs, name", BAD_TRAJECTORY_INPUTS)
def test_replace_trajectory_bad_inputs_raise_value_error_naming_the_argument(rng, kwargs, name):
    args = _trajectory_args(rng, **kwargs)
    with pytest.raises(ValueError, match=name):
        replace_trajectory(args["vo"], args["corrections"], args["dp"])


@pytest.mark.parametrize("args, name", [
    ((np.zeros((0, 4, 4)), None, SIGMA_V), "vo_relative"),
    ((np.zeros((4, 4)), None, SIGMA_V), "vo_relative"),
    ((np.broadcast_to(np.eye(4), (3, 4, 4)), np.zeros(6), SIGMA_V, None), "sigma_c"),
    ((np.broadcast_to(np.eye(4), (3, 4, 4)), np.zeros(6), np.broadcast_to(SIGMA_V, (2, 6, 6)), SIGMA_V),
     "sigma_v"),
    ((np.broadcast_to(np.eye(4), (3, 4, 4)), np.zeros((2, 6)), SIGMA_V, SIGMA_V), "correction"),
])
def test_relax_window_bad_inputs(args, name):
    with pytest.raises(ValueError, match=name):
        relax_window(*args)


# --------------------------------------------------------------------------- error statistics


def ar1(rng, n, a, d=2):
    """A stationary AR(1) sequence ``e_i = a e_{i-1} + w_i`` (autocorrelation ``a^k``)."""
    e = np.zeros((n, d))
    e[0] = rng.normal(size=d) / np.sqrt(1 - a * a)
    w = rng.normal(size=(n, d))
    for i in range(1, n):
        e[i] = a * e[i - 1] + w[i]
    return e


@pytest.mark.parametrize("a", [0.0, 0.8])
def test_error_autocorrelation_of_an_ar1_sequence(rng, a):
    rho = error_autocorrelation(ar1(rng, 20000, a), 3)
    assert rho.shape == (4, 2) and np.array_equal(rho[0], np.ones(2))
    assert np.abs(rho - (a ** np.arange(4))[:, None]).max() < 0.03


@pytest.mark.parametrize("a, dp", [(0.0, 3), (0.8, 3), (0.5, 5)])
def test_chained_variance_factor_predicts_the_variance_of_window_sums(rng, a, dp):
    e = ar1(rng, 60000, a)
    sums = np.add.reduceat(e, np.arange(0, len(e), dp))[:-1]  # non-overlapping windows of dp
    measured = sums.var(axis=0) / (dp * e.var(axis=0))
    predicted = chained_variance_factor(error_autocorrelation(e, dp), dp)
    assert np.allclose(predicted, measured, rtol=0.06), (predicted, measured)
    if a == 0.0:
        assert np.allclose(predicted, 1.0, atol=0.05)
    else:
        assert (predicted > 1.5).all()


def test_chained_variance_factor_limits():
    assert np.allclose(chained_variance_factor(np.ones((4, 3)), 4), 4.0)  # equal errors: dp
    assert np.allclose(chained_variance_factor(np.vstack([np.ones((1, 3)), np.zeros((3, 3))]), 4), 1.0)  # white
    assert np.allclose(chained_variance_factor(np.ones((1, 2)), 1), 1.0)


@pytest.mark.parametrize("call, name", [
    (lambda: error_autocorrelation(np.zeros((10, 2)), 2), "constant"),
    (lambda: error_autocorrelation(np.ones((3, 2)).cumsum(0), 2), "too few"),
    (lambda: error_autocorrelation(np.ones(10), 2), "errors"),
    (lambda: error_autocorrelation(np.ones((10, 2)).cumsum(0), 0), "max_lag"),
    (lambda: chained_variance_factor(np.ones((2, 2)), 3), "rho"),
    (lambda: chained_variance_factor(np.ones((3, 2)), 0), "dp"),
])
def test_error_statistics_bad_inputs(call, name):
    with pytest.raises(ValueError, match=name):
        call()


def test_fusion_covariances_sigma_v_scale():
    from types import SimpleNamespace

    from dpclite.learning.correct import fusion_covariances

    sv, sc = SIGMA_V, 4.0 * SIGMA_V
    model = SimpleNamespace(payload={"vo_error_covariance": sv.tolist(), "residual_covariance": sc.tolist()},
                            source="model")
    data = SimpleNamespace(seq_id="00", vo_covariances=None)
    v1, c1 = fusion_covariances(model, data)
    v3, c3 = fusion_covariances(model, data, "training", sigma_v_scale=3.0)
    assert np.allclose(v1, sv) and np.allclose(v3, 3.0 * sv) and np.allclose(c3, sc) and np.allclose(c1, sc)
    for bad in (0.0, -1.0, np.nan):
        with pytest.raises(ValueError, match="sigma_v_scale"):
            fusion_covariances(model, data, "training", sigma_v_scale=bad)
