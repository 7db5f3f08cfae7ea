"""Where the S-VO's error comes from, and how much of it a correction that sees no image removes.

Chapter 6 measures the course's S-VO (chapter 5) on synthetic worlds that differ in one
physical effect each (:func:`dpclite.datasets.sim.effect_datasets`) and on the ``kitti``
preset, which has them all:

- :func:`vo_errors`: per sequence, the segment errors (eq. 32, the paper's mean over the
  lengths 100-800 m), the per-pair errors (frame gap 1), the RANSAC inliers, the bridged
  frames, and each frame's motion error, from which :func:`worst_frames` picks the frames
  where the S-VO errs most;
- :func:`ablation`: the same over one dataset per effect, with the mean over sequences;
- :func:`blind_corrections`: the constant and the linear correction (``dpclite.learning.
  baselines``, fitted on the training sequences' targets of eq. 1) applied to held-out
  sequences by replacing each non-overlapping window's motion (eq. 4; replacement, beyond the paper, which fuses),
  and the share of the S-VO's segment error they remove: what DPC-Net has to beat.

numpy only (no torch).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from dpclite.datasets.kitti import Sequence, list_sequences
from dpclite.evaluation import metrics
from dpclite.geometry.trajectory import relative_from_poses, select_frames, trajectory_distances

#: The scalar errors of a run, averaged over sequences by :func:`mean_errors`.
SCALARS = ("length_m", "seg_trans_pct", "seg_rot_millideg_per_m", "pair_trans_pct", "pair_rot_deg",
           "median_inliers", "n_flagged")


def frame_errors(est, gt) -> dict:
    """Each frame's motion error: for the motion ``i-1 -> i`` (index i-1 of the arrays), the error
    pose ``(P_{i-1}^-1 P_i)^-1 (G_{i-1}^-1 G_i)``'s translation (m) and rotation (deg)
    (:func:`dpclite.evaluation.metrics.relative_pose_errors` at gap 1), and the true step (m)."""
    pairs = metrics.relative_pose_errors(est, gt, gaps=(1,))[1]
    return {"trans_m": pairs["trans_m_per_pair"], "rot_deg": pairs["rot_deg_per_pair"],
            "step_m": np.diff(trajectory_distances(gt))}


def _errors_of_run(seq: Sequence, res) -> dict:
    gt = select_frames(seq.poses, *res.frames)
    inliers = [s["inliers"] for s in res.stats if s["status"] == "ok"]
    return {
        **scalar_errors(res.poses, gt),
        "seq": seq.seq_id,
        "frames": list(res.frames),
        "length_m": float(trajectory_distances(gt)[-1]),
        "median_inliers": float(np.median(inliers)) if inliers else math.nan,
        "n_flagged": res.n_flagged,
        "per_frame": frame_errors(res.poses, gt),
        "vo_poses": res.poses,
        "gt_poses": gt,
    }


def vo_errors(root, seq_ids=None, camera: str = "gray", progress: bool = False) -> dict[str, dict]:
    """The S-VO (cached, one process per core: :func:`dpclite.vo.run_vo_many`) on ``seq_ids`` of
    ``root`` (default: every sequence with ground truth), scored against the ground truth.

    Per sequence: ``length_m``, ``seg_trans_pct`` (%), ``seg_rot_millideg_per_m`` (eq. 32;
    NaN on a sequence shorter than 100 m), ``n_segments``, ``pair_trans_pct`` and
    ``pair_rot_deg`` (frame gap 1; the translation pooled over the drive, ``trans_pct_pooled`` of
    :func:`dpclite.evaluation.metrics.relative_pose_errors`), ``median_inliers`` (frames estimated), ``n_flagged``
    (bridged frames), ``per_frame`` (:func:`frame_errors`), ``vo_poses``, ``gt_poses``.
    """
    from dpclite.odometry.vo import run_vo_many

    root = Path(root)
    ids = list(seq_ids) if seq_ids is not None else list_sequences(root)
    seqs = [Sequence(root, s) for s in ids]
    for s in seqs:
        if s.poses is None:
            raise ValueError(f"{root}: sequence {s.seq_id} has no ground-truth poses (poses/{s.seq_id}.txt)")
    results = run_vo_many(seqs, camera=camera, progress=progress)
    return {s.seq_id: _errors_of_run(s, r) for s, r in zip(seqs, results)}


def mean_errors(per_seq: dict[str, dict]) -> dict:
    """The mean over sequences of each of :data:`SCALARS` (sequences without segments left out of
    the segment errors' means; ``length_m`` is the total)."""
    out = {}
    for k in SCALARS:
        vals = [v[k] for v in per_seq.values()]
        out[k] = float(np.sum(vals)) if k == "length_m" else metrics.finite_mean(vals)
    out["n_sequences"] = len(per_seq)
    return out


#: The ablation's datasets per scale: at ``small`` two sequences of 250 m per effect (segments of
#: 100 and 200 m exist), at ``full`` the preset's own size.
ABLATION_SIZE = {"small": {"n_sequences": 2, "length_m": 250.0}, "full": {}}


def ablation_datasets(scale: str | None = None, progress: bool = False) -> dict[str, Path]:
    """One dataset per effect group and the ``kitti`` preset (:func:`dpclite.datasets.sim.effect_datasets`),
    all of the same size and seed (:data:`ABLATION_SIZE`), built on first use and cached."""
    from dpclite import paths
    from dpclite.datasets.sim import effect_datasets

    return effect_datasets(scale=scale, progress=progress, **ABLATION_SIZE[scale or paths.scale()])


def ablation(datasets: dict[str, Path], progress: bool = False) -> dict[str, dict]:
    """:func:`vo_errors` on each dataset of ``{effect: root}``: ``{effect: {"sequences": ..., "mean": ...}}``."""
    out = {}
    for effect, root in datasets.items():
        per_seq = vo_errors(root, progress=progress)
        out[effect] = {"root": str(root), "sequences": per_seq, "mean": mean_errors(per_seq)}
    return out


def worst_frames(per_seq: dict[str, dict], k: int = 1) -> list[dict]:
    """The ``k`` frames whose motion the S-VO got most wrong (translation error in metres) over the
    sequences of one :func:`vo_errors` result: ``{"seq", "frame", "trans_m", "rot_deg", "step_m"}``,
    ``frame`` the later frame of the pair (an index into the sequence's images)."""
    rows = []
    for sid, v in per_seq.items():
        pf = v["per_frame"]
        for j in np.argsort(pf["trans_m"])[::-1][:k]:
            rows.append({"seq": sid, "frame": int(v["frames"][0] + j + 1), "trans_m": float(pf["trans_m"][j]),
                         "rot_deg": float(pf["rot_deg"][j]), "step_m": float(pf["step_m"][j])})
    rows.sort(key=lambda r: -r["trans_m"])
    return rows[:k]


def repair_worst_motions(vo_poses, gt_poses, fraction: float = 0.01) -> tuple[np.ndarray, int]:
    """The VO poses with their worst ``fraction`` of frame-to-frame motions (largest translation
    error, :func:`frame_errors`) replaced by the true ones, and how many were replaced."""
    from dpclite.geometry.trajectory import poses_from_relative

    if not 0 <= fraction < 1:
        raise ValueError(f"fraction must be in [0, 1), got {fraction}")
    rel, rel_gt = relative_from_poses(vo_poses), relative_from_poses(gt_poses)
    k = int(round(fraction * len(rel)))
    worst = np.argsort(frame_errors(vo_poses, gt_poses)["trans_m"])[::-1][:k]
    rel[worst] = rel_gt[worst]
    return poses_from_relative(rel), k


def repair_worst_frames(run: dict, fraction: float = 0.01) -> dict:
    """A copy of a :func:`vo_errors` run whose worst ``fraction`` of frame-to-frame motions (largest
    translation error) are replaced by the true ones (``vo_poses``, ``per_frame`` and the scalar
    errors recomputed; ``n_replaced`` added): the S-VO without its rare gross failures
    (:func:`repair_worst_motions`)."""
    vo, k = repair_worst_motions(run["vo_poses"], run["gt_poses"], fraction)
    return {**run, **scalar_errors(vo, run["gt_poses"]), "vo_poses": vo,
            "per_frame": frame_errors(vo, run["gt_poses"]), "n_replaced": k}


def _reduction(before: float, after: float) -> float:
    """Percent of ``before`` removed (negative when ``after`` is worse)."""
    return 100.0 * (1.0 - after / before) if before > 0 and math.isfinite(after) else math.nan


def blind_corrections(root, train, test, dps=(3, 4, 5), test_dp: int = 4, camera: str = "gray",
                      runs: dict | None = None, progress: bool = False) -> dict:
    """The blind corrections of ``dpclite.learning.baselines`` on held-out sequences.

    ``constant`` (the mean of the training targets' ``log(T*)``, eq. 1) and ``linear``
    (least squares on ``[xi_hat, 1]``) are fitted on every window of every ``dps`` of the
    ``train`` sequences, then applied on each ``test`` sequence's non-overlapping windows of
    ``test_dp`` frames, each window's VO motion replaced by ``exp(xi^) That`` (eq. 4;
    :func:`dpclite.fusion.posegraph.replace_trajectory`). ``runs``: a :func:`vo_errors` result
    that holds these sequences already (else the VO is run, cached).

    Returns ``{"test": {seq: {"svo": ev, "constant": ev, "linear": ev}}, "reduction": {seq:
    {model: {"trans_pct": %, "rot_pct": %}}}, "mean_reduction": {model: {...}}, "train": [...],
    "dps", "test_dp"}``, ``ev`` the scalar errors of :func:`vo_errors` (segment and per-pair).
    """
    from dpclite.fusion.posegraph import replace_trajectory
    from dpclite.learning.baselines import ConstantCorrector, LinearCorrector
    from dpclite.learning.targets import CorrectionSamples, correction_samples

    train, test = list(train), list(test)
    if not train or not test:
        raise ValueError("blind_corrections: need at least one training and one test sequence")
    if set(train) & set(test):
        raise ValueError(f"blind_corrections: sequences {sorted(set(train) & set(test))} are in both folds")
    runs = dict(runs or {})
    missing = [s for s in train + test if s not in runs]
    if missing:
        runs.update(vo_errors(root, missing, camera, progress))
    samples = CorrectionSamples.concatenate([
        correction_samples(runs[s]["gt_poses"], runs[s]["vo_poses"], dps, "all", s) for s in train])
    models = {"constant": ConstantCorrector().fit(samples), "linear": LinearCorrector().fit(samples)}
    out = {"train": train, "dps": list(dps), "test_dp": int(test_dp), "n_train_samples": len(samples),
           "test": {}, "reduction": {}}
    for s in test:
        vo, gt = runs[s]["vo_poses"], runs[s]["gt_poses"]
        # the non-overlapping windows are exactly the full windows that replace_trajectory corrects
        xi_hat = correction_samples(gt, vo, (test_dp,), "nonoverlapping", s).xi_vo
        rows = {"svo": scalar_errors(vo, gt)}
        for name, model in models.items():
            rows[name] = scalar_errors(replace_trajectory(vo, model.predict(xi_hat), test_dp), gt)
        out["test"][s] = rows
        out["reduction"][s] = {name: {"trans_pct": _reduction(rows["svo"]["seg_trans_pct"], rows[name]["seg_trans_pct"]),
                                      "rot_pct": _reduction(rows["svo"]["seg_rot_millideg_per_m"],
                                                            rows[name]["seg_rot_millideg_per_m"])}
                               for name in models}
    out["mean_reduction"] = {name: {k: metrics.finite_mean([out["reduction"][s][name][k] for s in test])
                                    for k in ("trans_pct", "rot_pct")} for name in models}
    return out


def scalar_errors(est, gt) -> dict:
    """The scalar errors of a trajectory that chapter 6 reports: segment errors (eq. 32), per-pair errors
    (frame gap 1), m-ATE (eq. 30) and the number of segments."""
    ev = metrics.evaluate_trajectory(est, gt)
    return {"seg_trans_pct": ev["seg_trans_pct"], "seg_rot_millideg_per_m": ev["seg_rot_millideg_per_m"],
            "pair_trans_pct": ev["rpe"]["1"]["trans_pct_pooled"], "pair_rot_deg": ev["rpe"]["1"]["rot_deg"],
            "m_ate_trans_m": ev["m_ate_trans_m"], "n_segments": ev["n_segments"]}
