"""Tests of dpclite.datasets.distortion: eq. 29, its iterative inverse, the image warp and the blank-free crop."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from dpclite import kitti
from dpclite.distortion import (KAPPA, RadialDistortion, distort_dataset, distort_points, for_camera, undistort_points,
                                undistort_points_opencv)

# half-resolution KITTI-06 intrinsics (the synthetic default) and the full-resolution ones
K_HALF = np.array([[353.5456, 0.0, 300.69365], [0.0, 353.5456, 91.3052], [0.0, 0.0, 1.0]])
SIZE_HALF = (613, 185)
K_FULL = np.array([[707.0912, 0.0, 601.8873], [0.0, 707.0912, 183.1104], [0.0, 0.0, 1.0]])
SIZE_FULL = (1226, 370)
# a tiny camera with the same field of view (one tenth of the half resolution, pixel centres kept):
# its maps take milliseconds, for the tests that are about files and errors rather than the warp
SIZE_TINY = (61, 18)
K_TINY = np.array([[K_HALF[0, 0] / 10, 0.0, (K_HALF[0, 2] + 0.5) / 10 - 0.5],
                   [0.0, K_HALF[1, 1] / 10, (K_HALF[1, 2] + 0.5) / 10 - 0.5], [0.0, 0.0, 1.0]])


def test_distort_points_is_eq29(rng):
    """The package against eq. 29 written out component by component (r = sqrt(x_n^2 + y_n^2))
    and against OpenCV's forward plumb-bob model (cv2.projectPoints, distCoeffs k1, k2, 0, 0, k3)."""
    xn = rng.uniform(-0.9, 0.9, (100, 2))
    k1, k2, k3 = KAPPA
    x, y = xn[:, 0], xn[:, 1]
    r = np.sqrt(x ** 2 + y ** 2)
    factor = 1 + k1 * r ** 2 + k2 * r ** 4 + k3 * r ** 6
    expected = np.stack([factor * x, factor * y], axis=1)
    np.testing.assert_allclose(distort_points(xn), expected, rtol=0, atol=1e-15)
    rays = np.column_stack([xn, np.ones(len(xn))])
    projected, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), np.eye(3), np.array([k1, k2, 0.0, 0.0, k3]))
    np.testing.assert_allclose(distort_points(xn), projected.reshape(-1, 2), rtol=0, atol=1e-14)
    np.testing.assert_array_equal(distort_points(np.zeros((1, 2))), 0.0)


@pytest.mark.parametrize("K,size", [(K_HALF, SIZE_HALF), (K_FULL, SIZE_FULL)])
def test_undistort_points_agrees_with_opencv(rng, K, size):
    """Inside the image (every distorted pixel, corners included) the Newton inverse and OpenCV's
    iterative undistortPoints (COUNT + EPS, 100 iterations, eps 1e-12) agree to 1e-6 px."""
    W, H = size
    u = np.concatenate([rng.uniform(-0.5, W - 0.5, 5000), [-0.5, W - 0.5, -0.5, W - 0.5]])
    v = np.concatenate([rng.uniform(-0.5, H - 0.5, 5000), [-0.5, -0.5, H - 0.5, H - 0.5]])
    xd = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]], axis=1)
    ours, reference = undistort_points(xd), undistort_points_opencv(xd)
    assert np.abs(ours - reference).max() * K[0, 0] < 1e-6
    assert np.abs(ours - xd).max() * K[0, 0] > 10  # the field is strongly distorted: the check has teeth


@pytest.mark.parametrize("K,size", [(K_HALF, SIZE_HALF), (K_FULL, SIZE_FULL)])
def test_iterative_inverse_round_trips_to_1e6_px(rng, K, size):
    W, H = size
    f = K[0, 0]
    # distorted pixels anywhere in the image (and beyond its corners) -> undistort -> distort again
    u = rng.uniform(-0.2 * W, 1.2 * W, 5000)
    v = rng.uniform(-0.2 * H, 1.2 * H, 5000)
    xd = np.stack([(u - K[0, 2]) / f, (v - K[1, 2]) / f], axis=1)
    back = distort_points(undistort_points(xd))
    assert np.abs(back - xd).max() * f < 1e-6
    # and the other way round: undistorted -> distorted -> undistorted
    xn = rng.uniform(-0.9, 0.9, (5000, 2))
    again = undistort_points(distort_points(xn))
    assert np.abs(again - xn).max() * f < 1e-6
    # the centre is a fixed point
    np.testing.assert_array_equal(undistort_points(np.zeros((3, 2))), 0.0)


def test_inverse_refuses_a_folding_model():
    with pytest.raises(ValueError, match="not invertible"):
        undistort_points(np.array([[1.5, 0.0]]), kappa=(-1.0, 0.0, 0.0))


def test_straight_line_bows_as_barrel_distortion_says():
    """k1 < 0 (barrel): the ends of an off-centre straight line move further towards the centre
    than its middle, so the line bows away from the centre (its middle is the farthest point)."""
    for y in (0.15, -0.2):
        x = np.linspace(-0.8, 0.8, 33)
        line = np.stack([x, np.full_like(x, y)], axis=1)
        bent = distort_points(line)
        dist = np.abs(bent[:, 1])  # distance from the horizontal axis through the centre
        mid = len(x) // 2
        assert np.all(np.diff(dist[:mid + 1]) > 0) and np.all(np.diff(dist[mid:]) < 0)
        assert dist[mid] < abs(y)  # every point moved towards the centre (contraction)
        # the bending is symmetric and strictly inside the undistorted line
        np.testing.assert_allclose(dist, dist[::-1], atol=1e-15)
    # pincushion (k1 > 0) bows the other way: the ends are farthest from the axis
    bent = distort_points(np.stack([np.linspace(-0.8, 0.8, 33), np.full(33, 0.15)], 1), kappa=(0.3, 0, 0))
    assert np.abs(bent[0, 1]) > np.abs(bent[16, 1])


@pytest.mark.slow
def test_image_warp_moves_a_line_where_eq29_says():
    """The image-level warp (remap) agrees with eq. 29 on points: a rendered straight line lands
    on the predicted curve, so the maps point in the right direction (not the inverse)."""
    model = RadialDistortion(K_HALF, SIZE_HALF)
    W, H = SIZE_HALF
    v0 = 30.0
    # a soft horizontal line (Gaussian profile, sigma 1.5 px) at row v0 of the rectified image
    rows = np.arange(H, dtype=np.float64)[:, None]
    img = np.repeat(np.exp(-(rows - v0) ** 2 / (2 * 1.5 ** 2)), W, axis=1)
    out = model.distort((img * 200).astype(np.float32))
    f, cx, cy = K_HALF[0, 0], K_HALF[0, 2], K_HALF[1, 2]
    checked = 0
    for u_d in range(40, W - 40, 25):
        # predicted distorted row of the line at column u_d: solve along the column via eq. 29
        x_line = np.linspace(-1.2, 1.2, 20001)
        d = distort_points(np.stack([x_line, np.full_like(x_line, (v0 - cy) / f)], axis=1))
        k = np.argmin(np.abs(d[:, 0] * f + cx - u_d))
        v_pred = d[k, 1] * f + cy
        col = out[:, u_d].astype(np.float64)
        if col.max() < 100:  # the line is outside the distorted picture here
            continue
        lo, hi = int(v_pred) - 6, int(v_pred) + 7
        w = col[lo:hi]
        v_meas = (w * np.arange(lo, hi)).sum() / w.sum()
        assert abs(v_meas - v_pred) < 0.1, (u_d, v_meas, v_pred)
        checked += 1
    assert checked >= 15


@pytest.mark.slow
@pytest.mark.parametrize("K,size", [(K_HALF, SIZE_HALF), (K_FULL, SIZE_FULL)])
def test_crop_leaves_no_blank_pixel_and_is_largest(K, size):
    model = for_camera(K, size)
    W, H = size
    white = np.full((H, W), 255, np.uint8)
    distorted = model.distort(white)
    assert (distorted == 0).any()  # barrel distortion leaves a blank border ...
    assert model.apply(white).min() == 255  # ... which the crop removes entirely
    left, top, right, bottom = model.crop
    assert 0 < right - left < W + 1 and 0 < bottom - top < H + 1
    # centred on the principal point
    assert abs((left + right) / 2 - K[0, 2]) < 1e-9 and abs((top + bottom) / 2 - K[1, 2]) < 1e-9
    # maximal: the crop grown by 2 % in either direction shows blank pixels
    a, b = (right - left) / 2, (bottom - top) / 2
    assert not model._valid(a * 1.02, b) and not model._valid(a, b * 1.02)


def test_apply_rejects_wrong_size():
    model = for_camera(K_TINY, SIZE_TINY)
    with pytest.raises(ValueError, match="100x90.*61x18"):
        model.apply(np.zeros((90, 100), np.uint8))


def test_distort_dataset_keeps_layout_and_calibration(tmp_path, rng):
    src = tmp_path / "src"
    P0 = np.column_stack([K_TINY, np.zeros(3)])
    P1 = np.column_stack([K_TINY, [-0.537 * K_TINY[0, 0], 0, 0]])
    folder = src / "sequences" / "00"
    kitti.write_calib(folder / "calib.txt", {"P0": P0, "P1": P1})
    kitti.write_times(folder / "times.txt", np.arange(3) / 10)
    poses = np.tile(np.eye(4), (3, 1, 1))
    poses[:, 2, 3] = np.arange(3)
    kitti.write_poses(src / "poses" / "00.txt", poses)
    for cam in (0, 1):
        (folder / f"image_{cam}").mkdir(parents=True)
        for i in range(3):
            cv2.imwrite(str(folder / f"image_{cam}" / f"{i:06d}.png"),
                        rng.integers(0, 256, (SIZE_TINY[1], SIZE_TINY[0]), dtype=np.uint8))
    out = distort_dataset(src, tmp_path / "out")
    seq = kitti.Sequence(out, "00")
    original = kitti.Sequence(src, "00")
    assert seq.n_frames == 3 and seq.image_size == SIZE_TINY
    assert (out / "sequences" / "00" / "calib.txt").read_text() == (folder / "calib.txt").read_text()
    np.testing.assert_array_equal(seq.poses, original.poses)
    model = for_camera(K_TINY, SIZE_TINY)
    np.testing.assert_array_equal(seq.image(1, 1), model.apply(original.image(1, 1)))
    # cached: a second call with the same arguments writes nothing
    stamp = (out / "sequences" / "00" / "image_0" / "000000.png").stat().st_mtime_ns
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["kappa"] == list(KAPPA)
    distort_dataset(src, tmp_path / "out")
    assert (out / "sequences" / "00" / "image_0" / "000000.png").stat().st_mtime_ns == stamp
    # a regenerated source (here one frame fewer) is noticed, and no stale frame is left behind
    (folder / "image_0" / "000002.png").unlink()
    (folder / "image_1" / "000002.png").unlink()
    distort_dataset(src, tmp_path / "out")
    assert kitti.Sequence(out, "00").n_frames == 2
    # an interrupted copy (its manifest not yet written) is ours: the next call finishes it, not refuses it
    (out / "manifest.json").unlink()
    (out / "sequences" / "00" / "image_1" / "000001.png").unlink()
    assert kitti.Sequence(distort_dataset(src, tmp_path / "out"), "00").frames_available(1) == 2
    # a foreign non-empty folder is not written into
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="foreign"):
        distort_dataset(src, tmp_path / "foreign")


def test_sequences_distorted_side_by_side_are_the_same_bytes(tmp_path, rng, monkeypatch):
    src = tmp_path / "src"
    P0 = np.column_stack([K_TINY, np.zeros(3)])
    P1 = np.column_stack([K_TINY, [-0.537 * K_TINY[0, 0], 0, 0]])
    for seq in ("00", "01", "02"):
        folder = src / "sequences" / seq
        kitti.write_calib(folder / "calib.txt", {"P0": P0, "P1": P1})
        kitti.write_times(folder / "times.txt", np.arange(2) / 10)
        for cam in (0, 1):
            (folder / f"image_{cam}").mkdir(parents=True)
            for i in range(2):
                cv2.imwrite(str(folder / f"image_{cam}" / f"{i:06d}.png"),
                            rng.integers(0, 256, (SIZE_TINY[1], SIZE_TINY[0]), dtype=np.uint8))
    monkeypatch.setenv("DPCLITE_WORKERS", "1")
    one = distort_dataset(src, tmp_path / "one")
    monkeypatch.setenv("DPCLITE_WORKERS", "2")
    two = distort_dataset(src, tmp_path / "two")
    files = sorted(p.relative_to(one) for p in one.rglob("*.png"))
    assert len(files) == 3 * 2 * 2
    assert files == sorted(p.relative_to(two) for p in two.rglob("*.png"))
    assert all((one / f).read_bytes() == (two / f).read_bytes() for f in files)
    m1, m2 = (json.loads((r / "manifest.json").read_text()) for r in (one, two))
    assert m1["summary"] == m2["summary"] and list(m2["summary"]) == ["00", "01", "02"]
