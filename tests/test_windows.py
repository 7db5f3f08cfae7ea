"""Tests of dpclite.evaluation.windows: per-window and chained segment errors of corrected windows,
and the lesson they carry (a small consistent rotation wins per window and loses per segment)."""

from __future__ import annotations

import numpy as np
import pytest

from dpclite.evaluation import windows
from dpclite.learning.targets import correction_samples

DP = 3


def yaw(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    T = np.eye(4)
    T[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]   # about y (down): the camera's heading
    return T


def straight_drive(frame_yaw_errors) -> tuple[np.ndarray, np.ndarray]:
    """Ground truth 1 m a frame along z; the VO's frame motions carry the given yaw errors (rad)."""
    step = np.eye(4)
    step[2, 3] = 1.0
    n = len(frame_yaw_errors) + 1
    gt, vo = np.tile(np.eye(4), (n, 1, 1)), np.tile(np.eye(4), (n, 1, 1))
    for k, e in enumerate(frame_yaw_errors):
        gt[k + 1] = gt[k] @ step
        vo[k + 1] = vo[k] @ step @ yaw(e)
    return gt, vo


def test_exact_corrections_give_no_error_either_way():
    rng = np.random.default_rng(0)
    gt, vo = straight_drive(rng.normal(0, 2e-3, 300))
    s = correction_samples(gt, vo, (DP,), "nonoverlapping")
    pw = windows.window_errors(s, s.xi_target)
    assert pw["trans_pct"] < 1e-9 and pw["rot_deg_per_m"] < 1e-9
    ends = np.r_[s.start, s.start[-1] + DP]
    assert np.abs(windows.chained(s, s.xi_target, gt[0]) - gt[ends]).max() < 1e-9
    seg = windows.chained_segment_errors(s, s.xi_target, gt)
    assert seg["seg_trans_pct"] < 1e-7 and seg["seg_rot_millideg_per_m"] < 1e-6
    _, phi = windows.orientation_drift(s, s.xi_target, gt)
    assert np.abs(phi).max() < 1e-12


def test_no_correction_keeps_the_vo_and_a_consistent_yaw_adds_up_exactly():
    delta = 1e-3                                      # per frame, all about the same axis: they add up exactly
    gt, vo = straight_drive(np.full(300, delta))
    s = correction_samples(gt, vo, (DP,), "nonoverlapping")
    zero = np.zeros((len(s), 6))
    ends = np.r_[s.start, s.start[-1] + DP]
    assert np.abs(windows.chained(s, zero, gt[0]) - vo[ends]).max() < 1e-12
    dist, phi = windows.orientation_drift(s, zero, gt)
    assert np.allclose(dist, ends.astype(float))
    assert np.allclose(phi[:, 1], delta * ends, atol=1e-12) and np.abs(phi[:, [0, 2]]).max() < 1e-12
    assert np.allclose(windows.signed_rotation_error(s, zero), [0.0, DP * delta, 0.0], atol=1e-12)


def test_a_small_consistent_yaw_wins_per_window_and_loses_per_segment():
    sigma = 3e-3                                      # a window's yaw error: +-sigma, alternating (A) ...
    n_windows = 200
    a = np.repeat(sigma / DP * (-1.0) ** np.arange(n_windows), DP)
    b = np.full(n_windows * DP, sigma / 2 / DP)       # ... or sigma / 2 of one sign in every window (B)
    err = {}
    for name, frame_errors in (("A", a), ("B", b)):
        gt, vo = straight_drive(frame_errors)
        s = correction_samples(gt, vo, (DP,), "nonoverlapping")
        zero = np.zeros((len(s), 6))
        err[name] = (windows.window_errors(s, zero), windows.chained_segment_errors(s, zero, gt))
    (pw_a, seg_a), (pw_b, seg_b) = err["A"], err["B"]
    assert pw_b["rot_deg_per_m"] == pytest.approx(pw_a["rot_deg_per_m"] / 2, rel=1e-6)   # B: half the error per window
    # per segment A's yaw cancels within two windows, B's grows with the distance: many times worse
    assert seg_b["seg_rot_millideg_per_m"] > 10 * seg_a["seg_rot_millideg_per_m"]
    assert seg_b["seg_trans_pct"] > 10 * seg_a["seg_trans_pct"]


def test_bad_input_is_refused():
    gt, vo = straight_drive(np.zeros(60))
    s = correction_samples(gt, vo, (DP,), "nonoverlapping")
    with pytest.raises(ValueError, match="one correction per window"):
        windows.window_errors(s, np.zeros((len(s) - 1, 6)))
    overlapping = correction_samples(gt, vo, (DP,), "all")
    with pytest.raises(ValueError, match="consecutive non-overlapping"):
        windows.chained(overlapping, np.zeros((len(overlapping), 6)), gt[0])
