"""Read and write the official KITTI odometry layout (chapter 3).

A dataset root looks like the official download::

    ROOT/sequences/NN/image_0/000000.png ...   grayscale left   (rectified)
    ROOT/sequences/NN/image_1/000000.png ...   grayscale right
    ROOT/sequences/NN/image_2/000000.png ...   colour left
    ROOT/sequences/NN/image_3/000000.png ...   colour right
    ROOT/sequences/NN/calib.txt                P0: .. P3: (3x4 projections, row-major), Tr: ...
    ROOT/sequences/NN/times.txt                one timestamp (s) per frame
    ROOT/poses/NN.txt                          one pose T_0i per frame (12 numbers, row-major 3x4)

Notation (``notebooks/00_notation.md``): ``T_ab`` maps points in frame b into frame a; line i of
``poses/NN.txt`` is ``T_0i``, the pose of camera 0 at frame i in camera 0 at frame 0, and
the relative motion is ``T_ij = T_0i^-1 T_0j``.

The number of frames is taken from the images present (the official ``times.txt`` and
pose files list every frame of the full sequence even where only an excerpt of the
images is there). Bad input raises :class:`KittiFormatError` (or its subclasses) naming
the file and what is wrong; nothing is guessed silently.
"""

from __future__ import annotations

import os
import re
import struct
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np

#: Largest ``max |R^T R - I|`` (and ``|det R - 1|``) accepted for a rotation block. KITTI's
#: ground truth has 7 significant digits; its worst block over sequences 00-10 deviates by
#: 2.8e-7 (measured), so 1e-5 accepts it with a wide margin while any real corruption fails.
ROTATION_TOL = 1e-5

GRAY_CAMERAS = (0, 1)
COLOUR_CAMERAS = (2, 3)
PAIRS = {"gray": GRAY_CAMERAS, "grey": GRAY_CAMERAS, "colour": COLOUR_CAMERAS, "color": COLOUR_CAMERAS}

_FRAME_NAME = re.compile(r"^(\d{6})\.png$")
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


class KittiFormatError(ValueError):
    """A KITTI file or folder is malformed; the message names the file and the problem."""


class KittiMissingError(KittiFormatError, FileNotFoundError):
    """A file or folder the KITTI layout requires is missing (also a FileNotFoundError)."""


class KittiFrameError(KittiFormatError, IndexError):
    """A requested frame is outside the frames present (also an IndexError)."""


# --------------------------------------------------------------------------- helpers

def _require_file(path: Path, what: str) -> Path:
    path = Path(path)
    if not path.is_file():
        raise KittiMissingError(f"{path}: missing {what}")
    return path


def _parse_floats(fields: list[str], path: Path, lineno: int) -> np.ndarray:
    try:
        values = np.array([float(f) for f in fields], dtype=np.float64)
    except ValueError:
        raise KittiFormatError(f"{path}, line {lineno}: not a list of numbers: {' '.join(fields)[:80]!r}") from None
    if not np.all(np.isfinite(values)):
        raise KittiFormatError(f"{path}, line {lineno}: contains a non-finite number")
    return values


def _rotation_defects(R: np.ndarray) -> np.ndarray:
    """Per block: max(|R^T R - I|, |det R - 1|), the distance from SO(3) used by the checks."""
    RtR = np.swapaxes(R, -1, -2) @ R
    ortho = np.abs(RtR - np.eye(3)).max(axis=(-2, -1))
    return np.maximum(ortho, np.abs(np.linalg.det(R) - 1.0))


def _format_row(values: Iterable[float]) -> str:
    return " ".join(f"{v:.12e}" for v in values)


def normalise_seq_id(seq_id: int | str) -> str:
    """``6``, ``"6"`` or ``"06"`` -> ``"06"`` (KITTI's two-digit sequence names)."""
    if isinstance(seq_id, (int, np.integer)) and not isinstance(seq_id, bool):
        if seq_id < 0:
            raise ValueError(f"sequence id must be non-negative, got {seq_id}")
        return f"{int(seq_id):02d}"
    if isinstance(seq_id, str) and seq_id.strip().isdigit():
        return seq_id.strip().zfill(2)
    raise ValueError(f"sequence id must be an integer or a string of digits like '06', got {seq_id!r}")


# --------------------------------------------------------------------------- PNG images

def png_size(path: Path) -> tuple[int, int]:
    """``(width, height)`` of a PNG read from its header (no decoding)."""
    path = Path(path)
    with open(path, "rb") as f:
        head = f.read(24)
    if len(head) < 24 or head[:8] != _PNG_SIGNATURE or head[12:16] != b"IHDR":
        raise KittiFormatError(f"{path}: not a PNG file")
    width, height = struct.unpack(">II", head[16:24])
    return int(width), int(height)


#: zlib level of the PNGs the course writes (its datasets and distorted copies): 0 stores the pixels
#: unfiltered and undeflated. A half-resolution gray frame then encodes in 0.14 ms and decodes in
#: 0.23 ms, against 1.67 and 0.99 ms at level 1 (Huffman only after the sub filter), at about twice
#: the disk (111 against 58 KiB; ``benchmarks/sim_bench.py``, 2026-12-18, the 2-core course machine).
PNG_COMPRESSION = 0


def png_flags(compression: int = PNG_COMPRESSION) -> list[int]:
    """OpenCV's PNG flags for :func:`write_png` (also for ``cv2.imencode``): no row filter when the
    pixels are stored (level 0: a filter only helps deflate), else Huffman only after the sub filter."""
    import cv2

    if int(compression) == 0:
        return [cv2.IMWRITE_PNG_COMPRESSION, 0, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE]
    return [cv2.IMWRITE_PNG_COMPRESSION, int(compression), cv2.IMWRITE_PNG_STRATEGY,
            cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_SUB]


def write_png(path: str | os.PathLike, img: np.ndarray, compression: int = PNG_COMPRESSION) -> Path:
    """Write ``img`` (uint8, HxW or HxWx3 in OpenCV's BGR order) as a lossless PNG; returns the path.

    zlib ``compression`` level (:func:`png_flags`): by default (:data:`PNG_COMPRESSION`) the pixels
    are stored; at a level > 0, Huffman-only coding after the "sub" row filter encodes 1.7-2.6x and
    decodes 1.1-1.6x faster than OpenCV's default adaptive filters at the same level, at about the
    same size (clean and kitti-preset frames; ``benchmarks/sim_bench.py`` measures both). The pixels
    are the same at every level. A failed write raises OSError naming the file.
    """
    import cv2

    path = Path(path)
    try:
        ok = cv2.imwrite(str(path), img, png_flags(compression))
    except cv2.error as e:
        raise OSError(f"{path}: could not write image ({str(e).strip().splitlines()[-1]})") from None
    if not ok:
        raise OSError(f"{path}: could not write image")
    return path


# --------------------------------------------------------------------------- poses

def read_poses(path: str | os.PathLike, tol: float = ROTATION_TOL) -> np.ndarray:
    """Read a KITTI pose file: ``[N, 4, 4]`` float64, entry i is ``T_0i``.

    Each non-empty line holds 12 numbers, the row-major 3x4 ``[R | t]``. A line with
    another number of fields, a non-finite number, or a rotation block farther than
    ``tol`` from SO(3) raises :class:`KittiFormatError` naming the file and line.
    """
    path = _require_file(Path(path), "pose file")
    rows, linenos = [], []
    with open(path) as f:
        for lineno, line in enumerate(f, start=1):
            fields = line.split()
            if not fields:
                continue
            if len(fields) != 12:
                raise KittiFormatError(
                    f"{path}, line {lineno}: expected 12 numbers (row-major 3x4 [R|t]), got {len(fields)}")
            rows.append(_parse_floats(fields, path, lineno))
            linenos.append(lineno)
    if not rows:
        raise KittiFormatError(f"{path}: empty pose file (no poses)")
    poses = np.zeros((len(rows), 4, 4))
    poses[:, :3, :] = np.stack(rows).reshape(-1, 3, 4)
    poses[:, 3, 3] = 1.0
    defects = _rotation_defects(poses[:, :3, :3])
    bad = np.flatnonzero(defects > tol)
    if bad.size:
        k = int(bad[0])
        raise KittiFormatError(
            f"{path}, line {linenos[k]}: the 3x3 block is not a rotation "
            f"(max |R^T R - I|, |det R - 1| = {defects[k]:.3g} > {tol:g}); {bad.size} such line(s)")
    return poses


def write_poses(path: str | os.PathLike, poses: np.ndarray, tol: float = ROTATION_TOL) -> Path:
    """Write ``[N, 4, 4]`` (or ``[N, 3, 4]``) poses ``T_0i`` in KITTI format, ``%.12e``.

    The file is readable by the KITTI devkit and evo's ``kitti`` mode. Values with at most
    13 significant digits (every KITTI file) round-trip exactly through :func:`read_poses`;
    others to a relative 5e-13. Rotation blocks are checked as on reading, so what is
    written can be read back (project a drifting rotation first with ``lie.normalize``).
    """
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] not in ((4, 4), (3, 4)) or len(poses) == 0:
        raise ValueError(f"write_poses({path}): expected poses of shape [N, 4, 4] or [N, 3, 4] with N > 0, "
                         f"got {poses.shape}")
    if not np.all(np.isfinite(poses)):
        raise ValueError(f"write_poses({path}): poses contain non-finite values")
    if poses.shape[1] == 4 and not np.allclose(poses[:, 3, :], [0.0, 0.0, 0.0, 1.0], atol=1e-12):
        raise ValueError(f"write_poses({path}): the last row of a 4x4 pose must be [0, 0, 0, 1]")
    defects = _rotation_defects(poses[:, :3, :3])
    if np.any(defects > tol):
        k = int(np.argmax(defects > tol))
        raise ValueError(f"write_poses({path}): pose {k} has a rotation block off SO(3) by {defects[k]:.3g} > {tol:g}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as f:
        for T in poses:
            f.write(_format_row(T[:3, :].ravel()) + "\n")
    return path


# --------------------------------------------------------------------------- calibration

def read_calib(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read ``calib.txt``: ``{"P0": 3x4, .., "P3": 3x4, "Tr": ...}`` (float64).

    ``P0`` and ``P1`` (the grayscale pair) are required, ``P2``/``P3`` optional; each ``Pk``
    must be 12 numbers whose left 3x3 block is an intrinsic matrix K (upper triangular,
    positive focal lengths, ``K[2,2] = 1``) as in KITTI's rectified projections. Other keys
    (``Tr`` and the like) are kept as read, a flat float64 array.
    """
    path = _require_file(Path(path), "calibration file (calib.txt)")
    calib: dict[str, np.ndarray] = {}
    with open(path) as f:
        for lineno, line in enumerate(f, start=1):
            if not line.strip():
                continue
            key, sep, rest = line.partition(":")
            key = key.strip()
            if not sep or not key or " " in key:
                raise KittiFormatError(f"{path}, line {lineno}: expected 'KEY: numbers', got {line.strip()[:60]!r}")
            if key in calib:
                raise KittiFormatError(f"{path}, line {lineno}: key {key!r} appears twice")
            calib[key] = _parse_floats(rest.split(), path, lineno)
    for key in ("P0", "P1"):
        if key not in calib:
            raise KittiFormatError(f"{path}: no {key} line (the grayscale pair's projection P0/P1 is required)")
    for key in ("P0", "P1", "P2", "P3"):
        if key not in calib:
            continue
        if calib[key].size != 12:
            raise KittiFormatError(f"{path}: {key} has {calib[key].size} numbers, expected 12 numbers (a 3x4 matrix)")
        P = calib[key].reshape(3, 4)
        K = P[:, :3]
        below = np.abs([K[1, 0], K[2, 0], K[2, 1]]).max()
        if not (K[0, 0] > 0 and K[1, 1] > 0 and below <= 1e-9 * K[0, 0] and abs(K[2, 2] - 1) <= 1e-12):
            raise KittiFormatError(
                f"{path}: {key}'s left 3x3 block is not a rectified intrinsic matrix "
                f"(upper triangular, fx, fy > 0, K[2,2] = 1): {K.tolist()}")
        calib[key] = P
    return calib


def write_calib(path: str | os.PathLike, calib: Mapping[str, np.ndarray]) -> Path:
    """Write ``calib.txt`` in KITTI's format (``KEY: v v v ...``, ``%.12e``); P0..P3 first."""
    if "P0" not in calib or "P1" not in calib:
        raise ValueError(f"write_calib({path}): calib needs at least P0 and P1")
    keys = [k for k in ("P0", "P1", "P2", "P3") if k in calib] + [k for k in calib if k not in ("P0", "P1", "P2", "P3")]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as f:
        for key in keys:
            values = np.asarray(calib[key], dtype=np.float64).ravel()
            if key.startswith("P") and key[1:].isdigit() and values.size != 12:
                raise ValueError(f"write_calib({path}): {key} must be 3x4, got {values.size} numbers")
            f.write(f"{key}: {_format_row(values)}\n")
    return path


# --------------------------------------------------------------------------- times

def read_times(path: str | os.PathLike) -> np.ndarray:
    """Read ``times.txt``: one timestamp (s) per line -> ``[N]`` float64, strictly increasing."""
    path = _require_file(Path(path), "timestamp file (times.txt)")
    values = []
    with open(path) as f:
        for lineno, line in enumerate(f, start=1):
            fields = line.split()
            if not fields:
                continue
            if len(fields) != 1:
                raise KittiFormatError(f"{path}, line {lineno}: expected one timestamp, got {len(fields)} fields")
            values.append(_parse_floats(fields, path, lineno)[0])
    if not values:
        raise KittiFormatError(f"{path}: empty timestamp file")
    times = np.array(values)
    steps = np.diff(times)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0))
        raise KittiFormatError(f"{path}: timestamps must increase, but frame {k + 1} ({times[k + 1]}) "
                               f"is not after frame {k} ({times[k]})")
    return times


def write_times(path: str | os.PathLike, times: np.ndarray) -> Path:
    """Write ``times.txt`` (one ``%.12e`` timestamp per line)."""
    times = np.asarray(times, dtype=np.float64)
    if times.ndim != 1 or times.size == 0 or not np.all(np.isfinite(times)):
        raise ValueError(f"write_times({path}): expected a non-empty 1-D array of finite timestamps, got shape {times.shape}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as f:
        f.writelines(f"{t:.12e}\n" for t in times)
    return path


def projection_centre(P: np.ndarray) -> np.ndarray:
    """Optical centre (3,) of a rectified 3x4 projection ``P = K [I | t]``: ``-K^-1 P[:, 3]``
    (in the frame P projects from: camera 0 for KITTI's P0..P3)."""
    P = np.asarray(P, dtype=np.float64).reshape(3, 4)
    return -np.linalg.solve(P[:, :3], P[:, 3])


def T_cam_cam0_from_projection(P: np.ndarray) -> np.ndarray:
    """4x4 transform mapping camera-0 coordinates into the frame of the rectified camera
    whose projection is ``P`` (a pure translation by minus its optical centre)."""
    T = np.eye(4)
    T[:3, 3] = -projection_centre(P)
    return T


# --------------------------------------------------------------------------- layout

def list_sequences(root: str | os.PathLike) -> list[str]:
    """The two-digit sequence folders under ``ROOT/sequences``, sorted."""
    folder = Path(root) / "sequences"
    if not folder.is_dir():
        raise KittiMissingError(f"{folder}: missing folder (a KITTI odometry root holds sequences/ and poses/)")
    return sorted(p.name for p in folder.iterdir() if p.is_dir() and re.fullmatch(r"\d{2}", p.name))


def count_frames(folder: Path) -> int:
    """Number of frames ``000000.png .. NNNNNN.png`` in an image folder; they must be contiguous from 0."""
    folder = Path(folder)
    numbers = sorted(int(m.group(1)) for m in (_FRAME_NAME.match(n) for n in os.listdir(folder)) if m)
    if not numbers:
        raise KittiFormatError(f"{folder}: empty image folder (no NNNNNN.png frames)")
    if numbers[-1] != len(numbers) - 1:
        expected = 0
        for expected, n in enumerate(numbers):
            if n != expected:
                break
        raise KittiFormatError(
            f"{folder}: frames are not contiguous from 000000: {expected:06d}.png is missing "
            f"({len(numbers)} frames found, the last {numbers[-1]:06d}.png)")
    return len(numbers)


class Sequence:
    """One KITTI odometry sequence, images loaded lazily.

    Attributes: ``root``, ``seq_id`` (two digits), ``path``, ``n_frames`` (frames of the
    grayscale pair present, else of the colour pair), ``times`` and ``poses`` (as listed in
    ``times.txt`` and ``poses/NN.txt``, possibly longer than ``n_frames``; ``poses`` is
    None without a pose file), ``calib``, ``P`` (camera -> 3x4), ``image_size``
    (width, height).
    """

    def __init__(self, root: str | os.PathLike, seq_id: int | str):
        self.root = Path(root)
        self.seq_id = normalise_seq_id(seq_id)
        self.path = self.root / "sequences" / self.seq_id
        if not self.path.is_dir():
            available = list_sequences(self.root)
            raise KittiMissingError(f"{self.path}: missing sequence folder (sequences present: "
                                    f"{', '.join(available) or 'none'})")
        self.calib = read_calib(self.path / "calib.txt")
        self.P = {int(k[1]): v for k, v in self.calib.items() if k in ("P0", "P1", "P2", "P3")}
        self.times = read_times(self.path / "times.txt")
        pose_file = self.root / "poses" / f"{self.seq_id}.txt"
        self.poses = read_poses(pose_file) if pose_file.is_file() else None

        self._counts = {cam: count_frames(self._folder(cam)) for cam in range(4) if self._folder(cam).is_dir()}
        if not self._counts:
            raise KittiMissingError(f"{self.path}: no image folders (image_0 .. image_3)")
        for pair in (GRAY_CAMERAS, COLOUR_CAMERAS):
            a, b = pair
            if a in self._counts and b in self._counts and self._counts[a] != self._counts[b]:
                raise KittiFormatError(
                    f"{self.path}: the stereo pair image_{a}/image_{b} has {self._counts[a]} and "
                    f"{self._counts[b]} frames; both cameras of a pair must hold the same frames")
        for cam in self._counts:
            if cam not in self.P:
                raise KittiFormatError(f"{self.path / 'calib.txt'}: no P{cam} for the images in image_{cam}")
        self._primary = next((p[0] for p in (GRAY_CAMERAS, COLOUR_CAMERAS) if p[0] in self._counts and p[1] in self._counts),
                             min(self._counts))
        self.n_frames = self._counts[self._primary]
        most = max(self._counts.values())
        if most > len(self.times):
            raise KittiFormatError(f"{self.path / 'times.txt'}: lists {len(self.times)} timestamps but "
                                   f"there are images of {most} frames")
        if self.poses is not None and most > len(self.poses):
            raise KittiFormatError(f"{pose_file}: lists {len(self.poses)} poses but there are images of {most} frames")
        self._sizes: dict[int, tuple[int, int]] = {}

    # ----- layout
    def _folder(self, cam: int) -> Path:
        return self.path / f"image_{cam}"

    def _check_cam(self, cam: int) -> int:
        if isinstance(cam, bool) or not isinstance(cam, (int, np.integer)) or not 0 <= cam <= 3:
            raise ValueError(f"camera must be 0, 1 (grayscale) or 2, 3 (colour), got {cam!r}")
        return int(cam)

    def frames_available(self, cam: int) -> int:
        """Number of frames with an image for camera ``cam`` (0 when its folder is absent)."""
        return self._counts.get(self._check_cam(cam), 0)

    @property
    def cameras(self) -> list[int]:
        """The cameras with an image folder."""
        return sorted(self._counts)

    def image_path(self, i: int, cam: int) -> Path:
        """Path of frame ``i`` of camera ``cam``; raises when that image is not present."""
        cam = self._check_cam(cam)
        if cam not in self._counts:
            raise KittiMissingError(f"{self._folder(cam)}: missing folder (sequence {self.seq_id} has images "
                                    f"for cameras {self.cameras})")
        n = self._counts[cam]
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)):
            raise TypeError(f"frame index must be an integer, got {i!r}")
        if not 0 <= i < n:
            raise KittiFrameError(f"frame {i} of camera {cam} out of range: {self._folder(cam)} holds frames "
                                  f"000000-{n - 1:06d} ({n} frames)")
        return self._folder(cam) / f"{int(i):06d}.png"

    def camera_image_size(self, cam: int) -> tuple[int, int]:
        """``(width, height)`` of camera ``cam``'s frame 0 (read from the PNG header)."""
        cam = self._check_cam(cam)
        if cam not in self._sizes:
            self._sizes[cam] = png_size(self.image_path(0, cam))
        return self._sizes[cam]

    @property
    def image_size(self) -> tuple[int, int]:
        """``(width, height)`` of the images (of the grayscale pair when present)."""
        return self.camera_image_size(self._primary)

    def __len__(self) -> int:
        return self.n_frames

    def __repr__(self) -> str:
        counts = ", ".join(f"image_{c}: {n}" for c, n in sorted(self._counts.items()))
        return f"Sequence({str(self.root)!r}, {self.seq_id!r}; {self.n_frames} frames; {counts})"

    # ----- calibration
    def _projection(self, cam: int) -> np.ndarray:
        cam = self._check_cam(cam)
        if cam not in self.P:
            raise KittiFormatError(f"{self.path / 'calib.txt'}: no P{cam}")
        return self.P[cam]

    def K(self, cam: int = 0) -> np.ndarray:
        """Intrinsic matrix (3x3) of camera ``cam``: the left block of its rectified P."""
        return self._projection(cam)[:, :3].copy()

    def camera_centre(self, cam: int) -> np.ndarray:
        """Optical centre (3,) of camera ``cam`` in camera-0 coordinates: ``-K^-1 P[:, 3]``."""
        return projection_centre(self._projection(cam))

    def T_cam_cam0(self, cam: int) -> np.ndarray:
        """4x4 transform mapping camera-0 coordinates into camera ``cam``'s (rectified: a pure translation)."""
        return T_cam_cam0_from_projection(self._projection(cam))

    def baseline(self, pair: str = "gray") -> float:
        """Distance (m) between the optical centres of the pair's two cameras."""
        left, right = self._pair(pair)
        b = float(np.linalg.norm(self.camera_centre(right) - self.camera_centre(left)))
        if not b > 0:
            raise KittiFormatError(f"{self.path / 'calib.txt'}: cameras {left} and {right} have the same centre")
        return b

    @staticmethod
    def _pair(pair: str) -> tuple[int, int]:
        try:
            return PAIRS[pair]
        except (KeyError, TypeError):
            raise ValueError(f"pair/camera must be 'gray' or 'colour', got {pair!r}") from None

    # ----- images
    def image(self, i: int, cam: int = 0, gray: bool | None = None) -> np.ndarray:
        """Frame ``i`` of camera ``cam`` as uint8: HxW for cams 0/1 (or ``gray=True``), RGB HxWx3 for cams 2/3."""
        import cv2

        path = self.image_path(i, cam)
        cam = int(cam)
        if gray is None:
            gray = cam in GRAY_CAMERAS
        if not gray and cam in GRAY_CAMERAS:
            raise ValueError(f"camera {cam} is grayscale; it has no colour image (gray=False)")
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE if gray else cv2.IMREAD_COLOR)
        if img is None:
            raise KittiFormatError(f"{path}: cannot be decoded as an image")
        if not gray:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
        expected = self.camera_image_size(cam)
        if (img.shape[1], img.shape[0]) != expected:
            raise KittiFormatError(f"{path}: image is {img.shape[1]}x{img.shape[0]}, but frame 000000 of "
                                   f"image_{cam} is {expected[0]}x{expected[1]}")
        return img

    def stereo_pair(self, i: int, camera: str = "gray", gray: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(left, right) images of frame ``i`` of the grayscale (0, 1) or colour (2, 3) pair."""
        left_cam, right_cam = self._pair(camera)
        left, right = self.image(i, left_cam, gray), self.image(i, right_cam, gray)
        if left.shape != right.shape:
            raise KittiFormatError(f"{self.image_path(i, left_cam)} and {self.image_path(i, right_cam)}: images "
                                   f"of a stereo pair differ in size ({left.shape} vs {right.shape})")
        return left, right

    # ----- ground truth
    def _require_poses(self) -> np.ndarray:
        if self.poses is None:
            raise KittiMissingError(f"{self.root / 'poses' / (self.seq_id + '.txt')}: missing ground-truth pose file")
        return self.poses

    def _check_pose_index(self, i: int) -> int:
        poses = self._require_poses()
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < len(poses):
            raise KittiFrameError(f"frame {i!r} out of range: {self.root / 'poses' / (self.seq_id + '.txt')} "
                                  f"lists frames 0-{len(poses) - 1}")
        return int(i)

    def gt_pose(self, i: int) -> np.ndarray:
        """Ground-truth ``T_0i`` (4x4) of camera 0 (any frame the pose file lists)."""
        return self._require_poses()[self._check_pose_index(i)].copy()

    def relative_pose(self, i: int, j: int) -> np.ndarray:
        """Ground-truth relative motion ``T_ij = T_0i^-1 T_0j`` (4x4).

        A true matrix inverse, so ``T_0i T_ij = T_0j`` to rounding even though KITTI's
        7-digit rotations are orthonormal only to about 3e-7."""
        return np.linalg.inv(self.gt_pose(i)) @ self.gt_pose(j)
