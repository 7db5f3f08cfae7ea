"""``python -m dpclite correct``: apply a trained corrector to a sequence's S-VO.

The sequence is cut into non-overlapping windows ``i = 0, dp, 2dp, ...`` (the test dp:
4, or 3 on distorted images); the corrector predicts each window's ``xi`` and the
corrected estimate of the window is ``exp(xi^) That_{i,i+dp}`` (eq. 4). Two ways to put
them back into a full-rate trajectory:

- ``--fuse none``: replacement (beyond the paper, whose corrections are fused by the pose graph): each window's ``That_{i,i+dp}`` is replaced by the
  corrected one and the frames inside a window follow the VO;
- ``--fuse posegraph`` (default): the correction and the window's VO motions are fused
  by pose-graph relaxation (eqs. 21-25, :mod:`dpclite.fusion.posegraph`).

Several models of one kind (``--model A.pt B.pt``, e.g. trained with other seeds) correct with
the mean of their corrections (beyond the paper, :mod:`dpclite.learning.ensemble`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from dpclite.learning.checkpoint import LoadedCorrector, load_corrector
from dpclite.learning.ensemble import EnsembleCorrector


def apply_corrections(vo_poses: np.ndarray, dp: int, xi: np.ndarray,
                      fuse: str = "none", sigma_v=None, sigma_c=None) -> np.ndarray:
    """The corrected full-rate trajectory ``[N, 4, 4]`` from the VO poses and each window's ``xi``."""
    from dpclite.fusion import posegraph

    if fuse == "none":
        return posegraph.replace_trajectory(vo_poses, xi, dp)
    if fuse == "posegraph":
        return posegraph.fuse_trajectory(vo_poses, xi, dp, sigma_v, sigma_c)
    raise ValueError(f"--fuse must be posegraph or none, got {fuse!r}")


def correct_sequence(corrector: LoadedCorrector, data, dp: int, fuse: str = "posegraph", sigma_v: str = "training",
                     shuffle_images: np.random.Generator | None = None):
    """Correct one sequence (a :class:`dpclite.learning.dataset.SequenceData`; its frames must
    be of the model's camera and size when the corrector sees images).

    ``shuffle_images``: a generator that permutes the image quads among the windows (the
    shuffled-images control: the same corrector, each window shown another window's images;
    a corrector that sees no image is unchanged by it).
    Returns ``(poses [N, 4, 4], samples, xi [n, 6])``: the corrected trajectory, the test
    windows (non-overlapping, length ``dp``) and each window's predicted correction.
    """
    samples = data.samples((dp,), "nonoverlapping")
    frames = {data.seq_id: data.frames} if corrector.sees_images else None
    xi = corrector.predict(samples, frames, shuffle_images=shuffle_images)
    sv, sc = fusion_covariances(corrector, data, sigma_v) if fuse == "posegraph" else (None, None)
    return apply_corrections(data.vo, dp, xi, fuse, sv, sc), samples, xi


# --------------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, type=Path, help="dataset root (KITTI layout)")
    parser.add_argument("--sequence", required=True, metavar="NN")
    parser.add_argument("--model", required=True, type=Path, nargs="+", metavar="MODEL.pt",
                        help="from python -m dpclite train; several of one kind (e.g. trained with other --seed): "
                             "their mean correction (beyond the paper, dpclite.learning.ensemble)")
    parser.add_argument("--dp", type=int, default=4, help="test window length (default 4; the paper uses 3 when distorted)")
    parser.add_argument("--camera", default=None, choices=["gray", "colour"],
                        help="images the network sees (default: the model's; another is an error)")
    parser.add_argument("--size", default=None, help="network input HxW (default: the model's; another is an error)")
    parser.add_argument("--fuse", default="posegraph", choices=["posegraph", "none"],
                        help="pose-graph relaxation (eqs. 21-25, the paper's) or replacement of each window's motion (beyond the paper)")
    parser.add_argument("--sigma-v", default="training", choices=["training", "vo"],
                        help="pose-graph VO covariances: the spread of the VO's errors on the training sequences "
                             "(default) or the VO's own per-frame covariances (which count only pixel noise: on the "
                             "distorted world they are about 30x too small in translation, and fusion then ignores "
                             "the correction)")
    parser.add_argument("--out", required=True, type=Path, metavar="CORRECTED.txt", help="KITTI-format poses")
    parser.add_argument("--stats", default=None, type=Path, metavar="STATS.json", help="every window's predicted xi")


def main(args: argparse.Namespace) -> int:
    from dpclite.datasets.kitti import write_poses
    from dpclite.learning.dataset import load_sequence
    from dpclite.learning.images import parse_hw

    if args.dp < 1:
        raise ValueError(f"--dp must be >= 1, got {args.dp}")
    members = [load_corrector(path) for path in args.model]
    corrector = members[0] if len(members) == 1 else EnsembleCorrector(members)
    model_name = " + ".join(map(str, args.model))
    from dpclite.learning.dpcnet import PRESETS

    camera, size = corrector.camera or "colour", corrector.size or PRESETS["small"].input_size
    if args.camera is not None and corrector.sees_images and args.camera != camera:
        raise ValueError(f"--camera {args.camera}: {model_name} was trained on the {camera} images")
    if args.size is not None and corrector.sees_images and parse_hw(args.size) != tuple(size):
        raise ValueError(f"--size {args.size}: {model_name} was trained on {size[0]}x{size[1]} images")
    data = load_sequence(args.data, args.sequence, camera if corrector.sees_images else None, tuple(size),
                         progress=True)
    poses, samples, xi = correct_sequence(corrector, data, args.dp, args.fuse, args.sigma_v)
    write_poses(args.out, poses)
    if args.stats:
        args.stats.write_text(json.dumps(dict(model=model_name, models=list(map(str, args.model)),
                                              kind=corrector.kind, target=corrector.target,
                                              sequence=data.seq_id, dp=args.dp, fuse=args.fuse,
                                              windows=[dict(start=int(s), xi=x.tolist())
                                                       for s, x in zip(samples.start, xi)]), indent=1))
    print(f"wrote {len(poses)} corrected poses of sequence {data.seq_id} to {args.out} "
          f"({len(samples)} windows of dp {args.dp}, {corrector.kind}"
          + (f", the mean of {len(members)} models" if len(members) > 1 else "") + f", fuse {args.fuse})", file=sys.stderr)
    return 0


BRIDGED_VARIANCE = 1.0  # m^2 / rad^2: a VO motion without a covariance (bridged frame) is barely trusted


def fusion_covariances(corrector: LoadedCorrector, data, sigma_v: str = "training", sigma_v_scale: float = 1.0):
    """Sigma_v (eq. 23) and Sigma_c (eq. 24) of the pose graph, measured rather than guessed.

    ``sigma_v="vo"``: the VO's own per-frame covariances (inverse Gauss-Newton Hessian scaled
    by the residual variance); frames without one (the first, bridged ones) get
    ``BRIDGED_VARIANCE`` on the diagonal. ``"training"``: the spread of the VO's frame-to-frame
    errors on the training sequences (stored with the model). ``sigma_v_scale``: a factor on
    Sigma_v (default 1; an inflation chosen on the validation sequence, never on a test one,
    for VO errors that are correlated across a window, chapter 8). Sigma_c: the second moment
    of the corrector's residuals on the validation sequence (stored with the model; for a pose
    corrector, the training targets' covariance when the validation set was too small).
    """
    p = corrector.payload
    scale = float(sigma_v_scale)
    if not (np.isfinite(scale) and scale > 0.0):
        raise ValueError(f"sigma_v_scale must be a positive number, got {sigma_v_scale!r}")
    if sigma_v == "vo":
        if data.vo_covariances is None:
            raise ValueError(f"sequence {data.seq_id}: the VO gave no covariances; use --sigma-v training")
        sv = np.array(data.vo_covariances[1:], dtype=np.float64)
        bad = ~np.isfinite(sv).all(axis=(1, 2))
        sv[bad] = BRIDGED_VARIANCE * np.eye(6)
    elif sigma_v == "training":
        if p.get("vo_error_covariance") is None:
            raise ValueError(f"{corrector.source}: no training VO error covariance stored; use --sigma-v vo")
        sv = np.asarray(p["vo_error_covariance"])
    else:
        raise ValueError(f"--sigma-v must be vo or training, got {sigma_v!r}")
    sc = p.get("residual_covariance")
    if sc is None and corrector.target == "pose":  # the training targets' Sigma is the pose graph's 6x6 only for pose
        sc = p.get("covariance")
    if sc is None:
        raise ValueError(f"{corrector.source}: no correction covariance stored; use --fuse none")
    return scale * sv, np.asarray(sc)
