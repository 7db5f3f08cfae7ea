"""Tests of dpclite.evaluation.ablation: per-frame errors, worst frames, blind corrections."""

from __future__ import annotations

import numpy as np
import pytest

from dpclite.evaluation.ablation import blind_corrections, frame_errors, mean_errors, worst_frames
from dpclite.geometry.lie import se3_exp
from dpclite.geometry.trajectory import poses_from_relative


def drive(rng, n=700, step=1.2):
    """A gently turning drive: forward steps with small random yaw and pitch (ground truth)."""
    xi = np.zeros((n - 1, 6))
    xi[:, 2] = step * (1 + 0.2 * np.sin(np.arange(n - 1) / 40))
    xi[:, 4] = 0.01 * np.sin(np.arange(n - 1) / 25) + 0.002 * rng.standard_normal(n - 1)
    xi[:, 3] = 0.0005 * rng.standard_normal(n - 1)
    return poses_from_relative(se3_exp(xi))


def biased_vo(gt, rng, scale=1.03, yaw_bias=2e-4, noise=(0.002, 2e-5)):
    """A VO whose steps are ``scale`` too long and turn ``yaw_bias`` rad too far, plus white noise."""
    rel = np.linalg.inv(gt[:-1]) @ gt[1:]
    rel = rel.copy()
    rel[:, :3, 3] *= scale
    e = np.zeros((len(rel), 6))
    e[:, 4] = yaw_bias
    e[:, :3] = noise[0] * rng.standard_normal((len(rel), 3))
    e[:, 3:] += noise[1] * rng.standard_normal((len(rel), 3))
    return poses_from_relative(se3_exp(e) @ rel)


def run_of(sid, gt, vo):
    return {"seq": sid, "frames": [0, len(gt)], "gt_poses": gt, "vo_poses": vo}


def test_frame_errors_and_worst_frame(rng):
    gt = drive(rng, 60)
    rel = np.linalg.inv(gt[:-1]) @ gt[1:]
    rel[20, :3, 3] += [0.0, 0.0, 0.5]  # motion 20 -> 21 is 0.5 m too long
    rel[40, :3, 3] += [0.1, 0.0, 0.0]
    vo = poses_from_relative(rel)
    fe = frame_errors(vo, gt)
    assert fe["trans_m"].shape == (59,)
    np.testing.assert_allclose(fe["trans_m"][[20, 40]], [0.5, 0.1], atol=1e-9)
    assert np.all(np.delete(fe["trans_m"], [20, 40]) < 1e-9) and np.all(fe["rot_deg"] < 1e-5)
    np.testing.assert_allclose(fe["step_m"], np.linalg.norm((np.linalg.inv(gt[:-1]) @ gt[1:])[:, :3, 3], axis=1))
    per = {"07": {"frames": [5, 65], "per_frame": fe}}
    top = worst_frames(per, k=2)
    assert [r["frame"] for r in top] == [5 + 21, 5 + 41] and top[0]["trans_m"] == pytest.approx(0.5)


def test_blind_corrections_remove_a_constant_bias(rng):
    runs = {}
    for sid in ("00", "01", "02"):
        gt = drive(rng)
        runs[sid] = run_of(sid, gt, biased_vo(gt, rng))
    out = blind_corrections(None, ["00", "01"], ["02"], runs=runs)
    svo, const, lin = (out["test"]["02"][k] for k in ("svo", "constant", "linear"))
    assert svo["seg_trans_pct"] > 2.0  # the 3 % scale bias
    red = out["reduction"]["02"]
    # a bias that does not depend on the scene is what a blind correction removes
    assert red["constant"]["trans_pct"] > 50 and red["linear"]["trans_pct"] > 80
    assert red["linear"]["rot_pct"] > 50
    assert const["seg_trans_pct"] < svo["seg_trans_pct"] and lin["seg_trans_pct"] < const["seg_trans_pct"]
    assert out["mean_reduction"]["linear"]["trans_pct"] == pytest.approx(red["linear"]["trans_pct"])
    assert out["n_train_samples"] == 2 * sum(700 - dp for dp in (3, 4, 5))  # every i with i + dp < 700


def test_blind_corrections_cannot_remove_white_noise(rng):
    runs = {}
    for sid in ("00", "01"):
        gt = drive(rng)
        runs[sid] = run_of(sid, gt, biased_vo(gt, rng, scale=1.0, yaw_bias=0.0, noise=(0.01, 1e-4)))
    red = blind_corrections(None, ["00"], ["01"], runs=runs)["reduction"]["01"]
    assert abs(red["constant"]["trans_pct"]) < 15 and abs(red["linear"]["trans_pct"]) < 15


def test_blind_corrections_refuse_overlapping_folds():
    with pytest.raises(ValueError, match="both folds"):
        blind_corrections(None, ["00", "01"], ["01"], runs={})


def test_mean_errors_skips_sequences_without_segments():
    per = {"00": {"length_m": 900.0, "seg_trans_pct": 2.0, "seg_rot_millideg_per_m": 8.0, "pair_trans_pct": 1.0,
                  "pair_rot_deg": 0.05, "median_inliers": 200, "n_flagged": 0},
           "01": {"length_m": 80.0, "seg_trans_pct": float("nan"), "seg_rot_millideg_per_m": float("nan"),
                  "pair_trans_pct": 3.0, "pair_rot_deg": 0.07, "median_inliers": 100, "n_flagged": 2}}
    m = mean_errors(per)
    assert m["length_m"] == 980 and m["seg_trans_pct"] == 2.0 and m["pair_trans_pct"] == 2.0
    assert m["n_flagged"] == 1 and m["n_sequences"] == 2


def test_repairing_the_worst_frames_removes_the_gross_failures(rng):
    from dpclite.evaluation.ablation import repair_worst_frames

    gt = drive(rng, 700)
    rel = np.linalg.inv(gt[:-1]) @ gt[1:]
    bad = rel.copy()
    bad[[100, 400], :3, 3] += [0.0, 0.0, 3.0]  # two gross failures, nothing else wrong
    vo = poses_from_relative(bad)
    run = {"vo_poses": vo, "gt_poses": gt, "per_frame": frame_errors(vo, gt)}
    before = repair_worst_frames(run, 0.0)
    after = repair_worst_frames(run, 2 / 699)
    assert before["n_replaced"] == 0 and before["seg_trans_pct"] > 0.5
    assert after["n_replaced"] == 2 and after["seg_trans_pct"] < 1e-6
    assert after["per_frame"]["trans_m"].max() < 1e-9 and np.allclose(after["vo_poses"], gt)
    with pytest.raises(ValueError, match="fraction"):
        repair_worst_frames(run, 1.5)


def test_ablation_is_numpy_only_and_has_its_short_name():
    import subprocess
    import sys

    code = ("import sys, dpclite.ablation, dpclite.evaluation.ablation as a, dpclite.learning.baselines, "
            "dpclite.learning.targets, dpclite.fusion.posegraph\n"
            "assert dpclite.ablation is a\nassert 'torch' not in sys.modules, 'torch was imported'\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
