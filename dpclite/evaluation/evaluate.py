"""``python -m dpclite evaluate``: score an estimated trajectory against KITTI ground truth.

Prints m-ATE (eq. 30), c-ATE (eq. 31), segment errors (eq. 32) and relative pose errors
(:mod:`dpclite.evaluation.metrics`, chapter 3) as a table, or as JSON with ``--json`` (NaN is
written as ``null``). Both files are in KITTI format (12 numbers a line, ``T_0i``).
``--segment-step N`` starts a segment every N frames: 10 (default) as the KITTI devkit,
1 as the authors' evaluation code; the JSON's ``seg_step`` and the table say which.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from dpclite.datasets import kitti
from dpclite.cli import frames_argument, parse_frames  # noqa: F401  (parse_frames: importable here too)
from dpclite.evaluation import metrics

if TYPE_CHECKING:
    from dpclite.odometry.vo import VOResult


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--gt", required=True, type=Path, help="ground-truth poses (KITTI poses/NN.txt, camera 0)")
    parser.add_argument("--est", required=True, type=Path, help="estimated poses, KITTI format")
    parser.add_argument("--calib", type=Path, help="calib.txt of the sequence (needed for --camera other than 0)")
    parser.add_argument("--camera", type=int, default=0, choices=(0, 1, 2, 3),
                        help="camera the estimate is of (default 0); the ground truth is moved into it")
    parser.add_argument("--frames", type=frames_argument, help="the estimate covers ground-truth frames a..b-1 ('a:b', Python slice; "
                                         "'a:' to the end); the ground truth is re-based at frame a")
    parser.add_argument("--segment-step", type=segment_step_argument, default=metrics.DEFAULT_STEP, metavar="N",
                        help=f"start a segment every N frames (default {metrics.DEFAULT_STEP}, as the KITTI devkit; "
                             f"{metrics.AUTHORS_STEP} starts one at every frame, as the authors' evaluation code, "
                             f"utiasSTARS/pyslam TrajectoryMetrics); reported as seg_step")
    parser.add_argument("--gaps", type=int, nargs="+", default=list(metrics.DEFAULT_GAPS),
                        help="frame gaps of the relative pose errors (default: 1 4)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def segment_step_argument(value: str) -> int:
    """``type=`` for ``--segment-step``: a positive integer, or argparse's one-line error."""
    try:
        return metrics.check_step(int(value))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{value!r}: expected a positive integer number of frames "
                                         f"({metrics.DEFAULT_STEP}: the KITTI devkit, {metrics.AUTHORS_STEP}: "
                                         f"every frame, as the authors' code)") from None


def T_cam_cam0_from_calib(calib: dict, cam: int, source: str = "calib") -> np.ndarray:
    """The camera-0-to-camera-``cam`` transform of a rectified rig, ``[I | K^-1 P[:, 3]]``,
    from a calib dict alone (``Sequence.T_cam_cam0`` from a parsed file)."""
    key = f"P{cam}"
    if key not in calib:
        raise ValueError(f"{source}: no {key} line")
    return kitti.T_cam_cam0_from_projection(calib[key])


def json_ready(value):
    """Replace NaN/inf by None (JSON null) and numpy scalars by Python ones, recursively."""
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def _fmt(x, spec=".4f") -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def _every(step: int) -> str:
    return "frame" if step == 1 else f"{step} frames"


def _step_source(step: int) -> str:
    if step == metrics.DEFAULT_STEP:
        return "as in the KITTI devkit"
    if step == metrics.AUTHORS_STEP:
        return "as in the authors' code"
    return "set by --segment-step"


def format_table(res: dict) -> str:
    """A readable multi-line summary of :func:`dpclite.evaluation.metrics.evaluate_trajectory`'s dict."""
    rng = res.get("frames")
    where = f" (ground-truth frames {rng[0]}..{rng[1] - 1})" if rng else ""
    cam = f", camera {res['camera']}" if res.get("camera") else ""
    lines = [f"frames scored: {res['n_frames']}{where}{cam}",
             "",
             "absolute trajectory error (no alignment)",
             f"  m-ATE (eq. 30)     translation {_fmt(res['m_ate_trans_m'])} m    rotation {_fmt(res['m_ate_rot_deg'])} deg",
             f"  c-ATE (eq. 31)     translation {_fmt(res['c_ate_trans_m'], '.2f')} m    rotation {_fmt(res['c_ate_rot_deg'], '.2f')} deg"
             "   (summed to the last frame)",
             "",
             f"segment errors (eq. 32; a segment starts every {_every(res['seg_step'])}, "
             f"{_step_source(res['seg_step'])}; {res['n_segments']} segments)"]
    if res["n_segments"]:
        lines += [f"  mean of per-length means (paper)  translation {_fmt(res['seg_trans_pct'])} %   "
                  f"rotation {_fmt(res['seg_rot_millideg_per_m'])} millideg/m ({_fmt(res['seg_rot_deg_per_m'], '.6f')} deg/m)",
                  f"  pooled over segments (devkit)     translation {_fmt(res['seg_trans_pct_pooled'])} %   "
                  f"rotation {_fmt(res['seg_rot_millideg_per_m_pooled'])} millideg/m ({_fmt(res['seg_rot_deg_per_m_pooled'], '.6f')} deg/m)",
                  "  length (m)   segments   translation (%)   rotation (millideg/m)"]
        for L, v in res["seg_per_length"].items():
            rot = v["rot_deg_per_m"]
            rot = 1000 * rot if isinstance(rot, float) and math.isfinite(rot) else None
            lines.append(f"  {L:>10}   {v['n_segments']:>8}   {_fmt(v['trans_pct']):>15}   {_fmt(rot):>21}")
    else:
        lines.append(f"  {res['seg_message']}")
    lines += ["", "relative pose errors (per frame pair)",
              "  gap (frames)   pairs   translation (% of GT distance: mean, pooled)   rotation (deg)"]
    for g, v in res["rpe"].items():
        both = f"{_fmt(v['trans_pct'])}, {_fmt(v['trans_pct_pooled'])}"
        lines.append(f"  {g:>12}   {v['n_pairs']:>5}   {both:>46}   {_fmt(v['rot_deg']):>14}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> dict:
    """Read the files named in ``args`` and return the metrics dict (errors name the file)."""
    gt = kitti.read_poses(args.gt)
    est = kitti.read_poses(args.est)
    frames = args.frames
    T = None
    if args.camera != 0:
        if args.calib is None:
            raise ValueError(f"--camera {args.camera} needs --calib (the offset of camera {args.camera} "
                             f"comes from its projection matrix P{args.camera})")
        T = T_cam_cam0_from_calib(kitti.read_calib(args.calib), args.camera, source=str(args.calib))
    try:
        res = metrics.evaluate_trajectory(est, gt, frames=frames, T_cam_cam0=T,
                                          step=getattr(args, "segment_step", metrics.DEFAULT_STEP),
                                          gaps=tuple(args.gaps))
    except ValueError as exc:
        raise ValueError(f"--est {args.est} vs --gt {args.gt}: {exc}") from None
    res["camera"] = args.camera
    return res


def main(args: argparse.Namespace) -> int:
    res = run(args)  # bad input raises; python -m dpclite prints one line and exits 2
    if args.json:
        print(json.dumps(json_ready(res), indent=2, allow_nan=False))
    else:
        print(format_table(res))
    return 0


def evaluate_vo(result: VOResult, seq) -> dict:
    """Per-pair and drift accuracy of a VO run (``dpclite.odometry.vo.VOResult``) against the sequence's ground truth.

    ``trans_pct``/``rot_deg``: mean per-pair (consecutive frames) translation error in %
    of the true step and rotation error in degrees; ``drift_pct``: end-point position
    error in % of the distance travelled (``distance_m``). Colour runs are compared with
    the ground truth moved into camera 2.
    """
    if seq.poses is None:
        raise ValueError(f"evaluate_vo: sequence {seq.seq_id} at {seq.root} has no ground-truth poses")
    gt = metrics.select_frames(seq.poses, *result.frames)
    if result.camera in ("colour", "color"):
        gt = metrics.conjugate_into_camera(gt, seq.T_cam_cam0(2))
    rpe = metrics.relative_pose_errors(result.poses, gt, gaps=(1,))[1]
    end_m = float(metrics.absolute_errors(result.poses, gt)[0][-1])
    dist = float(metrics.trajectory_distances(gt)[-1])
    return dict(trans_pct=rpe["trans_pct"], rot_deg=rpe["rot_deg"], drift_pct=100.0 * end_m / dist,
                distance_m=dist, end_error_m=end_m, n_flagged=result.n_flagged)
