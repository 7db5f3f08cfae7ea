"""The paper's radial-distortion experiment (eq. 29, figure 4): distort rectified images, crop, scale back.

Eq. 29 (plumb bob, radial terms only) maps undistorted normalised image coordinates
``x_n = (u - cx) / fx, y_n = (v - cy) / fy`` to distorted ones:
``[x_d, y_d] = (1 + k1 r^2 + k2 r^4 + k3 r^6) [x_n, y_n]`` with ``r^2 = x_n^2 + y_n^2``;
the paper uses ``kappa = (-0.3, 0.2, 0.01)``.

To *make* a distorted image, every output (distorted) pixel needs the rectified pixel it
shows, i.e. eq. 29 solved for ``x_n`` given ``x_d``. Both sides scale the same direction,
so it is a scalar equation in the radius, ``r_d = r (1 + k1 r^2 + k2 r^4 + k3 r^6)``, which
:func:`undistort_points` solves by Newton's method (:func:`undistort_points_opencv` is OpenCV's
fixed-point iteration, the reference it is checked against). The rectified image is then sampled
bilinearly (``cv2.remap``). Barrel distortion (``k1 < 0``) pulls the picture towards the
centre and leaves a blank border; :class:`RadialDistortion` finds the largest axis-aligned
rectangle centred on the principal point that holds no blank pixel and scales it back to
the original size, in one resampling (the three panels of figure 4 are ``image``,
``distort(image)`` and ``apply(image)``).

A distorted dataset keeps the *undistorted* ``calib.txt``: the estimator is not told.
Command line: ``python -m dpclite distort --data ROOT --out DIR [--sequences 00 01] [--kappa -0.3 0.2 0.01]``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from dpclite import parallel, paths
from dpclite.datasets import kitti

KAPPA = (-0.3, 0.2, 0.01)  # the paper's coefficients (kappa_1, kappa_2, kappa_3)
DISTORTION_VERSION = 1


def distort_points(xn: np.ndarray, kappa=KAPPA) -> np.ndarray:
    """Eq. 29: undistorted normalised coordinates ``[..., 2]`` -> distorted ones."""
    xn = np.asarray(xn, dtype=np.float64)
    k1, k2, k3 = kappa
    r2 = (xn ** 2).sum(-1, keepdims=True)
    return xn * (1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3)


def _radial(r, kappa):
    k1, k2, k3 = kappa
    r2 = r * r
    return r * (1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3), 1 + 3 * k1 * r2 + 5 * k2 * r2 ** 2 + 7 * k3 * r2 ** 3


def undistort_points(xd: np.ndarray, kappa=KAPPA, max_iter: int = 50, tol: float = 1e-14) -> np.ndarray:
    """Invert eq. 29: distorted normalised coordinates ``[..., 2]`` -> undistorted ones.

    Newton's method on the radius, started at ``r = r_d``. Raises ValueError when the model
    is not invertible there (``d r_d / d r <= 0``, i.e. the distortion folds the image over)
    or Newton does not converge.
    """
    xd = np.asarray(xd, dtype=np.float64)
    rd = np.sqrt((xd ** 2).sum(-1))
    r = rd.copy()
    for _ in range(max_iter):
        f, df = _radial(r, kappa)
        if np.any(df <= 0):
            raise ValueError(f"eq. 29 with kappa={tuple(kappa)} is not invertible at radius {r[df <= 0].min():.3f} "
                             "(the distortion folds over there)")
        step = (f - rd) / df
        r = r - step
        if np.max(np.abs(step), initial=0.0) < tol:
            break
    else:
        raise ValueError(f"Newton's method for eq. 29 did not converge (kappa={tuple(kappa)})")
    scale = np.where(rd > 0, r / np.where(rd > 0, rd, 1.0), 1.0)
    return xd * scale[..., None]


def undistort_points_opencv(xd: np.ndarray, kappa=KAPPA, max_iter: int = 100, eps: float = 1e-12) -> np.ndarray:
    """OpenCV's iterative inverse of eq. 29, a reference for :func:`undistort_points`.

    ``distCoeffs = (k1, k2, 0, 0, k3)`` (no tangential terms), identity camera matrix (the
    points are normalised coordinates ``[..., 2]``) and the termination criterion
    ``COUNT + EPS`` with ``max_iter`` and ``eps`` (OpenCV's default runs 5 fixed-point iterations
    with no convergence test: for the paper's kappa about 0.1 px off in the corners of a full
    KITTI image). OpenCV 4's ``cv2.undistortPointsIter`` is ``cv2.undistortPoints(..., criteria=)``
    in OpenCV 5; either is used.
    """
    xd = np.asarray(xd, dtype=np.float64)
    k1, k2, k3 = kappa
    dist = np.array([k1, k2, 0.0, 0.0, k3], dtype=np.float64)
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, int(max_iter), float(eps))
    src = np.ascontiguousarray(xd.reshape(-1, 1, 2))
    if hasattr(cv2, "undistortPointsIter"):
        out = cv2.undistortPointsIter(src, np.eye(3), dist, None, None, criteria)
    else:
        out = cv2.undistortPoints(src, np.eye(3), dist, R=None, P=None, criteria=criteria)
    return out.reshape(xd.shape)


class RadialDistortion:
    """Eq. 29 applied to rectified images of one camera (intrinsics ``K``, size ``(width, height)``).

    - ``distort(img)``: the distorted image, blank (0) where it shows no rectified pixel;
    - ``crop``: ``(left, top, right, bottom)``, the largest blank-free rectangle of the distorted
      image centred on the principal point (continuous pixel coordinates, edges of the rectangle);
    - ``apply(img)``: that rectangle scaled back to ``(width, height)`` (one bilinear resampling).
    Maps are computed once per instance (and :func:`for_camera` caches instances).
    """

    def __init__(self, K: np.ndarray, size: tuple[int, int], kappa=KAPPA):
        self.K = np.asarray(K, dtype=np.float64)
        self.size = (int(size[0]), int(size[1]))
        self.kappa = tuple(float(k) for k in kappa)
        if len(self.kappa) != 3:
            raise ValueError(f"kappa must be three numbers (kappa_1, kappa_2, kappa_3), got {kappa!r}")
        W, H = self.size
        u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        self.map_distort = self._source(u, v)
        self.crop = self._largest_crop()
        self.map_apply = self._source(*self._crop_grid(self.crop))

    # distorted pixel coordinates -> rectified (source) pixel coordinates
    def _source(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        xd = np.stack([(u - cx) / fx, (v - cy) / fy], axis=-1)
        xn = undistort_points(xd, self.kappa)
        return (xn[..., 0] * fx + cx).astype(np.float32), (xn[..., 1] * fy + cy).astype(np.float32)

    def _crop_grid(self, crop, rows=None, cols=None):
        """Distorted coordinates sampled by the output pixels when ``crop`` is scaled to the full size."""
        W, H = self.size
        left, top, right, bottom = crop
        xs = left + (np.arange(W) + 0.5) * (right - left) / W if cols is None else cols
        ys = top + (np.arange(H) + 0.5) * (bottom - top) / H if rows is None else rows
        return np.meshgrid(xs, ys)

    def _inside(self, mx, my) -> np.ndarray:
        W, H = self.size
        return (mx >= 0) & (mx <= W - 1) & (my >= 0) & (my <= H - 1)

    def _valid(self, a: float, b: float) -> bool:
        """Is the crop of half-sizes (a, b) around the principal point blank-free at the output samples?

        The blank-free part of the distorted image is star-shaped around the principal point
        (the radius maps monotonically), so checking the outermost samples suffices.
        """
        W, H = self.size
        cx, cy = self.K[0, 2], self.K[1, 2]
        crop = (cx - a, cy - b, cx + a, cy + b)
        xs = crop[0] + (np.arange(W) + 0.5) * 2 * a / W
        ys = crop[1] + (np.arange(H) + 0.5) * 2 * b / H
        ring_u = np.concatenate([xs, xs, np.full(H, xs[0]), np.full(H, xs[-1])])
        ring_v = np.concatenate([np.full(W, ys[0]), np.full(W, ys[-1]), ys, ys])
        mx, my = self._source(ring_u, ring_v)
        return bool(self._inside(mx, my).all())

    def _largest_crop(self) -> tuple[float, float, float, float]:
        W, H = self.size
        cx, cy = self.K[0, 2], self.K[1, 2]
        a_max = min(cx + 0.5, W - 0.5 - cx)
        b_max = min(cy + 0.5, H - 0.5 - cy)
        if a_max <= 0 or b_max <= 0:
            raise ValueError(f"principal point ({cx}, {cy}) is outside the {W}x{H} image")
        best = (0.0, 0.0, 0.0)
        for a in np.linspace(a_max * 0.3, a_max, 96):
            if not self._valid(a, 1e-3):
                continue
            lo, hi = 1e-3, b_max
            if self._valid(a, hi):
                lo = hi
            else:
                for _ in range(30):
                    mid = 0.5 * (lo + hi)
                    lo, hi = (mid, hi) if self._valid(a, mid) else (lo, mid)
            if a * lo > best[0]:
                best = (a * lo, a, lo)
        if best[0] == 0:
            raise ValueError(f"kappa={self.kappa}: no blank-free crop exists for this camera")
        _, a, b = best
        # the final check on every output pixel (not only the ring); shrink a little if needed
        for _ in range(100):
            crop = (cx - a, cy - b, cx + a, cy + b)
            mx, my = self._source(*self._crop_grid(crop))
            if self._inside(mx, my).all():
                return crop
            a, b = a * 0.999, b * 0.999
        raise RuntimeError("could not find a blank-free crop")  # pragma: no cover

    def distort(self, img: np.ndarray) -> np.ndarray:
        """The distorted image (middle panel of figure 4): bilinear, blank (0) outside the rectified image."""
        self._check(img)
        return cv2.remap(img, *self.map_distort, interpolation=cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    def apply(self, img: np.ndarray) -> np.ndarray:
        """Distorted, cropped and scaled back to the original size (right panel of figure 4)."""
        self._check(img)
        return cv2.remap(img, *self.map_apply, interpolation=cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    def _check(self, img: np.ndarray) -> None:
        if (img.shape[1], img.shape[0]) != self.size:
            raise ValueError(f"image is {img.shape[1]}x{img.shape[0]}, but this distortion was built for "
                             f"{self.size[0]}x{self.size[1]}")


@lru_cache(maxsize=16)
def _cached(K_key: tuple, size: tuple[int, int], kappa: tuple) -> RadialDistortion:
    return RadialDistortion(np.array(K_key).reshape(3, 3), size, kappa)


def for_camera(K: np.ndarray, size: tuple[int, int], kappa=KAPPA) -> RadialDistortion:
    """A cached :class:`RadialDistortion` (maps are computed once per intrinsics, image size and kappa)."""
    return _cached(tuple(np.asarray(K, float).ravel().tolist()), tuple(int(s) for s in size),
                   tuple(float(k) for k in kappa))


# ----------------------------------------------------------------------------- datasets
def distort_sequence(src_root: str | Path, seq_id, out_root: str | Path, kappa=KAPPA) -> dict:
    """Write the distorted copy of one sequence (every camera present) under ``out_root``.

    ``calib.txt``, ``times.txt`` and ``poses/NN.txt`` are copied unchanged: the estimator is
    not told about the distortion. Returns a summary (frames per camera, crop rectangles).
    """
    seq = kitti.Sequence(src_root, seq_id)
    out_root = Path(out_root)
    folder = out_root / "sequences" / seq.seq_id
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(seq.path / "calib.txt", folder / "calib.txt")
    shutil.copyfile(seq.path / "times.txt", folder / "times.txt")
    pose_file = seq.root / "poses" / f"{seq.seq_id}.txt"
    if pose_file.is_file():
        (out_root / "poses").mkdir(parents=True, exist_ok=True)
        shutil.copyfile(pose_file, out_root / "poses" / f"{seq.seq_id}.txt")
    summary = {"frames": {}, "crop": {}}
    for cam in seq.cameras:
        size = seq.camera_image_size(cam)
        model = for_camera(seq.K(cam), size, kappa)
        (folder / f"image_{cam}").mkdir(exist_ok=True)
        n = seq.frames_available(cam)
        for i in range(n):
            src = seq.image_path(i, cam)
            img = cv2.imread(str(src), cv2.IMREAD_UNCHANGED)
            if img is None:
                raise kitti.KittiFormatError(f"{src}: cannot be decoded as an image")
            out = folder / f"image_{cam}" / src.name
            kitti.write_png(out, model.apply(img))
        summary["frames"][cam] = n
        summary["crop"][cam] = [round(c, 4) for c in model.crop]
    return summary


def source_fingerprint(root: Path, seqs: list[str]) -> str:
    """Content fingerprint (``dpclite.cache``) of the source sequences' files and pose files: a
    source rebuilt in place is noticed, a copied one is recognised."""
    from dpclite.cache import dataset_files, fingerprint

    for seq_id in seqs:
        if not (root / "sequences" / seq_id).is_dir():
            raise kitti.KittiMissingError(f"{root / 'sequences' / seq_id}: missing sequence folder")
    return fingerprint({"kind": "distortion-source"}, files=dataset_files(root, seqs), root=root)


def distort_dataset(src_root: str | Path, out_root: str | Path, sequences=None, kappa=KAPPA,
                    force: bool = False) -> Path:
    """Distort every (or the listed) sequence of a KITTI-layout dataset into ``out_root`` (same layout).

    Cached: when ``out_root/manifest.json`` records the same source, sequences and kappa, nothing is done.
    """
    src_root, out_root = Path(src_root).resolve(), Path(out_root)
    seqs = [kitti.normalise_seq_id(s) for s in sequences] if sequences else kitti.list_sequences(src_root)
    wanted = {"distortion_version": DISTORTION_VERSION, "sequences": seqs,
              "kappa": [float(k) for k in kappa], "source_fingerprint": source_fingerprint(src_root, seqs)}
    manifest_path = out_root / "manifest.json"
    if manifest_path.is_file() and not force:
        found = json.loads(manifest_path.read_text())
        if all(found.get(k) == v for k, v in wanted.items()):
            return out_root
    if out_root.resolve() == src_root:
        raise ValueError(f"--out {out_root} is the source dataset; write the distorted copy elsewhere")
    ours = out_root / ".dpclite-distorted"  # written before the first frame: a half-written copy is ours too
    if not force and not paths.may_build_in(out_root, ours.name):
        raise FileExistsError(f"{out_root}: exists, is not empty and has no manifest.json of a distorted "
                              "dataset; not writing into it (use force=True / --force)")
    out_root.mkdir(parents=True, exist_ok=True)
    manifest_path.unlink(missing_ok=True)
    ours.write_text("made by dpclite.distortion; safe to delete with the copy\n")
    for seq_id in seqs:  # no stale frames of an earlier, longer source
        shutil.rmtree(out_root / "sequences" / seq_id, ignore_errors=True)
    t0 = time.perf_counter()
    # one thread per sequence and core (dpclite.paths.workers): OpenCV's decoding, remapping and
    # encoding release the GIL; each sequence's files are the same bytes as from one thread
    done = parallel.side_by_side(lambda s: distort_sequence(src_root, s, out_root, kappa), seqs,
                                 paths.workers(len(seqs)))
    summaries = dict(zip(seqs, list(done)))
    manifest_path.write_text(json.dumps({**wanted, "source": str(src_root), "summary": summaries,
                                         "seconds": round(time.perf_counter() - t0, 1)}, indent=1))
    return out_root


# ----------------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, help="root of the source dataset (KITTI layout, rectified images)")
    parser.add_argument("--out", required=True, help="root of the distorted copy to write")
    parser.add_argument("--sequences", nargs="+", default=None, help="sequence ids (default: all)")
    parser.add_argument("--kappa", nargs=3, type=float, default=list(KAPPA), metavar=("K1", "K2", "K3"),
                        help="eq. 29 coefficients (default: the paper's -0.3 0.2 0.01)")
    parser.add_argument("--force", action="store_true", help="rewrite even when the cache matches")


def main(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    out = distort_dataset(args.data, args.out, args.sequences, tuple(args.kappa), force=args.force)
    manifest = json.loads((Path(out) / "manifest.json").read_text())
    for seq, info in manifest.get("summary", {}).items():
        print(f"{seq}: frames per camera {info['frames']}, crop (l, t, r, b) of camera 0 {info['crop'].get('0')}")
    print(f"{out}  ({time.perf_counter() - t0:.1f} s)")
    return 0
