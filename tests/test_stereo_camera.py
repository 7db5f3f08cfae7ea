"""Rectified stereo model: projection, triangulation and the Jacobians of eq. 28."""

from dataclasses import replace

import numpy as np
import pytest

from dpclite.geometry.lie import se3_exp
from dpclite.odometry.stereo_camera import StereoCamera, point_jacobian_left, reprojection_jacobian, transform_points

CAM = StereoCamera(fx=707.0912, fy=707.0912, cu=601.8873, cv=183.1104, b=0.5371)
# KITTI 06's colour pair: the right camera's centre is also off the left's by a few mm in y and z
CAM_COLOUR = StereoCamera(fx=707.0912, fy=707.0912, cu=601.8873, cv=183.1104, b=0.5354, by=-0.0033, bz=0.0029)
# ... measuring the right row too (libviso2's four numbers)
CAM_ROW = replace(CAM_COLOUR, right_row=True)


def random_points(rng, n):
    return np.column_stack([rng.uniform(-10, 10, n), rng.uniform(-2, 2, n), rng.uniform(3, 60, n)])


@pytest.mark.parametrize("cam", [CAM, CAM_COLOUR], ids=["collinear", "offset_centres"])
def test_triangulation_round_trip(rng, cam):
    p = random_points(rng, 200)
    y = cam.project(p)
    assert np.allclose(cam.triangulate(y), p, rtol=1e-12, atol=1e-10)
    assert np.allclose(cam.project(cam.triangulate(y)), y, atol=1e-9)


def test_right_projection_uses_the_right_camera_centre(rng):
    """uR is the pinhole projection from the right camera's own centre (b, by, bz)."""
    p = random_points(rng, 50)
    c = np.array([CAM_COLOUR.b, CAM_COLOUR.by, CAM_COLOUR.bz])
    pr = p - c  # the points in the right camera's frame (same rotation after rectification)
    uR = CAM_COLOUR.fx * pr[:, 0] / pr[:, 2] + CAM_COLOUR.cu
    assert np.allclose(CAM_COLOUR.project(p)[:, 2], uR, rtol=0, atol=1e-9)
    # ignoring bz would move uR by up to tenths of a pixel at these depths
    no_bz = replace(CAM_COLOUR, bz=0.0)
    assert np.abs(CAM_COLOUR.project(p)[:, 2] - no_bz.project(p)[:, 2]).max() > 0.05


def test_projection_is_rectified():
    y = CAM.project(np.array([1.0, 0.5, 10.0]))
    assert y[0] - y[2] == pytest.approx(CAM.fx * CAM.b / 10.0)  # disparity f b / Z


def test_triangulate_rejects_non_positive_disparity():
    with pytest.raises(ValueError, match="disparity"):
        CAM.triangulate(np.array([[100.0, 50.0, 100.5]]))


def test_depth_std_matches_perturbed_disparity(rng):
    z = np.array([5.0, 20.0, 50.0])
    d = CAM.fx * CAM.b / z
    dz = CAM.fx * CAM.b / (d - 1e-3) - z  # depth change for a 1e-3 px disparity error
    assert np.allclose(dz / 1e-3, CAM.depth_std(z), rtol=1e-3)


@pytest.mark.parametrize("cam", [CAM, CAM_COLOUR, CAM_ROW], ids=["collinear", "offset_centres", "right_row"])
def test_projection_jacobian_matches_finite_differences(rng, cam):
    p = random_points(rng, 20)
    J = cam.projection_jacobian(p)
    assert J.shape == (20, cam.measurement_size, 3)
    h = 1e-6
    for k in range(3):
        dp = np.zeros(3)
        dp[k] = h
        fd = (cam.project(p + dp) - cam.project(p - dp)) / (2 * h)
        assert np.allclose(J[:, :, k], fd, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("cam", [CAM, CAM_COLOUR, CAM_ROW], ids=["collinear", "offset_centres", "right_row"])
def test_reprojection_jacobian_left_perturbation_matches_finite_differences(rng, cam):
    p = random_points(rng, 20)
    T = se3_exp(np.array([0.1, -0.05, 1.2, 0.02, -0.03, 0.01]))
    G = reprojection_jacobian(cam, transform_points(T, p))
    h = 1e-6
    for k in range(6):
        d = np.zeros(6)
        d[k] = h
        plus = cam.project(transform_points(se3_exp(d) @ T, p))
        minus = cam.project(transform_points(se3_exp(-d) @ T, p))
        assert np.allclose(G[:, :, k], (plus - minus) / (2 * h), rtol=1e-5, atol=1e-5), f"column {k}"


def test_point_jacobian_is_I_minus_skew():
    q = np.array([1.0, 2.0, 3.0])
    J = point_jacobian_left(q)
    assert np.allclose(J[:, :3], np.eye(3))
    assert np.allclose(J[:, 3:] @ np.array([0.0, 0.0, 1.0]), np.cross([0.0, 0.0, 1.0], q))


def test_bad_camera_is_rejected():
    with pytest.raises(ValueError, match="b > 0"):
        StereoCamera(700.0, 700.0, 600.0, 180.0, -0.5)
    with pytest.raises(ValueError, match="mainly along x"):
        StereoCamera(700.0, 700.0, 600.0, 180.0, 0.5, bz=0.6)


class _FakeSequence:
    """The two methods ``StereoCamera.from_sequence`` reads, with a colour pair whose cameras
    have z offsets (as on real KITTI), so the P-matrix shortcut and the true centres differ."""

    def __init__(self):
        K = np.array([[700.0, 0, 600.0], [0, 700.0, 180.0], [0, 0, 1.0]])
        self.P = {0: np.hstack([K, np.zeros((3, 1))]), 1: np.hstack([K, K @ [[-0.54], [0], [0]]]),
                  2: np.hstack([K, K @ [[0.06], [0.001], [0.006]]]), 3: np.hstack([K, K @ [[-0.475], [-0.002], [0.003]]])}

    def K(self, cam):
        return self.P[cam][:, :3]

    def camera_centre(self, cam):
        return -np.linalg.solve(self.K(cam), self.P[cam][:, 3])


def test_colour_baseline_uses_true_camera_centres():
    seq = _FakeSequence()
    gray = StereoCamera.from_sequence(seq, "gray")
    colour = StereoCamera.from_sequence(seq, "colour")
    assert gray.b == pytest.approx(0.54)
    assert colour.b == pytest.approx(0.06 + 0.475)  # x offset of the centres
    assert colour.by == pytest.approx(0.003) and colour.bz == pytest.approx(0.003)  # y, z offsets too
    assert gray.by == 0.0 and gray.bz == 0.0
    shortcut = (seq.P[2][0, 3] - seq.P[3][0, 3]) / seq.P[2][0, 0]
    assert abs(shortcut - colour.b) > 1e-3  # the shortcut would be wrong here
    with pytest.raises(ValueError, match="camera"):
        StereoCamera.from_sequence(seq, "infrared")


# ---------------------------------------------------------------- the right row (libviso2's four numbers)


def test_right_row_projects_from_the_right_centre(rng):
    """vR is the right camera's own pinhole row; on the gray pair (no y/z offset) it equals vL."""
    p = random_points(rng, 50)
    y = CAM_ROW.project(p)
    assert y.shape == (50, 4) and CAM_ROW.measurement_size == 4 and CAM.measurement_size == 3
    pr = p - np.array([CAM_ROW.b, CAM_ROW.by, CAM_ROW.bz])
    assert np.allclose(y[:, 3], CAM_ROW.fy * pr[:, 1] / pr[:, 2] + CAM_ROW.cv, rtol=0, atol=1e-9)
    assert np.allclose(y[:, :3], CAM_COLOUR.project(p), rtol=0, atol=1e-12)  # the first three unchanged
    gray = replace(CAM, right_row=True).project(p)
    assert np.allclose(gray[:, 3], gray[:, 1], rtol=0, atol=1e-9)


def test_right_row_triangulates_from_the_left_row(rng):
    """The fourth number never moves the point: it is triangulated from (uL, vL, uR), as libviso2 does."""
    p = random_points(rng, 50)
    y = CAM_ROW.project(p)
    y_off = y.copy()
    y_off[:, 3] += 3.0
    assert np.allclose(CAM_ROW.triangulate(y_off), p, rtol=1e-12, atol=1e-10)
