"""Tests of ``python -m dpclite subsample`` (dpclite.subsample) on a tiny fake KITTI and on the excerpt."""

from __future__ import annotations

import io
import json
import sys

import cv2
import numpy as np
import pytest

from dpclite.__main__ import main as cli
from dpclite.kitti import KittiFormatError, KittiFrameError, KittiMissingError, Sequence
from dpclite.subsample import (ProgressBar, load_resized_cache, parse_frames, parse_range, parse_size, read_manifest,
                               subsample)

W, H = 40, 24  # fake source images
SIZE = (20, 12)  # cache size used on the fake data


@pytest.fixture
def fake(tmp_path, rng, kitti_fake):
    """Two tiny sequences (tests/kitti_fixtures.py): 00 with 6 gray and 4 colour frames, 03 with 5 of each."""
    root = tmp_path / "kitti"
    kitti_fake.make_dataset(root, rng, seq="00", n=6, colour_n=4, size=(W, H))
    kitti_fake.make_dataset(root, rng, seq="03", n=5, colour_n=5, size=(W, H))
    return root


@pytest.fixture
def argv_guard(monkeypatch):
    """dpclite.__main__.main rewrites sys.argv; restore it after the test."""
    monkeypatch.setattr(sys, "argv", list(sys.argv))


def test_range_is_renumbered_and_self_consistent(fake, tmp_path):
    out = subsample(fake, tmp_path / "out", sequences=["00"], frames=(1, 5), size=SIZE)
    src, sub = Sequence(fake, 0), Sequence(out, "00")
    assert sub.n_frames == 4 and [sub.frames_available(c) for c in range(4)] == [4, 4, 3, 3]
    for k in range(4):  # the same PNG bytes, renumbered: nothing re-encoded
        for cam in range(4):
            if k < sub.frames_available(cam):
                assert sub.image_path(k, cam).read_bytes() == src.image_path(k + 1, cam).read_bytes()
    assert len(sub.times) == len(sub.poses) == 4
    assert sub.times[0] == 0.0
    np.testing.assert_allclose(np.diff(sub.times), np.diff(src.times[1:5]), atol=1e-12)
    np.testing.assert_allclose(sub.poses[0], np.eye(4), atol=1e-12)
    for i, j in [(0, 3), (1, 2), (3, 0)]:
        np.testing.assert_allclose(sub.relative_pose(i, j), src.relative_pose(i + 1, j + 1), atol=1e-9)
    np.testing.assert_array_equal(sub.P[2], src.P[2])
    manifest = read_manifest(out)
    entry = manifest["sequences"]["00"]
    assert entry["source_frames"] == [1, 5] and entry["n_frames"] == 4 and entry["poses_rebased"]
    np.testing.assert_allclose(np.reshape(entry["T_0a"], (4, 4)), src.gt_pose(1))
    assert entry["time_offset_s"] == pytest.approx(src.times[1])
    assert manifest["size"] == list(SIZE) and manifest["format_version"] == 1
    assert manifest["source_root"] == str(fake.resolve()) and list(manifest["sequences"]) == ["00"]


def test_cache_holds_resized_rgb_frames(fake, tmp_path):
    out = subsample(fake, tmp_path / "out", sequences=["00"], frames=(1, 5), size=SIZE)
    src = Sequence(fake, 0)
    for cam in (2, 3):
        cache = load_resized_cache(out, 0, camera=cam)
        assert cache.shape == (3, SIZE[1], SIZE[0], 3) and cache.dtype == np.uint8
        for k in range(3):
            bgr = cv2.imread(str(src.image_path(k + 1, cam)), cv2.IMREAD_COLOR)
            expected = cv2.resize(bgr[..., ::-1], SIZE, interpolation=cv2.INTER_AREA)
            np.testing.assert_array_equal(cache[k], expected)
    np.testing.assert_array_equal(load_resized_cache(out, "00"), load_resized_cache(out, 0, camera=2))
    with pytest.raises(KittiMissingError, match="camera 0"):
        load_resized_cache(out, 0, camera=0)
    with pytest.raises(KittiMissingError, match="no sequence 03"):
        load_resized_cache(out, 3)


def test_gray_cache_and_default_range(fake, tmp_path):
    out = subsample(fake, tmp_path / "out", size=SIZE, gray=True, link=False)
    manifest = read_manifest(out)
    assert list(manifest["sequences"]) == ["00", "03"] and manifest["files"] == "copy"
    assert manifest["sequences"]["00"]["source_frames"] == [0, 6]
    assert not manifest["sequences"]["00"]["poses_rebased"]
    cache = load_resized_cache(out, 3)
    assert cache.shape == (5, SIZE[1], SIZE[0])
    src = Sequence(fake, 3)
    np.testing.assert_array_equal(cache[4], cv2.resize(src.image(4, 0), SIZE, interpolation=cv2.INTER_AREA))
    # a range starting at 0 keeps the listed times and poses unchanged
    sub = Sequence(out, 3)
    np.testing.assert_array_equal(sub.poses, src.poses[:5])
    np.testing.assert_array_equal(sub.times, src.times[:5])


def test_per_sequence_ranges(fake, tmp_path):
    out = subsample(fake, tmp_path / "out", sequences=["00", 3], frames={"00": (0, 2), "3": (2, 5)}, size=SIZE)
    assert Sequence(out, 0).n_frames == 2 and Sequence(out, 3).n_frames == 3
    assert load_resized_cache(out, 3).shape[0] == 3


def test_idempotent_and_refuses_to_clobber(fake, tmp_path):
    out = tmp_path / "out"
    subsample(fake, out, sequences=["00"], frames=(0, 3), size=SIZE)
    cache_file = out / "resized/00/image_2.npy"
    stamp = cache_file.stat().st_mtime_ns
    assert subsample(fake, out, sequences=["00"], frames=(0, 3), size=SIZE) == out
    assert cache_file.stat().st_mtime_ns == stamp  # nothing rewritten
    with pytest.raises(FileExistsError, match="--force"):
        subsample(fake, out, sequences=["00"], frames=(0, 4), size=SIZE)
    subsample(fake, out, sequences=["03"], frames=(0, 4), size=SIZE, force=True)
    assert list(read_manifest(out)["sequences"]) == ["03"] and not (out / "sequences/00").exists()
    assert not (out / "poses/00.txt").exists()
    # an interrupted run (manifest not complete) is rebuilt by the same command
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["complete"] = False
    (out / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(KittiFormatError, match="interrupted"):
        load_resized_cache(out, 3)
    subsample(fake, out, sequences=["03"], frames=(0, 4), size=SIZE)
    assert load_resized_cache(out, 3).shape[0] == 4


def test_refuses_foreign_folders(fake, tmp_path):
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    with pytest.raises(FileExistsError, match="not a subsample output"):
        subsample(fake, other, sequences=["00"], size=SIZE, force=True)
    assert (other / "notes.txt").read_text() == "keep me"
    with pytest.raises(ValueError, match="source dataset"):
        subsample(fake, fake, sequences=["00"], size=SIZE, force=True)
    with pytest.raises(ValueError, match="source dataset"):
        subsample(fake, fake.parent, sequences=["00"], size=SIZE, force=True)  # OUT above the source


def test_input_errors(fake, tmp_path):
    out = tmp_path / "out"
    with pytest.raises(KittiMissingError, match="sequences present: 00, 03"):
        subsample(fake, out, sequences=["07"], size=SIZE)
    with pytest.raises(KittiFrameError, match="beyond the 6 frames.*000000-000005"):
        subsample(fake, out, sequences=["00"], frames=(2, 7), size=SIZE)
    with pytest.raises(KittiFrameError, match="--gray"):  # colour images end at frame 3
        subsample(fake, out, sequences=["00"], frames=(4, 6), size=SIZE)
    with pytest.raises(ValueError, match="not selected: 03"):
        subsample(fake, out, sequences=["00"], frames={"03": (0, 2)}, size=SIZE)
    assert not out.exists()  # every error came before anything was written


@pytest.mark.parametrize("text", ["400by120", "400x", "0x120", "400x-3", "4x5x6"])
def test_bad_size(text):
    with pytest.raises(ValueError, match="size"):
        parse_size(text)


def test_parsers():
    assert parse_size("400x120") == (400, 120) and parse_size("64X32") == (64, 32)
    assert parse_range("3:10") == (3, 10) and parse_range("5:") == (5, None) and parse_range(":4") == (None, 4)
    assert parse_range("-10:") == (-10, None)  # Python slice semantics: the last 10 frames
    for bad in ("5:2", "3:3", "abc", "7", "1:2:3"):
        with pytest.raises(ValueError, match="--frames"):
            parse_range(bad)
    assert parse_frames(None) is None and parse_frames(["1:3"]) == (1, 3)
    assert parse_frames(["6=0:5", "01=2:"]) == {"06": (0, 5), "01": (2, None)}
    with pytest.raises(ValueError, match="NN=A:B"):
        parse_frames(["0:5", "1:3"])


def test_progress_bar(fake, tmp_path):
    stream = io.StringIO()
    subsample(fake, tmp_path / "out", sequences=["03", "00"], size=SIZE, progress=True, stream=stream)
    text = stream.getvalue()
    assert "sequence 03 (1/2) [" in text and "sequence 00 (2/2) [" in text
    assert "#" * 30 + "] 5/5" in text and "#" * 30 + "] 6/6" in text and text.endswith("\n")
    bar_stream = io.StringIO()
    bar = ProgressBar(4, "x", bar_stream, width=8, interval=3600.0)
    bar.update(2)
    assert "[####----] 2/4" in bar_stream.getvalue() and "s left" in bar_stream.getvalue()
    drawn = bar_stream.getvalue()
    bar.done = 2  # no growth of the bar and within the interval: no redraw
    bar.update(0)
    assert bar_stream.getvalue() == drawn
    bar.interval = 0.0  # past the interval: redrawn even without growth (the time-left estimate refreshes)
    bar.update(0)
    assert len(bar_stream.getvalue()) > len(drawn)
    bar.close()
    assert "[########] 4/4" in bar_stream.getvalue() and bar_stream.getvalue().endswith("\n")


def test_cli(fake, tmp_path, capsys, argv_guard, monkeypatch):
    out = tmp_path / "out"
    rc = cli(["subsample", "--kitti", str(fake), "--out", str(out), "--sequences", "00", "03",
              "--frames", "1:4", "--size", "20x12"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert "00: source frames 1-3 -> 3 frames" in captured.out and "sequence 03 (2/2) [" in captured.err
    assert load_resized_cache(out, 0).shape == (3, 12, 20, 3)
    rc = cli(["subsample", "--kitti", str(fake), "--out", str(out), "--sequences", "00", "--size", "20x12", "--quiet"])
    assert rc == 2 and "different subsample" in capsys.readouterr().err
    rc = cli(["subsample", "--kitti", str(fake), "--out", str(tmp_path / "o2"), "--size", "big"])
    assert rc == 2 and "WIDTHxHEIGHT" in capsys.readouterr().err
    monkeypatch.delenv("DPCLITE_KITTI", raising=False)
    rc = cli(["subsample", "--out", str(tmp_path / "o3")])
    assert rc == 2 and "DPCLITE_KITTI" in capsys.readouterr().err
    monkeypatch.setenv("DPCLITE_KITTI", str(fake))
    rc = cli(["subsample", "--out", str(tmp_path / "o4"), "--sequences", "3", "--frames", "0:2", "--gray", "--quiet"])
    assert rc == 0 and load_resized_cache(tmp_path / "o4", 3).shape == (2, 120, 400)


@pytest.mark.kitti
def test_excerpt_subsample(kitti_excerpt, tmp_path):
    out = subsample(kitti_excerpt, tmp_path / "sub", sequences=["06"], frames=(0, 20))
    src, sub = Sequence(kitti_excerpt, 6), Sequence(out, 6)
    assert sub.n_frames == 20 and sub.frames_available(2) == 10
    assert sub.image_size == (1226, 370) and sub.baseline() == pytest.approx(src.baseline(), abs=1e-12)
    np.testing.assert_array_equal(sub.image(19, 1), src.image(19, 1))
    np.testing.assert_array_equal(sub.poses, src.poses[:20])  # an exact slice when the range starts at 0
    cache = load_resized_cache(out, 6)
    assert cache.shape == (10, 120, 400, 3)
    np.testing.assert_array_equal(cache[9], cv2.resize(src.image(9, 2), (400, 120), interpolation=cv2.INTER_AREA))


@pytest.mark.kitti
def test_excerpt_gray_range(kitti_excerpt, tmp_path):
    out = subsample(kitti_excerpt, tmp_path / "sub", sequences=["06", "01"], frames=(30, 51), gray=True)
    for s in (6, 1):
        src, sub = Sequence(kitti_excerpt, s), Sequence(out, s)
        assert sub.n_frames == 21 and sub.frames_available(2) == 0
        assert load_resized_cache(out, s).shape == (21, 120, 400)
        np.testing.assert_allclose(sub.relative_pose(0, 20), src.relative_pose(30, 50), atol=1e-9)
    with pytest.raises(KittiFrameError, match="range 30:51"):
        subsample(kitti_excerpt, tmp_path / "rgb", sequences=["06"], frames=(30, 51))
