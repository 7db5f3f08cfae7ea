"""The steady roll an in-plane rotation of the right image puts into the four-number S-VO (chapter 6)."""

import numpy as np
import pytest

from dpclite.odometry.rig_bias import rig_measurements, standstill_error, street_points
from dpclite.odometry.stereo_camera import StereoCamera

CAM = StereoCamera(fx=353.5, fy=353.5, cu=300.7, cv=91.3, b=0.537)  # KITTI's gray pair at half resolution


def test_a_perfect_rig_measures_what_the_model_predicts(rng):
    p = street_points(rng, 50)
    from dataclasses import replace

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
