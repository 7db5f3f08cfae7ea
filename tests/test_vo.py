"""Stereo VO back end and estimator: RANSAC, Gauss-Newton (eq. 28), its covariance, failure handling,
the content-keyed cache, CLI, real excerpt."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from dpclite.datasets.kitti import Sequence, read_poses, write_calib, write_poses, write_times
from dpclite.evaluation.evaluate import evaluate_vo
from dpclite.geometry.lie import se3_exp, se3_inv, se3_log
from dpclite.odometry.stereo_camera import StereoCamera, transform_points
from dpclite.odometry.vo import (StereoVO, VOParams, VOResult, estimate_motion, gauss_newton, match_sigmas,
                                 relative_covariance, ransac, run_vo)

CAM = StereoCamera(fx=707.0912, fy=707.0912, cu=601.8873, cv=183.1104, b=0.5371)
XI_TRUE = np.array([0.05, -0.02, -1.1, 0.004, -0.012, 0.003])  # T_t+1,t: about 1.1 m forward


def scene(rng, n=300):
    """Points at t in the camera's view, and their noise-free measurements at t+1."""
    p = np.column_stack([rng.uniform(-15, 15, n), rng.uniform(-3, 2, n), rng.uniform(4, 50, n)])
    T = se3_exp(XI_TRUE)
    return p, CAM.project(transform_points(T, p)), T


def pose_error(T_est, T_true):
    xi = se3_log(se3_inv(T_true) @ T_est)
    return np.linalg.norm(xi[:3]), np.linalg.norm(xi[3:])


def test_gauss_newton_converges_to_true_motion_noise_free(rng):
    p, y, T = scene(rng)
    T_est, cost = gauss_newton(CAM, p, y, np.eye(4), steps=20)
    dt, dr = pose_error(T_est, T)
    assert dt < 1e-9 and dr < 1e-11
    assert cost < 1e-12


@pytest.mark.parametrize("symmetric", [False, True])
def test_gauss_newton_converges_quadratically(rng, symmetric):
    """From identity to a 1.1 m motion: errors shrink quadratically (an exact Jacobian)."""
    p, y, T = scene(rng)
    err = [pose_error(gauss_newton(CAM, p, y, np.eye(4), steps=k, symmetric=symmetric, tol=0)[0], T)[0]
           for k in (1, 2, 3, 4)]
    assert err[0] > 0.05  # it started far away
    for a, b in zip(err, err[1:]):
        assert b < 5.0 * a**2 + 1e-14, err  # e_{k+1} ~ c e_k^2; a linear rate would break this


def test_gauss_newton_cost_is_weighted_by_sigma(rng):
    p, y, T = scene(rng)
    y = y + rng.normal(0, 0.5, y.shape)
    _, c1 = gauss_newton(CAM, p, y, np.eye(4), sigma_px=1.0)
    _, c2 = gauss_newton(CAM, p, y, np.eye(4), sigma_px=0.5)
    assert c2 == pytest.approx(4 * c1, rel=1e-6)
    assert c1 == pytest.approx(y.size * 0.25, rel=0.2)  # ~ chi2 with 3N - 6 dof times sigma^2


def test_gauss_newton_weights_matches_by_their_sigma(rng):
    """Sigma_y per match (eq. 27): noisy matches given a large sigma barely pull the estimate."""
    p, y, T = scene(rng, 400)
    noisy = np.arange(len(p)) % 2 == 0
    sigma = np.where(noisy, 3.0, 0.1)
    y = y + rng.normal(0, 1, y.shape) * sigma[:, None]
    T_w, _ = gauss_newton(CAM, p, y, np.eye(4), steps=20, sigma_px=sigma)
    T_u, _ = gauss_newton(CAM, p, y, np.eye(4), steps=20)
    T_clean, _ = gauss_newton(CAM, p[~noisy], y[~noisy], np.eye(4), steps=20)
    assert pose_error(T_w, T)[0] < 0.5 * pose_error(T_u, T)[0]
    assert pose_error(T_w, T_clean)[0] < 0.2 * pose_error(T_u, T_clean)[0]  # ~ the clean half alone


def test_ransac_recovers_motion_with_30_percent_outliers(rng):
    p, y, T = scene(rng, 300)
    y = y + rng.normal(0, 0.2, y.shape)
    out = rng.random(len(p)) < 0.3
    y[out] += rng.uniform(-60, 60, (out.sum(), 3))  # gross mismatches
    T_r, inl_r = ransac(CAM, p, y, np.random.default_rng(1))
    assert pose_error(T_r, T)[0] < 0.1  # a 3-point hypothesis: coarse
    T_est, inl, cost, cov = estimate_motion(CAM, p, y, np.random.default_rng(1))
    dt, dr = pose_error(T_est, T)
    assert dt < 0.01 and dr < 2e-4, (dt, dr)
    assert not np.any(inl & out)  # no outlier kept
    assert np.mean(inl[~out]) > 0.95  # nearly all inliers found


# --------------------------------------------------------------------------- covariance
def test_relative_covariance_follows_the_inverse_and_the_left_perturbation(rng):
    """``relative = M T^-1`` with ``T = exp(delta^) That``: ``log(relative relative_hat^-1) = -Ad(relative_hat) delta``
    to first order, which is what maps the covariance (``Ad cov Ad^T``)."""
    T_hat = se3_exp(XI_TRUE)
    M = se3_exp(np.array([0.3, 0.1, -0.9, 0.02, 0.05, -0.01]))  # as after a bridge
    rel_hat = M @ se3_inv(T_hat)
    delta = 1e-6 * rng.normal(size=6)
    eps = se3_log(M @ se3_inv(se3_exp(delta) @ T_hat) @ se3_inv(rel_hat))
    cov = relative_covariance(rel_hat, np.outer(delta, delta))  # the map applied to one sample
    assert np.allclose(np.outer(eps, eps), cov, rtol=1e-4, atol=1e-20)


@pytest.mark.slow
def test_covariance_matches_the_spread_over_repeated_noisy_measurements():
    """One pair of frames, 200 renderings of its matches with Gaussian pixel noise of the sigma_l
    that eq. 27 assumes (``match_sigmas``, centre weighting on): the sample covariance of the
    estimated ``T_{i-1,i}`` matches the mean predicted covariance (measured: diagonal ratios
    0.86-1.20, whitened eigenvalues 0.74-1.39 over 4 seeds; the 200-sample spread of a variance
    is about +-10 %)."""
    rng = np.random.default_rng(0)
    n = 100
    p = np.column_stack([rng.uniform(-15, 15, n), rng.uniform(-3, 2, n), rng.uniform(6, 50, n)])
    T = se3_exp(XI_TRUE)
    y0 = CAM.project(transform_points(T, p))
    params = VOParams(sigma_px=0.5, ransac_hypotheses=8)  # no outliers: a few hypotheses suffice
    sigma = match_sigmas(CAM, y0, params)
    rel_true = se3_inv(T)
    eps, covs = [], []
    for _ in range(200):
        y = y0 + rng.normal(size=y0.shape) * sigma[:, None]
        T_est, inl, cost, cov = estimate_motion(CAM, p, y, rng, params)
        rel = se3_inv(T_est)
        eps.append(se3_log(rel @ se3_inv(rel_true)))  # rel = exp(eps^) rel_true
        covs.append(relative_covariance(rel, cov))
    eps, P = np.array(eps), np.mean(covs, axis=0)
    S = np.cov(eps.T)
    ratio = np.diag(S) / np.diag(P)
    assert np.all((ratio > 0.7) & (ratio < 1.4)), ratio
    Li = np.linalg.inv(np.linalg.cholesky(P))
    ev = np.linalg.eigvalsh(Li @ S @ Li.T)  # the whole matrix, correlations of rho and phi included
    assert ev.min() > 0.6 and ev.max() < 1.6, ev
    assert np.all(np.abs(eps.mean(axis=0)) < 3 * np.sqrt(np.diag(P) / len(eps)))  # unbiased


def test_covariance_scales_with_the_measured_residuals(rng):
    """s^2 = cost / (3N - 6): the same geometry with twice the pixel noise gives 4x the covariance,
    although the assumed sigma_px is unchanged."""
    p, y0, T = scene(rng, 200)
    noise = rng.normal(size=y0.shape)
    params = VOParams(centre_weighting=False)
    covs = [estimate_motion(CAM, p, y0 + s * noise, np.random.default_rng(0), params)[3] for s in (0.2, 0.4)]
    assert np.allclose(np.diag(covs[1]) / np.diag(covs[0]), 4.0, rtol=0.02)
    # and the scale itself: sigma_px = 1 assumed, 0.2 px real -> variances ~ 0.04 of the unscaled Hessian's
    _, _, cost, _ = estimate_motion(CAM, p, y0 + 0.2 * noise, np.random.default_rng(0), params)
    assert cost / (3 * len(p) - 6) == pytest.approx(0.04, rel=0.15)


# --------------------------------------------------------------------------- synthetic images
def render_pair(cam: StereoCamera, x_cam: float, texture: np.ndarray, size=(480, 200)):
    """Left/right images of two fronto-parallel textured planes (top: Z=8 m, bottom: Z=20 m)
    seen from a camera at ``x_cam`` metres along x (texture: 100 px per metre)."""
    w, h = size
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    z = np.where(v < h / 2, 8.0, 20.0).astype(np.float32)
    out = []
    for cx in (x_cam, x_cam + cam.b):
        X = (u - cam.cu) * z / cam.fx + cx
        Y = (v - cam.cv) * z / cam.fy
        mx = (X * 100 + texture.shape[1] / 2).astype(np.float32)
        my = (Y * 100 + texture.shape[0] / 2 + np.where(v < h / 2, 0, 900)).astype(np.float32)
        out.append(cv2.remap(texture, mx, my, cv2.INTER_LINEAR))
    return out


CAM_SMALL = StereoCamera(fx=400.0, fy=400.0, cu=240.0, cv=100.0, b=0.5)


@pytest.fixture(scope="module")
def synthetic_frames(texture):
    cam = CAM_SMALL
    step = 0.1  # m per frame along x
    return cam, step, [render_pair(cam, i * step, texture) for i in range(6)]


def test_blank_frames_are_flagged_and_bridged(synthetic_frames):
    cam, step, frames = synthetic_frames
    frames = list(frames)
    h, w = frames[0][0].shape
    frames[2] = (np.zeros((h, w), np.uint8), np.zeros((h, w), np.uint8))  # black
    frames[4] = (np.full((h, w), 255, np.uint8), frames[4][1])  # saturated left image
    vo = StereoVO(cam)
    stats = [vo.step(L, R) for L, R in frames]
    status = [s["status"] for s in stats]
    assert status[0] == "first"
    assert "bridged" in status[2] and "black" in status[2]
    assert "bridged" in status[4] and "saturated" in status[4]
    assert status[1] == status[3] == status[5] == "ok"
    res = VOResult(np.stack([np.eye(4)] * 6), stats, (0, 6), "gray")
    assert res.n_flagged == 2 and res.summary()["n_flagged"] == 2 and res.to_json()["summary"]["n_flagged"] == 2
    # covariance: NaN where nothing was measured (first, bridged), positive definite elsewhere
    cov = res.covariances
    assert cov.shape == (6, 6, 6)
    assert np.all(np.isnan(cov[[0, 2, 4]]))
    for k in (1, 3, 5):
        assert np.all(np.linalg.eigvalsh(cov[k]) > 0)
    js = res.to_json()["frames"]
    assert js[0]["covariance"] is None and js[2]["covariance"] is None and len(js[1]["covariance"]) == 36
    assert np.array_equal(np.reshape(js[1]["covariance"], (6, 6)), cov[1])  # row-major
    # the bridged frames repeat the last good motion (constant velocity)
    assert np.allclose(stats[2]["relative"], stats[1]["relative"])
    poses = [np.eye(4)]
    for s in stats[1:]:
        poses.append(poses[-1] @ s["relative"])
    x = np.array([P[0, 3] for P in poses])
    assert np.all(np.isfinite(np.stack(poses)))
    # frame 3 is matched against frame 1 across the black frame; the path stays on track
    assert np.allclose(x, step * np.arange(6), atol=0.02), x


def test_textureless_and_unrelated_frames_do_not_crash(synthetic_frames, rng):
    cam, step, frames = synthetic_frames
    h, w = frames[0][0].shape
    grey = np.full((h, w), 128, np.uint8)
    noise = (rng.random((h, w)) * 255).astype(np.uint8)  # texture, but nothing matches
    vo = StereoVO(cam)
    stats = [vo.step(*frames[0]), vo.step(grey, grey), vo.step(noise, noise[:, ::-1].copy()), vo.step(*frames[3]),
             vo.step(*frames[4])]
    assert "textureless" in stats[1]["status"]
    assert "bridged" in stats[2]["status"] and "too few" in stats[2]["status"]
    assert stats[4]["status"] == "ok"
    assert abs(stats[4]["relative"][0, 3] - step) < 0.02


# --------------------------------------------------------------------------- KITTI layout + CLI
def write_dataset(root, cam, step, frames):
    """``frames`` (stereo pairs taken every ``step`` m along x) in the KITTI layout under ``root``, sequence 00."""
    seq = root / "sequences" / "00"
    for c in (0, 1):
        (seq / f"image_{c}").mkdir(parents=True, exist_ok=True)
    for i, (L, R) in enumerate(frames):
        cv2.imwrite(str(seq / "image_0" / f"{i:06d}.png"), L)
        cv2.imwrite(str(seq / "image_1" / f"{i:06d}.png"), R)
    K = np.array([[cam.fx, 0, cam.cu], [0, cam.fy, cam.cv], [0, 0, 1.0]])
    P0 = np.hstack([K, np.zeros((3, 1))])
    P1 = np.hstack([K, K @ np.array([[-cam.b], [0], [0]])])
    write_calib(seq / "calib.txt", {"P0": P0, "P1": P1})
    write_times(seq / "times.txt", 0.1 * np.arange(len(frames)))
    gt = np.stack([np.eye(4)] * len(frames))
    gt[:, 0, 3] = step * np.arange(len(frames))
    (root / "poses").mkdir(exist_ok=True)
    write_poses(root / "poses" / "00.txt", gt)
    return root


@pytest.fixture(scope="module")
def texture():
    rng = np.random.default_rng(7)
    tex = cv2.GaussianBlur((rng.random((2400, 4000)) * 255).astype(np.float32), (0, 0), 2.0)
    return cv2.normalize(tex, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


@pytest.fixture(scope="module")
def synthetic_root(tmp_path_factory, synthetic_frames):
    return write_dataset(tmp_path_factory.mktemp("kitti"), *synthetic_frames)


def test_run_vo_on_kitti_layout_and_cache(synthetic_root, tmp_path, monkeypatch):
    monkeypatch.setenv("DPCLITE_DATA", str(tmp_path))
    seq = Sequence(synthetic_root, "00")
    res = run_vo(seq, cache=True)
    ev = evaluate_vo(res, seq)
    assert res.poses.shape == (6, 4, 4) and np.allclose(res.poses[0], np.eye(4))
    assert ev["drift_pct"] < 5 and res.n_flagged == 0
    cached = list((tmp_path / "cache" / "vo").glob("*.npz"))
    assert len(cached) == 1 and not res.from_cache
    again = run_vo(seq, cache=True)  # read back, identical
    assert again.from_cache
    assert np.array_equal(again.poses, res.poses) and [s["status"] for s in again.stats] == [s["status"] for s in res.stats]
    assert np.array_equal(again.covariances, res.covariances, equal_nan=True)  # the covariance survives the cache
    assert np.all(np.isfinite(again.covariances[1:]))
    other = run_vo(seq, frames=(1, 5), cache=True)  # another key
    assert len(other.poses) == 4 and len(list((tmp_path / "cache" / "vo").glob("*.npz"))) == 2


def test_cache_is_keyed_on_content_not_paths(texture, tmp_path, monkeypatch):
    """A dataset rebuilt IN PLACE with other images (same folder, same names) gets fresh poses;
    an unchanged one is read back from the cache."""
    monkeypatch.setenv("DPCLITE_DATA", str(tmp_path / "data"))
    root = tmp_path / "kitti"

    def build(step):
        return write_dataset(root, CAM_SMALL, step, [render_pair(CAM_SMALL, i * step, texture) for i in range(4)])

    build(0.1)
    first = run_vo(Sequence(root, "00"), cache=True)
    assert not first.from_cache and abs(first.poses[-1][0, 3] - 0.3) < 0.03
    build(0.2)  # rebuilt in place: twice the step
    fresh = run_vo(Sequence(root, "00"), cache=True)
    assert not fresh.from_cache, "stale cache served for a dataset rebuilt in place"
    assert abs(fresh.poses[-1][0, 3] - 0.6) < 0.06, fresh.poses[-1][0, 3]
    again = run_vo(Sequence(root, "00"), cache=True)  # unchanged since: a hit
    assert again.from_cache and np.array_equal(again.poses, fresh.poses)


@pytest.mark.slow
def test_cli_writes_valid_pose_file(synthetic_root, tmp_path):
    out, stats = tmp_path / "est.txt", tmp_path / "stats.json"
    r = subprocess.run([sys.executable, "-m", "dpclite", "vo", "--data", str(synthetic_root), "--sequence", "00",
                        "--frames", "0:5", "--out", str(out), "--stats", str(stats), "--no-cache"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    poses = read_poses(out)
    assert poses.shape == (5, 4, 4) and np.allclose(poses[0], np.eye(4))
    assert len(out.read_text().strip().splitlines()) == 5
    js = json.loads(stats.read_text())
    assert js["summary"]["n_frames"] == 5 and len(js["frames"]) == 5
    assert {"status", "inliers", "cost", "relative", "ms", "covariance"} <= set(js["frames"][1])
    assert js["frames"][0]["covariance"] is None  # the first frame: nothing measured
    cov = np.reshape(js["frames"][1]["covariance"], (6, 6))  # 36 numbers, row-major
    assert np.allclose(cov, cov.T) and np.all(np.linalg.eigvalsh(cov) > 0)
    assert abs(poses[-1][0, 3] - 0.4) < 0.05


def test_bad_frames_argument_is_reported(synthetic_root):
    with pytest.raises(ValueError, match="frames"):
        run_vo(Sequence(synthetic_root, "00"), frames=(3, 99))


# --------------------------------------------------------------------------- real KITTI excerpt
@pytest.mark.slow
@pytest.mark.kitti
def test_real_excerpt_short_run(kitti_excerpt):
    """06 frames 0-10, gray pair. Measured on the course machine: 1.2 %, 0.11 deg, drift 1.6 %;
    the bounds are about twice that."""
    seq = Sequence(kitti_excerpt, "06")
    res = run_vo(seq, frames=(0, 11))
    ev = evaluate_vo(res, seq)
    assert res.n_flagged == 0
    assert ev["trans_pct"] < 2.5 and ev["rot_deg"] < 0.25 and ev["drift_pct"] < 3.0, ev


@pytest.mark.slow
@pytest.mark.kitti
def test_real_excerpt_colour_pair(kitti_excerpt):
    """06 frames 0-5 with the colour pair (cameras 2/3), scored in camera 2's frame. Measured:
    about 2 % per pair; bound 5 %."""
    seq = Sequence(kitti_excerpt, "06")
    res = run_vo(seq, frames=(0, 6), camera="colour")
    ev = evaluate_vo(res, seq)
    assert res.n_flagged == 0 and ev["trans_pct"] < 5.0 and ev["rot_deg"] < 0.3, ev


def test_cli_reports_bad_frames_without_traceback(synthetic_root, tmp_path):
    r = subprocess.run([sys.executable, "-m", "dpclite", "vo", "--data", str(synthetic_root), "--sequence", "00",
                        "--frames", "2:40", "--out", str(tmp_path / "x.txt"), "--no-cache"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "2:40" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x.txt").exists()


@pytest.mark.slow
def test_run_vo_many_matches_run_vo(tmp_path, monkeypatch):
    """Sequences computed side by side in their own processes give the poses of one run_vo each."""
    from dpclite.sim import synthetic_dataset
    from dpclite.vo import run_vo_many

    root = synthetic_dataset("small", root=tmp_path / "w", n_sequences=2, n_frames=8, colour=False, seed=4)
    monkeypatch.setenv("DPCLITE_DATA", str(tmp_path / "data"))
    monkeypatch.setenv("DPCLITE_WORKERS", "2")
    seqs = [Sequence(root, s) for s in ("00", "01")]
    many = run_vo_many(seqs)
    assert all(r.from_cache for r in many)  # computed in the child processes, read back from the cache
    assert len(list((tmp_path / "data" / "cache" / "vo").glob("*.npz"))) == 2
    for seq, r in zip(seqs, many):
        direct = run_vo(seq, cache=False)
        assert np.array_equal(direct.poses, r.poses)
        assert [s["status"] for s in direct.stats] == [s["status"] for s in r.stats]


def test_right_row_covariance_counts_four_residuals(rng):
    """s^2 = cost / (4N - 6) with the right row: pure noise of sigma on every number gives s^2 ~ sigma^2."""
    from dataclasses import replace as _replace

    from dpclite.odometry.vo import motion_covariance

    cam4 = _replace(CAM, right_row=True)
    p = np.column_stack([rng.uniform(-15, 15, 2000), rng.uniform(-3, 2, 2000), rng.uniform(4, 50, 2000)])
    y = cam4.project(p) + rng.normal(0, 0.7, (2000, 4))
    _, s2 = motion_covariance(cam4, np.eye(4), p, y)
    assert s2 == pytest.approx(0.49 * 4 * 2000 / (4 * 2000 - 6), rel=0.05)


def test_motion_gate_keeps_the_scene_when_a_vehicle_fills_the_view(rng):
    """Traffic: 60 % of the matches lie on a vehicle close ahead that moves 1.5 m a frame against the
    scene. Plain RANSAC follows the vehicle (it has the most inliers); with the motion gate round the
    constant-velocity prediction (the true motion, 0.15 m off, as a braking car's) it keeps the scene."""
    n_static, n_car = 120, 180
    p_static = np.column_stack([rng.uniform(-15, 15, n_static), rng.uniform(-3, 2, n_static),
                                rng.uniform(6, 50, n_static)])
    p_car = np.column_stack([rng.uniform(-1.5, 1.5, n_car), rng.uniform(-1.2, 0.3, n_car), rng.uniform(9, 12, n_car)])
    T = se3_exp(XI_TRUE)
    T_car = se3_exp(np.array([0.0, 0.0, 1.5, 0.0, 0.0, 0.0])) @ T  # the vehicle's points as the camera sees them
    y = np.vstack([CAM.project(transform_points(T, p_static)), CAM.project(transform_points(T_car, p_car))])
    p = np.vstack([p_static, p_car])
    T_pred = se3_exp(np.array([0.0, 0.0, 0.15, 0.0, 0.0, 0.0])) @ T
    params = VOParams(right_row=False)
    T_plain, _, _, _ = estimate_motion(CAM, p, y, np.random.default_rng(1), params, T_pred)
    T_gated, inl, _, _ = estimate_motion(CAM, p, y, np.random.default_rng(1), params, T_pred, gate_frames=1)
    assert pose_error(T_plain, T)[0] > 1.0  # locked onto the vehicle
    assert pose_error(T_gated, T)[0] < 1e-6 and inl[:n_static].all() and not inl[n_static:].any()
    # no gate without a prediction to trust, and none when switched off
    T_off, _, _, _ = estimate_motion(CAM, p, y, np.random.default_rng(1), VOParams(right_row=False, gate_m=0), T_pred,
                                     gate_frames=1)
    assert pose_error(T_off, T)[0] > 1.0


def test_motion_gate_without_patience_falls_back_when_nothing_inside_has_enough_inliers(rng):
    """With ``gate_patience=0`` a prediction far from every hypothesis (the car started moving before
    the VO knew it) does not freeze the estimate: with no hypothesis inside the gate holding
    min_inliers, the best of all wins."""
    p, y, T = scene(rng, 200)
    T_est, inl, _, _ = estimate_motion(CAM, p, y, rng, VOParams(right_row=False, gate_patience=0), np.eye(4),
                                       gate_frames=1)
    assert pose_error(T_est, T)[0] < 1e-6 and inl.all()


def test_motion_gate_with_patience_keeps_inside_the_gate(rng):
    """By default nothing outside the gate wins: the best motion within it comes back with fewer than
    min_inliers, so that StereoVO bridges the frame instead of trusting a motion 1.1 m off its prediction."""
    p, y, T = scene(rng, 200)
    params = VOParams(right_row=False)
    T_est, inl, _, _ = estimate_motion(CAM, p, y, rng, params, np.eye(4), gate_frames=1)
    assert params.gate_patience > 0 and inl.sum() < params.min_inliers
    assert pose_error(T_est, T)[0] > 1.0
    dev = se3_log(T_est, check=False)  # against the prediction, the identity
    assert np.linalg.norm(dev[:3]) <= params.gate_m and np.linalg.norm(dev[3:]) <= params.gate_rad


def test_a_refinement_that_leaves_the_gate_is_not_trusted(rng, monkeypatch):
    """With ``gate_bounds_refinement`` the gate bounds the final estimate, not only RANSAC's choice: where
    the Gauss-Newton refinement of a pick inside the gate ends outside it (here forced 0.5 m along, as when
    re-selected inliers slide onto a vehicle), RANSAC's pick comes back with no inliers, so StereoVO bridges
    the frame. Without the gate, or without the option (the default), the same refinement is kept."""
    import dpclite.odometry.vo as vo_module

    p, y, T = scene(rng, 200)
    real = vo_module.gauss_newton
    shift = se3_exp(np.array([0.0, 0.0, 0.5, 0.0, 0.0, 0.0]))
    monkeypatch.setattr(vo_module, "gauss_newton", lambda *a, **k: (shift @ real(*a, **k)[0], 0.0))
    params = VOParams(right_row=False, gate_bounds_refinement=True)
    T_gated, inl, cost, cov = estimate_motion(CAM, p, y, np.random.default_rng(1), params, T, gate_frames=1)
    assert not inl.any() and cost == np.inf and np.isnan(cov).all()
    assert pose_error(T_gated, T)[0] < 1e-6  # RANSAC's pick, unrefined
    T_default, _, _, _ = estimate_motion(CAM, p, y, np.random.default_rng(1), VOParams(right_row=False), T,
                                         gate_frames=1)
    assert pose_error(T_default, T)[0] > 0.4  # the option off: the refinement, trusted
    T_plain, _, _, _ = estimate_motion(CAM, p, y, np.random.default_rng(1), params, T, gate_frames=0)
    assert pose_error(T_plain, T)[0] > 0.4  # the refinement, trusted
    # a refinement that stays inside the gate is kept
    small = se3_exp(np.array([0.0, 0.0, 0.05, 0.0, 0.0, 0.0]))
    monkeypatch.setattr(vo_module, "gauss_newton", lambda *a, **k: (small @ real(*a, **k)[0], 0.0))
    T_in, inl_in, _, _ = estimate_motion(CAM, p, y, np.random.default_rng(1), params, T, gate_frames=1)
    assert 0.04 < pose_error(T_in, T)[0] < 0.3 and inl_in.sum() >= params.min_inliers


def test_stereo_vo_bridges_frames_without_a_motion_in_the_gate_then_drops_it(synthetic_frames, monkeypatch):
    """StereoVO's side of the patience: while the gated solve finds no motion within the gate (here
    forced for three calls), each frame is bridged at constant velocity; after ``gate_patience`` of
    them the next frame is solved without the gate, and once solved the gate is back."""
    import dpclite.odometry.vo as vo_module

    cam, step, frames = synthetic_frames
    real = vo_module.estimate_motion
    calls = []

    def estimate(cam_, p, y, rng, params, T0=None, gate_frames=0):
        calls.append(gate_frames)
        T, inl, cost, cov = real(cam_, p, y, rng, params, T0, gate_frames)
        if gate_frames > 0 and 3 <= len(calls) <= 5:  # the third to fifth solves: nothing inside the gate
            return T, np.zeros_like(inl), np.inf, np.full((6, 6), np.nan)
        return T, inl, cost, cov

    monkeypatch.setattr(vo_module, "estimate_motion", estimate)
    vo = StereoVO(cam, VOParams(gate_patience=3))
    stats = [vo.step(*f) for f in frames + [frames[-1], frames[-1]]]  # then the camera stands still
    status = [s["status"] for s in stats]
    assert status[0] == "first" and status[1:3] == ["ok", "ok"], status
    assert status[3:6] == ["bridged: no motion within the gate"] * 3, status
    assert calls[:6] == [0, 1, 1, 1, 1, 0], calls  # ungated until the velocity is known; ungated after 3 misses
    assert status[6] == "ok" and vo.gate_misses == 0 and calls[6] == 1, (status, calls)
    assert np.allclose([s["relative"] for s in stats[3:6]], stats[2]["relative"])  # constant velocity
