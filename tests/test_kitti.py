"""Tests of dpclite.kitti: readers/writers, Sequence, and every malformed-input error.

Tiny datasets are written in tmp_path by ``tests/kitti_fixtures.py`` (the ``kitti_fake``
fixture), so these run without KITTI; the tests marked ``kitti`` read the real excerpt and
skip without it.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from dpclite import kitti
from dpclite.kitti import (KittiFormatError, KittiFrameError, KittiMissingError, Sequence, list_sequences,
                           read_calib, read_poses, read_times, write_calib, write_poses, write_times)


# --------------------------------------------------------------------------- the tiny dataset

@pytest.fixture
def fake(tmp_path, rng, kitti_fake) -> Path:
    return kitti_fake.make_dataset(tmp_path / "kitti", rng)


# --------------------------------------------------------------------------- poses

def test_poses_round_trip(tmp_path, rng, kitti_fake):
    T = kitti_fake.random_poses(rng, 20)
    path = write_poses(tmp_path / "p.txt", T)
    back = read_poses(path)
    assert back.shape == (20, 4, 4) and back.dtype == np.float64
    np.testing.assert_allclose(back, T, rtol=1e-12, atol=1e-12)
    lines = path.read_text().splitlines()
    assert len(lines) == 20 and all(len(line.split()) == 12 for line in lines)
    # a 3x4 input is accepted too, and a second round trip is exact
    write_poses(tmp_path / "q.txt", back[:, :3, :])
    assert np.array_equal(read_poses(tmp_path / "q.txt"), back)


def test_poses_with_kitti_precision_are_accepted(tmp_path, rng, kitti_fake):
    """7 significant digits (KITTI's ground truth) must pass the rotation check."""
    T = kitti_fake.random_poses(rng, 200)
    text = "\n".join(" ".join(f"{v:.6e}" for v in t[:3].ravel()) for t in T)
    (tmp_path / "p.txt").write_text(text + "\n")
    np.testing.assert_allclose(read_poses(tmp_path / "p.txt"), T, atol=1e-4)


@pytest.mark.parametrize("corrupt, message", [
    (lambda rows: rows[1].pop(), "expected 12 numbers"),
    (lambda rows: rows[1].append("1.0"), "expected 12 numbers"),
    (lambda rows: rows[1].__setitem__(0, "abc"), "not a list of numbers"),
    (lambda rows: rows[1].__setitem__(0, "nan"), "non-finite"),
    (lambda rows: rows[1].__setitem__(0, str(float(rows[1][0]) * 1.01)), "not a rotation"),
])
def test_read_poses_errors_name_file_and_line(tmp_path, rng, corrupt, message, kitti_fake):
    T = kitti_fake.random_poses(rng, 3)
    rows = [[f"{v:.12e}" for v in t[:3].ravel()] for t in T]
    corrupt(rows)
    path = tmp_path / "bad.txt"
    path.write_text("\n".join(" ".join(r) for r in rows) + "\n")
    with pytest.raises(KittiFormatError, match=message) as err:
        read_poses(path)
    assert str(path) in str(err.value) and "line 2" in str(err.value)


def test_read_poses_rejects_reflection_empty_and_missing(tmp_path):
    reflection = np.diag([1.0, 1.0, -1.0])
    (tmp_path / "r.txt").write_text(" ".join(f"{v}" for v in np.hstack([reflection, np.zeros((3, 1))]).ravel()))
    with pytest.raises(KittiFormatError, match="not a rotation"):
        read_poses(tmp_path / "r.txt")
    (tmp_path / "e.txt").write_text("\n\n")
    with pytest.raises(KittiFormatError, match="empty"):
        read_poses(tmp_path / "e.txt")
    with pytest.raises(FileNotFoundError, match="nope.txt"):
        read_poses(tmp_path / "nope.txt")


def test_write_poses_rejects_bad_input(tmp_path, rng, kitti_fake):
    T = kitti_fake.random_poses(rng, 2)
    with pytest.raises(ValueError, match="shape"):
        write_poses(tmp_path / "p.txt", T[0])
    bad = T.copy()
    bad[1, :3, :3] *= 1.001
    with pytest.raises(ValueError, match="SO\\(3\\)"):
        write_poses(tmp_path / "p.txt", bad)
    bad = T.copy()
    bad[0, 3, 0] = 1.0
    with pytest.raises(ValueError, match="last row"):
        write_poses(tmp_path / "p.txt", bad)


# --------------------------------------------------------------------------- calib and times

def test_calib_round_trip_keeps_other_keys(tmp_path, kitti_fake):
    calib = {f"P{c}": kitti_fake.projection(kitti_fake.CENTRES[c]) for c in range(4)}
    calib["Tr"] = np.linspace(-1, 1, 12)
    back = read_calib(write_calib(tmp_path / "calib.txt", calib))
    assert list(back) == ["P0", "P1", "P2", "P3", "Tr"]
    for key in calib:
        assert back[key].shape == ((3, 4) if key.startswith("P") else (12,))
        np.testing.assert_allclose(back[key].ravel(), calib[key].ravel(), rtol=1e-12)


@pytest.mark.parametrize("drop", ["P0", "P1"])
def test_calib_without_gray_projection_fails(tmp_path, drop, kitti_fake):
    calib = {f"P{c}": kitti_fake.projection(kitti_fake.CENTRES[c]) for c in range(4)}
    path = tmp_path / "calib.txt"
    path.write_text("".join(f"{k}: {' '.join(map(str, v.ravel()))}\n" for k, v in calib.items() if k != drop))
    with pytest.raises(KittiFormatError, match=f"no {drop}") as err:
        read_calib(path)
    assert str(path) in str(err.value)


@pytest.mark.parametrize("text, message", [
    ("P0: 1 2 3\nP1: 1 2 3\n", "12 numbers"),
    ("P0 1 0 0 0 0 1 0 0 0 0 1 0\n", "KEY: numbers"),
    ("P0: 1 0 0 0 0 1 0 0 0 0 1 0\nP0: 1 0 0 0 0 1 0 0 0 0 1 0\n", "twice"),
    ("P0: 1 0 0 0 0 1 0 0 0 0 1 0\nP1: 1 0 0 0 5 1 0 0 0 0 1 0\n", "intrinsic"),
])
def test_calib_malformed(tmp_path, text, message):
    path = tmp_path / "calib.txt"
    path.write_text(text)
    with pytest.raises(KittiFormatError, match=message) as err:
        read_calib(path)
    assert str(path) in str(err.value)


def test_times_round_trip_and_errors(tmp_path):
    t = np.cumsum(np.full(7, 0.1036))
    np.testing.assert_allclose(read_times(write_times(tmp_path / "t.txt", t)), t, rtol=1e-12)
    (tmp_path / "bad.txt").write_text("0.0\n0.2\n0.1\n")
    with pytest.raises(KittiFormatError, match="increase"):
        read_times(tmp_path / "bad.txt")
    (tmp_path / "two.txt").write_text("0.0\n0.1 0.2\n")
    with pytest.raises(KittiFormatError, match="line 2"):
        read_times(tmp_path / "two.txt")
    (tmp_path / "empty.txt").write_text("")
    with pytest.raises(KittiFormatError, match="empty"):
        read_times(tmp_path / "empty.txt")


# --------------------------------------------------------------------------- Sequence on a fake dataset

def test_sequence_counts_and_images(fake):
    seq = Sequence(fake, 0)
    assert (seq.seq_id, seq.path) == ("00", fake / "sequences" / "00")
    assert seq.n_frames == len(seq) == 5
    assert [seq.frames_available(c) for c in range(4)] == [5, 5, 3, 3]
    assert len(seq.times) == 9 and seq.poses.shape == (9, 4, 4)  # as listed, longer than the images
    assert seq.image_size == (32, 16)
    g = seq.image(4, 0)
    assert g.shape == (16, 32) and g.dtype == np.uint8
    c = seq.image(2, 3)
    assert c.shape == (16, 32, 3) and c.dtype == np.uint8
    assert seq.image(2, 3, gray=True).shape == (16, 32)
    left, right = seq.stereo_pair(1, "colour")
    assert left.shape == right.shape == (16, 32, 3)
    assert not np.array_equal(*seq.stereo_pair(1, "gray"))


def test_colour_images_come_back_rgb(fake):
    img = np.zeros((16, 32, 3), np.uint8)
    img[..., 0] = 200  # red in RGB order
    cv2.imwrite(str(fake / "sequences/00/image_2/000001.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    out = Sequence(fake, "0").image(1, 2)
    assert np.all(out[..., 0] == 200) and np.all(out[..., 1:] == 0)


def test_sequence_id_forms(fake):
    assert Sequence(fake, "00").seq_id == Sequence(fake, "0").seq_id == "00"
    with pytest.raises(ValueError, match="sequence id"):
        Sequence(fake, "a0")
    assert list_sequences(fake) == ["00"]


def test_camera_geometry(fake, kitti_fake):
    seq = Sequence(fake, 0)
    for cam, centre in kitti_fake.CENTRES.items():
        np.testing.assert_allclose(seq.camera_centre(cam), centre, atol=1e-12)
        K = [[kitti_fake.FX, 0, kitti_fake.CX], [0, kitti_fake.FY, kitti_fake.CY], [0, 0, 1]]
        np.testing.assert_allclose(seq.K(cam), K, atol=1e-12)
        T = seq.T_cam_cam0(cam)
        np.testing.assert_allclose(T[:3, :3], np.eye(3))
        # the camera's own centre maps to its origin, and P projects like K [T_cam_cam0]
        np.testing.assert_allclose(T @ np.append(centre, 1.0), [0, 0, 0, 1], atol=1e-12)
        X = np.array([1.0, -2.0, 10.0, 1.0])
        np.testing.assert_allclose(seq.P[cam] @ X, seq.K(cam) @ (T @ X)[:3], atol=1e-9)
    assert seq.baseline() == pytest.approx(0.5, abs=1e-12)
    expected = np.linalg.norm(np.subtract(kitti_fake.CENTRES[3], kitti_fake.CENTRES[2]))
    assert seq.baseline("colour") == pytest.approx(expected, abs=1e-12)
    # the (P2[0,3] - P3[0,3]) / fx shortcut ignores the z offsets and misses it
    shortcut = (seq.P[2][0, 3] - seq.P[3][0, 3]) / kitti_fake.FX
    assert abs(shortcut - expected) > 1e-4
    with pytest.raises(ValueError, match="gray"):
        seq.baseline("left")


def test_relative_pose(fake):
    seq = Sequence(fake, 0)
    T_13 = seq.relative_pose(1, 3)
    np.testing.assert_allclose(seq.gt_pose(1) @ T_13, seq.gt_pose(3), atol=1e-12)
    np.testing.assert_allclose(seq.relative_pose(2, 2), np.eye(4), atol=1e-12)
    np.testing.assert_allclose(seq.relative_pose(1, 3) @ seq.relative_pose(3, 1), np.eye(4), atol=1e-12)
    assert seq.gt_pose(8).shape == (4, 4)  # the pose file lists frames beyond the images
    with pytest.raises(KittiFrameError, match="out of range"):
        seq.gt_pose(9)


# --------------------------------------------------------------------------- Sequence errors

def test_frame_out_of_range(fake):
    seq = Sequence(fake, 0)
    for i, cam in [(5, 0), (-1, 1), (3, 2)]:
        with pytest.raises(IndexError, match=f"image_{cam}"):
            seq.image(i, cam)
    with pytest.raises(KittiFrameError, match="000000-000002"):
        seq.stereo_pair(3, "colour")
    with pytest.raises(ValueError, match="grayscale"):
        seq.image(0, 0, gray=False)
    with pytest.raises(ValueError, match="camera"):
        seq.image(0, 4)


def test_missing_things(tmp_path, rng, kitti_fake):
    root = kitti_fake.make_dataset(tmp_path / "k", rng, colour_n=None, poses=False)
    seq = Sequence(root, 0)
    assert seq.poses is None and seq.frames_available(2) == 0
    with pytest.raises(KittiMissingError, match="image_2"):
        seq.image(0, 2)
    with pytest.raises(FileNotFoundError, match="poses"):
        seq.gt_pose(0)
    with pytest.raises(KittiMissingError, match="sequences present: 00"):
        Sequence(root, 7)
    with pytest.raises(KittiMissingError, match="sequences"):
        Sequence(tmp_path / "nowhere", 0)
    (root / "sequences/00/times.txt").unlink()
    with pytest.raises(FileNotFoundError, match="times.txt"):
        Sequence(root, 0)
    (root / "sequences/00/calib.txt").unlink()
    with pytest.raises(FileNotFoundError, match="calib.txt"):
        Sequence(root, 0)


def test_empty_and_non_contiguous_folders(fake):
    (fake / "sequences/00/image_3/000001.png").unlink()
    with pytest.raises(KittiFormatError, match=r"image_3: frames are not contiguous from 000000: 000001.png is missing"):
        Sequence(fake, 0)
    for f in (fake / "sequences/00/image_3").iterdir():
        f.unlink()
    with pytest.raises(KittiFormatError, match="image_3: empty image folder"):
        Sequence(fake, 0)


def test_pair_with_different_counts(fake):
    (fake / "sequences/00/image_1/000004.png").unlink()
    with pytest.raises(KittiFormatError, match="image_0/image_1 has 5 and 4 frames"):
        Sequence(fake, 0)


def test_images_of_different_sizes(tmp_path, rng, kitti_fake):
    root = kitti_fake.make_dataset(tmp_path / "k", rng)
    right = root / "sequences/00/image_1"
    for i in range(5):  # the right camera is a consistent 30x16, the left 32x16
        cv2.imwrite(str(right / f"{i:06d}.png"), np.zeros((16, 30), np.uint8))
    with pytest.raises(KittiFormatError, match="differ in size"):
        Sequence(root, 0).stereo_pair(0)
    cv2.imwrite(str(root / "sequences/00/image_0/000003.png"), np.zeros((17, 32), np.uint8))
    with pytest.raises(KittiFormatError, match=r"000003.png: image is 32x17"):
        Sequence(root, 0).image(3, 0)


def test_undecodable_image(fake):
    (fake / "sequences/00/image_0/000002.png").write_bytes(b"\x89PNG\r\n\x1a\ngarbage")
    with pytest.raises(KittiFormatError, match="000002.png: cannot be decoded"):
        Sequence(fake, 0).image(2, 0)


def test_more_images_than_listed_frames(tmp_path, rng, kitti_fake):
    root = kitti_fake.make_dataset(tmp_path / "k", rng, n=5, n_listed=4)
    with pytest.raises(KittiFormatError, match="times.txt: lists 4 timestamps"):
        Sequence(root, 0)


def test_fewer_poses_than_images(tmp_path, rng, kitti_fake):
    root = kitti_fake.make_dataset(tmp_path / "k", rng, n=5)
    poses = read_poses(root / "poses/00.txt")
    write_poses(root / "poses/00.txt", poses[:4])
    with pytest.raises(KittiFormatError, match="00.txt: lists 4 poses but there are images of 5 frames"):
        Sequence(root, 0)


def test_full_download_like_sequences(tmp_path, rng, kitti_fake):
    """As in the official download: times/poses list exactly the frames with images; a
    test sequence (11-21) has no pose file; a colour-only download has no image_0/1."""
    root = kitti_fake.make_dataset(tmp_path / "k", rng, seq="00", n=6, colour_n=6, n_listed=6)
    kitti_fake.make_dataset(root, rng, seq="11", n=4, colour_n=4, n_listed=4, poses=False)
    seq = Sequence(root, 0)
    assert seq.n_frames == len(seq.times) == len(seq.poses) == 6
    np.testing.assert_allclose(seq.relative_pose(0, 5), seq.gt_pose(5), atol=1e-12)  # T_00 = I
    test_seq = Sequence(root, 11)
    assert test_seq.n_frames == 4 and test_seq.poses is None
    assert test_seq.stereo_pair(3, "colour")[1].shape == (16, 32, 3)
    colour_only = kitti_fake.make_dataset(tmp_path / "c", rng, n=0, colour_n=3, gray=False)
    seq = Sequence(colour_only, 0)
    assert seq.cameras == [2, 3] and seq.n_frames == 3 and seq.image_size == (32, 16)
    with pytest.raises(KittiMissingError, match="image_0: missing folder"):
        seq.stereo_pair(0, "gray")


def test_calib_lacking_projection_of_present_camera(fake):
    calib = read_calib(fake / "sequences/00/calib.txt")
    del calib["P3"]
    write_calib(fake / "sequences/00/calib.txt", calib)
    with pytest.raises(KittiFormatError, match="no P3"):
        Sequence(fake, 0)


# --------------------------------------------------------------------------- the real excerpt

@pytest.mark.kitti
def test_excerpt_sequence_06(kitti_excerpt):
    seq = Sequence(kitti_excerpt, "06")
    assert seq.n_frames == 51 and seq.frames_available(2) == seq.frames_available(3) == 10
    assert seq.image_size == (1226, 370)
    assert len(seq.times) == seq.poses.shape[0] == 1101
    left, right = seq.stereo_pair(50)
    assert left.shape == right.shape == (370, 1226) and left.dtype == np.uint8
    assert seq.stereo_pair(9, "colour")[0].shape == (370, 1226, 3)
    with pytest.raises(KittiFrameError, match="image_2"):
        seq.image(10, 2)
    # the baseline from camera centres agrees with the textbook b = -P1[0,3] / P1[0,0] (notebooks/00_notation.md)
    P1 = seq.P[1]
    assert seq.baseline("gray") == pytest.approx(-P1[0, 3] / P1[0, 0], abs=1e-12)
    assert 0.53 < seq.baseline("gray") < 0.545
    assert 0.5 < seq.baseline("colour") < 0.56
    # colour camera 2 sits a few centimetres to the left of camera 0 (x negative)
    assert -0.1 < seq.camera_centre(2)[0] < -0.03


@pytest.mark.kitti
def test_excerpt_ground_truth_is_consistent(kitti_excerpt):
    seq = Sequence(kitti_excerpt, 6)
    steps = np.array([np.linalg.norm(seq.relative_pose(i, i + 1)[:3, 3]) for i in range(50)])
    assert np.all((steps > 0.1) & (steps < 3.0))  # 1-30 m/s at 10 Hz
    for i, j in [(0, 50), (10, 20), (30, 1100)]:
        np.testing.assert_allclose(seq.gt_pose(i) @ seq.relative_pose(i, j), seq.gt_pose(j), atol=1e-9)
    np.testing.assert_allclose(seq.relative_pose(0, 25) @ seq.relative_pose(25, 50), seq.relative_pose(0, 50),
                               atol=1e-9)
    assert np.all(np.diff(seq.times[:51]) > 0.09) and np.all(np.diff(seq.times[:51]) < 0.12)


@pytest.mark.kitti
def test_excerpt_pose_files_round_trip_exactly(kitti_excerpt, tmp_path):
    for name in ("00.txt", "06.txt"):
        poses = read_poses(kitti_excerpt / "poses" / name)
        again = read_poses(write_poses(tmp_path / name, poses))
        assert np.array_equal(again, poses)
    assert list_sequences(kitti_excerpt) == ["01", "06"]
    assert Sequence(kitti_excerpt, 1).image_size == (1241, 376)


def test_module_exports_the_contract():
    for name in ("read_poses", "write_poses", "read_calib", "write_calib", "read_times", "write_times",
                 "Sequence", "list_sequences"):
        assert callable(getattr(kitti, name))


# --------------------------------------------------------------------------- writing images

@pytest.mark.parametrize("compression", [kitti.PNG_COMPRESSION, 1])
@pytest.mark.parametrize("shape", [(37, 53), (37, 53, 3)])
def test_write_png_is_lossless_and_names_a_failure(tmp_path, rng, shape, compression):
    """Stored (the default) or deflated (Huffman only after the sub filter), every pixel is kept; a
    failed write names the file."""
    img = rng.integers(0, 256, shape, dtype=np.uint8)
    img[:10] = 77  # flat rows too, where the filter and the Huffman coder behave differently
    path = kitti.write_png(tmp_path / "a.png", img, compression)
    assert np.array_equal(cv2.imread(str(path), cv2.IMREAD_UNCHANGED), img)
    with pytest.raises(OSError, match="no-such-folder"):
        kitti.write_png(tmp_path / "no-such-folder" / "b.png", img)


@pytest.mark.parametrize("shape", [(37, 53), (37, 53, 3)])
def test_write_png_stores_the_pixels_uncompressed_by_default(tmp_path, shape):
    """The course's datasets trade disk for speed: by default the pixels are stored, not deflated
    (at least a byte a pixel on disk, even for a flat image), and a compression level > 0 deflates
    (that both keep every pixel: the test above)."""
    img = np.full(shape, 77, np.uint8)
    assert kitti.PNG_COMPRESSION == 0
    assert kitti.write_png(tmp_path / "stored.png", img).stat().st_size >= img.size
    assert kitti.write_png(tmp_path / "deflated.png", img, compression=1).stat().st_size < img.size / 4
