"""The steady error an imperfect stereo rig puts into the S-VO, even standing still (chapter 6).

On real KITTI, libviso2's frame-to-frame motions roll about the forward axis by about a quarter of
a milliradian every frame, on every drive and when the car stands still: a calibration error, not
a motion one. One mechanism fits it. The right image of a rectified pair is rotated a little in its
own plane against the left (by ``a``, a residual of the calibration), so its rows tilt:
``vR - vL ~ a (uL - cu)``. The S-VO triangulates each point from the left row and predicts the
right row equal to it (``StereoCamera(right_row=True)``, libviso2's four-number measurement). At
standstill the best motion it can fit rolls the camera by about ``a / 2``: half the tilt goes into
the left rows' errors, half into the right ones'. A three-number S-VO (``vR`` not measured) sees
nothing, since the same error sits in both frames.

- :func:`rig_measurements`: the four numbers ``(uL, vL, uR, vR)`` of points seen by a rig whose
  right camera is rotated away from the rectified model;
- :func:`standstill_error`: the target ``e = log(T T_hat^-1)`` (eq. 1, with ``T = I``) of the S-VO's
  solve (eq. 28) on such a rig standing still;
- :func:`closed_form_roll`: chapter 6's first-order answer for the in-plane part, ``r = a/2 Σx²/(Σx²+Σy²)``
  over the image's pixels (the solve's ``e_z``), with :func:`image_points` and :func:`course_camera` to
  check it against :func:`standstill_error` without a dataset.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from dpclite.geometry.lie import se3_log, so3_exp
from dpclite.odometry.stereo_camera import StereoCamera


def rig_measurements(cam: StereoCamera, points: np.ndarray, right_rotation) -> np.ndarray:
    """``[N, 4]`` measurements ``(uL, vL, uR, vR)`` of ``points`` ``[N, 3]`` (left camera frame) by the
    rig of ``cam`` whose right camera is rotated by ``so3_exp(right_rotation)`` (rad, about its own
    x, y, z) about its centre, as :func:`dpclite.datasets.sim_effects.rig_projections` renders it."""
    p = np.asarray(points, dtype=np.float64)
    R = so3_exp(np.asarray(right_rotation, dtype=np.float64))
    q = (p - np.array([cam.b, cam.by, cam.bz])) @ R.T  # the points in the true right camera
    return np.column_stack([cam.fx * p[:, 0] / p[:, 2] + cam.cu, cam.fy * p[:, 1] / p[:, 2] + cam.cv,
                            cam.fx * q[:, 0] / q[:, 2] + cam.cu, cam.fy * q[:, 1] / q[:, 2] + cam.cv])


def street_points(rng: np.random.Generator, n: int = 400) -> np.ndarray:
    """``n`` points spread as a street's features are (15 m either side, 3 m up to the road, 5-40 m ahead)."""
    return np.column_stack([rng.uniform(-15, 15, n), rng.uniform(-3, 1.6, n), rng.uniform(5, 40, n)])


def course_camera(resolution: str = "half") -> tuple[StereoCamera, tuple[int, int]]:
    """The rectified gray pair the course's worlds write to ``calib.txt`` (KITTI 06's, scaled to
    ``resolution``) and its image size ``(width, height)``: what ``StereoCamera.from_sequence`` reads
    back from a generated sequence, without building one."""
    from dpclite.datasets.sim import true_projections

    P, size = true_projections(resolution)
    return StereoCamera.from_projections(P[0], P[1]), size


def image_points(cam: StereoCamera, width: int, height: int, rng: np.random.Generator, n: int = 2000,
                 depth: tuple[float, float] = (5.0, 40.0)) -> np.ndarray:
    """``n`` points ``[n, 3]`` (left camera frame) seen uniformly over the left image's pixels
    (``-0.5 .. width - 0.5`` by ``-0.5 .. height - 0.5``) at depths uniform in ``depth`` (m): the
    spread of pixels :func:`closed_form_roll` sums over."""
    u = rng.uniform(-0.5, width - 0.5, n)
    v = rng.uniform(-0.5, height - 0.5, n)
    z = rng.uniform(depth[0], depth[1], n)
    return np.column_stack([(u - cam.cu) / cam.fx * z, (v - cam.cv) / cam.fy * z, z])


def closed_form_roll(width: int, height: int, cx: float, cy: float, a: float) -> float:
    """The roll ``r`` (rad) of the four-number S-VO standing still with its right image rotated by ``a``
    (rad) in its own plane, to first order in ``a`` (chapter 6's Theory): the solve (eq. 28) minimises
    ``Σ 2 r² y² + r² x² + (a - r)² x²`` with ``x = u - cx``, ``y = v - cy``, so
    ``r = a/2 Σx² / (Σx² + Σy²)``, here summed over every pixel centre of a ``width`` x ``height`` image.
    It is the ``phi_z`` of :func:`standstill_error` for points spread evenly over the image
    (:func:`image_points`): ``a / 2`` for an image much wider than tall, ``a / 4`` for a square one
    centred on its principal point."""
    x2 = float(np.sum((np.arange(width) - cx) ** 2)) * height  # Σx² over the width x height grid
    y2 = float(np.sum((np.arange(height) - cy) ** 2)) * width
    return 0.5 * a * x2 / (x2 + y2)


def standstill_error(cam: StereoCamera, right_rotation, right_row: bool = True, points: np.ndarray | None = None,
                     rng: np.random.Generator | None = None) -> np.ndarray:
    """The target ``e = [rho; phi]`` (eq. 1) of one frame-to-frame solve (eq. 28, noise free) of a rig
    standing still whose right camera is rotated by ``right_rotation``: ``log(T_hat^-1)``, the error
    a correction would have to undo. ``right_row``: the four-number measurement (else three)."""
    from dpclite.odometry.vo import gauss_newton

    if points is None:
        points = street_points(np.random.default_rng(0) if rng is None else rng)
    model = replace(cam, right_row=right_row)
    y = rig_measurements(cam, points, right_rotation)[:, : model.measurement_size]
    T, _ = gauss_newton(model, model.triangulate(y), y)  # T_t+1,t; the VO's relative motion is its inverse
    return se3_log(T)  # e = log(I T_hat^-1) with T_hat = T^-1
