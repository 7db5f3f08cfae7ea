"""The rectified stereo camera: projection, triangulation and the Jacobians of eq. 26-28.

Chapter 05 (``notebooks/05_stereo_vo.ipynb``) derives everything here.

A rectified pair shares intrinsics ``(fx, fy, cu, cv)`` and rotation; the right camera
sits at ``+b`` along the left camera's x axis (``notebooks/00_notation.md``). A point
``p = (X, Y, Z)`` in the LEFT camera frame is observed as the 3-vector
``y = (uL, vL, uR)``::

    uL = fx X / Z + cu,   vL = fy Y / Z + cv,   uR = fx (X - b) / Z + cu

(the right row vR equals vL after rectification, so on a perfect rig it carries no information).
Its inverse (triangulation from the disparity ``d = uL - uR``) is ``Z = fx b / d``. A
disparity error ``delta d`` moves the depth by ``Z^2 / (fx b) * delta d``: depth
uncertainty grows as ``Z^2``.

KITTI's colour cameras are not exactly on one line with camera 0: the projections
P2/P3 put the right camera's centre a few mm off the left's in y and z too (on 06:
``(0.5354, -0.0033, 0.0029)`` m). ``by``/``bz`` carry that offset, and then::

    uR = fx (X - b) / (Z - bz) + cu,   Z = (fx b - (uR - cu) bz) / (uL - uR)

(``by`` moves only vR). With ``by = bz = 0`` (the gray pair) this is the model above.

**The right row** (``right_row=True``, libviso2's four-number measurement): ``y = (uL, vL, uR, vR)``
with ``vR = fy (Y - by) / (Z - bz) + cv`` predicted from the point, while the point itself is still
triangulated from ``(uL, vL, uR)`` alone. On a perfect rig ``vR = vL`` and nothing changes. On a
real one the right image is a little rotated in its own plane against the left (a residual of the
calibration): its rows tilt by that angle ``a``, ``vR - vL ~ a (uL - cu)``, and a frame-to-frame
solve that predicts ``vR = vL`` can only explain the tilt by rolling the camera by about ``a / 2``,
every frame, even standing still (chapter 6).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StereoCamera:
    """Rectified stereo model ``g(p) = (uL, vL, uR)`` (the paper's projection function)."""

    fx: float
    fy: float
    cu: float
    cv: float
    b: float  # baseline in metres, > 0 (right camera at +b along x)
    by: float = 0.0  # right camera centre minus left camera centre, y (m): 0 on an ideal rectified pair
    bz: float = 0.0  # ... and z (m); KITTI's colour pair has a few mm of each (module docstring)
    right_row: bool = False  # also measure the right row vR (libviso2's four numbers; module docstring)

    def __post_init__(self):
        if not (self.fx > 0 and self.fy > 0 and self.b > 0):
            raise ValueError(f"StereoCamera needs fx, fy, b > 0, got fx={self.fx}, fy={self.fy}, b={self.b}")
        if not (abs(self.by) < self.b and abs(self.bz) < self.b):
            raise ValueError(f"StereoCamera: the right camera must sit mainly along x, got b={self.b}, "
                             f"by={self.by}, bz={self.bz}")

    @classmethod
    def from_projections(cls, P_left: np.ndarray, P_right: np.ndarray) -> "StereoCamera":
        """The model of a rectified pair given by its 3x4 projections (KITTI's ``P0``/``P1`` or ``P2``/``P3``)."""
        from dpclite.datasets.kitti import projection_centre

        return cls._from_offset(P_left[:, :3], projection_centre(P_right) - projection_centre(P_left))

    @classmethod
    def from_sequence(cls, seq, camera: str = "gray") -> "StereoCamera":
        """The model of a ``dpclite.kitti.Sequence`` pair ("gray": cams 0/1, "colour": 2/3).

        The baseline is the x offset between the TRUE camera centres (``-K^-1 P[:,3]``),
        not the ``(P_l[0,3] - P_r[0,3]) / fx`` shortcut, which differs by 0.2-0.5 % on the
        colour pair of real KITTI; the y and z offsets of the centres go to ``by``/``bz``.
        """
        left, right = camera_indices(camera)
        return cls._from_offset(seq.K(left), np.asarray(seq.camera_centre(right), dtype=np.float64)
                                - np.asarray(seq.camera_centre(left), dtype=np.float64))

    @classmethod
    def _from_offset(cls, K, centre_offset) -> "StereoCamera":
        """From the left camera's intrinsics and the right centre minus the left one (m)."""
        K, c = np.asarray(K, dtype=np.float64), centre_offset
        return cls(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), float(c[0]), float(c[1]),
                   float(c[2]))

    @property
    def measurement_size(self) -> int:
        """Numbers per stereo measurement: 3 ``(uL, vL, uR)``, or 4 with ``right_row``."""
        return 4 if self.right_row else 3

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cu], [0.0, self.fy, self.cv], [0.0, 0.0, 1.0]])

    def project(self, p: np.ndarray) -> np.ndarray:
        """``[..., 3]`` points in the left frame -> ``[..., 3]`` measurements ``(uL, vL, uR)``
        (``[..., 4]`` with ``vR`` last when ``right_row``)."""
        p = np.asarray(p, dtype=np.float64)
        y = np.empty(p.shape[:-1] + (self.measurement_size,))  # filled in place: cheaper than stacking
        inv_z = 1.0 / p[..., 2]
        y[..., 0] = self.fx * p[..., 0] * inv_z + self.cu
        y[..., 1] = self.fy * p[..., 1] * inv_z + self.cv
        inv_zr = 1.0 / (p[..., 2] - self.bz)  # from the right centre
        y[..., 2] = self.fx * (p[..., 0] - self.b) * inv_zr + self.cu
        if self.right_row:
            y[..., 3] = self.fy * (p[..., 1] - self.by) * inv_zr + self.cv
        return y

    def triangulate(self, y: np.ndarray) -> np.ndarray:
        """``[..., 3]`` measurements ``(uL, vL, uR)`` -> points (the inverse ``g^-1`` of eq. 26).

        A fourth number (``vR``) is ignored: the point comes from the left row, as in libviso2.
        Raises ValueError where the disparity ``uL - uR`` is not positive.
        """
        y = np.asarray(y, dtype=np.float64)[..., :3]
        d = y[..., 0] - y[..., 2]
        if np.any(d <= 0):
            raise ValueError(f"triangulate: {int(np.sum(d <= 0))} measurement(s) with disparity <= 0")
        z = (self.fx * self.b - (y[..., 2] - self.cu) * self.bz) / d
        x = (y[..., 0] - self.cu) * z / self.fx
        yy = (y[..., 1] - self.cv) * z / self.fy
        return np.stack([x, yy, z], axis=-1)

    def projection_jacobian(self, p: np.ndarray) -> np.ndarray:
        """``d g / d p``: ``[..., 3]`` points -> ``[..., 3, 3]`` (rows uL, vL, uR; ``[..., 4, 3]`` with vR)."""
        p = np.asarray(p, dtype=np.float64)
        x, y, z = p[..., 0], p[..., 1], p[..., 2]
        iz = 1.0 / z
        iz2 = iz * iz
        J = np.zeros(p.shape[:-1] + (self.measurement_size, 3))
        J[..., 0, 0] = self.fx * iz
        J[..., 0, 2] = -self.fx * x * iz2
        J[..., 1, 1] = self.fy * iz
        J[..., 1, 2] = -self.fy * y * iz2
        izr = 1.0 / (z - self.bz)  # inverse depth in the right camera
        J[..., 2, 0] = self.fx * izr
        J[..., 2, 2] = -self.fx * (x - self.b) * izr * izr
        if self.right_row:
            J[..., 3, 1] = self.fy * izr
            J[..., 3, 2] = -self.fy * (y - self.by) * izr * izr
        return J

    def depth_std(self, z: np.ndarray, disparity_std: float = 1.0) -> np.ndarray:
        """First-order depth standard deviation ``Z^2 / (fx b) * sigma_d``."""
        return np.asarray(z, dtype=np.float64) ** 2 / (self.fx * self.b) * disparity_std


def camera_indices(camera: str) -> tuple[int, int]:
    """KITTI camera numbers of a pair: "gray" -> (0, 1), "colour"/"color" -> (2, 3)."""
    if camera == "gray":
        return 0, 1
    if camera in ("colour", "color"):
        return 2, 3
    raise ValueError(f"camera must be 'gray' or 'colour', got {camera!r}")


def transform_points(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``T p`` for ``T [..., 4, 4]`` and points ``p [..., N, 3]`` (broadcast over leading dims)."""
    T = np.asarray(T, dtype=np.float64)
    return p @ np.swapaxes(T[..., :3, :3], -1, -2) + T[..., None, :3, 3]


def point_jacobian_left(q: np.ndarray) -> np.ndarray:
    """``d (exp(delta^) T p) / d delta`` at ``delta = 0`` for ``q = T p``: ``[I, -q^]``, ``[..., 3, 6]``.

    The left perturbation of chapter 1 (eq. 8), tangent order ``[rho; phi]``.
    """
    q = np.asarray(q, dtype=np.float64)
    J = np.zeros(q.shape[:-1] + (3, 6))
    J[..., 0, 0] = J[..., 1, 1] = J[..., 2, 2] = 1.0
    x, y, z = q[..., 0], q[..., 1], q[..., 2]  # -q^ = [[0, z, -y], [-z, 0, x], [y, -x, 0]]
    J[..., 0, 4], J[..., 0, 5] = z, -y
    J[..., 1, 3], J[..., 1, 5] = -z, x
    J[..., 2, 3], J[..., 2, 4] = y, -x
    return J


def reprojection_jacobian(cam: StereoCamera, q: np.ndarray) -> np.ndarray:
    """``d g(exp(delta^) T p) / d delta`` for ``q = T p``: ``[..., 3, 6]`` (``[..., 4, 6]`` with the right
    row; eq. 28's Jacobian)."""
    return cam.projection_jacobian(q) @ point_jacobian_left(q)
