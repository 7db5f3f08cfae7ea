"""Sparse stereo features: bucketed detection, stereo and temporal KLT matching, circular check.

Chapter 05 (``notebooks/05_stereo_vo.ipynb``) draws each step on a real pair. The
detectors and the pyramidal Lucas-Kanade tracker are OpenCV's; this module only decides
where to look and which matches to trust:

1. keypoints (FAST or GFTT) spread over the image by ``bucket x bucket`` px buckets with
   a cap per bucket (libviso2's 50 x 50 px bucketing);
2. a stereo match left -> right (KLT, then kept only near the same rectified row and
   with a disparity in range);
3. a temporal match left_t -> left_t+1 (KLT, optionally started from a predicted flow);
4. the circular check: left_t -> left_t+1 -> right_t+1 -> right_t must land within
   ``circle_tol`` px of the stereo match right_t of step 2, closing the loop over the
   four images of two stereo pairs.

Tracks persist: the matches that survive at t+1 are reused as the features of t+1, and
new keypoints are added only in buckets that have fallen below their cap.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np


@dataclass(frozen=True)
class FeatureParams:
    """Knobs of the front end (defaults chosen on KITTI-sized images, ~1226 x 370)."""

    detector: str = "fast"  # "fast" or "gftt"
    fast_threshold: int = 15
    gftt_quality: float = 0.01
    bucket: int = 50  # bucket size in px at reference_width (libviso2: 50 x 50 px on KITTI)
    reference_width: int | None = 1226  # buckets scale with the image width (None: bucket in px as given)
    per_bucket: int = 4  # cap per bucket
    border: int = 8  # px ignored at the image border
    min_distance: float = 6.0  # px between a new keypoint and an existing track
    klt_win: int = 11
    klt_levels: int = 4
    klt_levels_guided: int = 2  # when the KLT starts from a prediction (tracking, loop closure)
    klt_iters: int = 30
    row_tol: float = 1.0  # |vR - vL| allowed on a rectified pair, px
    min_disparity: float = 0.5
    max_disparity: float = 200.0
    circle_tol: float = 1.0  # circular-check tolerance, px
    max_track_age: int = 1000


@dataclass
class StereoFeatures:
    """Matched stereo keypoints of one frame: ``left[i]`` and ``right[i]`` (px, float32)."""

    left: np.ndarray  # [N, 2]
    right: np.ndarray  # [N, 2]
    age: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int32))  # frames tracked

    def __len__(self) -> int:
        return len(self.left)

    def measurements(self, right_row: bool = False) -> np.ndarray:
        """``[N, 3]`` float64 stereo measurements ``(uL, vL, uR)``; ``[N, 4]`` with ``vR`` last when
        ``right_row`` (:class:`dpclite.odometry.stereo_camera.StereoCamera`)."""
        cols = [self.left[:, 0], self.left[:, 1], self.right[:, 0]] + ([self.right[:, 1]] if right_row else [])
        return np.column_stack(cols).astype(np.float64)


def image_is_degenerate(img: np.ndarray, min_std: float = 2.0) -> str | None:
    """A reason string when ``img`` cannot carry features (blank, black, saturated), else None."""
    img = np.asarray(img)
    if img.size == 0:
        return "empty image"
    sub = img[::4, ::4]
    mean = float(sub.mean())
    if float(sub.std()) < min_std:
        if mean < 10:
            return "black image"
        if mean > 245:
            return "saturated image"
        return "blank (textureless) image"
    return None


def bucket_size(width: int, params: FeatureParams = FeatureParams()) -> float:
    """Bucket side in px for an image ``width`` px wide (50 px at KITTI's 1226 px by default)."""
    if params.reference_width is None:
        return float(params.bucket)
    return params.bucket * width / params.reference_width


def detect(img: np.ndarray, params: FeatureParams = FeatureParams(), existing: np.ndarray | None = None) -> np.ndarray:
    """Keypoints ``[N, 2]`` float32 spread by bucketing: at most ``per_bucket`` per bucket.

    With ``existing`` tracks, a bucket keeps room only for ``per_bucket - (tracks in it)``
    new keypoints, and keypoints closer than ``min_distance`` to a track are dropped.
    """
    h, w = img.shape[:2]
    if params.detector == "fast":
        kps = cv2.FastFeatureDetector_create(params.fast_threshold, True).detect(img)
        if not kps:
            return np.zeros((0, 2), np.float32)
        xy = cv2.KeyPoint_convert(kps).reshape(-1, 2).astype(np.float32)
        resp = np.array([k.response for k in kps], dtype=np.float32)
    elif params.detector == "gftt":
        cand = cv2.goodFeaturesToTrack(img, 4000, params.gftt_quality, 3)
        if cand is None:
            return np.zeros((0, 2), np.float32)
        xy = cand.reshape(-1, 2).astype(np.float32)
        resp = -np.arange(len(xy), dtype=np.float32)  # returned strongest first
    else:
        raise ValueError(f"detector must be 'fast' or 'gftt', got {params.detector!r}")
    b = params.border
    inside = (xy[:, 0] >= b) & (xy[:, 0] < w - b) & (xy[:, 1] >= b) & (xy[:, 1] < h - b)
    xy, resp = xy[inside], resp[inside]
    size = bucket_size(w, params)
    nbx = int(w // size) + 1
    n_buckets = nbx * (int(h // size) + 1)

    def bucket_of(p):
        return (p[:, 1] // size).astype(np.int64) * nbx + (p[:, 0] // size).astype(np.int64)

    room = np.full(n_buckets, params.per_bucket, dtype=np.int64)
    if existing is not None and len(existing):
        room -= np.bincount(bucket_of(existing), minlength=n_buckets)
        occupied = np.zeros((h // 4 + 1, w // 4 + 1), bool)  # coarse occupancy grid, 4 px cells
        r = int(np.ceil(params.min_distance / 4))
        ex = (existing[:, 1] // 4).astype(int), (existing[:, 0] // 4).astype(int)
        rows = [np.clip(ex[0] + dy, 0, h // 4) for dy in range(-r, r + 1)]
        cols = [np.clip(ex[1] + dx, 0, w // 4) for dx in range(-r, r + 1)]
        for row in rows:
            for col in cols:
                occupied[row, col] = True
        free = ~occupied[(xy[:, 1] // 4).astype(int), (xy[:, 0] // 4).astype(int)]
        xy, resp = xy[free], resp[free]
    if len(xy) == 0:
        return np.zeros((0, 2), np.float32)
    bid = bucket_of(xy)
    order = np.lexsort((-resp, bid))
    sb = bid[order]
    starts = np.flatnonzero(np.r_[True, sb[1:] != sb[:-1]])
    rank = np.arange(len(sb)) - np.repeat(starts, np.diff(np.r_[starts, len(sb)]))
    keep = order[rank < room[sb]]
    return xy[keep]


def _klt(img0, img1, p0, params: FeatureParams, guess=None, levels=None):
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, params.klt_iters, 0.01)
    kw = dict(winSize=(params.klt_win, params.klt_win), maxLevel=params.klt_levels if levels is None else levels,
              criteria=crit)
    p0 = np.ascontiguousarray(p0, dtype=np.float32).reshape(-1, 1, 2)
    if len(p0) == 0:
        return np.zeros((0, 2), np.float32), np.zeros(0, bool)
    if guess is not None:
        p1 = np.ascontiguousarray(guess, dtype=np.float32).reshape(-1, 1, 2).copy()
        p1, st, _ = cv2.calcOpticalFlowPyrLK(img0, img1, p0, p1, flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **kw)
    else:
        p1, st, _ = cv2.calcOpticalFlowPyrLK(img0, img1, p0, None, **kw)
    p1 = p1.reshape(-1, 2)
    h, w = img1.shape[:2]
    ok = (st.reshape(-1) == 1) & np.all(np.isfinite(p1), axis=1)
    ok &= (p1[:, 0] >= 0) & (p1[:, 0] <= w - 1) & (p1[:, 1] >= 0) & (p1[:, 1] <= h - 1)
    return p1, ok


def stereo_match(left: np.ndarray, right: np.ndarray, pts: np.ndarray, params: FeatureParams = FeatureParams(),
                 guess_disparity: np.ndarray | float | None = None, levels: int | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Right-image matches of left keypoints ``pts``: ``(right_pts [N, 2], ok [N])``.

    KLT from left to right; kept where the match stays within ``row_tol`` of the same
    rectified row and the disparity lies in ``[min_disparity, max_disparity]``.
    """
    if len(pts) == 0:
        return np.zeros((0, 2), np.float32), np.zeros(0, bool)
    guess = None
    if guess_disparity is not None:
        guess = pts.copy()
        guess[:, 0] -= np.asarray(guess_disparity, dtype=np.float32)
    pr, ok = _klt(left, right, pts, params, guess, levels=levels)
    d = pts[:, 0] - pr[:, 0]
    ok &= (np.abs(pr[:, 1] - pts[:, 1]) < params.row_tol) & (d >= params.min_disparity) & (d <= params.max_disparity)
    return pr, ok


def new_features(left: np.ndarray, right: np.ndarray, params: FeatureParams = FeatureParams(),
                 existing: StereoFeatures | None = None) -> StereoFeatures:
    """Detect keypoints in ``left`` (around ``existing`` tracks) and match them into ``right``."""
    pts = detect(left, params, None if existing is None else existing.left)
    pr, ok = stereo_match(left, right, pts, params)
    new = StereoFeatures(pts[ok], pr[ok], np.zeros(int(ok.sum()), np.int32))
    if existing is None or len(existing) == 0:
        return new
    return StereoFeatures(np.vstack([existing.left, new.left]), np.vstack([existing.right, new.right]),
                          np.concatenate([existing.age, new.age]))


def track(prev: StereoFeatures, prev_left: np.ndarray, prev_right: np.ndarray, left: np.ndarray,
          right: np.ndarray, params: FeatureParams = FeatureParams(), guess_left: np.ndarray | None = None
          ) -> tuple[np.ndarray, StereoFeatures]:
    """Track ``prev`` features into the next stereo pair with the circular check.

    Returns ``(index, cur)``: ``prev`` feature ``index[k]`` matches ``cur`` feature ``k``
    (both with a stereo match), having passed left_t -> left_t+1 -> right_t+1 -> right_t
    within ``circle_tol`` px of ``prev.right``. ``guess_left`` (``[N, 2]``) optionally
    seeds the temporal KLT (e.g. a constant-velocity prediction).
    """
    n = len(prev)
    if n == 0:
        return np.zeros(0, np.int64), StereoFeatures(np.zeros((0, 2), np.float32), np.zeros((0, 2), np.float32),
                                                     np.zeros(0, np.int32))
    l1, ok = _klt(prev_left, left, prev.left, params, guess_left,
                  levels=None if guess_left is None else params.klt_levels_guided)
    disp0 = prev.left[:, 0] - prev.right[:, 0]
    r1, ok_s = stereo_match(left, right, l1, params, guess_disparity=disp0, levels=params.klt_levels_guided)
    ok &= ok_s & (prev.age < params.max_track_age)
    idx = np.flatnonzero(ok)
    # close the loop: right_t+1 -> right_t, started from the temporal flow seen on the left
    r0_guess = r1[idx] - (l1[idx] - prev.left[idx])
    r0, ok_r = _klt(right, prev_right, r1[idx], params, r0_guess, levels=params.klt_levels_guided)
    ok_c = ok_r & (np.linalg.norm(r0 - prev.right[idx], axis=1) < params.circle_tol)
    idx = idx[ok_c]
    return idx, StereoFeatures(l1[idx], r1[idx], prev.age[idx] + 1)
