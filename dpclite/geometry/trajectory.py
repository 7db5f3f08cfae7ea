"""Trajectory algebra (numpy only): composing relative motions into poses and back,
re-basing, selecting frames, moving a trajectory into another camera of the rig, and
cumulative path length.

A trajectory is an ``[N, 4, 4]`` float64 array of poses ``T_0i`` (KITTI's ``poses/NN.txt``:
camera 0 at frame i in camera 0 at frame 0; notation in ``notebooks/00_notation.md``). The
relative motion between frames i and j is ``T_ij = T_0i^-1 T_0j``. The estimator
(:mod:`dpclite.odometry.vo`) composes its output with these functions and the scorer
(:mod:`dpclite.evaluation.metrics`) re-bases and selects with them; chapter 3 introduces them.
"""

from __future__ import annotations

import numpy as np

from dpclite.geometry.lie import se3_inv


def rebase(poses: np.ndarray) -> np.ndarray:
    """Re-express a trajectory relative to its first pose: ``T_0i <- T_00^-1 T_0i``."""
    poses = np.asarray(poses, dtype=np.float64)
    return se3_inv(poses[0]) @ poses


def poses_from_relative(relative, first: np.ndarray | None = None) -> np.ndarray:
    """Absolute poses from relative motions: ``T_0i = T_0,i-1 T_{i-1,i}``.

    ``relative``: ``[N-1, 4, 4]``, entry k the motion ``T_{k,k+1}`` (the frame-to-frame
    output of a VO, or :func:`relative_from_poses`); ``first``: ``T_00`` (default the
    identity, as in KITTI's pose files). Returns ``[N, 4, 4]`` float64. The inverse of
    :func:`relative_from_poses`.
    """
    rel = np.asarray(relative, dtype=np.float64)
    if rel.size == 0:  # no motion (e.g. an empty list): just the first pose
        rel = rel.reshape(0, 4, 4)
    if rel.ndim != 3 or rel.shape[1:] != (4, 4):
        raise ValueError(f"relative motions: expected shape [N-1, 4, 4], got {rel.shape}")
    out = np.empty((rel.shape[0] + 1, 4, 4))
    out[0] = np.eye(4) if first is None else np.asarray(first, dtype=np.float64)
    for k in range(rel.shape[0]):
        out[k + 1] = out[k] @ rel[k]
    return out


def relative_from_poses(poses) -> np.ndarray:
    """Frame-to-frame motions ``T_{i,i+1} = T_0i^-1 T_0,i+1`` of ``[N, 4, 4]`` poses: ``[N-1, 4, 4]``.

    A true matrix inverse (not ``se3_inv``), so that :func:`poses_from_relative` gives the
    poses back to rounding even for KITTI's 7-digit, not quite orthonormal rotations.
    """
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4) or poses.shape[0] < 1:
        raise ValueError(f"poses: expected shape [N, 4, 4] with N >= 1, got {poses.shape}")
    return np.linalg.inv(poses[:-1]) @ poses[1:]


def resolve_frames(frames, n: int, what: str = "the sequence") -> tuple[int, int]:
    """A frame range ``(a, b)`` with Python slice semantics, resolved against ``n`` frames.

    ``frames``: None (all frames) or ``(a, b)`` as :func:`dpclite.cli.parse_frames` returns
    it (``a`` or ``b`` may be None or negative, counted from the end as in a slice).
    Returns ``(a, b)`` with ``0 <= a < b <= n``. Unlike a slice, a range that reaches past
    the last frame or selects nothing is an error (ValueError naming ``what``), not a
    silently shorter run.
    """
    if frames is None:
        frames = (None, None)
    a, b = frames
    if (a is not None and not -n <= a < n) or (b is not None and not -n <= b <= n):
        raise ValueError(f"frame range {_text(a, b)} goes beyond the {n} frames of {what}")
    a, b, _ = slice(a, b).indices(n)
    if b <= a:
        raise ValueError(f"frame range {_text(*frames)} selects no frame of the {n} frames of {what}")
    return a, b


def _text(a, b) -> str:
    return f"{'' if a is None else a}:{'' if b is None else b}"


def select_frames(gt: np.ndarray, first: int | None, stop: int | None = None) -> np.ndarray:
    """Ground truth of frames ``first .. stop-1`` (Python slice, see :func:`resolve_frames`),
    re-based so that frame ``first`` is the identity."""
    gt = np.asarray(gt, dtype=np.float64)
    a, b = resolve_frames((first, stop), gt.shape[0], "the ground truth")
    return rebase(gt[a:b])


def conjugate_into_camera(poses: np.ndarray, T_cam_cam0: np.ndarray) -> np.ndarray:
    """Move a camera-0 trajectory into another rigidly attached camera.

    ``T_c,0i = T_cam_cam0 T_0i T_cam_cam0^-1``: the pose of camera ``cam`` at frame i in
    the frame of camera ``cam`` at frame 0 (KITTI's ground truth is camera 0's; a colour
    camera-2 trajectory is scored against the ground truth conjugated into camera 2).
    """
    T = np.asarray(T_cam_cam0, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"T_cam_cam0 must be 4x4, got {T.shape}")
    return T @ np.asarray(poses, dtype=np.float64) @ se3_inv(T)


def trajectory_distances(poses: np.ndarray) -> np.ndarray:
    """Cumulative path length (m) at every frame, from the positions (the devkit's ``trajectoryDistances``)."""
    t = np.asarray(poses, dtype=np.float64)[:, :3, 3]
    steps = np.linalg.norm(np.diff(t, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])
