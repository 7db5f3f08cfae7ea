"""How much of a drive's error could a correction that sees no image remove at best?

DPC-Net's premise (Sec. I) is that a classical estimator errs in a way that can be learned.
Its blind counterparts (``dpclite.learning.baselines``) learn the part of that error that needs
no image: a bias (``constant``) or an error linear in the VO's own estimate (``linear``).
Fitted on other drives, they remove what those drives share. Fitted on the very windows they
are scored on (in-sample, an oracle no real corrector has), they show the most any such
correction could remove of this drive's error: its *headroom*. A VO whose windows err by a
common bias has much; one whose errors are zero-mean noise and rare failures has little, and
then no corrector fitted elsewhere can remove much either. The in-sample fit is generous: it
also removes the mean error this drive happened to make (a random walk's drift, which a
correction fitted on other drives cannot know), so it bounds from above what a blind correction
fitted elsewhere removes; it is not what one would get.

- :func:`bias_share`: per component of the targets ``log(T*_i)`` (eq. 1), the share of their
  second moment that is their mean, i.e. what a constant removes of the targets' mean square;
- :func:`headroom`: the in-sample constant and linear corrections of one drive's
  non-overlapping windows (eq. 4), applied by replacement and by the pose graph (eqs. 21-25),
  and the share of the S-VO's segment errors (eq. 32) they remove; optionally on the drive with
  its worst motions first replaced by the true ones (``repair``, chapter 6), to see the
  headroom left once the gross failures are gone.

``python -m dpclite headroom --data ROOT --sequence NN ...`` prints it and writes ``--json``.
The functions are numpy only (no torch); the command reads the cached S-VO runs through
``dpclite.learning.dataset``, which loads torch.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from dpclite.evaluation import metrics
from dpclite.evaluation.ablation import repair_worst_motions, scalar_errors

#: The segment errors whose share removed is reported (translation %, rotation millideg/m).
SEGMENT_KEYS = ("seg_trans_pct", "seg_rot_millideg_per_m")
FUSES = ("none", "posegraph")
CORRECTORS = ("constant", "linear")
#: Out of sample on real KITTI: the share of libviso2's segment errors (translation, rotation; test
#: sequences 00, 02, 05) that a constant correction fitted on 05-10 removes, measured on the trajectories
#: the authors' lab released (chapter 6).
LIBVISO2_CONSTANT_REMOVED = {"00": (54, 67), "02": (59, 58), "05": (54, 74)}
#: Added to the diagonals of the in-sample Sigma_v and Sigma_c (m^2, rad^2): keeps the pose graph
#: well posed where a component never errs (an exact fit leaves zero residuals); far below any real VO's.
COVARIANCE_FLOOR = 1e-12


def bias_share(xi: np.ndarray) -> np.ndarray:
    """``mean(x)^2 / mean(x^2)`` per column of ``xi`` ``[N, 6]``: the share of each component's
    second moment that a constant correction removes (1 for a pure bias, 0 for zero-mean
    errors; NaN for a component that is always zero)."""
    xi = np.asarray(xi, dtype=np.float64)
    if xi.ndim != 2 or xi.shape[1] != 6 or xi.shape[0] < 1:
        raise ValueError(f"bias_share: expected targets [N, 6] with N >= 1, got {xi.shape}")
    second = (xi ** 2).mean(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(second > 0, xi.mean(axis=0) ** 2 / second, np.nan)


def headroom(gt_poses, vo_poses, dp: int = 4, repair: float = 0.0, seq_id: str = "") -> dict:
    """The in-sample blind corrections of one drive and the share of its S-VO error they remove.

    ``gt_poses``, ``vo_poses``: ``[M, 4, 4]`` poses of the same frames. ``dp``: the window length
    (the test dp: 4, or 3 on the distorted world). ``repair``: the fraction of the worst
    frame-to-frame motions replaced by the true ones before anything is fitted (0: none).
    ``seq_id``: the drive's name in error messages.

    Both correctors are fitted by least squares on the drive's own non-overlapping windows
    (the test windows of ``correct`` and ``paper``) and applied to them. The pose graph uses
    Sigma_v = the second moment of this drive's frame-to-frame VO errors and Sigma_c = that of
    the corrector's residuals on these windows: in-sample too (each plus
    :data:`COVARIANCE_FLOOR` on the diagonal).

    Returns ``{"dp", "repair", "n_repaired", "n_windows", "svo": {errors}, "constant" and
    "linear": {"none"|"posegraph": {errors, "removed_pct": [trans, rot]}}, "bias_share": [6]}``, the
    errors those of :func:`dpclite.evaluation.ablation.scalar_errors`;
    with ``repair`` > 0, ``svo`` is the repaired S-VO and the shares are of its errors.
    """
    from dpclite.fusion.posegraph import fuse_trajectory, replace_trajectory
    from dpclite.learning.baselines import ConstantCorrector, LinearCorrector
    from dpclite.learning.targets import correction_samples
    from dpclite.evaluation.tables import removed_pct
    from dpclite.learning.train import residual_covariance

    if not isinstance(dp, (int, np.integer)) or dp < 1:
        raise ValueError(f"headroom: dp must be a positive integer, got {dp!r}")
    if not (isinstance(repair, (int, float)) and 0 <= repair < 1):
        raise ValueError(f"headroom: repair must be a fraction in [0, 1), got {repair!r}")
    gt = np.asarray(gt_poses, dtype=np.float64)
    vo, n_repaired = repair_worst_motions(vo_poses, gt, repair)
    windows = correction_samples(gt, vo, (int(dp),), "nonoverlapping", seq_id=seq_id, min_samples=7)
    steps = correction_samples(gt, vo, (1,), "all", seq_id=seq_id).xi_target
    floor = COVARIANCE_FLOOR * np.eye(6)
    sigma_v = steps.T @ steps / len(steps) + floor
    svo = scalar_errors(vo, gt)
    out = {"dp": int(dp), "repair": float(repair), "n_repaired": int(n_repaired), "n_windows": len(windows),
           "svo": svo, "bias_share": bias_share(windows.xi_target).tolist()}
    for name, model in zip(CORRECTORS, (ConstantCorrector(), LinearCorrector())):
        xi = model.fit(windows).predict(windows.xi_vo)
        sigma_c = np.asarray(residual_covariance(xi, windows.T_target)) + floor
        rows = {"none": replace_trajectory(vo, xi, int(dp)),
                "posegraph": fuse_trajectory(vo, xi, int(dp), sigma_v, sigma_c)}
        out[name] = {fuse: {**(e := scalar_errors(poses, gt)), "removed_pct": [removed_pct(svo[k], e[k]) for k in SEGMENT_KEYS]}
                     for fuse, poses in rows.items()}
    return out


def mean_removed(results: list[dict]) -> dict:
    """``{"constant"|"linear": {fuse: [trans, rot]}}``: the mean share removed over drives (finite ones)."""
    return {name: {fuse: [metrics.finite_mean([r[name][fuse]["removed_pct"][j] for r in results])
                          for j in range(len(SEGMENT_KEYS))] for fuse in FUSES}
            for name in CORRECTORS}


def measure(drives, dp: int = 4, repair: float = 0.01) -> dict:
    """:func:`headroom` of each drive (anything with ``seq_id``, ``gt`` and ``vo``, such as
    :class:`dpclite.learning.dataset.SequenceData`), as it is and, with ``repair`` > 0, repaired.

    Returns ``{"dp", "repair", "sequences": {seq_id: {"as_is": ..., "repaired": ...}}, "mean": {tag:
    :func:`mean_removed`}}``.
    """
    tags = {"as_is": 0.0, **({"repaired": repair} if repair > 0 else {})}
    seqs = {d.seq_id: {tag: headroom(d.gt, d.vo, dp, f, d.seq_id) for tag, f in tags.items()} for d in drives}
    return {"dp": dp, "repair": repair, "sequences": seqs,
            "mean": {tag: mean_removed([v[tag] for v in seqs.values()]) for tag in tags}}


# --------------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, type=Path, help="dataset root (KITTI layout)")
    parser.add_argument("--sequence", required=True, nargs="+", metavar="NN", help="the drives to measure")
    parser.add_argument("--dp", type=int, default=4, help="window length (default 4; 3 on the distorted world)")
    parser.add_argument("--repair", type=float, default=0.01, metavar="FRACTION",
                        help="also measure each drive with this fraction of its worst motions replaced by the "
                             "true ones (default 0.01; 0 skips it)")
    parser.add_argument("--json", type=Path, default=None, metavar="OUT.json", help="write every number here")


def main(args: argparse.Namespace) -> int:
    from dpclite.evaluation.evaluate import json_ready
    from dpclite.learning.dataset import load_sequences

    if args.dp < 1:
        raise ValueError(f"--dp must be >= 1, got {args.dp}")
    if not 0 <= args.repair < 1:
        raise ValueError(f"--repair must be a fraction in [0, 1), got {args.repair}")
    drives = load_sequences(args.data, args.sequence, None, progress=True)  # names a missing sequence
    try:
        doc = {"data": str(args.data), **measure(drives, args.dp, args.repair)}
    except ValueError as err:
        raise ValueError(f"{args.data}: {err}") from None
    print(f"headroom of the blind corrections, fitted in-sample (an oracle) on the dp {args.dp} windows: "
          "share of the S-VO's segment errors removed, translation / rotation %")
    for tag, m in doc["mean"].items():
        print("as is:" if tag == "as_is" else f"worst {100 * args.repair:g} % of motions repaired:")
        for s, v in doc["sequences"].items():
            row = v[tag]
            cells = "  ".join(f"{name} {fuse} {_pair(row[name][fuse]['removed_pct'])}"
                              for name in CORRECTORS for fuse in FUSES)
            print(f"  {s}: S-VO {_pair([row['svo'][k] for k in SEGMENT_KEYS], '.2f')}  {cells}")
        if len(doc["sequences"]) > 1:
            print("  mean: " + "  ".join(f"{name} {fuse} {_pair(m[name][fuse])}" for name in CORRECTORS for fuse in FUSES))
    if args.json:
        args.json.write_text(json.dumps(json_ready(doc), indent=1, allow_nan=False) + "\n")
        print(f"wrote {args.json}", file=sys.stderr)
    return 0


def _pair(values, spec="+.0f") -> str:
    return " / ".join("n/a" if not math.isfinite(v) else format(v, spec) for v in values)
