"""Correction targets (eq. 1): what DPC-Net learns, from ground truth and a VO's estimates.

For frames ``i`` and ``i + dp`` of a sequence, the true relative motion is
``T_{i,i+dp} = T_0i^-1 T_0,i+dp`` (ground truth), the estimate ``That_{i,i+dp}`` is the
VO's frame-to-frame motions compounded over the window, and the target correction is

    T*_i = T_{i,i+dp} That_{i,i+dp}^-1                                   (eq. 1)

so that ``exp(xi*^) That_{i,i+dp} = T_{i,i+dp}`` with ``xi* = log(T*_i)v`` (eq. 4).

Windows (as the authors' code samples them): every start ``i`` for training (``M - dp``
samples per dp of an M-frame sequence), non-overlapping starts ``i = 0, dp, 2dp, ...``
for validation and test. numpy only; the torch ``Dataset`` is :mod:`dpclite.learning.dataset`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dpclite.geometry.lie import normalize, se3_inv, se3_log

WINDOWS = ("all", "nonoverlapping")


@dataclass
class CorrectionSamples:
    """Correction samples of one sequence (or several, concatenated).

    Arrays of length N: ``seq`` (sequence id of each sample), ``start`` (frame index i,
    relative to the poses given), ``dp``, ``T_true`` / ``T_vo`` / ``T_target`` ``[N, 4, 4]``
    (``T_{i,i+dp}``, ``That_{i,i+dp}``, ``T*_i``), ``xi_target`` and ``xi_vo`` ``[N, 6]``
    (``log(T*_i)`` and ``log(That_{i,i+dp})``, ``[rho; phi]``).
    """

    seq: np.ndarray
    start: np.ndarray
    dp: np.ndarray
    T_true: np.ndarray
    T_vo: np.ndarray
    T_target: np.ndarray
    xi_target: np.ndarray = field(repr=False)
    xi_vo: np.ndarray = field(repr=False)

    def __len__(self) -> int:
        return int(self.start.shape[0])

    def subset(self, mask_or_index) -> "CorrectionSamples":
        return CorrectionSamples(**{k: getattr(self, k)[mask_or_index] for k in self.__dataclass_fields__})

    @staticmethod
    def concatenate(parts: list["CorrectionSamples"]) -> "CorrectionSamples":
        if not parts:
            raise ValueError("no correction samples to concatenate")
        return CorrectionSamples(**{k: np.concatenate([getattr(p, k) for p in parts])
                                    for k in CorrectionSamples.__dataclass_fields__})


ROBUST_SIGMA = 1.4826  # a normal distribution's standard deviation over its median absolute deviation


def gross_failure_free(samples: "CorrectionSamples", k: float) -> np.ndarray:
    """Mask of the samples whose target ``log(T*)`` lies within ``k`` robust standard deviations
    (1.4826 x the median absolute deviation) of the median target in every component.

    Beyond the paper. The few windows where the VO failed grossly have targets many times larger
    than the rest; squared losses (the least squares of ``linear``, eqs. 2-3 weighted by the
    covariance of eqs. 5-6, itself inflated by them) then follow those few windows. Screening them
    out of the *training* set lets a corrector learn the VO's systematic error; validation and test
    windows are never screened.
    """
    if not (np.isfinite(k) and k > 0):
        raise ValueError(f"the gross-failure screen needs k > 0 robust standard deviations, got {k!r}")
    y = np.asarray(samples.xi_target, dtype=np.float64)
    if len(y) == 0:
        return np.zeros(0, dtype=bool)
    med = np.median(y, axis=0)
    spread = ROBUST_SIGMA * np.median(np.abs(y - med), axis=0)
    spread = np.where(spread > 0, spread, np.finfo(float).tiny)  # a component that never varies screens nothing
    return (np.abs(y - med) <= k * spread).all(axis=1)


def window_starts(n_frames: int, dp: int, windows: str = "all") -> np.ndarray:
    """Start frames of the windows of ``dp`` frames in an ``n_frames`` sequence.

    ``"all"``: every ``i`` with ``i + dp < n_frames`` (training); ``"nonoverlapping"``:
    ``i = 0, dp, 2dp, ...`` (validation and test).
    """
    if windows not in WINDOWS:
        raise ValueError(f"windows must be one of {WINDOWS}, got {windows!r}")
    if dp < 1:
        raise ValueError(f"dp must be >= 1, got {dp}")
    step = 1 if windows == "all" else dp
    return np.arange(0, max(n_frames - dp, 0), step)


def correction_samples(gt_poses, vo_poses, dps=(4,), windows: str = "all", seq_id: str = "",
                       min_samples: int = 1) -> CorrectionSamples:
    """Targets ``T*_i = T_{i,i+dp} That_{i,i+dp}^-1`` (eq. 1) of one sequence.

    ``gt_poses``, ``vo_poses``: ``[M, 4, 4]`` poses ``T_0i`` of the same frames (the ground
    truth re-based and, for a colour-camera VO, moved into that camera); both are projected
    onto SE(3) first (``lie.normalize``). ``dps``: window
    lengths; ``windows``: see :func:`window_starts`. Raises ValueError when the trajectories
    disagree in length or give fewer than ``min_samples`` samples (a sequence too short for dp).
    """
    gt = np.asarray(gt_poses, dtype=np.float64)
    vo = np.asarray(vo_poses, dtype=np.float64)
    if gt.ndim != 3 or gt.shape[1:] != (4, 4) or vo.shape != gt.shape:
        raise ValueError(f"sequence {seq_id or '?'}: ground truth {gt.shape} and VO {vo.shape} must both be "
                         f"[M, 4, 4] poses of the same frames")
    # KITTI's 7-digit rotations are orthonormal to about 3e-7 only: project onto SE(3) first, so
    # that eq. 4 holds exactly (exp(xi*^) That = T to rounding) and log is well defined
    gt, vo = np.asarray(normalize(gt)), np.asarray(normalize(vo))
    m = gt.shape[0]
    starts, lengths = [], []
    for dp in dps:
        s = window_starts(m, int(dp), windows)
        starts.append(s)
        lengths.append(np.full(s.shape, int(dp)))
    start = np.concatenate(starts).astype(int)
    dp_arr = np.concatenate(lengths).astype(int)
    if start.size < min_samples:
        raise ValueError(f"sequence {seq_id or '?'}: {m} frames give {start.size} samples for dp {list(dps)} "
                         f"({windows} windows); need at least {min_samples}: use a longer sequence or a smaller dp")
    end = start + dp_arr
    T_true = np.linalg.inv(gt[start]) @ gt[end]
    T_vo = np.linalg.inv(vo[start]) @ vo[end]
    T_target = T_true @ se3_inv(T_vo)
    return CorrectionSamples(seq=np.full(start.shape, str(seq_id), dtype=object), start=start, dp=dp_arr,
                             T_true=T_true, T_vo=T_vo, T_target=T_target,
                             xi_target=np.asarray(se3_log(T_target, check=False)),
                             xi_vo=np.asarray(se3_log(T_vo, check=False)))


def target_covariance(samples: CorrectionSamples) -> np.ndarray:
    """The empirical covariance of the training targets' ``log(T*)`` (eqs. 5-6), 6x6, ``[rho; phi]``
    (:func:`dpclite.learning.losses.correction_covariance`, which loads torch)."""
    from dpclite.learning.losses import correction_covariance

    return np.asarray(correction_covariance(samples.T_target), dtype=np.float64)
