"""Front end: bucketed detection, stereo row matching, temporal tracking with the circular check."""

import cv2
import numpy as np
import pytest

from dpclite.odometry.stereo_features import (FeatureParams, StereoFeatures, bucket_size, detect, image_is_degenerate,
                                              new_features, track)


@pytest.fixture
def texture(rng):
    t = cv2.GaussianBlur((rng.random((300, 700)) * 255).astype(np.float32), (0, 0), 1.5)
    return cv2.normalize(t, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def shift(img, dx, dy=0.0):
    M = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(img, M, (img.shape[1], img.shape[0]), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


@pytest.mark.parametrize("detector", ["fast", "gftt"])
def test_bucketing_caps_every_bucket(texture, detector):
    params = FeatureParams(detector=detector, bucket=50, per_bucket=3, reference_width=None)
    pts = detect(texture, params)
    bid = (pts[:, 1] // 50).astype(int) * 100 + (pts[:, 0] // 50).astype(int)
    counts = np.bincount(bid)
    assert counts.max() <= 3
    assert (counts == 3).sum() > 0.8 * (6 * 14)  # textured everywhere: most buckets full
    b = params.border
    assert np.all((pts >= b) & (pts < np.array(texture.shape[::-1]) - b))


def test_buckets_scale_with_image_width():
    assert bucket_size(1226) == pytest.approx(50.0)
    assert bucket_size(613) == pytest.approx(25.0)
    assert bucket_size(613, FeatureParams(reference_width=None)) == 50


def test_existing_tracks_fill_their_buckets(texture):
    params = FeatureParams(per_bucket=3)
    first = detect(texture, params)
    more = detect(texture, params, existing=first)
    assert len(more) < 0.1 * len(first)  # buckets already full: (almost) nothing new


def test_stereo_match_recovers_subpixel_disparity(texture):
    right = shift(texture, -12.3)  # uR = uL - 12.3
    feats = new_features(texture, right, FeatureParams())
    d = feats.left[:, 0] - feats.right[:, 0]
    inner = (feats.left[:, 0] > 30) & (feats.left[:, 0] < 660)
    assert len(feats) > 100
    assert np.median(np.abs(d[inner] - 12.3)) < 0.05
    assert np.all(np.abs(feats.left[:, 1] - feats.right[:, 1]) < 1.0)


def test_track_with_circular_check_rejects_bad_stereo(texture):
    right = shift(texture, -10.0)
    params = FeatureParams()
    feats = new_features(texture, right, params)
    n = len(feats)
    bad = np.arange(n) % 5 == 0
    corrupted = feats.right.copy()
    corrupted[bad, 0] -= 3.0  # wrong stereo matches at t: the loop cannot close on them
    prev = StereoFeatures(feats.left, corrupted, np.zeros(n, np.int32))
    left1, right1 = shift(texture, 4.0, 1.0), shift(texture, -6.0, 1.0)
    idx, cur = track(prev, texture, right, left1, right1, params)
    kept = np.zeros(n, bool)
    kept[idx] = True
    assert not np.any(kept & bad)
    assert kept[~bad].mean() > 0.8
    inner = np.all((prev.left[idx] > 30) & (prev.left[idx] < np.array([670, 270])), axis=1)  # away from warp borders
    assert inner.sum() > 100
    assert np.allclose(cur.left[inner] - prev.left[idx][inner], [4.0, 1.0], atol=0.1)


@pytest.mark.parametrize("value, word", [(0, "black"), (255, "saturated"), (128, "textureless")])
def test_degenerate_images_are_named(value, word):
    assert word in image_is_degenerate(np.full((50, 80), value, np.uint8))


def test_textured_image_is_not_degenerate(texture):
    assert image_is_degenerate(texture) is None


def test_unknown_detector_is_rejected(texture):
    with pytest.raises(ValueError, match="detector"):
        detect(texture, FeatureParams(detector="orbx"))
