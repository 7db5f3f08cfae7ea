"""Tests of the synthetic world (dpclite.sim, sim_world, sim_render): exact geometry, drives, layout, cache."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from dpclite import kitti
from dpclite.lie import so3_angle
from dpclite.sim import (KITTI06_P, SimParams, apply_nuisances, build_world, exposure_gains, load_manifest,
                         render_setup, scale_params, synthetic_dataset, true_projections, written_projections)
from dpclite.sim_render import MARKER_BACKGROUND, Camera, Scene, make_textures, render
from dpclite.sim_world import add_markers
from dpclite.vo import run_vo

MARKER_SIGMA_M = 0.10  # the marker spot's standard deviation on the board (10 texels of 1 cm)


def marker_centroid(img: np.ndarray, u: float, v: float, sigma_px: float) -> tuple[float, float, float]:
    """Intensity centroid of the marker spot around the predicted (u, v); also the peak above background."""
    r = int(np.ceil(3.5 * sigma_px))
    ui, vi = int(round(u)), int(round(v))
    win = np.maximum(img[vi - r:vi + r + 1, ui - r:ui + r + 1].astype(np.float64) - MARKER_BACKGROUND, 0)
    yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
    return ui + (win * xx).sum() / win.sum(), vi + (win * yy).sum() / win.sum(), win.max()


@pytest.fixture(scope="module")
def marker_dataset(tmp_path_factory):
    """A short drive with marker boards along it, all four cameras, written in the KITTI layout."""
    root = tmp_path_factory.mktemp("sim") / "markers"
    return synthetic_dataset("small", root=root, n_sequences=1, n_frames=70, markers=4, seed=7)


@pytest.mark.slow
def test_markers_appear_where_gt_poses_and_calib_project_them(marker_dataset):
    """Geometry is exact: project each marker centre with poses/NN.txt and calib.txt, find the spot there."""
    seq = kitti.Sequence(marker_dataset, "00")
    X = np.array(load_manifest(marker_dataset)["sequences"]["00"]["markers_cam0"])
    W, H = seq.image_size
    errors, stereo = [], []
    for i in range(seq.n_frames):
        T_i0 = np.linalg.inv(seq.gt_pose(i))
        Xc = X @ T_i0[:3, :3].T + T_i0[:3, 3]
        ahead = Xc[Xc[:, 2] > 0.5]
        if not len(ahead):
            continue
        x = ahead[np.argmin(ahead[:, 2])]  # the nearest board ahead: no other board can hide it
        if not 7.0 < x[2] < 30.0:  # nearer, perspective moves a spot's centroid (0.16 px at 5 m, measured)
            continue
        found = {}
        for cam in range(4):
            p = seq.P[cam] @ np.append(x, 1.0)
            u, v = p[:2] / p[2]
            sigma_px = MARKER_SIGMA_M * seq.P[cam][0, 0] / p[2]
            margin = 4 * sigma_px + 2
            if not (margin < u < W - margin and margin < v < H - margin):
                continue
            cu, cv_, peak = marker_centroid(seq.image(i, cam, gray=True), u, v, sigma_px)
            assert peak > 150, f"frame {i} camera {cam}: no marker spot at the projected place ({u:.1f}, {v:.1f})"
            errors.append((cu - u, cv_ - v))
            found[cam] = (cu, cv_, x[2])
        if 0 in found and 1 in found:
            stereo.append((found[0][1] - found[1][1], found[0][0] - found[1][0], seq.P[0][0, 0] * seq.baseline() / x[2]))
    errors = np.array(errors)
    assert len(errors) >= 40, f"only {len(errors)} marker sightings"
    assert np.abs(errors).max() < 0.1  # sub-pixel in every camera
    assert np.median(np.abs(errors)) < 0.02
    stereo = np.array(stereo)
    assert len(stereo) >= 10
    assert np.abs(stereo[:, 0]).max() < 0.05  # rectified: the rows of the gray pair agree
    assert np.abs(stereo[:, 1] - stereo[:, 2]).max() < 0.1  # disparity = f b / z


@pytest.mark.slow
def test_render_api_projects_marker_under_pitch_and_roll():
    """The renderer alone: a marker straight ahead of a pitched, rolled camera at full resolution."""
    P, (W, H) = true_projections("full")
    cam = Camera(P[0][:, :3], W, H)
    textures = make_textures(3)
    R = cv2.Rodrigues(np.array([0.02, 0.3, -0.015]))[0]  # camera-to-world rotation
    C = np.array([2.0, -1.65, 5.0])
    T_G_c = np.eye(4)
    T_G_c[:3, :3], T_G_c[:3, 3] = R, C
    for depth, offset in ((9.0, (0.5, -0.3)), (20.0, (-2.0, 0.4))):
        centre = C + R @ np.array([offset[0], offset[1], depth])
        facing = -(R[:, 2])[[0, 2]]
        scene = add_markers(Scene(), centre[None], facing[None])
        img = render(scene, textures, cam, np.linalg.inv(T_G_c))
        x = np.linalg.inv(T_G_c) @ np.append(centre, 1)
        u, v = (P[0] @ x)[:2] / x[2]
        cu, cv_, peak = marker_centroid(img, u, v, MARKER_SIGMA_M * P[0][0, 0] / x[2])
        assert peak > 200
        assert abs(cu - u) < 0.05 and abs(cv_ - v) < 0.05


def test_coarse_culling_changes_no_pixel(monkeypatch):
    """Rendering only the quads whose bounding sphere can reach the image gives the same bytes
    as rendering every quad (poses along a drive of a kitti-preset world, both cameras)."""
    import dpclite.datasets.sim_render as sim_render

    params = scale_params("small", "kitti")
    world = build_world(params, 1)
    textures = make_textures(params.seed, extra=True)
    cameras, T_cc0, *_ = render_setup(params)
    every = lambda scene, *args: np.arange(len(scene))  # noqa: E731
    kept = []
    for i in range(0, len(world.drive.poses), 97):
        scene = world.scene_at(i)
        for k, cam in cameras.items():
            T = T_cc0[k] @ np.linalg.inv(world.drive.poses[i])
            kept.append(len(sim_render._may_be_drawn(scene, cam.K, T[:3, :3], T[:3, 3], cam.width, cam.height)))
            img, iz = render(scene, textures, cam, T, return_depth=True)
            with monkeypatch.context() as m:
                m.setattr(sim_render, "_may_be_drawn", every)
                img_all, iz_all = render(scene, textures, cam, T, return_depth=True)
            assert np.array_equal(img, img_all) and np.array_equal(iz, iz_all), (i, k)
    assert np.mean(kept) < 0.6 * len(world.scene)  # it does cull


def test_quads_at_one_depth_are_drawn_in_scene_order():
    """Ties in depth (the shared corner of a wall's pieces) are drawn in the scene's order, on
    every CPU: a grid of 40 small quads at 40 depths, each there twice with different textures,
    in a shuffled order, shows the first copy of each."""
    P, (W, H) = true_projections("half")
    cam = Camera(P[0][:, :3], W, H)
    textures = make_textures(3)
    rng = np.random.default_rng(0)
    depth = rng.permutation(np.linspace(6.0, 30.0, 40))
    col, row = np.arange(40) % 10, np.arange(40) // 10
    # each quad spans the same angle at its depth, so the grid's cells do not overlap in the image
    O = np.stack([(col - 5.0) * 0.1 * depth, (row - 2.0) * 0.1 * depth, depth], axis=1)
    E1 = np.stack([0.08 * depth, 0 * depth, 0 * depth], axis=1)
    E2 = np.stack([0 * depth, 0.08 * depth, 0 * depth], axis=1)
    copies = np.concatenate([np.arange(40), np.arange(40)])  # quad j twice: copy 0 and copy 1
    which = np.concatenate([np.zeros(40), np.ones(40)])
    order = rng.permutation(80)
    copies, which = copies[order], which[order]
    origins = np.stack([which * 500.0 + 50.0, np.zeros(80)], axis=1)

    def scene(idx):
        n = len(idx)
        return Scene(O[copies[idx]], E1[copies[idx]], E2[copies[idx]], np.tile([0.0, 0.0, -1.0], (n, 1)),
                     np.full(n, 1), origins[idx])

    first = np.array([np.nonzero(copies == j)[0][0] for j in range(40)])
    img = render(scene(np.arange(80)), textures, cam, np.eye(4))
    assert np.array_equal(img, render(scene(np.sort(first)), textures, cam, np.eye(4)))
    second = np.setdiff1d(np.arange(80), first)
    assert not np.array_equal(img, render(scene(second), textures, cam, np.eye(4)))


@pytest.mark.slow
def test_dataset_layout_colour_and_cache(marker_dataset):
    seq = kitti.Sequence(marker_dataset, "00")
    assert seq.cameras == [0, 1, 2, 3] and seq.n_frames == 70 and len(seq.times) == 70
    assert seq.image_size == (613, 185)
    np.testing.assert_allclose(np.diff(seq.times), 0.1, atol=1e-12)
    np.testing.assert_allclose(seq.gt_pose(0), np.eye(4), atol=1e-12)
    gray, rgb = seq.image(0, 0), seq.image(0, 2)
    assert gray.ndim == 2 and rgb.shape == (185, 613, 3)
    # stored, not deflated (kitti.PNG_COMPRESSION): at least a byte a pixel and channel on disk
    assert seq.image_path(0, 0).stat().st_size >= gray.size and seq.image_path(0, 2).stat().st_size >= rgb.size
    # colour order: the sky at the top centre is blue (B > R) once read back as RGB
    sky = rgb[:3, 250:350].reshape(-1, 3).astype(int)
    assert np.median(sky[:, 2] - sky[:, 0]) > 30
    # the calibration is KITTI 06's at half resolution (pixel centres kept: u' = (u + 0.5) / 2 - 0.5)
    assert seq.K(0)[0, 0] == pytest.approx(707.0912 / 2, abs=1e-9)
    assert seq.K(0)[0, 2] == pytest.approx((601.8873 + 0.5) / 2 - 0.5, abs=1e-9)
    assert seq.baseline("gray") == pytest.approx(379.8145 / 707.0912, abs=1e-9)
    np.testing.assert_allclose(seq.camera_centre(2), -np.linalg.solve(KITTI06_P[2][:, :3], KITTI06_P[2][:, 3]),
                               atol=1e-12)
    # cached: the same call again does nothing (no file rewritten)
    stamp = (marker_dataset / "sequences" / "00" / "image_0" / "000000.png").stat().st_mtime_ns
    again = synthetic_dataset("small", root=marker_dataset, n_sequences=1, n_frames=70, markers=4, seed=7)
    assert again == marker_dataset
    assert (marker_dataset / "sequences" / "00" / "image_0" / "000000.png").stat().st_mtime_ns == stamp


@pytest.mark.slow
def test_texture_gives_corner_features_everywhere_below_the_sky(marker_dataset):
    seq = kitti.Sequence(marker_dataset, "00")
    fast = cv2.FastFeatureDetector_create(threshold=12)
    W, H = seq.image_size
    for i in (5, 35, 65):
        img = seq.image(i, 0)
        for y0 in (H // 3, 2 * H // 3):  # the lower two thirds: road, cars, facades
            for x0 in range(0, W - W // 4 + 1, W // 4):
                cell = img[y0:y0 + H // 3, x0:x0 + W // 4]
                assert len(fast.detect(cell)) >= 10, f"frame {i}: a textureless cell at ({x0}, {y0})"


@pytest.mark.slow
def test_drive_is_kitti_like():
    """A long generated drive: speeds 0-15 m/s, stops, corners, loops, small pitch and roll."""
    p = SimParams(n_frames=3000, seed=11)
    world = build_world(p, 0)
    T = world.drive.poses
    step = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
    speed = step * 10.0
    assert speed.max() <= 15.0 and speed.max() > 10.0
    assert (speed < 1e-9).sum() >= 10  # standing still at stops
    assert step.sum() > 1000  # long enough for 100-800 m segment errors
    # corners: heading turns by more than 60 degrees within 10 s at least three times
    heading = np.unwrap(np.arctan2(T[:, 0, 2], T[:, 2, 2]))
    turns = np.abs(heading[100:] - heading[:-100])
    assert (turns > np.radians(60)).sum() > 30
    # closed loops: the car comes back within 5 m of a place it left more than 60 s earlier
    xz = T[::10][:, [0, 2], 3]
    d = np.linalg.norm(xz[:, None] - xz[None], axis=-1)
    assert (d[np.triu_indices(len(xz), k=60)] < 5.0).any()
    # small pitch and roll: camera y axis within 2 degrees of the world's down axis
    tilt = np.degrees(np.arccos(np.clip(T[:, 1, 1], -1, 1)))
    assert tilt.max() < 2.0 and tilt.max() > 0.1
    # camera height 1.65 m +- bounce
    assert np.abs(T[:, 1, 3] + 1.65).max() < 0.05


@pytest.mark.slow
def test_deterministic_from_seed():
    a, b = build_world(SimParams(n_frames=200, seed=5), 1), build_world(SimParams(n_frames=200, seed=5), 1)
    np.testing.assert_array_equal(a.drive.poses, b.drive.poses)
    np.testing.assert_array_equal(a.scene.O, b.scene.O)
    c = build_world(SimParams(n_frames=200, seed=6), 1)
    assert not np.allclose(a.drive.poses[-1], c.drive.poses[-1])


@pytest.mark.slow
def test_miscalibrated_calib_file(tmp_path):
    """The written calib.txt differs from the true camera as asked; the manifest records both."""
    root = synthetic_dataset("small", root=tmp_path / "mis", n_sequences=1, n_frames=3, colour=False,
                             calib_baseline_scale=1.05, calib_focal_scale=0.98, calib_principal_offset=(2.0, -1.0))
    seq = kitti.Sequence(root, "00")
    P_true, _ = true_projections("half")
    assert seq.baseline("gray") == pytest.approx(1.05 * 379.8145 / 707.0912, rel=1e-12)
    assert seq.K(0)[0, 0] == pytest.approx(0.98 * P_true[0][0, 0], rel=1e-12)
    assert seq.K(0)[0, 2] == pytest.approx(P_true[0][0, 2] + 2.0, abs=1e-9)
    assert seq.K(0)[1, 2] == pytest.approx(P_true[0][1, 2] - 1.0, abs=1e-9)
    manifest = load_manifest(root)
    np.testing.assert_allclose(manifest["true_calib"]["P1"], P_true[1])
    np.testing.assert_allclose(manifest["written_calib"]["P1"], seq.P[1], atol=1e-9)
    assert seq.cameras == [0, 1]  # colour skipped


@pytest.mark.slow
def test_wrong_baseline_scales_vo_translations_only(tmp_path):
    """A calib.txt baseline s times the true one: the VO's translations come out s times too long
    and its rotations are unchanged (the triangulated scene is scaled about the camera)."""
    common = dict(n_sequences=1, n_frames=6, colour=False, seed=3)
    true = kitti.Sequence(synthetic_dataset("small", root=tmp_path / "true", **common), "00")
    wrong = kitti.Sequence(synthetic_dataset("small", root=tmp_path / "wrong", calib_baseline_scale=1.05, **common), "00")
    np.testing.assert_array_equal(wrong.image(3, 1), true.image(3, 1))  # rendered with the true camera
    a, b = run_vo(true).relative[1:], run_vo(wrong).relative[1:]
    ratio = np.linalg.norm(b[:, :3, 3], axis=1) / np.linalg.norm(a[:, :3, 3], axis=1)
    np.testing.assert_allclose(ratio, 1.05, rtol=0, atol=1e-6)
    assert so3_angle(b[:, :3, :3] @ np.swapaxes(a[:, :3, :3], -1, -2)).max() < 1e-9


def test_foreign_folder_is_not_overwritten(tmp_path):
    (tmp_path / "kitti" / "sequences").mkdir(parents=True)
    with pytest.raises(FileExistsError, match="not a synthetic dataset"):
        synthetic_dataset("small", root=tmp_path / "kitti", n_sequences=1, n_frames=2, colour=False)
    assert (tmp_path / "kitti" / "sequences").is_dir()


@pytest.mark.slow  # builds (renders) a dataset
def test_stale_build_lock_is_broken(tmp_path):
    import subprocess
    import sys

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    (tmp_path / "ds.lock").write_text(dead.stdout.strip())  # a builder that died
    root = synthetic_dataset("small", root=tmp_path / "ds", n_sequences=1, n_frames=2, colour=False)
    assert kitti.Sequence(root, "00").n_frames == 2
    assert not (tmp_path / "ds.lock").exists()


def test_written_projections_default_is_truth():
    P_true, _ = true_projections("full")
    P = written_projections(P_true, SimParams())
    for k in range(4):
        np.testing.assert_allclose(P[k], KITTI06_P[k], atol=1e-9)


@pytest.mark.slow
def test_replay_reproduces_a_given_trajectory(tmp_path):
    """Replaying a pose file writes those very poses; the scene is built along them, and the
    terrain follows the trajectory's climb (here 5 %), 1.65 m below the camera."""
    source = build_world(SimParams(n_frames=60, seed=9), 0).drive.poses
    T_0i = np.linalg.inv(source[0]) @ source
    travelled = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(T_0i[:, :3, 3], axis=0), axis=1))])
    T_0i[:, 1, 3] -= 0.05 * travelled  # climbing (y points down)
    pose_file = kitti.write_poses(tmp_path / "given.txt", T_0i)
    root = synthetic_dataset("small", root=tmp_path / "replay", replay=(str(pose_file),), n_frames=60, colour=False)
    seq = kitti.Sequence(root, "00")
    assert seq.n_frames == 60 and kitti.list_sequences(root) == ["00"]
    np.testing.assert_allclose(seq.poses, kitti.read_poses(pose_file), atol=1e-11)
    assert seq.image(50, 0).std() > 20  # there is a textured scene around the replayed path
    assert travelled[-1] > 20
    # the terrain follows the climb: 1.65 m below the camera everywhere along the path, ends included
    world = build_world(SimParams(n_frames=60, replay=(str(pose_file),)), 0)
    C = world.drive.poses[:, :3, 3]
    np.testing.assert_allclose(world.ground_y(C[:, [0, 2]]), C[:, 1] + 1.65, atol=0.03)
    # and the renderer draws it there: back-project the bottom row's pixels with their inverse depth
    P, (W, H) = true_projections("half")
    cam = Camera(P[0][:, :3], W, H)
    for i in (30, 59):
        T_G_c = world.drive.poses[i]
        _, inv_depth = render(world.scene, make_textures(2018), cam, np.linalg.inv(T_G_c),
                              return_depth=True, ground_plane=world.ground_plane)
        u = np.arange(200, 420, 20)
        rays = np.linalg.solve(cam.K, np.stack([u, np.full(len(u), H - 1.0), np.ones(len(u))]))
        X = (T_G_c[:3, :3] @ (rays / inv_depth[H - 1, u])).T + T_G_c[:3, 3]
        np.testing.assert_allclose(X[:, 1], world.ground_y(X[:, [0, 2]]), atol=0.05)


def test_nuisances(rng):
    img = np.full((100, 120), 100, np.uint8)
    noisy = apply_nuisances(img, rng, 1.0, 5.0, 0.0).astype(float)
    assert noisy.std() == pytest.approx(5.0, rel=0.05)
    assert apply_nuisances(img, rng, 1.2, 0.0, 0.0).mean() == pytest.approx(120, abs=0.5)
    edge = np.zeros((50, 50), np.uint8)
    edge[:, 25:] = 200
    blurred = apply_nuisances(edge, rng, 1.0, 0.0, 2.0).astype(float)
    assert np.abs(np.diff(blurred, axis=1)).max() < 0.5 * 200
    gains = exposure_gains(rng, 2000, 0.1)
    assert np.log(gains).std() == pytest.approx(0.1 * np.sqrt(1 + 1 / 9), rel=0.2)
    assert np.all(exposure_gains(rng, 10, 0.0) == 1.0)
    # a default image is untouched
    assert apply_nuisances(img, rng, 1.0, 0.0, 0.0) is img


def test_bad_parameters_are_named():
    with pytest.raises(ValueError, match="resolution"):
        SimParams(resolution="quarter")
    with pytest.raises(TypeError, match="unknown parameter"):
        synthetic_dataset("small", n_frame=3)
    with pytest.raises(FileNotFoundError, match="nowhere.txt"):
        SimParams(replay=("nowhere.txt",))


@pytest.mark.slow
def test_cli_simulate_then_distort(tmp_path, capsys):
    from dpclite.__main__ import main

    out = tmp_path / "cli"
    assert main(["simulate", "--out", str(out), "--sequences", "1", "--frames", "3", "--no-colour", "--noise", "1.5"]) == 0
    assert str(out) in capsys.readouterr().out
    seq = kitti.Sequence(out, "00")
    assert seq.n_frames == 3 and seq.cameras == [0, 1]
    assert load_manifest(out)["params"]["noise_sigma"] == 1.5
    dist = tmp_path / "cli-distorted"
    assert main(["distort", "--data", str(out), "--out", str(dist), "--kappa", "-0.3", "0.2", "0.01"]) == 0
    assert kitti.Sequence(dist, "00").n_frames == 3


@pytest.mark.slow
def test_sequences_rendered_in_parallel_are_byte_identical(tmp_path, monkeypatch):
    """One process per sequence (DPCLITE_WORKERS=2) writes exactly the files one process writes."""
    kw = dict(n_sequences=2, n_frames=4, colour=False, seed=11, traffic=0.6, exposure_ms=8.0)
    monkeypatch.setenv("DPCLITE_WORKERS", "1")
    one = synthetic_dataset("small", root=tmp_path / "one", **kw)
    monkeypatch.setenv("DPCLITE_WORKERS", "2")
    two = synthetic_dataset("small", root=tmp_path / "two", **kw)
    files = sorted(p.relative_to(one) for p in one.rglob("*") if p.is_file() and p.name != "manifest.json")
    assert len([f for f in files if f.suffix == ".png"]) == 2 * 4 * 2
    assert files == sorted(p.relative_to(two) for p in two.rglob("*") if p.is_file() and p.name != "manifest.json")
    for f in files:
        assert (one / f).read_bytes() == (two / f).read_bytes(), f

    def summaries(root):  # each sequence's summary, less its render time
        return {k: {kk: vv for kk, vv in v.items() if kk != "seconds"} for k, v in load_manifest(root)["sequences"].items()}

    assert summaries(one) == summaries(two)


def test_a_generator_version_bump_rebuilds_a_cached_dataset(tmp_path, monkeypatch):
    """A dataset rendered by an older generator (same parameters, other SIM_VERSION) is not taken as cached."""
    from dpclite.datasets import sim

    kw = dict(root=tmp_path / "w", n_sequences=1, n_frames=3, colour=False)
    root = sim.synthetic_dataset("small", **kw)
    stamp = (root / "sequences" / "00" / "image_0" / "000000.png").stat().st_mtime_ns
    assert sim.synthetic_dataset("small", **kw) == root  # same version: cached, nothing rewritten
    assert (root / "sequences" / "00" / "image_0" / "000000.png").stat().st_mtime_ns == stamp
    monkeypatch.setattr(sim, "SIM_VERSION", sim.SIM_VERSION + 1)
    sim.synthetic_dataset("small", **kw)
    assert json.loads((root / "manifest.json").read_text())["sim_version"] == sim.SIM_VERSION
    assert (root / "sequences" / "00" / "image_0" / "000000.png").stat().st_mtime_ns != stamp
