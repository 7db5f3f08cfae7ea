"""Corrected windows scored two ways: one window at a time (chapter 7) and chained into a trajectory and
scored by its segments (eq. 32, chapter 9).

The two can disagree in sign. A per-window sum adds up the *size* of each window's error; a segment adds
up the errors themselves, with their signs, over 100-800 m. A correction that removes large errors of
changing sign but leaves (or adds) a small rotation error of one sign wins per window and loses per
segment: the consistent rotation compounds into a heading drift, and a heading error makes the position
error grow with the distance driven.
"""

from __future__ import annotations

import numpy as np

from dpclite.evaluation import metrics
from dpclite.evaluation.decompose import apply_correction
from dpclite.geometry.lie import se3_inv, se3_log
from dpclite.geometry.trajectory import poses_from_relative


def corrected(samples, xi) -> np.ndarray:
    """The corrected window motions ``exp(xi^) That_{i,i+dp}`` (eq. 4), ``[N, 4, 4]``."""
    if np.shape(xi) != (len(samples), 6):
        raise ValueError(f"xi must be [{len(samples)}, 6] (one correction per window), got {np.shape(xi)}")
    return apply_correction(samples.T_vo, xi)


def window_errors(samples, xi) -> dict:
    """Per-window errors of the corrected windows against the truth, ``E = T^-1 exp(xi^) That``:
    ``trans_pct`` (the translation errors' sizes summed, as a percentage of the distance of the windows),
    ``median_m`` (the median translation error) and ``rot_deg_per_m`` (the rotation angles summed, in
    degrees per metre)."""
    E = se3_inv(samples.T_true) @ corrected(samples, xi)
    dist = np.linalg.norm(samples.T_true[:, :3, 3], axis=1).sum()
    t = np.linalg.norm(E[:, :3, 3], axis=1)
    r = np.degrees(np.linalg.norm(se3_log(E, check=False)[:, 3:], axis=1))
    return {"trans_pct": 100 * t.sum() / dist, "median_m": float(np.median(t)), "rot_deg_per_m": r.sum() / dist}


def signed_rotation_error(samples, xi) -> np.ndarray:
    """The mean over the windows of the rotation part of ``ln(T^-1 exp(xi^) That)`` (rad, ``[3]``, with its
    sign): the part of the per-window rotation error that is the same in every window."""
    E = se3_inv(samples.T_true) @ corrected(samples, xi)
    return se3_log(E, check=False)[:, 3:].mean(axis=0)


def _check_chain(samples) -> None:
    start, dp = np.asarray(samples.start), np.asarray(samples.dp)
    if len(start) < 2 or np.any(start[1:] != start[:-1] + dp[:-1]):
        raise ValueError("chaining needs consecutive non-overlapping windows of one sequence "
                         "(samples(..., 'nonoverlapping') of one drive)")


def _window_ends(samples) -> np.ndarray:
    """The frames at the window ends of a chain: every window's start and the last window's end."""
    return np.r_[samples.start, samples.start[-1] + samples.dp[-1]]


def chained(samples, xi, first_pose: np.ndarray) -> np.ndarray:
    """The corrected windows composed into a trajectory of the window ends, starting at ``first_pose``
    (``[N + 1, 4, 4]``): what replacing the VO by the corrected windows gives (chapter 8)."""
    _check_chain(samples)
    return poses_from_relative(corrected(samples, xi), first_pose)


def chained_segment_errors(samples, xi, gt: np.ndarray) -> dict:
    """Segment errors (eq. 32) of :func:`chained` against the ground truth ``gt`` (the sequence's poses)
    at the window ends, with a segment starting at every window end (the authors' step, counted in
    windows): ``seg_trans_pct`` and ``seg_rot_millideg_per_m`` as :func:`metrics.segment_errors`."""
    truth = np.asarray(gt)[_window_ends(samples)]
    return metrics.segment_errors(chained(samples, xi, truth[0]), truth, step=1)


def orientation_drift(samples, xi, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distance driven (m) and the orientation error ``ln(C^T C_hat)`` (rad, ``[N + 1, 3]``, signed;
    the second component is the heading, about the camera's y axis) of :func:`chained` at each window end,
    against ``gt``: how a consistent per-window rotation adds up."""
    truth = np.asarray(gt)[_window_ends(samples)]
    err = se3_inv(truth) @ chained(samples, xi, truth[0])
    dist = np.r_[0.0, np.cumsum(np.linalg.norm(samples.T_true[:, :3, 3], axis=1))]
    return dist, se3_log(err, check=False)[:, 3:]
