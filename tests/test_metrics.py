"""Tests of dpclite.evaluation.metrics (eqs. 30-32) against analytic cases and an independent reference.

The reference below is written from the devkit's description (and, with ``step=1``, that of
the authors' utiasSTARS/pyslam ``TrajectoryMetrics.segment_errors``) with plain loops and its
own small helpers (Rodrigues, inverse by np.linalg.inv, angle from the quaternion); it
shares no code with dpclite. The trajectory algebra is tested in test_trajectory.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dpclite.evaluation import metrics

LENGTHS = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)


# --------------------------------------------------------------------------- test helpers
def rodrigues(axis_angle) -> np.ndarray:
    v = np.asarray(axis_angle, dtype=float)
    theta = np.linalg.norm(v)
    if theta < 1e-15:
        return np.eye(3)
    k = v / theta
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(theta) * K + (1 - math.cos(theta)) * K @ K


def pose(R, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def ry(a: float) -> np.ndarray:
    """Yaw: rotation about the camera's y axis (down in KITTI)."""
    return rodrigues([0.0, a, 0.0])


def curvy_trajectory(rng: np.random.Generator, n: int, speed=1.0, planar=False) -> np.ndarray:
    """A smooth random drive: speed (m/frame) varies, yaw (and pitch unless planar) rates are smooth."""
    yaw_rate = np.convolve(rng.normal(0, 0.02, n + 40), np.ones(40) / 40, mode="valid")[:n]
    pitch_rate = 0 if planar else np.convolve(rng.normal(0, 0.004, n + 40), np.ones(40) / 40, mode="valid")[:n]
    v = speed * (1.0 + 0.3 * np.sin(np.arange(n) / 57.0)) + rng.uniform(0, 0.1 * speed, n)
    poses = [np.eye(4)]
    for i in range(1, n):
        step = pose(rodrigues([0 if planar else pitch_rate[i], yaw_rate[i], 0.0]), [0.0, 0.0, v[i]])
        poses.append(poses[-1] @ step)
    return np.array(poses)


def drifting_estimate(rng: np.random.Generator, gt: np.ndarray, sigma_t=0.01, sigma_r=0.002) -> np.ndarray:
    """Chain the true relative motions, each corrupted by a small random pose."""
    est = [gt[0].copy()]
    for i in range(1, len(gt)):
        rel = np.linalg.inv(gt[i - 1]) @ gt[i]
        noise = pose(rodrigues(rng.normal(0, sigma_r, 3)), rng.normal(0, sigma_t, 3))
        est.append(est[-1] @ rel @ noise)
    return np.array(est)


def angle_ref(R) -> float:
    """Rotation angle via the unit quaternion: 2 atan2(|v|, |w|) (independent of dpclite)."""
    w = 0.5 * math.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2]))
    v = 0.5 * np.sqrt(np.maximum(0.0, [1 + R[0, 0] - R[1, 1] - R[2, 2],
                                       1 - R[0, 0] + R[1, 1] - R[2, 2],
                                       1 - R[0, 0] - R[1, 1] + R[2, 2]]))
    return 2.0 * math.atan2(float(np.linalg.norm(v)), w)


def reference_segments(est, gt, lengths=LENGTHS, step=10):
    """KITTI devkit calcSequenceErrors, in plain loops: list of (first, last, L, t_err/L, r_err/L)."""
    n = len(gt)
    dist = [0.0]
    for i in range(1, n):
        dist.append(dist[-1] + float(np.linalg.norm(gt[i, :3, 3] - gt[i - 1, :3, 3])))
    out = []
    for first in range(0, n, step):
        for L in lengths:
            last = -1
            for i in range(first, n):
                if dist[i] > dist[first] + L:
                    last = i
                    break
            if last == -1:
                continue
            d_gt = np.linalg.inv(gt[first]) @ gt[last]
            d_est = np.linalg.inv(est[first]) @ est[last]
            err = np.linalg.inv(d_est) @ d_gt
            out.append((first, last, L, float(np.linalg.norm(err[:3, 3])) / L, angle_ref(err[:3, :3]) / L,
                        dist[last] - dist[first]))
    return out


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def drive():
    """A 3D curvy drive of about 1 km (so the longer lengths fit only early starts) and a drifting estimate.

    Built once per module (tests must not modify the arrays in place)."""
    rng = np.random.default_rng(20180101)
    gt = curvy_trajectory(rng, 950, speed=1.05)
    est = drifting_estimate(rng, gt)
    gt.flags.writeable = est.flags.writeable = False
    return est, gt


# --------------------------------------------------------------------------- tests
def test_identical_trajectories_give_zero_errors(drive):
    _, gt = drive
    t, r = metrics.m_ate(gt, gt)
    assert t == pytest.approx(0, abs=1e-12) and r == pytest.approx(0, abs=1e-9)
    seg = metrics.segment_errors(gt, gt)
    assert seg["n_segments"] > 100
    for key in ("seg_trans_pct", "seg_rot_deg_per_m", "seg_trans_pct_pooled", "seg_rot_deg_per_m_pooled"):
        assert seg[key] == pytest.approx(0, abs=1e-9), key
    for g, v in metrics.relative_pose_errors(gt, gt).items():
        assert v["trans_pct"] == pytest.approx(0, abs=1e-9) and v["rot_deg"] == pytest.approx(0, abs=1e-9)


def test_agrees_with_independent_devkit_reference(drive):
    est, gt = drive
    ref = reference_segments(est, gt)
    seg = metrics.segment_errors(est, gt)
    s = seg["segments"]
    assert seg["n_segments"] == len(ref) > 300
    np.testing.assert_array_equal(s["first"], [r[0] for r in ref])
    np.testing.assert_array_equal(s["last"], [r[1] for r in ref])
    np.testing.assert_array_equal(s["length"], [r[2] for r in ref])
    np.testing.assert_allclose(s["trans_pct"], [100 * r[3] for r in ref], rtol=0, atol=1e-9)
    np.testing.assert_allclose(s["rot_deg_per_m"], [math.degrees(r[4]) for r in ref], rtol=0, atol=1e-9)

    # the two aggregates differ here (long lengths have fewer segments), so each is checked
    pooled_t = np.mean([100 * r[3] for r in ref])
    pooled_r = np.mean([math.degrees(r[4]) for r in ref])
    by_len_t = [np.mean([100 * r[3] for r in ref if r[2] == L]) for L in LENGTHS]
    by_len_r = [np.mean([math.degrees(r[4]) for r in ref if r[2] == L]) for L in LENGTHS]
    counts = [sum(r[2] == L for r in ref) for L in LENGTHS]
    assert counts[0] > 3 * counts[-1] > 0, "the drive must hold few long segments for the aggregates to differ"
    assert seg["seg_trans_pct_pooled"] == pytest.approx(pooled_t, abs=1e-9)
    assert seg["seg_rot_deg_per_m_pooled"] == pytest.approx(pooled_r, abs=1e-9)
    assert seg["seg_trans_pct"] == pytest.approx(np.mean(by_len_t), abs=1e-9)
    assert seg["seg_rot_deg_per_m"] == pytest.approx(np.mean(by_len_r), abs=1e-9)
    assert seg["seg_rot_millideg_per_m"] == pytest.approx(1000 * np.mean(by_len_r), abs=1e-6)
    assert abs(seg["seg_trans_pct"] - seg["seg_trans_pct_pooled"]) > 1e-6
    for L, n, t, r in zip(LENGTHS, counts, by_len_t, by_len_r):
        v = seg["per_length"][L]
        assert v["n_segments"] == n
        assert v["trans_pct"] == pytest.approx(t, abs=1e-9) and v["rot_deg_per_m"] == pytest.approx(r, abs=1e-9)


def test_ate_and_rpe_agree_with_reference(drive):
    est, gt = drive
    err_t = [float(np.linalg.norm((np.linalg.inv(e) @ g)[:3, 3])) for e, g in zip(est, gt)]
    err_r = [math.degrees(angle_ref((np.linalg.inv(e) @ g)[:3, :3])) for e, g in zip(est, gt)]
    t, r = metrics.m_ate(est, gt)
    assert t == pytest.approx(sum(err_t[1:]) / (len(gt) - 1), abs=1e-9)
    assert r == pytest.approx(sum(err_r[1:]) / (len(gt) - 1), abs=1e-9)
    ct, cr = metrics.c_ate(est, gt)
    for q in (0, 1, 17, len(gt) - 1):
        assert ct[q] == pytest.approx(sum(err_t[1:q + 1]), abs=1e-8)
        assert cr[q] == pytest.approx(sum(err_r[1:q + 1]), abs=1e-8)
    # m-ATE's position error is the distance between the positions
    assert err_t[500] == pytest.approx(float(np.linalg.norm(est[500, :3, 3] - gt[500, :3, 3])), abs=1e-9)

    rpe = metrics.relative_pose_errors(est, gt, gaps=(1, 4))
    for g in (1, 4):
        pct, rot = [], []
        for i in range(len(gt) - g):
            err = np.linalg.inv(np.linalg.inv(est[i]) @ est[i + g]) @ (np.linalg.inv(gt[i]) @ gt[i + g])
            path = sum(np.linalg.norm(gt[k + 1, :3, 3] - gt[k, :3, 3]) for k in range(i, i + g))
            pct.append(100 * np.linalg.norm(err[:3, 3]) / path)
            rot.append(math.degrees(angle_ref(err[:3, :3])))
        assert rpe[g]["n_pairs"] == len(gt) - g
        assert rpe[g]["trans_pct"] == pytest.approx(np.mean(pct), abs=1e-9)
        assert rpe[g]["rot_deg"] == pytest.approx(np.mean(rot), abs=1e-9)


@pytest.mark.parametrize("s", [1.03, 0.9])
def test_straight_line_scale_error(rng, s):
    n = 1200
    z = np.concatenate([[0.0], np.cumsum(rng.uniform(0.6, 1.6, n - 1))])  # uneven speed: overshoot varies
    gt = np.array([pose(np.eye(3), [0, 0, zi]) for zi in z])
    est = np.array([pose(np.eye(3), [0, 0, s * zi]) for zi in z])
    seg = metrics.segment_errors(est, gt)
    sg = seg["segments"]
    assert seg["n_segments"] > 200
    for f, l, L, t_pct, r in zip(sg["first"], sg["last"], sg["length"], sg["trans_pct"], sg["rot_deg_per_m"]):
        # end frame: the first whose distance exceeds start + L (computed here by a loop)
        expected_last = next(i for i in range(f, n) if z[i] - z[f] > L)
        assert l == expected_last
        actual = z[l] - z[f]
        assert t_pct == pytest.approx(100 * abs(s - 1) * actual / L, rel=1e-9)
        assert r == pytest.approx(0, abs=1e-12)
    ratios = (z[sg["last"]] - z[sg["first"]]) / sg["length"]
    assert ratios.max() > 1.002, "the test must see segments longer than nominal"
    assert seg["seg_trans_pct_pooled"] == pytest.approx(100 * abs(s - 1) * ratios.mean(), rel=1e-9)


def test_constant_yaw_drift_gives_analytic_rotation_error(rng):
    delta = 2e-4  # rad of extra yaw per frame
    gt = curvy_trajectory(rng, 1000, speed=1.1, planar=True)  # yaw-only rotations: they commute
    est = np.array([g @ pose(ry(delta * i), [0, 0, 0]) for i, g in enumerate(gt)])
    seg = metrics.segment_errors(est, gt)
    sg = seg["segments"]
    expected = np.degrees(delta * (sg["last"] - sg["first"])) / sg["length"]
    np.testing.assert_allclose(sg["rot_deg_per_m"], expected, rtol=1e-7, atol=0)
    rpe = metrics.relative_pose_errors(est, gt, gaps=(1, 4))
    assert rpe[1]["rot_deg"] == pytest.approx(math.degrees(delta), rel=1e-7)
    assert rpe[4]["rot_deg"] == pytest.approx(math.degrees(4 * delta), rel=1e-7)
    n = len(gt)
    _, m_rot = metrics.m_ate(est, gt)  # mean over p = 1..n-1 of delta * p
    assert m_rot == pytest.approx(math.degrees(delta) * n / 2, rel=1e-7)
    _, c_rot = metrics.c_ate(est, gt)
    q = np.arange(n)
    np.testing.assert_allclose(c_rot, math.degrees(delta) * q * (q + 1) / 2, rtol=1e-7, atol=1e-12)


def test_rounded_ground_truth_reads_no_rotation_error(rng):
    """7-significant-digit ground truth vs the exact trajectory: the atan2 angle reads ~1e-5 deg, not 0.03."""
    gt = curvy_trajectory(rng, 900, speed=1.2)
    rounded = np.array([[[float(f"{x:.6e}") for x in row] for row in T] for T in gt])
    _, r = metrics.absolute_errors(gt, rounded)
    assert r.max() < 1e-4
    seg = metrics.segment_errors(gt, rounded)
    assert np.abs(seg["segments"]["rot_deg_per_m"]).max() * 100 < 1e-4  # deg over a 100 m segment


def test_mismatched_lengths_raise(drive):
    est, gt = drive
    for fn in (metrics.m_ate, metrics.c_ate, metrics.segment_errors, metrics.relative_pose_errors,
               metrics.evaluate_trajectory):
        with pytest.raises(ValueError, match="poses"):
            fn(est[:-1], gt)


def test_bad_input_raises_with_name(drive):
    est, gt = drive
    bad = est.copy()
    bad[5, :3, :3] *= 1.1
    with pytest.raises(ValueError, match="estimate: pose 5"):
        metrics.m_ate(bad, gt)
    with pytest.raises(ValueError, match="shape"):
        metrics.m_ate(est[:, :3, :], gt)
    nan = gt.copy()
    nan[7, 0, 3] = np.nan
    with pytest.raises(ValueError, match="ground truth: pose 7"):
        metrics.segment_errors(est, nan)


def test_short_sequence_has_no_segments_but_rpe(drive):
    est, gt = drive
    with pytest.warns(UserWarning, match="no segments"):
        seg = metrics.segment_errors(est[:60], gt[:60])
    assert seg["n_segments"] == 0 and "shorter than" in seg["message"]
    assert math.isnan(seg["seg_trans_pct"]) and math.isnan(seg["seg_rot_deg_per_m_pooled"])
    assert all(v["n_segments"] == 0 and math.isnan(v["trans_pct"]) for v in seg["per_length"].values())
    rpe = metrics.relative_pose_errors(est[:60], gt[:60])
    assert rpe[1]["n_pairs"] == 59 and rpe[1]["trans_pct"] > 0
    short = metrics.relative_pose_errors(est[:3], gt[:3], gaps=(4,))
    assert short[4]["n_pairs"] == 0 and math.isnan(short[4]["rot_deg"])


def test_segments_only_where_they_fit(rng):
    gt = curvy_trajectory(rng, 330, speed=1.0)  # roughly 330-400 m: lengths beyond it never fit
    total = metrics.trajectory_distances(gt)[-1]
    seg = metrics.segment_errors(gt, gt)
    for L, v in seg["per_length"].items():
        assert (v["n_segments"] > 0) == (L < total)


def test_camera_two_conjugation(drive):
    est0, gt = drive
    c2 = np.array([0.06, -0.001, 0.003])  # centre of camera 2 in camera-0 coordinates
    T_c2c0 = pose(np.eye(3), -c2)
    gt_c2 = np.array([T_c2c0 @ g @ np.linalg.inv(T_c2c0) for g in gt])  # camera 2's true trajectory
    # a perfect camera-2 estimate scores zero only when the ground truth is moved into camera 2
    exact = metrics.evaluate_trajectory(gt_c2, gt, T_cam_cam0=T_c2c0)
    assert exact["m_ate_trans_m"] == pytest.approx(0, abs=1e-9)
    assert exact["rpe"]["1"]["trans_pct"] == pytest.approx(0, abs=1e-9)
    wrong = metrics.evaluate_trajectory(gt_c2, gt)
    assert wrong["m_ate_trans_m"] > 0.01


def test_frame_range_rebases_ground_truth(drive):
    est, gt = drive
    a, b = 200, 700
    perfect = np.array([np.linalg.inv(gt[a]) @ g for g in gt[a:b]])
    res = metrics.evaluate_trajectory(perfect, gt, frames=(a, b))
    assert res["n_frames"] == b - a and res["frames"] == [a, b]
    assert res["m_ate_trans_m"] == pytest.approx(0, abs=1e-9)
    assert res["n_segments"] > 0 and res["seg_trans_pct"] == pytest.approx(0, abs=1e-9)
    with pytest.raises(ValueError, match="200:701"):
        metrics.evaluate_trajectory(perfect, gt, frames=(a, b + 1))
    with pytest.raises(ValueError, match="beyond the 950 frames"):
        metrics.evaluate_trajectory(perfect, gt, frames=(a, 5000))


def test_end_frame_strictly_exceeds_the_length():
    """At exactly 1 m per frame the distance hits start + L at frame f + L; the devkit takes f + L + 1."""
    n = 900
    gt = np.array([pose(np.eye(3), [0, 0, float(i)]) for i in range(n)])
    est = np.array([pose(np.eye(3), [0, 0, 1.02 * i]) for i in range(n)])
    seg = metrics.segment_errors(est, gt)
    sg = seg["segments"]
    np.testing.assert_array_equal(sg["last"] - sg["first"], sg["length"].astype(int) + 1)
    np.testing.assert_allclose(sg["trans_pct"], 2.0 * (sg["length"] + 1) / sg["length"], rtol=1e-9)


# --------------------------------------------------------------------------- segment starts
def test_step_one_agrees_with_reference_and_gives_more_segments(drive):
    """Step 1 (a start at every frame, the authors' code) against the same independent loops."""
    est, gt = (x[:450] for x in drive)  # ~480 m: lengths 100-400 m fit, the loops stay quick
    ten = metrics.segment_errors(est, gt)
    one = metrics.segment_errors(est, gt, step=1)
    assert ten["seg_step"] == 10 and one["seg_step"] == 1
    ref = reference_segments(est, gt, step=1)
    assert one["n_segments"] == len(ref) > 9 * ten["n_segments"] > 0
    np.testing.assert_array_equal(one["segments"]["first"], [r[0] for r in ref])
    np.testing.assert_array_equal(one["segments"]["last"], [r[1] for r in ref])
    np.testing.assert_allclose(one["segments"]["trans_pct"], [100 * r[3] for r in ref], rtol=0, atol=1e-9)
    for L in LENGTHS:
        n1, n10 = one["per_length"][L]["n_segments"], ten["per_length"][L]["n_segments"]
        assert n1 > n10 or n1 == n10 == 0
    # step 10's segments are step 1's that start on a multiple of 10
    keep = one["segments"]["first"] % 10 == 0
    np.testing.assert_array_equal(one["segments"]["last"][keep], ten["segments"]["last"])
    np.testing.assert_allclose(one["segments"]["trans_pct"][keep], ten["segments"]["trans_pct"], atol=1e-12)


def test_step_does_not_change_a_constant_error():
    """Straight line at exactly 1 m a frame, every step 2 % long: every segment of length L has the
    same error 2 (L + 1) / L %, so the per-length means agree whatever the step; the counts do not."""
    n = 900
    gt = np.array([pose(np.eye(3), [0, 0, float(i)]) for i in range(n)])
    est = np.array([pose(np.eye(3), [0, 0, 1.02 * i]) for i in range(n)])
    res = {step: metrics.evaluate_trajectory(est, gt, step=step) for step in (1, 10, 7)}
    assert [res[s]["seg_step"] for s in (1, 10, 7)] == [1, 10, 7]
    assert res[1]["n_segments"] > 5 * res[10]["n_segments"] > 0
    for L in LENGTHS:
        key = f"{L:g}"
        expected = 2.0 * (L + 1) / L
        for step in (1, 10, 7):
            assert res[step]["seg_per_length"][key]["trans_pct"] == pytest.approx(expected, rel=1e-9), (step, L)
        # starts 0, step, 2 step, ... up to the last one with a frame beyond start + L (at start + L + 1)
        assert res[1]["seg_per_length"][key]["n_segments"] == n - int(L) - 1
        assert res[10]["seg_per_length"][key]["n_segments"] == len(range(0, n - int(L) - 1, 10))
    assert res[1]["seg_trans_pct"] == pytest.approx(res[10]["seg_trans_pct"], rel=1e-12)


@pytest.mark.parametrize("step", [0, -1, 2.5, True, "10"])
def test_bad_step_is_refused(step):
    gt = np.array([pose(np.eye(3), [0, 0, float(i)]) for i in range(150)])
    est = gt.copy()
    for fn in (metrics.segment_frames, metrics.segment_errors, metrics.evaluate_trajectory):
        args = (gt,) if fn is metrics.segment_frames else (est, gt)
        with pytest.raises(ValueError, match="segment step must be a positive integer"):
            fn(*args, step=step)


def test_pooled_pair_error_is_not_fooled_by_creeping_at_a_stop():
    """Three steps of 1 m, 2 cm and 1 m, each 1 cm wrong: the mean of per-pair percentages is
    dominated by the creeping step (50 %), the pooled one is 3 cm over 2.02 m."""
    steps = [1.0, 0.02, 1.0]
    gt = [np.eye(4)]
    est = [np.eye(4)]
    for s in steps:
        g = gt[-1].copy()
        g[2, 3] += s
        e = est[-1].copy()
        e[2, 3] += s + 0.01
        gt.append(g)
        est.append(e)
    rpe = metrics.relative_pose_errors(np.array(est), np.array(gt), gaps=(1,))[1]
    assert rpe["trans_pct"] == pytest.approx((1 + 50 + 1) / 3)
    assert rpe["trans_pct_pooled"] == pytest.approx(100 * 0.03 / 2.02)
    res = metrics.evaluate_trajectory(np.array(est), np.array(gt))
    assert res["rpe"]["1"]["trans_pct_pooled"] == pytest.approx(rpe["trans_pct_pooled"])
