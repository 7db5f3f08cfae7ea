"""Trajectory metrics of the paper (section "Evaluation Metrics"): m-ATE (eq. 30),
c-ATE (eq. 31), segment errors (eq. 32) and relative pose errors.

Explained in chapter 3 (``notebooks/03_kitti_and_metrics.ipynb``). The trajectory algebra it
uses (composing, re-basing, selecting frames) is :mod:`dpclite.geometry.trajectory`.

Notation (``notebooks/00_notation.md``): a trajectory is an ``[N, 4, 4]`` float64 array of poses
``T_0i`` (KITTI's ``poses/NN.txt``: frame i in the frame of the first camera), the
estimate written ``That_0i``, the ground truth ``T_0i``.

- Absolute error of frame p: ``E_p = That_0p^-1 T_0p``. Its translational error is
  ``|t(E_p)|`` (= the distance between the estimated and true positions) and its
  rotational error the rotation angle of ``R(E_p)``. This is eq. 30's ``ln(.)`` made
  concrete as in the authors' evaluation code: utiasSTARS/pyslam, ``pyslam/metrics.py``,
  class ``TrajectoryMetrics`` (``traj_errors``, ``mean_err``, ``cum_err``), which takes
  the norm of ``t`` and of ``log R`` of that error pose. (Eq. 30 writes ``That_p0^-1 T_p0``
  with ``T_p0 = T_0p^-1``: the same rotation angle, but its translation ``t^ - R^ R^T t``
  mixes the rotation error into the position error, so it is not used.) Eq. 30 averages
  over p = 1..N, the frames after the origin; ``TrajectoryMetrics.mean_err`` also counts
  frame 0 (zero error when both start at the same pose), so its mean is smaller by the
  factor (N-1)/N of an N-pose trajectory.
- Segment errors (eq. 32): the error pose ``(That_0f^-1 That_0l)^-1 (T_0f^-1 T_0l)`` of
  each segment, the KITTI devkit's ``pose_error``, divided by the nominal length. The
  segment starts differ between the two references: the KITTI devkit
  (``evaluate_odometry.cpp``, ``step_size = 10``) starts a segment every 10 frames, the
  authors' ``TrajectoryMetrics.segment_errors`` one at every frame. Both end a segment at
  the first frame whose ground-truth distance from the start exceeds the length. The
  ``step`` argument picks the spacing (default 10, the devkit's; 1 for the authors');
  every result says which it used (``seg_step``).
- Rotation angles come from ``dpclite.lie.so3_angle``: the rotation is re-orthonormalised
  and the angle taken with an atan2 formula. KITTI's ground truth has 7 significant
  digits; arccos of the trace would read up to about 0.03 deg for an exact estimate.
- Every input pose is first projected onto SE(3) (``dpclite.lie.normalize``) so that
  the inverse of a pose is exact.
- No alignment of any kind (no Umeyama, no scale): both trajectories start at the
  same pose. :func:`evaluate_trajectory` re-bases both onto their first pose.
"""

from __future__ import annotations

import math
import warnings
from typing import Iterable, Sequence

import numpy as np

from dpclite.geometry.lie import normalize, se3_inv, so3_angle
# the trajectory algebra lives in dpclite.geometry.trajectory; re-exported here, where chapter 3 met it
from dpclite.geometry.trajectory import (conjugate_into_camera, poses_from_relative, rebase,  # noqa: F401
                                        relative_from_poses, resolve_frames, select_frames, trajectory_distances)

DEFAULT_LENGTHS: tuple[float, ...] = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)
DEFAULT_STEP = 10  # the KITTI devkit's step_size: a new segment start every 10 frames (1 s)
AUTHORS_STEP = 1  # utiasSTARS/pyslam TrajectoryMetrics.segment_errors: a segment start at every frame
DEFAULT_GAPS: tuple[int, ...] = (1, 4)


# --------------------------------------------------------------------------- inputs
def as_trajectory(poses, name: str = "trajectory") -> np.ndarray:
    """Check an ``[N, 4, 4]`` pose array and return it as float64 projected onto SE(3).

    Raises ValueError naming ``name`` when the shape is wrong, a value is not finite,
    the bottom row is not ``[0, 0, 0, 1]`` or a rotation block is not a rotation
    (orthonormality or determinant off by more than 1e-3: rounding is fine, garbage is not).
    """
    arr = np.asarray(poses, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise ValueError(f"{name}: expected poses of shape [N, 4, 4], got {arr.shape}")
    if arr.shape[0] == 0:
        raise ValueError(f"{name}: the trajectory is empty")
    bad = ~np.isfinite(arr).all(axis=(1, 2))
    if bad.any():
        raise ValueError(f"{name}: pose {int(np.argmax(bad))} has non-finite values")
    bottom = np.abs(arr[:, 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1)
    if (bottom > 1e-9).any():
        raise ValueError(f"{name}: pose {int(np.argmax(bottom > 1e-9))} has a bottom row "
                         f"{arr[int(np.argmax(bottom > 1e-9)), 3]} instead of [0, 0, 0, 1]")
    R = arr[:, :3, :3]
    ortho = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R)
    bad = (ortho > 1e-3) | (np.abs(det - 1.0) > 1e-3)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{name}: pose {i} has a rotation block that is not a rotation "
                         f"(|R^T R - I| = {ortho[i]:.3g}, det = {det[i]:.6g})")
    return np.asarray(normalize(arr), dtype=np.float64)


def _check_pair(est, gt) -> tuple[np.ndarray, np.ndarray]:
    est = as_trajectory(est, "estimate")
    gt = as_trajectory(gt, "ground truth")
    if est.shape[0] != gt.shape[0]:
        raise ValueError(f"the estimate has {est.shape[0]} poses but the ground truth has "
                         f"{gt.shape[0]}: they must cover the same frames (select a frame "
                         f"range of the ground truth to score a partial estimate)")
    return est, gt


def _relative_errors(est: np.ndarray, gt: np.ndarray, first: np.ndarray, last: np.ndarray):
    """Translational (m) and rotational (rad) errors of ``(P_f^-1 P_l)^-1 (G_f^-1 G_l)``."""
    d_est = se3_inv(est[first]) @ est[last]
    d_gt = se3_inv(gt[first]) @ gt[last]
    err = se3_inv(d_est) @ d_gt
    return np.linalg.norm(err[:, :3, 3], axis=1), np.asarray(so3_angle(err[:, :3, :3]))


# --------------------------------------------------------------------------- ATE
def absolute_errors(est, gt) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame absolute errors of ``E_p = That_0p^-1 T_0p``: ``(|t(E_p)|`` in m, angle of ``R(E_p)`` in deg)."""
    est, gt = _check_pair(est, gt)
    err = se3_inv(est) @ gt
    trans = np.linalg.norm(err[:, :3, 3], axis=1)
    rot = np.degrees(np.asarray(so3_angle(err[:, :3, :3])))
    return trans, rot


def c_ate(est, gt) -> tuple[np.ndarray, np.ndarray]:
    """Cumulative absolute trajectory error (eq. 31), no alignment.

    Returns ``(trans_m, rot_deg)``, arrays of length N: entry q is
    ``sum_{p=1..q} |ln(E_p)|`` with ``E_p = That_0p^-1 T_0p``, translational part
    ``|t(E_p)|`` (m) and rotational part the angle of ``R(E_p)`` (deg). Frame 0 is the
    common origin, so entry 0 is the empty sum, 0.
    """
    trans, rot = absolute_errors(est, gt)
    trans[0] = rot[0] = 0.0
    return np.cumsum(trans), np.cumsum(rot)


def m_ate(est, gt) -> tuple[float, float]:
    """Mean absolute trajectory error (eq. 30), no alignment: ``(trans_m, rot_deg)``.

    The mean over frames p = 1..N-1 (frame 0 is the common origin) of ``|t(E_p)|`` (m)
    and of the angle of ``R(E_p)`` (deg), ``E_p = That_0p^-1 T_0p``. Needs N >= 2.
    """
    trans, rot = absolute_errors(est, gt)
    if trans.shape[0] < 2:
        raise ValueError("m-ATE needs at least 2 poses (frame 0 is the origin)")
    return float(trans[1:].mean()), float(rot[1:].mean())


def finite_mean(values) -> float:
    """The mean of the finite ``values``; NaN when there is none (e.g. no segment fits a short sequence)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else math.nan


# --------------------------------------------------------------------------- segments
def check_step(step) -> int:
    """``step`` as a positive int; ValueError (one line) for anything else (0, -3, 2.5, True)."""
    if isinstance(step, bool) or not isinstance(step, (int, np.integer, float)) or int(step) != step or step < 1:
        raise ValueError(f"segment step must be a positive integer number of frames (10: the KITTI devkit, "
                         f"1: every frame, as the authors' code), got {step!r}")
    return int(step)


def segment_frames(gt, lengths: Iterable[float] = DEFAULT_LENGTHS, step: int = DEFAULT_STEP):
    """The segments of eq. 32: ``(first, last, length)`` integer/float arrays.

    Starts every ``step`` frames (10: the KITTI devkit; 1: the authors' code, see the module
    docstring); for each nominal length L the end frame is the first frame whose cumulative
    ground-truth distance exceeds ``dist[first] + L``; a start with no such frame (the
    sequence is too short) gives no segment of that length.
    Ordered like the devkit: by start frame, then by length.
    """
    step = check_step(step)
    lengths = np.asarray(list(lengths), dtype=np.float64)
    if lengths.ndim != 1 or lengths.size == 0 or not (lengths > 0).all():
        raise ValueError(f"segment lengths must be positive, got {lengths}")
    dist = trajectory_distances(gt)
    starts = np.arange(0, dist.shape[0], step)
    target = dist[starts][:, None] + lengths[None, :]          # [S, L]
    last = np.searchsorted(dist, target, side="right")          # first index with dist > target
    first = np.broadcast_to(starts[:, None], last.shape)
    length = np.broadcast_to(lengths[None, :], last.shape)
    ok = last < dist.shape[0]
    return first[ok], last[ok], length[ok]


def segment_errors(est, gt, lengths: Iterable[float] = DEFAULT_LENGTHS,
                   step: int = DEFAULT_STEP) -> dict:
    """Segment errors (eq. 32) as the KITTI odometry devkit computes them (``step=10``) or
    as the authors' code does (``step=1``: a segment starts at every frame).

    Every segment (see :func:`segment_frames`) gives the error pose
    ``E = (P_f^-1 P_l)^-1 (G_f^-1 G_l)`` (P estimate, G ground truth); its translational
    error ``|t(E)|`` and rotation angle are divided by the NOMINAL length L (as both the
    devkit and the authors' code do, not by the segment's actual length).

    Returned dict (``pct`` = percent of the length; rotation in deg/m and millideg/m):

    - ``seg_trans_pct``, ``seg_rot_deg_per_m``, ``seg_rot_millideg_per_m``: the mean over
      lengths of the per-length means (the paper's "mean segment error" of Table I);
    - ``seg_trans_pct_pooled``, ``seg_rot_deg_per_m_pooled``,
      ``seg_rot_millideg_per_m_pooled``: the devkit's mean over all segments pooled;
    - ``seg_step``: the frames between segment starts; ``n_segments``; ``per_length``:
      ``{L: {"n_segments", "trans_pct", "rot_deg_per_m"}}`` for every requested L (NaN
      where none fits); ``segments``: per-segment arrays
      ``first, last, length, trans_pct, rot_deg_per_m`` for plots;
    - ``message``: empty, or why there are no segments (then the aggregates are NaN and
      a ``UserWarning`` is issued).
    """
    step = check_step(step)
    est, gt = _check_pair(est, gt)
    lengths = tuple(float(x) for x in lengths)
    first, last, length = segment_frames(gt, lengths, step)
    if first.size:
        t_err, r_err = _relative_errors(est, gt, first, last)
    else:
        t_err = r_err = np.zeros(0)
    trans_pct = 100.0 * t_err / length
    rot_deg_per_m = np.degrees(r_err) / length

    per_length = {}
    for L in lengths:
        sel = length == L
        n = int(sel.sum())
        per_length[L] = {
            "n_segments": n,
            "trans_pct": float(trans_pct[sel].mean()) if n else math.nan,
            "rot_deg_per_m": float(rot_deg_per_m[sel].mean()) if n else math.nan,
        }
    filled = [v for v in per_length.values() if v["n_segments"]]
    message = ""
    if filled:
        seg_t = float(np.mean([v["trans_pct"] for v in filled]))
        seg_r = float(np.mean([v["rot_deg_per_m"] for v in filled]))
        pooled_t, pooled_r = float(trans_pct.mean()), float(rot_deg_per_m.mean())
    else:
        seg_t = seg_r = pooled_t = pooled_r = math.nan
        total = float(trajectory_distances(gt)[-1])
        message = (f"no segments: the ground truth is {total:.1f} m long, shorter than the "
                   f"shortest segment length {min(lengths):g} m; use relative pose errors")
        warnings.warn(message, UserWarning, stacklevel=2)
    return {
        "seg_trans_pct": seg_t,
        "seg_rot_deg_per_m": seg_r,
        "seg_rot_millideg_per_m": 1000.0 * seg_r,
        "seg_trans_pct_pooled": pooled_t,
        "seg_rot_deg_per_m_pooled": pooled_r,
        "seg_rot_millideg_per_m_pooled": 1000.0 * pooled_r,
        "seg_step": step,
        "n_segments": int(first.size),
        "per_length": per_length,
        "segments": {"first": first, "last": last, "length": length,
                     "trans_pct": trans_pct, "rot_deg_per_m": rot_deg_per_m},
        "message": message,
    }


# --------------------------------------------------------------------------- RPE
def relative_pose_errors(est, gt, gaps: Sequence[int] = DEFAULT_GAPS) -> dict:
    """Relative pose errors over fixed frame gaps (for sequences too short for segments).

    For every pair ``(i, i+g)`` the error pose ``(P_i^-1 P_{i+g})^-1 (G_i^-1 G_{i+g})``
    gives a translational error divided by the ground-truth path length between the two
    frames (``trans_pct``, percent; pairs where the ground truth did not move are left
    out of that mean) and a rotation angle (``rot_deg``). Returns, per gap g,
    ``{"n_pairs", "trans_pct", "trans_pct_pooled", "rot_deg", "trans_m", "trans_pct_per_pair",
    "trans_m_per_pair", "rot_deg_per_pair"}`` with the means first (NaN when the trajectory is shorter than g+1).
    ``trans_pct_pooled`` is the summed translational error over the summed ground-truth
    distance of the same pairs (%): unlike the mean of per-pair percentages it stays finite in
    meaning when the car creeps at a stop (1 cm wrong on a 2 cm step is 50 %).
    """
    est, gt = _check_pair(est, gt)
    dist = trajectory_distances(gt)
    n = gt.shape[0]
    out = {}
    for g in gaps:
        if int(g) != g or g < 1:
            raise ValueError(f"frame gaps must be positive integers, got {g}")
        g = int(g)
        i = np.arange(max(n - g, 0))
        j = i + g
        if i.size:
            t_err, r_err = _relative_errors(est, gt, i, j)
        else:
            t_err = r_err = np.zeros(0)
        moved = dist[j] - dist[i]
        with np.errstate(divide="ignore", invalid="ignore"):
            pct = np.where(moved > 1e-9, 100.0 * t_err / moved, np.nan)
        rot = np.degrees(r_err)
        valid = np.isfinite(pct)
        out[g] = {
            "n_pairs": int(i.size),
            "trans_pct": float(pct[valid].mean()) if valid.any() else math.nan,
            "trans_pct_pooled": float(100.0 * t_err[valid].sum() / moved[valid].sum()) if valid.any() else math.nan,
            "rot_deg": float(rot.mean()) if i.size else math.nan,
            "trans_m": float(t_err.mean()) if i.size else math.nan,
            "trans_pct_per_pair": pct,
            "trans_m_per_pair": t_err,
            "rot_deg_per_pair": rot,
        }
    return out


# --------------------------------------------------------------------------- all together
def evaluate_trajectory(est, gt, *, frames: tuple[int, int | None] | None = None,
                        T_cam_cam0: np.ndarray | None = None,
                        lengths: Iterable[float] = DEFAULT_LENGTHS, step: int = DEFAULT_STEP,
                        gaps: Sequence[int] = DEFAULT_GAPS) -> dict:
    """All metrics of an estimate against the ground truth, as a JSON-ready dict.

    - ``frames=(a, b)``: the estimate covers ground-truth frames ``a .. b-1`` (Python slice
      semantics, :func:`resolve_frames`); the ground truth is cut and re-based so frame a is
      the identity. The result's ``frames`` is the resolved ``[a, b]``.
    - ``T_cam_cam0``: the estimate is of another camera (e.g. colour camera 2); the
      ground truth (camera 0's) is conjugated into it (:func:`conjugate_into_camera`).
    - ``step``: frames between segment starts (default 10, the KITTI devkit's; 1 starts one
      at every frame, as the authors' code); the result's ``seg_step``.
    - Both trajectories are re-based onto their first pose (no other alignment).

    Keys: ``n_frames``, ``m_ate_trans_m``, ``m_ate_rot_deg`` (eq. 30), ``c_ate_trans_m``,
    ``c_ate_rot_deg`` (eq. 31 at the last frame), ``seg_trans_pct``, ``seg_rot_deg_per_m``,
    ``seg_rot_millideg_per_m`` (mean of per-length means, the paper's),
    ``seg_trans_pct_pooled``, ``seg_rot_deg_per_m_pooled``,
    ``seg_rot_millideg_per_m_pooled`` (the devkit's pooled mean), ``seg_step``, ``n_segments``,
    ``seg_per_length`` (``{"100": {...}, ...}``), ``seg_message``, and ``rpe``
    (``{"1": {"n_pairs", "trans_pct", "rot_deg", "trans_m"}, ...}``). NaN where undefined.
    """
    step = check_step(step)
    gt = as_trajectory(gt, "ground truth")
    est = as_trajectory(est, "estimate")
    where = ""
    if frames is not None:
        a, b = resolve_frames(frames, gt.shape[0], "the ground truth")
        gt = select_frames(gt, a, b)
        where = f" (ground-truth frames {a}:{b})"
    if est.shape[0] != gt.shape[0]:
        raise ValueError(f"the estimate has {est.shape[0]} poses but the ground truth has "
                         f"{gt.shape[0]}{where}: they must cover the same frames")
    resolved = None if frames is None else [a, b]
    gt = rebase(gt)
    if T_cam_cam0 is not None:
        gt = conjugate_into_camera(gt, T_cam_cam0)
    est = rebase(est)

    m_t, m_r = m_ate(est, gt) if est.shape[0] >= 2 else (math.nan, math.nan)
    c_t, c_r = c_ate(est, gt)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the message is returned instead
        seg = segment_errors(est, gt, lengths, step)
    rpe = relative_pose_errors(est, gt, gaps)
    result = {
        "n_frames": int(est.shape[0]),
        "frames": resolved,
        "m_ate_trans_m": m_t,
        "m_ate_rot_deg": m_r,
        "c_ate_trans_m": float(c_t[-1]),
        "c_ate_rot_deg": float(c_r[-1]),
    }
    for key in ("seg_trans_pct", "seg_rot_deg_per_m", "seg_rot_millideg_per_m",
                "seg_trans_pct_pooled", "seg_rot_deg_per_m_pooled",
                "seg_rot_millideg_per_m_pooled", "seg_step", "n_segments"):
        result[key] = seg[key]
    result["seg_per_length"] = {f"{L:g}": dict(v) for L, v in seg["per_length"].items()}
    result["seg_message"] = seg["message"]
    result["rpe"] = {str(g): {k: v[k] for k in ("n_pairs", "trans_pct", "trans_pct_pooled", "rot_deg", "trans_m")}
                     for g, v in rpe.items()}
    return result
