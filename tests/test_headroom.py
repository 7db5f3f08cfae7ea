"""Tests of dpclite.evaluation.headroom: how much of a drive's error a blind correction could remove at best."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from dpclite.geometry.lie import se3_exp, se3_log
from dpclite.geometry.trajectory import poses_from_relative, relative_from_poses


def straight_drive(n=500, step=1.0, wiggle=0.0, rng=None):
    """Forward steps of ``step`` m along z (ground truth); ``wiggle`` rad of random yaw per step."""
    xi = np.zeros((n - 1, 6))
    xi[:, 2] = step
    if wiggle:
        xi[:, 4] = wiggle * rng.standard_normal(n - 1)
    return poses_from_relative(se3_exp(xi))


def vo_with(gt, error_xi):
    """A VO whose every frame-to-frame motion is the true one with ``exp(error^)`` in front."""
    return poses_from_relative(se3_exp(np.asarray(error_xi)) @ relative_from_poses(gt))


def test_bias_share_is_the_part_of_the_second_moment_a_constant_removes(rng):
    from dpclite.evaluation.headroom import bias_share

    const = np.tile([0.1, -0.2, 0.3, 1e-3, 2e-3, -3e-3], (50, 1))
    assert np.allclose(bias_share(const), 1.0)
    zero_mean = rng.standard_normal((50, 6))
    zero_mean -= zero_mean.mean(axis=0)
    assert np.allclose(bias_share(zero_mean), 0.0, atol=1e-12)
    half = np.stack([np.full(6, 1.0), np.zeros(6)] * 25)  # mean 0.5, second moment 0.5
    assert np.allclose(bias_share(half), 0.5)
    # a component that is always zero has nothing to remove: NaN, not a division by zero
    assert math.isnan(bias_share(np.zeros((5, 6)))[0])
    with pytest.raises(ValueError, match=r"\[N, 6\]"):
        bias_share(np.zeros((5, 3)))


def test_a_pure_bias_is_removed_by_the_insample_constant():
    from dpclite.evaluation.headroom import headroom

    gt = straight_drive(500)
    err = np.tile([0.0, 0.0, 0.02, 0.0, 4e-4, 0.0], (499, 1))  # 2 % too long, turning 0.4 mrad a step
    h = headroom(gt, vo_with(gt, err), dp=4)
    assert h["svo"]["seg_trans_pct"] > 1.0 and h["n_windows"] == 124 and h["dp"] == 4
    for fuse in ("none", "posegraph"):
        t, r = h["constant"][fuse]["removed_pct"]
        assert t > 95 and r > 95, (fuse, t, r)
    assert h["bias_share"][2] > 0.99 and h["bias_share"][4] > 0.99


def test_errors_whose_mean_is_zero_leave_the_insample_constant_nothing(rng):
    from dpclite.evaluation.headroom import headroom

    gt = straight_drive(2001)
    err = np.zeros((2000, 6))
    err[:, 4] = 2e-3 * rng.standard_normal(2000)  # random yaw errors: a random walk of heading ...
    err[:, 4] -= err[:, 4].mean()  # ... whose mean over the drive is exactly zero: no bias, not even by chance
    h = headroom(gt, vo_with(gt, err), dp=4)
    assert h["svo"]["seg_rot_millideg_per_m"] > 1  # there is error to remove
    assert h["bias_share"][4] < 1e-3
    t, r = h["constant"]["none"]["removed_pct"]
    assert abs(t) < 0.5 and abs(r) < 0.5, (t, r)
    # fused, a zero correction still re-weights the VO's own error inside the windows a little
    t, r = h["constant"]["posegraph"]["removed_pct"]
    assert abs(t) < 3 and abs(r) < 3, (t, r)


def test_the_insample_linear_removes_an_error_proportional_to_the_motion(rng):
    from dpclite.evaluation.headroom import headroom

    gt = straight_drive(800, step=1.0, wiggle=0.01, rng=rng)
    xi_true = np.asarray(se3_log(relative_from_poses(gt)))
    err = np.zeros((799, 6))
    err[:, 4] = 0.2 * xi_true[:, 4]  # turns 20 % too far: no mean error on a wiggling drive
    h = headroom(gt, vo_with(gt, err), dp=4)
    lin, const = h["linear"]["none"]["removed_pct"], h["constant"]["none"]["removed_pct"]
    assert lin[1] > 80 and lin[1] > const[1] + 20, (lin, const)


def test_repair_replaces_the_worst_motions_before_anything_is_fitted():
    from dpclite.evaluation.headroom import headroom

    gt = straight_drive(500)
    err = np.tile([0.0, 0.0, 0.02, 0.0, 0.0, 0.0], (499, 1))
    err[[50, 300], 0] = 2.0  # two gross lateral failures on top of the scale bias
    vo = vo_with(gt, err)
    raw, fixed = headroom(gt, vo, dp=4), headroom(gt, vo, dp=4, repair=2 / 499)
    assert raw["n_repaired"] == 0 and fixed["n_repaired"] == 2
    assert fixed["svo"]["seg_trans_pct"] < raw["svo"]["seg_trans_pct"]
    # without its failures the drive's error is the bias alone, which the constant removes
    assert fixed["constant"]["none"]["removed_pct"][0] > 95
    assert raw["constant"]["none"]["removed_pct"][0] < fixed["constant"]["none"]["removed_pct"][0]
    with pytest.raises(ValueError, match="repair"):
        headroom(gt, vo, dp=4, repair=1.0)
    with pytest.raises(ValueError, match="dp"):
        headroom(gt, vo, dp=0)


def test_repair_worst_motions_is_chapter_6s_repair(rng):
    from dpclite.evaluation.ablation import frame_errors, repair_worst_frames, repair_worst_motions

    gt = straight_drive(300, wiggle=0.005, rng=rng)
    err = 0.01 * rng.standard_normal((299, 6))
    vo = vo_with(gt, err)
    poses, k = repair_worst_motions(vo, gt, 0.05)
    run = repair_worst_frames({"vo_poses": vo, "gt_poses": gt, "per_frame": frame_errors(vo, gt)}, 0.05)
    assert k == run["n_replaced"] == 15 and np.array_equal(poses, run["vo_poses"])
    same, k0 = repair_worst_motions(vo, gt, 0.0)
    assert k0 == 0 and np.allclose(same, vo)


def test_headroom_is_numpy_only():
    import subprocess
    import sys

    code = ("import sys, numpy as np; from dpclite.evaluation.headroom import headroom; "
            "from dpclite.geometry.lie import se3_exp; from dpclite.geometry.trajectory import poses_from_relative; "
            "x = np.zeros((99, 6)); x[:, 2] = 1.0; gt = poses_from_relative(se3_exp(x)); x[:, 2] = 1.02; "
            "headroom(gt, poses_from_relative(se3_exp(x)), 4); print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_headroom_from_the_command_line(tiny_world, tmp_path, capsys):
    from dpclite.__main__ import main

    out = tmp_path / "h.json"
    # the tiny world's drives are shorter than the shortest segment (100 m): the shares are null, the layout is checked
    assert main(["headroom", "--data", str(tiny_world), "--sequence", "00", "01", "--dp", "4",
                 "--repair", "0.05", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["dp"] == 4 and doc["repair"] == 0.05 and sorted(doc["sequences"]) == ["00", "01"]
    for s in ("00", "01"):
        for tag in ("as_is", "repaired"):
            row = doc["sequences"][s][tag]
            assert set(row) >= {"svo", "constant", "linear", "bias_share", "n_windows", "n_repaired"}
            assert set(row["constant"]) == {"none", "posegraph"}
        assert doc["sequences"][s]["as_is"]["n_repaired"] == 0 and doc["sequences"][s]["repaired"]["n_repaired"] == 2
    assert set(doc["mean"]) == {"as_is", "repaired"}
    assert "headroom" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["--sequence", "07"], "07"),
    (["--sequence", "00", "--repair", "1.5"], "--repair"),
    (["--sequence", "00", "--dp", "0"], "--dp"),
    (["--sequence", "00", "--dp", "400"], "dp"),
])
def test_headroom_bad_input_is_one_line_and_exit_code_2(tiny_world, capsys, argv, message):
    from dpclite.__main__ import main

    assert main(["headroom", "--data", str(tiny_world), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err
