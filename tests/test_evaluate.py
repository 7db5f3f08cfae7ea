"""End-to-end tests of ``python -m dpclite evaluate`` through ``dpclite.__main__.main``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dpclite import kitti
from dpclite.__main__ import main
from dpclite.evaluation import metrics
from dpclite.evaluation.evaluate import T_cam_cam0_from_calib

REQUIRED_KEYS = ("m_ate_trans_m", "m_ate_rot_deg", "seg_trans_pct", "seg_rot_deg_per_m",
                 "seg_trans_pct_pooled", "seg_rot_deg_per_m_pooled", "seg_step", "n_segments", "rpe")


def so3(axis_angle):
    v = np.asarray(axis_angle, float)
    th = np.linalg.norm(v)
    if th == 0:
        return np.eye(3)
    k = v / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


def drive(rng, n, speed=1.0, noise=0.0):
    """Ground truth of a curving drive and (with noise) a drifting estimate of it."""
    gt, est = [np.eye(4)], [np.eye(4)]
    for i in range(1, n):
        step = np.eye(4)
        step[:3, :3] = so3([0, 0.01 * np.sin(i / 40), 0])
        step[:3, 3] = [0, 0, speed]
        wobble = np.eye(4)
        wobble[:3, :3] = so3(rng.normal(0, noise / 10, 3))
        wobble[:3, 3] = rng.normal(0, noise, 3)
        gt.append(gt[-1] @ step)
        est.append(est[-1] @ step @ wobble)
    return np.array(est), np.array(gt)


def run_cli(capsys, *argv):
    code = main(["evaluate", *map(str, argv)])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_json_output_has_keys_and_matches_library(tmp_path, rng, capsys):
    est, gt = drive(rng, 400, speed=1.0, noise=0.01)
    kitti.write_poses(tmp_path / "gt.txt", gt)
    kitti.write_poses(tmp_path / "est.txt", est)
    code, out, _ = run_cli(capsys, "--gt", tmp_path / "gt.txt", "--est", tmp_path / "est.txt", "--json")
    assert code == 0
    res = json.loads(out)
    for key in REQUIRED_KEYS:
        assert key in res, key
    assert set(res["rpe"]) == {"1", "4"}
    for g in ("1", "4"):
        assert {"trans_pct", "rot_deg"} <= set(res["rpe"][g])
    lib = metrics.evaluate_trajectory(kitti.read_poses(tmp_path / "est.txt"), kitti.read_poses(tmp_path / "gt.txt"))
    assert res["n_segments"] == lib["n_segments"] > 0
    for key in REQUIRED_KEYS[:-2]:
        assert res[key] == pytest.approx(lib[key], rel=1e-12), key
    assert res["rpe"]["4"]["trans_pct"] == pytest.approx(lib["rpe"]["4"]["trans_pct"], rel=1e-12)
    assert res["m_ate_trans_m"] > 0 and res["seg_trans_pct"] > 0


def test_table_output(tmp_path, rng, capsys):
    est, gt = drive(rng, 150, noise=0.01)
    kitti.write_poses(tmp_path / "gt.txt", gt)
    kitti.write_poses(tmp_path / "est.txt", est)
    code, out, _ = run_cli(capsys, "--gt", tmp_path / "gt.txt", "--est", tmp_path / "est.txt")
    assert code == 0
    assert "m-ATE" in out and "segment errors" in out and "relative pose errors" in out
    assert "mean of per-length means" in out and "pooled" in out
    assert "a segment starts every 10 frames, as in the KITTI devkit" in out


def test_segment_step_reaches_the_result(tmp_path, rng, capsys):
    est, gt = drive(rng, 400, speed=1.0, noise=0.01)
    kitti.write_poses(tmp_path / "gt.txt", gt)
    kitti.write_poses(tmp_path / "est.txt", est)
    files = ["--gt", tmp_path / "gt.txt", "--est", tmp_path / "est.txt"]
    code, out, _ = run_cli(capsys, *files, "--json")
    assert code == 0
    ten = json.loads(out)
    code, out, _ = run_cli(capsys, *files, "--json", "--segment-step", 1)
    assert code == 0
    one = json.loads(out)
    assert ten["seg_step"] == 10 and one["seg_step"] == 1
    lib = metrics.evaluate_trajectory(kitti.read_poses(tmp_path / "est.txt"), kitti.read_poses(tmp_path / "gt.txt"),
                                      step=1)
    assert one["n_segments"] == lib["n_segments"] > 5 * ten["n_segments"] > 0
    for key in ("seg_trans_pct", "seg_rot_deg_per_m", "seg_trans_pct_pooled"):
        assert one[key] == pytest.approx(lib[key], rel=1e-12), key
    assert one["seg_per_length"]["100"]["n_segments"] == lib["seg_per_length"]["100"]["n_segments"]
    assert one["m_ate_trans_m"] == pytest.approx(ten["m_ate_trans_m"], rel=1e-12)  # the step touches segments only
    code, out, _ = run_cli(capsys, *files, "--segment-step", 1)
    assert code == 0 and "a segment starts every frame, as in the authors' code" in out


@pytest.mark.parametrize("bad", ["0", "-2", "1.5", "ten"])
def test_bad_segment_step_is_one_line(tmp_path, capsys, bad):
    code, out, err = run_cli(capsys, "--gt", tmp_path / "gt.txt", "--est", tmp_path / "est.txt", f"--segment-step={bad}")
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "--segment-step" in err and "positive integer" in err


def test_short_sequence_writes_null_not_nan(tmp_path, rng, capsys):
    est, gt = drive(rng, 30, noise=0.01)  # 29 m: no 100 m segment
    kitti.write_poses(tmp_path / "gt.txt", gt)
    kitti.write_poses(tmp_path / "est.txt", est)
    code, out, _ = run_cli(capsys, "--gt", tmp_path / "gt.txt", "--est", tmp_path / "est.txt", "--json")
    assert code == 0
    assert "NaN" not in out
    res = json.loads(out)
    assert res["n_segments"] == 0 and res["seg_trans_pct"] is None and res["seg_rot_deg_per_m_pooled"] is None
    assert "no segments" in res["seg_message"]
    assert res["rpe"]["1"]["trans_pct"] > 0
    code, out, _ = run_cli(capsys, "--gt", tmp_path / "gt.txt", "--est", tmp_path / "est.txt")
    assert code == 0 and "no segments" in out


def test_frames_and_camera_two(tmp_path, rng, capsys):
    _, gt = drive(rng, 300)
    P = {f"P{k}": np.array([[700.0, 0, 600, 0], [0, 700, 180, 0], [0, 0, 1, 0]]) for k in range(4)}
    P["P1"][0, 3] = -0.54 * 700
    P["P2"][:, 3] = [700 * 0.06 + 600 * 0.005, 180 * 0.005, 0.005]  # camera-2 offset [0.06, 0, 0.005] (in K^-1 P)
    kitti.write_calib(tmp_path / "calib.txt", P)
    T = T_cam_cam0_from_calib(kitti.read_calib(tmp_path / "calib.txt"), 2)
    assert np.allclose(T[:3, 3], [0.06, 0.0, 0.005], atol=1e-9)
    a, b = 50, 250
    sub = np.linalg.inv(gt[a]) @ gt[a:b]
    est_c2 = T @ sub @ np.linalg.inv(T)  # a perfect camera-2 estimate of frames a..b-1
    kitti.write_poses(tmp_path / "gt.txt", gt)
    kitti.write_poses(tmp_path / "est.txt", est_c2)
    args = ["--gt", tmp_path / "gt.txt", "--est", tmp_path / "est.txt", "--frames", f"{a}:{b}", "--json"]
    code, out, _ = run_cli(capsys, *args, "--calib", tmp_path / "calib.txt", "--camera", 2)
    assert code == 0
    res = json.loads(out)
    assert res["n_frames"] == b - a and res["frames"] == [a, b] and res["camera"] == 2
    assert res["m_ate_trans_m"] == pytest.approx(0, abs=1e-8)
    assert res["seg_trans_pct"] == pytest.approx(0, abs=1e-8)
    code, out, _ = run_cli(capsys, *args)  # scored as camera 0: the lever arm shows up
    assert code == 0 and json.loads(out)["m_ate_trans_m"] > 1e-3
    code, _, err = run_cli(capsys, *args, "--camera", 2)
    assert code == 2 and "--calib" in err


@pytest.mark.kitti
def test_real_excerpt_camera_two_end_to_end(kitti_excerpt, tmp_path, capsys):
    seq = kitti.Sequence(kitti_excerpt, "06")
    for cam in (1, 2, 3):
        assert np.allclose(T_cam_cam0_from_calib(seq.calib, cam), seq.T_cam_cam0(cam), atol=1e-12)
    a, b = 10, 51
    T = seq.T_cam_cam0(2)
    sub = np.linalg.inv(seq.poses[a]) @ seq.poses[a:b]
    kitti.write_poses(tmp_path / "est.txt", metrics.conjugate_into_camera(sub, T))
    gt_file = kitti_excerpt / "poses" / "06.txt"
    argv = ["--gt", gt_file, "--est", tmp_path / "est.txt", "--frames", f"{a}:{b}", "--json"]
    code, out, _ = run_cli(capsys, *argv, "--calib", seq.path / "calib.txt", "--camera", 2)
    assert code == 0
    res = json.loads(out)
    assert res["n_segments"] == 0 and res["seg_trans_pct"] is None   # 40 frames: too short for 100 m
    # exact up to KITTI's 7 significant digits (rotations off SO(3) by ~1e-7, over ~60 m of path)
    assert res["m_ate_trans_m"] < 1e-5 and res["rpe"]["1"]["trans_pct"] < 1e-4 and res["rpe"]["4"]["rot_deg"] < 1e-4
    code, out, _ = run_cli(capsys, *argv)                              # as camera 0: the 6 cm lever arm shows
    assert code == 0 and json.loads(out)["m_ate_trans_m"] > 1e-4


def test_errors_name_the_file(tmp_path, rng, capsys):
    est, gt = drive(rng, 100)
    kitti.write_poses(tmp_path / "gt.txt", gt)
    kitti.write_poses(tmp_path / "est.txt", est[:90])
    code, _, err = run_cli(capsys, "--gt", tmp_path / "gt.txt", "--est", tmp_path / "missing.txt")
    assert code == 2 and "missing.txt" in err
    code, _, err = run_cli(capsys, "--gt", tmp_path / "gt.txt", "--est", tmp_path / "est.txt")
    assert code == 2 and "est.txt" in err and "90" in err and "100" in err
    (tmp_path / "bad.txt").write_text("1 0 0 0 0 1 0 0 0 0 1\n")
    code, _, err = run_cli(capsys, "--gt", tmp_path / "bad.txt", "--est", tmp_path / "est.txt")
    assert code == 2 and "bad.txt" in err
    code, _, err = run_cli(capsys, "--gt", tmp_path / "gt.txt", "--est", tmp_path / "est.txt", "--frames", "5-9")
    assert code == 2 and "--frames" in err
