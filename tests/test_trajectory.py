"""Tests of the trajectory algebra, ``dpclite.geometry.trajectory`` (chapter 3).

References are written here with plain loops and ``np.linalg.inv``; they share no code
with dpclite. (``resolve_frames`` is tested with the frame-range parser in test_cli.py.)
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dpclite.geometry.trajectory import (conjugate_into_camera, poses_from_relative, rebase, relative_from_poses,
                                         select_frames, trajectory_distances)


def rodrigues(axis_angle) -> np.ndarray:
    v = np.asarray(axis_angle, dtype=float)
    theta = np.linalg.norm(v)
    if theta < 1e-15:
        return np.eye(3)
    k = v / theta
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(theta) * K + (1 - math.cos(theta)) * K @ K


def pose(R, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def ry(a: float) -> np.ndarray:
    """Yaw: rotation about the camera's y axis (down in KITTI)."""
    return rodrigues([0.0, a, 0.0])


@pytest.fixture
def drive(rng) -> np.ndarray:
    """300 poses of a random 3D drive (about 1 m a frame), composed by a loop."""
    poses = [np.eye(4)]
    for _ in range(299):
        step = pose(rodrigues(rng.normal(0, [0.004, 0.02, 0.002])), [0.0, 0.0, rng.uniform(0.8, 1.2)])
        poses.append(poses[-1] @ step)
    return np.array(poses)


def test_poses_from_relative_and_back(drive):
    rel = [np.linalg.inv(drive[i]) @ drive[i + 1] for i in range(len(drive) - 1)]  # loop reference
    np.testing.assert_allclose(relative_from_poses(drive), rel, atol=1e-12)
    back = poses_from_relative(relative_from_poses(drive))
    assert back.shape == drive.shape
    np.testing.assert_allclose(back, drive, atol=1e-9)
    # composition order: T_0i = T_0,i-1 T_{i-1,i} (a step forward, then a turn, differs from the reverse)
    step, turn = pose(np.eye(3), [0, 0, 1.0]), pose(ry(0.5), [0, 0, 0])
    P = poses_from_relative(np.array([step, turn, step]))
    np.testing.assert_allclose(P[3], step @ turn @ step, atol=1e-15)
    np.testing.assert_allclose(P[3, :3, 3], [math.sin(0.5), 0, 1 + math.cos(0.5)], atol=1e-12)
    start = pose(ry(0.1), [1.0, 2.0, 3.0])
    np.testing.assert_allclose(poses_from_relative(np.array([step]), first=start)[1], start @ step)
    assert poses_from_relative(np.zeros((0, 4, 4))).shape == (1, 4, 4)
    np.testing.assert_array_equal(poses_from_relative([]), np.eye(4)[None])  # a one-frame VO run
    with pytest.raises(ValueError, match="relative motions"):
        poses_from_relative(drive[:, :3, :])
    with pytest.raises(ValueError, match="poses"):
        relative_from_poses(drive[:, :3, :])


def test_round_trip_of_rounded_ground_truth(drive):
    """KITTI's 7-digit rotations are not orthonormal: the true inverse still gives the poses back."""
    rounded = np.array([[[float(f"{x:.6e}") for x in row] for row in T] for T in drive])
    assert np.abs(np.swapaxes(rounded[:, :3, :3], 1, 2) @ rounded[:, :3, :3] - np.eye(3)).max() > 1e-8
    np.testing.assert_allclose(poses_from_relative(relative_from_poses(rounded), first=rounded[0]), rounded,
                               rtol=0, atol=1e-9)


def test_rebase(drive, rng):
    A = pose(rodrigues(rng.normal(0, 0.5, 3)), rng.normal(0, 10, 3))  # any start pose
    moved = A @ drive
    out = rebase(moved)
    np.testing.assert_allclose(out[0], np.eye(4), atol=1e-12)
    for i in (1, 50, 299):
        np.testing.assert_allclose(out[i], np.linalg.inv(moved[0]) @ moved[i], atol=1e-9)
    np.testing.assert_allclose(out, drive, atol=1e-9)  # re-basing undoes a common left factor


def test_select_frames(drive):
    a, b = 100, 250
    sub = select_frames(drive, a, b)
    assert sub.shape == (b - a, 4, 4)
    np.testing.assert_allclose(sub[0], np.eye(4), atol=1e-12)
    np.testing.assert_allclose(sub[10], np.linalg.inv(drive[a]) @ drive[a + 10], atol=1e-9)
    last = select_frames(drive, -20)  # Python slice semantics: the last 20 frames
    assert last.shape == (20, 4, 4)
    np.testing.assert_allclose(last[-1], np.linalg.inv(drive[-20]) @ drive[-1], atol=1e-9)
    with pytest.raises(ValueError, match="100:301"):
        select_frames(drive, 100, 301)
    with pytest.raises(ValueError, match="selects no frame"):
        select_frames(drive, 5, 3)


def test_conjugate_into_camera(drive):
    c2 = np.array([0.06, -0.001, 0.003])  # centre of camera 2 in camera-0 coordinates
    T_c2c0 = pose(np.eye(3), -c2)
    gt_c2 = conjugate_into_camera(drive, T_c2c0)
    # geometric meaning: the position of camera 2 at frame i, in camera 2 at frame 0
    for i in (0, 100, 299):
        world = drive[i] @ np.append(c2, 1.0)
        np.testing.assert_allclose(gt_c2[i, :3, 3], (T_c2c0 @ world)[:3], atol=1e-12)
        np.testing.assert_allclose(gt_c2[i, :3, :3], drive[i, :3, :3], atol=1e-12)
    np.testing.assert_allclose(gt_c2[0], np.eye(4), atol=1e-12)
    # the lever arm changes the path: positions differ by R_0i c2 - c2, up to |2 c2|
    offset = np.linalg.norm(gt_c2[:, :3, 3] - drive[:, :3, 3], axis=1)
    assert 1e-3 < offset.max() <= 2 * np.linalg.norm(c2) + 1e-12
    with pytest.raises(ValueError, match="4x4"):
        conjugate_into_camera(drive, np.eye(3))


def test_trajectory_distances(drive, rng):
    z = np.concatenate([[0.0], np.cumsum(rng.uniform(0.5, 1.5, 99))])
    line = np.array([pose(ry(rng.normal()), [0, 0, zi]) for zi in z])  # rotations do not count
    np.testing.assert_allclose(trajectory_distances(line), z, atol=1e-12)
    steps = [np.linalg.norm(drive[i + 1, :3, 3] - drive[i, :3, 3]) for i in range(len(drive) - 1)]
    np.testing.assert_allclose(trajectory_distances(drive), np.concatenate([[0.0], np.cumsum(steps)]), atol=1e-9)
