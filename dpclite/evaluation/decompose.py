"""Decompose a stereo VO's error, drive by drive: how much of it is a bias that other drives share,
how much is linear in the VO's own motion estimate, and how much sits in its worst 1 % of motions.

``python -m dpclite decompose --data ROOT [--vo DIR] [--dp 1] [--json OUT]``

Definitions (notation of ``CONVENTIONS.md``: ``xi = [rho; phi]``, translation first):

- Motions at gap ``dp``: the true ``T_k = G_k^-1 G_{k+dp}`` and the estimated
  ``That_k = P_k^-1 P_{k+dp}`` (G the ground truth, P the VO poses ``T_0i``) for every frame k with
  ``k + dp`` in range (overlapping windows when dp > 1). Their error is the paper's target (eq. 1):
  ``e_k = log(T_k That_k^-1)`` in R^6, and ``xi_hat_k = log(That_k)``.
- Leave one out: every correction of drive d is fitted on the motions of the OTHER drives only.
  The **constant** ``c_d`` is the mean of their ``e_k`` (pooled over their motions); the **linear**
  correction is the least-squares fit of ``e_k`` on ``[xi_hat_k; 1]`` (7 regressors, a 7 x 6 matrix
  ``W``, predicting ``W^T [xi_hat_k; 1]``). Both are applied on the left (eq. 4):
  ``That_k <- exp(xi^) That_k``.
- **Repair the worst 1 %**: the ``ceil(0.01 n)`` motions (at least one) of the drive with the largest
  ``|e_k|`` (2-norm of the 6-vector, metres and radians as they come) are replaced by ``T_k``; no other
  correction is applied to that variant.
- Every variant (raw, constant, linear, repaired) is a trajectory rebuilt by chaining motions from
  the first ground-truth pose ``G_0`` (:func:`chain`). At dp = 1 these are the frame-to-frame
  motions, every one corrected. At dp > 1 the correction (and the repair) acts on the
  NON-overlapping windows ``k = 0, dp, 2 dp, ...``, which are chained; the frames inside a window
  follow the VO from the window's start, and the frames after the last full window follow the VO
  from its end (replacement without fusion, as :func:`dpclite.fusion.posegraph.replace_trajectory`).
  The statistics (mean, median, fits) use every overlapping motion; the repair ranks the windows chained.
- Segment errors (eq. 32) of each variant against the ground truth, by
  :func:`dpclite.evaluation.metrics.segment_errors` with the KITTI devkit's rule (a segment starts
  every 10 frames; lengths 100, 200, ..., 800 m; the error pose ``(P_f^-1 P_l)^-1 (G_f^-1 G_l)`` over the
  nominal length), reported as the paper's mean over lengths of the per-length means: translation in
  %, rotation in millideg/m. The share a variant removes is
  :func:`dpclite.evaluation.tables.removed_pct` ``= 100 (raw - variant) / raw``, translation and
  rotation separately (NaN on a drive shorter than 100 m: it has no segment).

JSON (``--json OUT``; NaN is written as ``null``; errors ``e_k`` in m and rad, in the order
``rho_x, rho_y, rho_z, phi_x, phi_y, phi_z``):

- top level: ``data`` (the root), ``vo`` (the ``--vo`` folder, or ``"S-VO"`` for the course's cached
  runs), ``dp``, ``repair_fraction`` (0.01), ``repair_rounding`` (``"ceil"``), ``seg_step`` (10),
  ``seg_lengths_m``, ``components`` (the six names above), ``drives`` and ``mean``;
- ``drives``: ``{NN: {...}}`` with ``n_frames``, ``length_m`` (ground-truth path), ``n_motions``
  (motions at dp, overlapping), ``n_windows`` (motions chained), ``n_segments``,
  ``raw_seg_trans_pct``, ``raw_seg_rot_millideg_per_m``, ``segment_errors`` (``{"raw"|"constant"|
  "linear"|"repaired": [trans %, rot millideg/m]}``), ``constant_removed_pct``,
  ``linear_removed_pct``, ``repair_removed_pct`` (each ``[trans, rot]`` in %), ``n_repaired``,
  ``repaired_windows`` (indices into the chained windows: the frame index is ``dp`` times it),
  ``mean_error``, ``median_error`` (per component, over the drive's motions), ``constant`` (``c_d``,
  6 numbers) and ``linear_coefficients`` (``W``, 7 rows of 6: the regressors ``xi_hat`` then 1);
- ``mean``: ``n_drives``, ``n_motions`` (all drives), ``raw_seg_trans_pct``,
  ``raw_seg_rot_millideg_per_m``, ``constant_removed_pct``, ``linear_removed_pct``,
  ``repair_removed_pct`` (means over the drives with a finite value), ``raw_seg_trans_pct_range``
  (``[min, max]`` over drives), ``mean_error`` and ``median_error`` (per component, over every motion
  of every drive).

The functions are numpy only (no torch); without ``--vo`` the command runs the course's S-VO
(:func:`dpclite.odometry.vo.run_vo`, cached under ``data/cache/vo/``, the same runs as
``dpclite.learning.dataset.load_sequences``), imported only then.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from dpclite.datasets import kitti
from dpclite.evaluation import metrics
from dpclite.evaluation.tables import removed_pct
from dpclite.geometry.lie import se3_exp, se3_inv, se3_log

#: Fraction of a drive's motions replaced by the true ones in the "repaired" variant (rounded up).
REPAIR_FRACTION = 0.01
#: Names of the six components of ``e_k`` (translation first).
COMPONENTS = ("rho_x", "rho_y", "rho_z", "phi_x", "phi_y", "phi_z")
VARIANTS = ("raw", "constant", "linear", "repaired")
#: Tolerance on the rotation blocks of a ``--vo`` file (an estimate may be written with fewer digits
#: than the ground truth; the poses are projected onto SE(3) before use).
VO_ROTATION_TOL = 1e-3
#: Real KITTI, for comparison (chapter 6): the same decomposition of libviso2's trajectories on the eight
#: drives 00, 02, 05-10 (the trajectories the authors' lab released with utiasSTARS/ss-dpc-net), as
#: measured with an independent numpy script and recorded in the project's issue that asked for this
#: command. Segment errors in % and millideg/m; shares removed in % (translation, rotation); phi_z in mrad.
LIBVISO2_KITTI = {
    "raw_seg_trans_pct": 2.38, "raw_seg_rot_millideg_per_m": 11.4, "raw_seg_trans_pct_range": (1.2, 3.1),
    "constant_removed_pct": (50, 64), "repair_removed_pct": (1, 1),
    "mean_phi_z_mrad": {"00": -0.24, "02": -0.21, "05": -0.25, "08": -0.24},
}


@dataclass
class Motions:
    """One drive's motions at gap ``dp`` (:func:`frame_errors`): ``T`` and ``T_hat`` ``[n, 4, 4]``,
    ``e = log(T T_hat^-1)`` and ``xi_hat = log(T_hat)`` ``[n, 6]``; entry k starts at frame k."""

    T: np.ndarray
    T_hat: np.ndarray
    e: np.ndarray
    xi_hat: np.ndarray
    dp: int


def _check_dp(dp) -> int:
    if isinstance(dp, bool) or not isinstance(dp, (int, np.integer)) or dp < 1:
        raise ValueError(f"dp must be a positive integer number of frames, got {dp!r}")
    return int(dp)


def frame_errors(G, P, dp: int = 1, name: str = "drive") -> Motions:
    """The motions of a drive at gap ``dp`` and their errors, the target of eq. 1.

    ``G``, ``P``: ``[N, 4, 4]`` ground-truth and VO poses ``T_0i`` of the same frames (projected onto
    SE(3)). Returns :class:`Motions` with ``T_k = G_k^-1 G_{k+dp}``, ``T_hat_k = P_k^-1 P_{k+dp}``,
    ``e_k = log(T_k T_hat_k^-1)`` and ``xi_hat_k = log(T_hat_k)`` for k = 0 .. N-1-dp.
    """
    dp = _check_dp(dp)
    G = metrics.as_trajectory(G, f"{name}: ground truth")
    P = metrics.as_trajectory(P, f"{name}: VO")
    if G.shape[0] != P.shape[0]:
        raise ValueError(f"{name}: the VO has {P.shape[0]} poses but the ground truth has {G.shape[0]}")
    if G.shape[0] <= dp:
        raise ValueError(f"{name}: {G.shape[0]} poses give no motion at dp {dp}")
    T = se3_inv(G[:-dp]) @ G[dp:]
    T_hat = se3_inv(P[:-dp]) @ P[dp:]
    return Motions(T, T_hat, se3_log(T @ se3_inv(T_hat)), se3_log(T_hat), dp)


def _stack(arrays, width: int, what: str) -> np.ndarray:
    arrays = [np.asarray(a, dtype=np.float64).reshape(-1, width) for a in arrays]
    out = np.concatenate(arrays, axis=0) if arrays else np.zeros((0, width))
    if out.shape[0] == 0:
        raise ValueError(f"{what}: no motion to fit on")
    return out


def fit_constant(errors_list: Sequence[np.ndarray]) -> np.ndarray:
    """The constant correction: the mean of ``e_k`` (eq. 1) over every motion of the given drives,
    pooled (``[6]``). Applied on the left (eq. 4) by :func:`apply_correction`."""
    return _stack(errors_list, 6, "fit_constant").mean(axis=0)


def fit_linear(errors_list: Sequence[np.ndarray], xi_hat_list: Sequence[np.ndarray]) -> np.ndarray:
    """The linear correction: least squares of ``e_k`` (eq. 1) on ``[xi_hat_k; 1]`` over every motion
    of the given drives: ``W`` ``[7, 6]`` (rows: the regressors ``xi_hat``, then the intercept),
    minimising ``sum_k |e_k - W^T [xi_hat_k; 1]|^2`` (minimum-norm where the regressors are degenerate)."""
    e = _stack(errors_list, 6, "fit_linear")
    x = _stack(xi_hat_list, 6, "fit_linear")
    if x.shape[0] != e.shape[0]:
        raise ValueError(f"fit_linear: {e.shape[0]} errors but {x.shape[0]} xi_hat")
    X = np.concatenate([x, np.ones((x.shape[0], 1))], axis=1)
    return np.linalg.lstsq(X, e, rcond=None)[0]


def predict_linear(W, xi_hat) -> np.ndarray:
    """``W^T [xi_hat_k; 1]`` for every row of ``xi_hat`` ``[n, 6]``: the linear correction's ``xi``."""
    xi_hat = np.asarray(xi_hat, dtype=np.float64).reshape(-1, 6)
    return np.concatenate([xi_hat, np.ones((xi_hat.shape[0], 1))], axis=1) @ np.asarray(W, dtype=np.float64)


def apply_correction(T_hat, xi) -> np.ndarray:
    """The corrected motions ``exp(xi^) T_hat`` (eq. 4: the correction on the left); ``xi`` is one
    ``[6]`` vector for every motion or ``[n, 6]``, one per motion of ``T_hat`` ``[n, 4, 4]``."""
    return se3_exp(np.asarray(xi, dtype=np.float64)) @ np.asarray(T_hat, dtype=np.float64)


def n_repaired(n: int, fraction: float = REPAIR_FRACTION) -> int:
    """How many of ``n`` motions the repair replaces: ``ceil(fraction n)``, at least 1 (0 when
    ``fraction`` is 0 or there is no motion)."""
    if not 0 <= fraction < 1:
        raise ValueError(f"repair fraction must be in [0, 1), got {fraction}")
    if fraction == 0 or n == 0:
        return 0
    return max(1, min(n, math.ceil(fraction * n - 1e-9)))


def repair_worst(T, T_hat, e, fraction: float = REPAIR_FRACTION) -> tuple[np.ndarray, np.ndarray]:
    """``T_hat`` with its worst motions replaced by the true ones ``T``: the :func:`n_repaired`
    motions of the largest ``|e_k|`` (2-norm of the 6-vector, m and rad as they come). Returns the
    repaired ``[n, 4, 4]`` motions and the indices replaced (sorted)."""
    T, T_hat = np.asarray(T, dtype=np.float64), np.asarray(T_hat, dtype=np.float64)
    norm = np.linalg.norm(np.asarray(e, dtype=np.float64).reshape(-1, 6), axis=1)
    if not (T.shape == T_hat.shape and norm.shape[0] == T.shape[0]):
        raise ValueError(f"repair_worst: T {T.shape}, T_hat {T_hat.shape} and e ({norm.shape[0]}) disagree")
    worst = np.sort(np.argsort(-norm, kind="stable")[:n_repaired(norm.shape[0], fraction)])
    out = T_hat.copy()
    out[worst] = T[worst]
    return out, worst


def window_starts(n_frames: int, dp: int) -> np.ndarray:
    """The non-overlapping windows chained at gap ``dp``: ``k = 0, dp, 2 dp, ...`` with ``k + dp < n_frames``."""
    return np.arange(0, n_frames - _check_dp(dp), dp)


def chain(first, windows, vo, dp: int = 1) -> np.ndarray:
    """A trajectory ``[N, 4, 4]`` rebuilt from ``first`` (the first ground-truth pose) by chaining
    the non-overlapping windows' motions ``windows`` ``[n, 4, 4]`` (window j from frame ``j dp`` to
    ``(j + 1) dp``); ``vo``: the ``[N, 4, 4]`` VO poses, which the frames inside a window (from its
    start) and after the last window (from its end) follow. At dp = 1 simply
    ``T_0,k+1 = T_0k windows[k]``."""
    dp = _check_dp(dp)
    vo = np.asarray(vo, dtype=np.float64)
    windows = np.asarray(windows, dtype=np.float64).reshape(-1, 4, 4)
    n = vo.shape[0]
    if windows.shape[0] != len(window_starts(n, dp)):
        raise ValueError(f"chain: {windows.shape[0]} windows for {n} frames at dp {dp}, "
                         f"expected {len(window_starts(n, dp))}")
    out = np.empty((n, 4, 4))
    start = np.asarray(first, dtype=np.float64)
    for j, W in enumerate(windows):
        i = j * dp
        out[i] = start
        if dp > 1:
            out[i + 1:i + dp] = start @ se3_inv(vo[i]) @ vo[i + 1:i + dp]
        start = start @ W
    end = windows.shape[0] * dp
    out[end] = start
    if end + 1 < n:
        out[end + 1:] = start @ se3_inv(vo[end]) @ vo[end + 1:]
    return out


def segment_pair(est, gt, lengths=metrics.DEFAULT_LENGTHS, step: int = metrics.DEFAULT_STEP) -> dict:
    """Segment errors (eq. 32, the KITTI devkit's rule by default) of ``est`` against ``gt``:
    ``{"trans_pct", "rot_millideg_per_m", "n_segments"}`` (the paper's mean of per-length means;
    NaN when the drive is shorter than the shortest length)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # no segments: NaN, said in the table
        seg = metrics.segment_errors(est, gt, lengths, step)
    return {"trans_pct": seg["seg_trans_pct"], "rot_millideg_per_m": seg["seg_rot_millideg_per_m"],
            "n_segments": seg["n_segments"]}


def _pair(before: dict, after: dict) -> list[float]:
    return [removed_pct(before["trans_pct"], after["trans_pct"]),
            removed_pct(before["rot_millideg_per_m"], after["rot_millideg_per_m"])]


def decompose(drives: Mapping[str, tuple], dp: int = 1, repair: float = REPAIR_FRACTION,
              lengths=metrics.DEFAULT_LENGTHS, step: int = metrics.DEFAULT_STEP) -> dict:
    """The decomposition of every drive's error (see the module docstring), as the JSON-ready dict
    of ``--json`` less its top-level ``data`` and ``vo``.

    ``drives``: ``{seq_id: (G, P)}``, ground-truth and VO poses ``[N, 4, 4]`` of the same frames, at
    least 2 drives (each drive's corrections are fitted on the others). ``dp``: the motions' frame
    gap; ``repair``: the fraction of the worst motions repaired (:func:`n_repaired`); ``lengths`` and
    ``step``: the segments (eq. 32; default the KITTI devkit's).
    """
    dp = _check_dp(dp)
    if len(drives) < 2:
        raise ValueError(f"decompose: {len(drives)} drive(s) ({', '.join(drives) or 'none'}); the leave-one-out "
                         f"corrections need at least 2 (each drive's are fitted on the others)")
    ids = list(drives)
    poses = {}
    for d in ids:
        G, P = drives[d]
        G = metrics.as_trajectory(G, f"drive {d}: ground truth")
        P = metrics.as_trajectory(P, f"drive {d}: VO")
        poses[d] = (G, P)
    motions = {d: frame_errors(*poses[d], dp, name=f"drive {d}") for d in ids}

    out = {}
    for d in ids:
        G, P = poses[d]
        m = motions[d]
        others = [motions[o] for o in ids if o != d]
        c = fit_constant([o.e for o in others])
        W = fit_linear([o.e for o in others], [o.xi_hat for o in others])
        w = window_starts(G.shape[0], dp)
        T_w, T_hat_w, e_w, xi_hat_w = m.T[w], m.T_hat[w], m.e[w], m.xi_hat[w]
        repaired, worst = repair_worst(T_w, T_hat_w, e_w, repair)
        variants = {"raw": T_hat_w, "constant": apply_correction(T_hat_w, c),
                    "linear": apply_correction(T_hat_w, predict_linear(W, xi_hat_w)), "repaired": repaired}
        seg = {k: segment_pair(chain(G[0], v, P, dp), G, lengths, step) for k, v in variants.items()}
        raw = seg["raw"]
        out[d] = {
            "n_frames": int(G.shape[0]),
            "length_m": float(metrics.trajectory_distances(G)[-1]),
            "n_motions": int(m.e.shape[0]),
            "n_windows": int(len(w)),
            "n_segments": int(raw["n_segments"]),
            "raw_seg_trans_pct": raw["trans_pct"],
            "raw_seg_rot_millideg_per_m": raw["rot_millideg_per_m"],
            "segment_errors": {k: [v["trans_pct"], v["rot_millideg_per_m"]] for k, v in seg.items()},
            "constant_removed_pct": _pair(raw, seg["constant"]),
            "linear_removed_pct": _pair(raw, seg["linear"]),
            "repair_removed_pct": _pair(raw, seg["repaired"]),
            "n_repaired": int(len(worst)),
            "repaired_windows": [int(i) for i in worst],
            "mean_error": m.e.mean(axis=0).tolist(),
            "median_error": np.median(m.e, axis=0).tolist(),
            "constant": c.tolist(),
            "linear_coefficients": W.tolist(),
        }

    def over(key, j=None):
        return metrics.finite_mean([v[key] if j is None else v[key][j] for v in out.values()])

    raw_t = [v["raw_seg_trans_pct"] for v in out.values() if math.isfinite(v["raw_seg_trans_pct"])]
    every = np.concatenate([m.e for m in motions.values()])
    mean = {
        "n_drives": len(out),
        "n_motions": int(every.shape[0]),
        "raw_seg_trans_pct": over("raw_seg_trans_pct"),
        "raw_seg_rot_millideg_per_m": over("raw_seg_rot_millideg_per_m"),
        **{k: [over(k, 0), over(k, 1)] for k in ("constant_removed_pct", "linear_removed_pct", "repair_removed_pct")},
        "raw_seg_trans_pct_range": [min(raw_t), max(raw_t)] if raw_t else [math.nan, math.nan],
        "mean_error": every.mean(axis=0).tolist(),
        "median_error": np.median(every, axis=0).tolist(),
    }
    return {"dp": dp, "repair_fraction": float(repair), "repair_rounding": "ceil", "seg_step": int(step),
            "seg_lengths_m": [float(L) for L in lengths], "components": list(COMPONENTS),
            "drives": out, "mean": mean}


# --------------------------------------------------------------------------- output
def _f(x, spec) -> str:
    return "n/a" if x is None or not math.isfinite(x) else format(x, spec)


def _tr(pair) -> str:
    return f"{_f(pair[0], '+.0f')} / {_f(pair[1], '+.0f')}"


def format_table(doc: dict) -> str:
    """The readable tables of :func:`decompose`'s dict: the segment errors and shares removed per
    drive and their mean, then each drive's mean and median ``e_k`` (phi in mrad, rho in mm)."""
    pct = 100 * doc["repair_fraction"]
    lines = [f"decomposition of the VO's segment errors (eq. 32; KITTI devkit rule: a segment every "
             f"{doc['seg_step']} frames, {min(doc['seg_lengths_m']):g}-{max(doc['seg_lengths_m']):g} m) "
             f"of {len(doc['drives'])} drives, motions at dp {doc['dp']}",
             "constant and linear corrections fitted on the other drives (leave one out), applied on the left "
             "(eq. 4); shares removed in %, translation / rotation",
             f"{'drive':<6} {'motions':>7} {'raw trans %':>11} {'raw rot mdeg/m':>14} {'constant':>12} "
             f"{'linear':>12} {f'worst {pct:g} % repaired':>22}"]
    for d, v in doc["drives"].items():
        lines.append(f"{d:<6} {v['n_motions']:>7} {_f(v['raw_seg_trans_pct'], '.3f'):>11} "
                     f"{_f(v['raw_seg_rot_millideg_per_m'], '.2f'):>14} {_tr(v['constant_removed_pct']):>12} "
                     f"{_tr(v['linear_removed_pct']):>12} {_tr(v['repair_removed_pct']):>22}")
    m = doc["mean"]
    lines.append(f"{'mean':<6} {m['n_motions']:>7} {_f(m['raw_seg_trans_pct'], '.3f'):>11} "
                 f"{_f(m['raw_seg_rot_millideg_per_m'], '.2f'):>14} {_tr(m['constant_removed_pct']):>12} "
                 f"{_tr(m['linear_removed_pct']):>12} {_tr(m['repair_removed_pct']):>22}")
    lo, hi = m["raw_seg_trans_pct_range"]
    lines.append(f"raw translation error over the drives: {_f(lo, '.3f')} .. {_f(hi, '.3f')} %")
    short = [d for d, v in doc["drives"].items() if not v["n_segments"]]
    if short:
        lines.append(f"no segment (shorter than {min(doc['seg_lengths_m']):g} m): {', '.join(short)}")
    lines += ["", "motion errors e_k = log(T_k That_k^-1) (eq. 1): phi in mrad, rho in mm",
              f"{'drive':<6} {'':<6} " + " ".join(f"{c:>9}" for c in ("phi_x", "phi_y", "phi_z", "rho_x", "rho_y", "rho_z"))]
    rows = list(doc["drives"].items()) + [("all", m)]
    for d, v in rows:
        for stat in ("mean", "median"):
            e = 1000.0 * np.asarray(v[f"{stat}_error"])
            cells = " ".join(f"{x:>+9.4f}" for x in (*e[3:], *e[:3]))
            lines.append(f"{d if stat == 'mean' else '':<6} {stat:<6} {cells}")
    return "\n".join(lines)


# --------------------------------------------------------------------------- inputs
def _require_root(root: Path) -> None:
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: missing dataset root (a KITTI odometry root holds sequences/ and poses/)")
    kitti.list_sequences(root)  # names a missing sequences/
    if not (root / "poses").is_dir():
        raise FileNotFoundError(f"{root / 'poses'}: missing folder (a KITTI odometry root holds sequences/ and "
                                f"poses/, the ground truth)")


def drives_from_files(root, vo_dir) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{NN: (G, P)}`` for every ``vo_dir/NN.txt`` (KITTI pose format) with a ground truth
    ``root/poses/NN.txt``; each VO file must hold one pose per ground-truth line."""
    root, vo_dir = Path(root), Path(vo_dir)
    _require_root(root)
    if not vo_dir.is_dir():
        raise FileNotFoundError(f"{vo_dir}: missing --vo folder (one KITTI pose file NN.txt per drive)")
    out = {}
    for path in sorted(vo_dir.iterdir()):
        if not (path.is_file() and re.fullmatch(r"\d{2}\.txt", path.name)):
            continue
        gt_file = root / "poses" / path.name
        if not gt_file.is_file():
            continue
        G = kitti.read_poses(gt_file)
        P = kitti.read_poses(path, tol=VO_ROTATION_TOL)
        if P.shape[0] != G.shape[0]:
            raise ValueError(f"{path}: {P.shape[0]} poses, but the ground truth {gt_file} has {G.shape[0]}: "
                             f"one VO pose (line) per ground-truth frame")
        out[path.stem] = (G, P)
    return out


def drives_from_svo(root, progress: bool = True) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{NN: (G, P)}`` for every sequence of ``root`` with a ground truth: the course's S-VO
    (gray pair, default parameters, cached; :func:`dpclite.odometry.vo.run_vo`) over every frame with
    both an image and a pose, as :func:`dpclite.learning.dataset.load_sequences` runs it."""
    from dpclite.odometry import vo as vo_module
    from dpclite.odometry.stereo_camera import camera_indices

    root = Path(root)
    _require_root(root)
    seqs = [kitti.Sequence(root, s) for s in kitti.list_sequences(root) if (root / "poses" / f"{s}.txt").is_file()]
    left = camera_indices("gray")[0]
    ranges = []
    for seq in seqs:
        n = min(seq.frames_available(left), len(seq.poses))
        if n < 2:
            raise ValueError(f"{seq.path}: {seq.frames_available(left)} gray images (image_{left}) with a pose; "
                             f"the S-VO needs at least 2 (or pass --vo DIR)")
        ranges.append((0, n))
    vo_module.prefetch_vo(list(zip(seqs, ranges)), "gray", progress)
    out = {}
    for seq, (a, b) in zip(seqs, ranges):
        res = vo_module.run_vo(seq, (a, b), "gray", cache=True, progress=progress)
        out[seq.seq_id] = (metrics.select_frames(seq.poses, a, b), np.asarray(res.poses))
    return out


# --------------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, type=Path, metavar="ROOT",
                        help="dataset root (KITTI odometry layout: sequences/NN/, poses/NN.txt)")
    parser.add_argument("--vo", type=Path, default=None, metavar="DIR",
                        help="the VO trajectories, DIR/NN.txt in the KITTI pose format (default: the course's "
                             "cached S-VO run of every sequence with ground truth)")
    parser.add_argument("--dp", type=int, default=1, help="frame gap of the motions (default 1)")
    parser.add_argument("--json", type=Path, default=None, metavar="OUT", help="write every number here")


def main(args: argparse.Namespace) -> int:
    from dpclite.cli import require_positive
    from dpclite.evaluation.evaluate import json_ready

    require_positive("--dp", args.dp)
    root = Path(args.data)
    if args.vo is not None:
        drives = drives_from_files(root, args.vo)
        where = f"with a VO file in {args.vo} and ground truth in {root / 'poses'}"
    else:
        drives = drives_from_svo(root)
        where = f"with ground truth under {root}"
    if len(drives) < 2:
        raise ValueError(f"{args.vo if args.vo is not None else root}: {len(drives)} drive(s) {where} "
                         f"({', '.join(drives) or 'none'}); the leave-one-out corrections need at least 2")
    try:
        doc = decompose(drives, args.dp)
    except ValueError as err:
        raise ValueError(f"{root}: {err}") from None
    doc = {"data": str(root), "vo": str(args.vo) if args.vo is not None else "S-VO", **doc}
    print(format_table(doc))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(json_ready(doc), indent=1, allow_nan=False) + "\n")
        print(f"wrote {args.json}", file=sys.stderr)
    return 0
