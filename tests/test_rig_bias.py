"""The steady roll an in-plane rotation of the right image puts into the four-number S-VO (chapter 6)."""

from dataclasses import replace

import numpy as np
import pytest

from dpclite.odometry.rig_bias import (closed_form_roll, course_camera, image_points, rig_measurements, standstill_error,
                                       street_points)
from dpclite.odometry.stereo_camera import StereoCamera

CAM = StereoCamera(fx=353.5, fy=353.5, cu=300.7, cv=91.3, b=0.537)  # KITTI's gray pair at half resolution


def test_a_perfect_rig_measures_what_the_model_predicts(rng):
    p = street_points(rng, 50)
    assert np.allclose(rig_measurements(CAM, p, (0, 0, 0)), replace(CAM, right_row=True).project(p), atol=1e-9)


def test_an_in_plane_rotation_tilts_the_right_rows(rng):
    """vR - vL ~ a (uR - cu): the rows tilt by the angle (to first order; by the right camera's columns)."""
    p = street_points(rng, 200)
    a = 5e-4
    y = rig_measurements(CAM, p, (0, 0, a))
    assert np.allclose(y[:, 3] - y[:, 1], a * (y[:, 2] - CAM.cu), atol=2e-3)


@pytest.mark.parametrize("angle", [5e-4, -3e-4])
def test_right_row_turns_an_in_plane_rotation_into_a_steady_roll(angle):
    """Standing still, the three-number solve sees nothing (the error is the same at both frames), the
    four-number one rolls by a little under a / 2 (the rolled columns must also fit, so the image's
    spread in rows takes a share) and does not pitch or yaw."""
    e3 = standstill_error(CAM, (0.0, 0.0, angle), right_row=False)
    assert np.abs(e3).max() < 1e-9
    e4 = standstill_error(CAM, (0.0, 0.0, angle))
    assert 0.4 < e4[5] / angle < 0.5, e4
    assert np.abs(e4[3:5]).max() < 0.02 * abs(angle)


def test_the_roll_does_not_depend_on_the_scene(rng):
    """A calibration error: the same roll (within a few %) whatever points the street happens to offer."""
    rolls = [standstill_error(CAM, (0, 0, 5e-4), points=street_points(np.random.default_rng(s)))[5] for s in range(5)]
    assert np.ptp(rolls) < 0.05 * np.mean(rolls)


def test_closed_form_roll_limits_and_sums():
    """a/2 for a wide image, a/4 for a square one centred on its principal point, and the sums by hand."""
    a = -5e-4
    assert closed_form_roll(2001, 1, 1000.0, 0.0, a) == pytest.approx(a / 2, rel=1e-12)  # one row: all x
    assert closed_form_roll(101, 101, 50.0, 50.0, a) == pytest.approx(a / 4, rel=1e-12)
    u, v = np.meshgrid(np.arange(7), np.arange(3))
    x2, y2 = ((u - 2.5) ** 2).sum(), ((v - 1.2) ** 2).sum()
    assert closed_form_roll(7, 3, 2.5, 1.2, a) == pytest.approx(a / 2 * x2 / (x2 + y2), rel=1e-12)


def test_course_camera_is_kittis_gray_pair_at_half_resolution():
    cam, size = course_camera()
    assert size == (613, 185)
    assert (cam.fx, cam.cu, cam.cv) == pytest.approx((353.5456, 300.69365, 91.3052))
    assert cam.b == pytest.approx(0.5372, abs=1e-4)  # KITTI's 0.54 m baseline


@pytest.mark.parametrize("size", [(613, 185), (613, 613)])
def test_closed_form_roll_is_what_the_solve_gives(size):
    """The first-order derivation agrees with the exact solve (eq. 28) for points spread over the image.
    Tolerance: with n = 2000 uniform points, Σx² and Σy² each scatter by 0.89/sqrt(n) = 2 %, so the
    ratio Σx²/(Σx²+Σy²) = q scatters by (1 - q) sqrt(2) 2 %: 0.24 % for the course's 613 x 185
    image (q = 0.92), 1.4 % for a square one (q = 0.5); 4 of those, rounded up."""
    W, H = size
    cam, _ = course_camera()
    cam = replace(cam, cv=(H - 1) / 2)
    a = -5e-4
    e = standstill_error(cam, (0.0, 0.0, a), points=image_points(cam, W, H, np.random.default_rng(7)))
    r = closed_form_roll(W, H, cam.cu, cam.cv, a)
    assert e[5] == pytest.approx(r, rel=0.01 if H < W else 0.06)


def test_course_camera_is_what_a_generated_sequence_reads_back(tmp_path, monkeypatch):
    from dpclite.datasets.kitti import Sequence
    from dpclite.datasets.sim import synthetic_dataset
    from dpclite.odometry.stereo_camera import StereoCamera

    monkeypatch.setenv("DPCLITE_DATA", str(tmp_path))
    root = synthetic_dataset("small", preset="kitti", name="cam", n_sequences=1, n_frames=2)
    assert course_camera()[0] == StereoCamera.from_sequence(Sequence(root, "00"))
