"""The training data of DPC-Net: one sequence's ground truth, S-VO estimates and resized
frames (:class:`SequenceData`), and the torch ``Dataset`` of image quads and targets.

A sample is the image quad ``I_{t_i, t_i+dp}`` (the stereo pairs at both time steps;
the left images alone for the monocular rotation and yaw variants, as in the paper),
normalised per channel with the training set's mean and spread, together with the VO's
estimate ``xi_hat = log(That_{i,i+dp})`` and the target ``T*_i`` (eq. 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch.utils.data import Dataset

from dpclite.learning.targets import CorrectionSamples, correction_samples


@dataclass
class SequenceData:
    """What training and correction need of one sequence.

    ``gt`` and ``vo``: ``[M, 4, 4]`` poses ``T_0i`` of camera 0 (the VO runs on the gray pair
    as in the paper's estimator; the ground truth is re-based on the first frame);
    ``frames``: uint8 ``[M, 2, H, W, C]`` resized images of the network's camera pair.
    """

    seq_id: str
    gt: np.ndarray
    vo: np.ndarray
    frames: np.ndarray | None
    vo_covariances: np.ndarray | None = None

    def samples(self, dps, windows: str) -> CorrectionSamples:
        return correction_samples(self.gt, self.vo, dps, windows, seq_id=self.seq_id)


def load_sequence(root, seq_id: str, camera: str | None = "colour", size: tuple[int, int] = (32, 96),
                  vo_camera: str = "gray", progress: bool = True) -> SequenceData:
    """Ground truth, the (cached) S-VO over every frame with images, and the resized frames
    of the ``camera`` pair (none with ``camera=None``: a blind corrector needs no image)."""
    return load_sequences(root, [seq_id], camera, size, vo_camera, progress)[0]


def load_sequences(root, seq_ids, camera: str | None = "colour", size: tuple[int, int] = (32, 96),
                   vo_camera: str = "gray", progress: bool = True) -> list[SequenceData]:
    """:func:`load_sequence` of several sequences of ``root``, in order. The S-VO runs of those not
    yet cached run side by side, one process per core (:func:`dpclite.vo.prefetch_vo`), and the
    resized frames of two sequences at a time (PNG decoding releases the GIL): the same results
    as one :func:`load_sequence` call each, in about half the time on two cores."""
    from dpclite import parallel, paths
    from dpclite.datasets.kitti import Sequence
    from dpclite.geometry.trajectory import select_frames
    from dpclite.learning.images import resized_frames
    from dpclite.odometry.stereo_camera import camera_indices
    from dpclite.odometry.vo import prefetch_vo, run_vo

    seqs = [Sequence(root, s) for s in seq_ids]
    for seq in seqs:
        if seq.poses is None:
            raise FileNotFoundError(f"{seq.root / 'poses' / (seq.seq_id + '.txt')}: missing ground truth; "
                                    f"sequence {seq.seq_id} cannot give correction targets")
    frames = [None] * len(seqs) if camera is None else list(parallel.side_by_side(
        lambda seq: resized_frames(seq, camera, size, progress=progress), seqs, paths.workers(len(seqs))))
    ranges = []
    for seq, f in zip(seqs, frames):
        n_vo = seq.frames_available(camera_indices(vo_camera)[0])
        ranges.append((0, min(n_vo, len(seq.poses), n_vo if f is None else len(f))))
    prefetch_vo(list(zip(seqs, ranges)), vo_camera, progress)
    out = []
    for seq, f, ab in zip(seqs, frames, ranges):
        res = run_vo(seq, ab, vo_camera, cache=True, progress=progress)
        cov = getattr(res, "covariances", None)
        m = ab[1]
        out.append(SequenceData(seq.seq_id, select_frames(seq.poses, 0, m), np.asarray(res.poses),
                                None if f is None else f[:m], None if cov is None else np.asarray(cov)))
    return out


@dataclass
class Normalisation:
    """Per-channel image mean/std (0-255 scale) and the mean/std of ``xi_hat`` over the training set."""

    image_mean: np.ndarray
    image_std: np.ndarray
    xi_mean: np.ndarray
    xi_std: np.ndarray

    @staticmethod
    def fit(frames: list[np.ndarray], samples: CorrectionSamples, mono: bool) -> "Normalisation":
        """The training set's statistics. ``frames``: each sequence's ``[M, 2, H, W, C]`` images (the left
        camera's alone with ``mono``); the image mean and (population) std per channel, plus 1e-3.

        The pixels are streamed, one frame at a time (a KITTI fold at 120 x 400 RGB is about 55 GB as
        one float64 array): each frame's count, mean and sum of squared deviations in float64, merged
        into the running ones by Chan et al.'s pairwise update, which is as accurate as the
        two-pass formula on the whole array (no cancellation of large sums of squares)."""
        n, mean, m2 = 0, None, None
        for seq in frames:
            for frame in seq:
                x = (frame[:1] if mono else frame).astype(np.float64)  # the one frame of float64
                c = x.shape[-1]
                x = x.reshape(-1, c)
                k = x.shape[0]
                if k == 0:
                    continue
                fmean = x.mean(axis=0)
                x -= fmean
                np.square(x, out=x)
                fm2 = x.sum(axis=0)
                del x  # before the next frame's copy: never two at once
                if mean is None:
                    n, mean, m2 = k, fmean, fm2
                    continue
                delta = fmean - mean
                total = n + k
                mean = mean + delta * (k / total)
                m2 = m2 + fm2 + delta ** 2 * (n * k / total)
                n = total
        if mean is None:
            raise ValueError("Normalisation.fit: no frame to fit the image mean and spread on")
        std = np.sqrt(m2 / n) + 1e-3
        xi_std = samples.xi_vo.std(axis=0)
        return Normalisation(mean, std, samples.xi_vo.mean(axis=0), np.where(xi_std > 1e-12, xi_std, 1.0))

    def state(self) -> dict:
        return {k: np.asarray(getattr(self, k)).tolist() for k in ("image_mean", "image_std", "xi_mean", "xi_std")}

    @staticmethod
    def from_state(state: dict) -> "Normalisation":
        return Normalisation(*(np.asarray(state[k], dtype=np.float64)
                               for k in ("image_mean", "image_std", "xi_mean", "xi_std")))


# Mirror augmentation. Mirroring the world in the camera's x (right) axis, S = diag(-1, 1, 1), maps a
# rectified stereo rig onto one: the right camera becomes the left one, and each image is flipped left to
# right (exactly so when the principal point is the image centre; KITTI's lies within 2 % of the width of
# it). A motion T becomes S T S, so a target T* = T That^-1 (eq. 1) becomes S T* S, and xi = [rho; phi]
# becomes [S rho; det(S) S phi] = MIRROR_XI * xi.
MIRROR_T = np.diag([-1.0, 1.0, 1.0, 1.0])
MIRROR_XI = np.array([-1.0, 1.0, 1.0, 1.0, -1.0, -1.0])
AUGMENTATIONS = ("none", "mirror")


def image_quad(frames: np.ndarray, start: int, dp: int, mono: bool, norm: Normalisation,
               mirrored: bool = False) -> torch.Tensor:
    """``[2, C', H, W]`` float32: the (stereo or left) images at ``start`` and ``start + dp``, normalised,
    each time step's images stacked on channels (C' = 2C stereo, C mono). ``mirrored``: the images the
    mirrored rig sees (cameras swapped, each flipped left to right; see :data:`MIRROR_XI`)."""
    quad = frames[[start, start + dp]]  # [2, 2, H, W, C]
    if mirrored:
        quad = quad[:, ::-1, :, ::-1]
    if mono:
        quad = quad[:, :1]
    x = (quad.astype(np.float32) - norm.image_mean.astype(np.float32)) / norm.image_std.astype(np.float32)
    x = np.moveaxis(x, -1, 2)  # [2, cams, C, H, W]
    return torch.from_numpy(np.ascontiguousarray(x.reshape(2, -1, *x.shape[-2:])))


class CorrectionDataset(Dataset):
    """Samples of one or several sequences: ``(images [2, C', H, W], xi_hat normalised [6], xi_hat [6],
    T* [4, 4], index)``. With ``mirror``, twice as many: sample ``n + k`` is sample ``k`` seen by the
    mirrored rig (:data:`MIRROR_XI`): its images, its VO estimate and its target mirrored."""

    def __init__(self, samples: CorrectionSamples, frames: dict[str, np.ndarray], norm: Normalisation,
                 mono: bool = False, mirror: bool = False):
        missing = sorted(set(samples.seq) - set(frames))
        if missing:
            raise ValueError(f"no frames for sequence(s) {missing}")
        self.samples, self.frames, self.norm, self.mono, self.mirror = samples, frames, norm, mono, mirror
        xi_vo, T_target = samples.xi_vo, samples.T_target
        if mirror:
            xi_vo = np.concatenate([xi_vo, xi_vo * MIRROR_XI])
            T_target = np.concatenate([T_target, MIRROR_T @ T_target @ MIRROR_T])
        self.xi_hat_norm = torch.from_numpy(((xi_vo - norm.xi_mean) / norm.xi_std).astype(np.float32))
        self.xi_hat = torch.from_numpy(xi_vo.astype(np.float32))
        self.T_target = torch.from_numpy(T_target.astype(np.float32))

    def __len__(self) -> int:
        return len(self.samples) * (2 if self.mirror else 1)

    def __getitem__(self, k: int):
        s, n = self.samples, len(self.samples)
        j = k % n
        x = image_quad(self.frames[s.seq[j]], int(s.start[j]), int(s.dp[j]), self.mono, self.norm, mirrored=k >= n)
        return x, self.xi_hat_norm[k], self.xi_hat[k], self.T_target[k], k
