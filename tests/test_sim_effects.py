"""Tests of the synthetic world's physical effects (dpclite.sim_effects, dpclite.sim_traffic, the presets)."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from dpclite import kitti
from dpclite.datasets import sim_effects as fx
from dpclite.sim import (EFFECT_GROUPS, SimParams, build_world, effect_params, iter_frames, load_manifest,
                         radiance_frame, render_setup, scale_params, synthetic_dataset, true_projections)
from dpclite.sim_render import Camera, Scene, make_textures, render
from dpclite.sim_world import add_markers

from test_sim import MARKER_SIGMA_M, marker_centroid

# the fields SimParams had before the effects: a clean dataset's manifest must list exactly these
FIELDS_BEFORE = {"seed", "n_sequences", "n_frames", "resolution", "colour", "v_max", "stop_every_m", "density",
                 "noise_sigma", "blur_sigma", "exposure_sigma", "calib_baseline_scale", "calib_focal_scale",
                 "calib_principal_offset", "replay", "markers", "png_compression"}


# ----------------------------------------------------------------------------- clean stays as it was
def test_clean_parameters_are_the_old_ones():
    """Clean datasets keep their manifests (and so their caches): no effect field is recorded."""
    assert set(SimParams().to_json()) == FIELDS_BEFORE
    assert set(scale_params("small", "clean").to_json()) == FIELDS_BEFORE
    on = SimParams(traffic=1.0).to_json()
    assert set(on) == FIELDS_BEFORE | {"traffic"}
    assert set(SimParams(bumps_per_km=5.0).to_json()) == FIELDS_BEFORE | {"bumps_per_km", "bump_rad"}


def test_presets_and_effect_groups():
    kitti_p = scale_params("small", "kitti")
    assert kitti_p.n_sequences >= 6 and not kitti_p.colour
    # every effect but the later ones is in the mix (bump_rad at its default), and in one ablation group
    assert set(fx.effects_on(kitti_p)) == set(fx.CLEAN) - {"bump_rad"} - set(fx.NOT_IN_MIX)
    assert {k for g in EFFECT_GROUPS.values() for k in g} == set(fx.CLEAN) - set(fx.NOT_IN_MIX)
    assert set(fx.NOT_IN_MIX) <= set(fx.CLEAN)
    traffic_only = SimParams(**{k: v for k, v in effect_params("traffic", "small").items() if k != "preset"})
    assert fx.effects_on(traffic_only) == ["traffic"]
    with pytest.raises(ValueError, match="preset"):
        scale_params("small", "foggy")
    with pytest.raises(ValueError, match="vignetting"):
        SimParams(vignetting=1.5)


@pytest.mark.slow
def test_clean_frames_are_the_plain_renderer_bit_for_bit():
    """With every effect off, the frames are exactly render() of the static scene with the nominal cameras."""
    p = SimParams(n_frames=4, colour=False, seed=21)
    world = build_world(p, 0)
    P, (W, H) = true_projections("half")
    textures = make_textures(21)
    for i, images in iter_frames(p, 0, world):
        for k in (0, 1):
            T = np.eye(4)
            T[:3, 3] = np.linalg.solve(P[k][:, :3], P[k][:, 3])
            ref = render(world.scene, textures, Camera(P[k][:, :3], W, H), T @ np.linalg.inv(world.drive.poses[i]))
            np.testing.assert_array_equal(images[k], ref)


@pytest.mark.slow
def test_effects_do_not_disturb_each_other():
    """Each effect draws from its own random stream: traffic leaves the scene and poses alone, bumps
    change only the rotations, texture only the facades' materials."""
    clean = build_world(SimParams(n_frames=300, seed=4), 0)
    traffic = build_world(SimParams(n_frames=300, seed=4, traffic=1.0), 0)
    np.testing.assert_array_equal(traffic.drive.poses, clean.drive.poses)
    np.testing.assert_array_equal(traffic.scene.O, clean.scene.O)
    assert len(traffic.vehicles) > 0
    bumps = build_world(SimParams(n_frames=300, seed=4, bumps_per_km=30.0, bump_rad=0.01), 0)
    np.testing.assert_array_equal(bumps.drive.poses[:, :3, 3], clean.drive.poses[:, :3, 3])
    dR = np.einsum("nji,njk->nik", clean.drive.poses[:, :3, :3], bumps.drive.poses[:, :3, :3])
    angle = np.arccos(np.clip((np.trace(dR, axis1=1, axis2=2) - 1) / 2, -1, 1))
    assert angle.max() > 0.004  # bumps pitch the camera by milliradians ...
    assert angle.max() < 0.02
    assert (angle < 1e-12).sum() > 0  # ... and only after a bump
    tex = build_world(SimParams(n_frames=300, seed=4, repetitive_fraction=0.5, bland_fraction=0.3), 0)
    np.testing.assert_array_equal(tex.scene.O, clean.scene.O)
    changed = tex.scene.material != clean.scene.material
    assert 0.3 < changed.mean() / np.isin(clean.scene.material, [1, 2, 3]).mean() < 1.0


# ----------------------------------------------------------------------------- rig
def test_rig_projections_move_only_the_right_cameras():
    P, _ = true_projections("half")
    p = SimParams(rig_rotation=(0.001, -0.0005, 0.0007), rig_baseline_scale=1.01, rig_focal_scale=0.995)
    Q = fx.rig_projections(P, p)
    for k in (0, 2):
        K, T = fx.split_projection(Q[k])
        np.testing.assert_allclose(K[0, 0], 0.995 * P[k][0, 0], rtol=1e-12)
        np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-12)
    K1, T1 = fx.split_projection(Q[1])
    assert K1[0, 0] == pytest.approx(0.995 * P[1][0, 0], rel=1e-12)
    np.testing.assert_allclose(K1[:2, 2], P[1][:2, 2], atol=1e-9)
    np.testing.assert_allclose(cv2.Rodrigues(T1[:3, :3])[0].ravel(), [0.001, -0.0005, 0.0007], atol=1e-12)
    centre = -T1[:3, :3].T @ T1[:3, 3]
    b = np.linalg.solve(P[1][:, :3], P[1][:, 3])[0]
    np.testing.assert_allclose(centre, [-1.01 * b, 0, 0], atol=1e-12)
    # the calib.txt of such a dataset still states the nominal cameras
    assert fx.effects_on(p) == ["rig_rotation", "rig_baseline_scale", "rig_focal_scale"]


@pytest.mark.slow
def test_rig_vertical_disparity_is_the_set_rectification_error():
    """A right camera rotated by a about x: a marker ahead appears f tan(a) rows lower or higher in
    the right image than in the left, where calib.txt (nominal) predicts the same row."""
    a = 0.002
    p = SimParams(resolution="full", rig_rotation=(a, 0.0, 0.0))
    cameras, T_cc0, _, P_nom, (W, H) = render_setup(p)
    textures = make_textures(3)
    C = np.array([0.0, -1.65, 0.0])
    measured = []
    for depth, x in ((12.0, 0.3), (25.0, -1.0)):
        centre = C + np.array([x, -0.2, depth])
        scene = add_markers(Scene(), centre[None], np.array([[0.0, -1.0]]))
        T_c0_G = np.eye(4)
        T_c0_G[:3, 3] = -C
        v = {}
        for k in (0, 1):
            img = render(scene, textures, cameras[k], T_cc0[k] @ T_c0_G)
            X = T_cc0[k] @ T_c0_G @ np.append(centre, 1)
            uv = (cameras[k].K @ X[:3])[:2] / X[2]
            cu, cv_, peak = marker_centroid(img, *uv, MARKER_SIGMA_M * cameras[k].K[0, 0] / X[2])
            assert peak > 200
            v[k] = cv_
        nominal = [(P_nom[k] @ np.append(centre - C, 1)) for k in (0, 1)]
        assert nominal[0][1] / nominal[0][2] == pytest.approx(nominal[1][1] / nominal[1][2], abs=1e-9)
        measured.append(v[1] - v[0])
    f = P_nom[0][1, 1]
    # rotation about x by a moves rows by about -f tan(a) (plus a tiny term from the row's offset)
    np.testing.assert_allclose(measured, -f * np.tan(a), atol=0.05)


# ----------------------------------------------------------------------------- motion blur
def _edge_blur_width(exposure_s: float, omega: float) -> tuple[float, float]:
    """10-90 % width and 50 % position of a vertical edge blurred by a yaw rate ``omega`` (rad/s)."""
    K = np.array([[350.0, 0, 200], [0, 350.0, 50], [0, 0, 1]])
    img = np.zeros((100, 400), np.float32)
    img[:, 200:] = 200.0
    inv_depth = np.zeros_like(img)  # at infinity: rotation alone moves it
    out = fx.motion_blur(img, inv_depth, K, np.eye(4), np.array([0, 0, 0, 0, omega, 0.0]), exposure_s,
                         max_samples=41)
    row = out[50].astype(float)
    x = np.arange(len(row))
    lo, mid, hi = (np.interp(q, row, x) for q in (20.0, 100.0, 180.0))
    return hi - lo, mid


def test_motion_blur_smears_along_the_flow_and_keeps_the_centre():
    f = 350.0
    w_slow, c_slow = _edge_blur_width(0.03, 1.0)
    w_fast, c_fast = _edge_blur_width(0.03, 3.0)
    # a box of f * omega * T px (10.5 and 31.5 px): its 10-90 % ramp is 80 % of that
    assert w_slow == pytest.approx(0.8 * f * 1.0 * 0.03, rel=0.1)
    assert w_fast == pytest.approx(0.8 * f * 3.0 * 0.03, rel=0.1)
    # symmetric about the frame time: the edge's half-level stays at its place (199.5)
    assert c_slow == pytest.approx(199.5, abs=0.1) and c_fast == pytest.approx(199.5, abs=0.1)
    img = np.arange(40000, dtype=np.float32).reshape(100, 400) % 251
    same = fx.motion_blur(img, np.zeros_like(img), np.eye(3), np.eye(4), np.zeros(6), 0.0)
    np.testing.assert_array_equal(same, img)


@pytest.mark.slow
def test_motion_blur_grows_with_speed_in_the_world():
    """Rendered frames lose sharpness (mean gradient) the faster the car drives."""
    world = build_world(SimParams(n_frames=200, seed=8), 0)
    speed = np.linalg.norm(np.diff(world.drive.poses[:, :3, 3], axis=0), axis=1) * 10
    slow, fast = int(np.argmin(np.where(speed > 1.0, speed, np.inf))), int(np.argmax(speed))
    assert speed[fast] > 3 * speed[slow]
    cams, T_cc0, *_ = render_setup(SimParams(colour=False))
    textures = make_textures(8)

    def sharp(i, exposure):
        img = render_frame_gray(world, textures, cams, T_cc0, i, exposure)
        return np.abs(np.diff(img, axis=1)).mean()

    loss = [sharp(i, 0.015) / sharp(i, 0.0) for i in (slow, fast)]
    assert loss[1] < loss[0] < 1.0
    assert loss[1] < 0.95


def render_frame_gray(world, textures, cams, T_cc0, i, exposure):
    from dpclite.sim import render_frame

    return render_frame(world, textures, {0: cams[0]}, T_cc0, i, exposure)[0].astype(float)


# ----------------------------------------------------------------------------- sensor and exposure
def test_shot_and_read_noise_and_vignetting(rng):
    flat = np.full((200, 300), 1.0, np.float32)
    for level in (40.0, 160.0):
        img = fx.sensor_image(flat * level, rng, 1.0, None, 20.0, 2.0).astype(float)
        assert img.var() == pytest.approx(level / 20.0 + 4.0 + 1 / 12, rel=0.06)  # + rounding
        assert img.mean() == pytest.approx(level, abs=0.1)
    v = fx.vignette((185, 613), 0.3)
    assert v.max() == pytest.approx(1.0, abs=1e-3) and v.min() == pytest.approx(0.7, abs=1e-6)
    img = fx.sensor_image(flat * 100, rng, 1.5, fx.vignette(flat.shape, 0.3), 0.0, 0.0)
    assert img[100, 150] == 150 and img[0, 0] == 105


def test_auto_exposure_follows_a_brightness_step_with_its_time_constant():
    tau, dt = 0.5, 0.1
    b = np.r_[np.full(50, 100.0), np.full(100, 200.0)]
    g = fx.auto_exposure_gains(b, tau, target=110.0, dt=dt)
    err = np.log(g) - np.log(110.0 / 200.0)
    k = np.arange(51, 80)
    fitted = -dt / np.polyfit(k - 51, np.log(err[k]), 1)[0]
    assert fitted == pytest.approx(tau, rel=1e-6)
    assert g[50] == pytest.approx(1.1)  # metered on the frame before: one frame late
    ae = fx.AutoExposure(tau, target=110.0, dt=dt)
    np.testing.assert_allclose([ae.gain(x) for x in b], g, rtol=1e-12)
    np.testing.assert_allclose(fx.auto_exposure_gains(b, 0.0), 110.0 / b)


# ----------------------------------------------------------------------------- traffic
@pytest.mark.slow
def test_moving_vehicles_project_where_their_motion_puts_them():
    """A marker on the back of a leading vehicle: found where T_G_v(t) and the camera pose project it."""
    p = SimParams(n_frames=600, seed=12, traffic=3.0)
    world = build_world(p, 0)
    lead = [v for v in world.vehicles if v.kind == "leading"]
    assert lead
    v = lead[0]
    L = v.body.length
    back = np.array([[0.0, -1.0, -L / 2 - 0.02]])
    v.body = add_markers(v.body, back, np.array([[0.0, -1.0]]))
    v.body.length = L
    cams, T_cc0, _, P, (W, H) = render_setup(SimParams(colour=False))
    textures = make_textures(p.seed)
    errors, moved = [], []
    frames = range(v.frames[0] + 5, v.frames[1], 7)
    for i in frames:
        T_G_v = v.pose(i * 0.1, world.ground_y)
        X_G = T_G_v @ np.append(back[0], 1)
        moved.append(X_G[:3])
        T_c0_G = np.linalg.inv(world.drive.poses[i])
        scene = world.scene_at(i)
        img, iz = render(scene, textures, cams[0], T_cc0[0] @ T_c0_G, return_depth=True)
        X = T_c0_G @ X_G
        if not 5.0 < X[2] < 40.0:
            continue
        u, w = (P[0] @ X)[:2] / X[2]
        s = MARKER_SIGMA_M * P[0][0, 0] / X[2]
        if not (4 * s + 2 < u < W - 4 * s - 2 and 4 * s + 2 < w < H - 4 * s - 2):
            continue
        r = int(np.ceil(3.5 * s))
        window = iz[int(round(w)) - r:int(round(w)) + r + 1, int(round(u)) - r:int(round(u)) + r + 1]
        if np.abs(window * X[2] - 1).max() > 0.02:  # something else (another vehicle) hides part of it
            continue
        cu, cv_, peak = marker_centroid(img, u, w, s)
        assert peak > 150, f"frame {i}: no marker at ({u:.1f}, {w:.1f})"
        errors.append((cu - u, cv_ - w))
    assert len(errors) >= 5
    assert np.abs(errors).max() < 0.1
    assert np.linalg.norm(moved[-1] - moved[0]) > 10.0  # it really drove


# ----------------------------------------------------------------------------- geometry with the effects
@pytest.mark.slow
def test_markers_project_exactly_with_every_effect_but_the_rig(tmp_path):
    """The projection check of test_sim, on a dataset with the kitti mix minus the rig imperfection."""
    kw = {k: v for k, v in dataclasses.asdict(scale_params("small", "kitti")).items()
          if k in fx.CLEAN and k not in EFFECT_GROUPS["rig"]}
    root = synthetic_dataset("small", root=tmp_path / "fx", n_sequences=1, n_frames=70, markers=4, seed=7,
                             colour=False, **kw)
    seq = kitti.Sequence(root, "00")
    X = np.array(load_manifest(root)["sequences"]["00"]["markers_cam0"])
    W, H = seq.image_size
    errors = []
    for i in range(seq.n_frames):
        T_i0 = np.linalg.inv(seq.gt_pose(i))
        Xc = X @ T_i0[:3, :3].T + T_i0[:3, 3]
        ahead = Xc[Xc[:, 2] > 0.5]
        if not len(ahead):
            continue
        x = ahead[np.argmin(ahead[:, 2])]
        if not 7.0 < x[2] < 30.0:
            continue
        for cam in (0, 1):
            p = seq.P[cam] @ np.append(x, 1.0)
            u, v = p[:2] / p[2]
            s = MARKER_SIGMA_M * seq.P[cam][0, 0] / p[2]
            if not (4 * s + 2 < u < W - 4 * s - 2 and 4 * s + 2 < v < H - 4 * s - 2):
                continue
            cu, cv_, peak = marker_centroid(seq.image(i, cam, gray=True).astype(float), u, v, s)
            assert peak > 100
            errors.append((cu - u, cv_ - v))
    errors = np.array(errors)
    assert len(errors) >= 20
    assert np.median(np.abs(errors)) < 0.05
    assert np.abs(errors).max() < 0.25  # noise and blur move a centroid a little, never a pixel


@pytest.mark.slow
def test_kitti_preset_holds_the_experiment_in_miniature():
    """Six sequences, each at least 800 m (segment errors of 100-800 m exist), with stops and loops."""
    p = scale_params("small", "kitti")
    assert p.n_sequences >= 6
    loops = 0
    for i in range(p.n_sequences):
        T = build_world(p, i).drive.poses
        step = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
        assert step.sum() >= 800.0, f"sequence {i}: {step.sum():.0f} m"
        assert (step < 1e-9).sum() >= 10, f"sequence {i}: no stop"
        xz = T[::10][:, [0, 2], 3]
        d = np.linalg.norm(xz[:, None] - xz[None], axis=-1)
        loops += bool((d[np.triu_indices(len(xz), k=60)] < 5.0).any())
    assert loops >= 1


@pytest.mark.slow
def test_cli_preset_writes_the_nominal_calib_and_records_the_true_cameras(tmp_path, capsys):
    from dpclite.__main__ import main

    out = tmp_path / "k"
    assert main(["simulate", "--preset", "kitti", "--out", str(out), "--sequences", "1", "--frames", "3",
                 "--traffic", "0.5"]) == 0
    assert str(out) in capsys.readouterr().out
    m = load_manifest(out)
    kitti_p = scale_params("small", "kitti")
    assert m["params"]["traffic"] == 0.5 and m["params"]["exposure_ms"] == kitti_p.exposure_ms
    seq = kitti.Sequence(out, "00")
    P_nom, _ = true_projections("half")
    np.testing.assert_allclose(seq.P[1], P_nom[1], atol=1e-9)  # calib.txt: the rectified model
    K1, T1 = fx.split_projection(np.array(m["true_calib"]["P1"]))  # the images: the imperfect rig
    np.testing.assert_allclose(cv2.Rodrigues(T1[:3, :3])[0].ravel(), kitti_p.rig_rotation, atol=1e-12)
    assert seq.cameras == [0, 1]
    assert main(["simulate", "--preset", "foggy", "--out", str(tmp_path / "x")]) == 2


# ----------------------------------------------------------------------------- sun, the car's shadow
def _flat_view():
    """Camera 0 at KITTI's height over the flat ground, looking along +z of G; the ground rendered."""
    P, (W, H) = true_projections("half")
    cam = Camera(P[0][:, :3], W, H)
    T_G_c0 = np.eye(4)
    T_G_c0[1, 3] = -1.65  # y down: the camera 1.65 m above the ground y = 0
    img, iz = render(Scene(), make_textures(3), cam, np.linalg.inv(T_G_c0), return_depth=True)
    return cam, T_G_c0, img, iz


def test_ego_shadow_falls_where_the_sun_puts_it():
    """A low sun straight behind the car: the roof's front edge throws the shadow's far edge to
    z = 1.4 + 1.45 / tan(e) ahead of the camera, between the car's sides."""
    cam, T_G_c0, img, iz = _flat_view()
    e = np.radians(10.0)
    sun = np.array([0.0, np.sin(e), np.cos(e)])  # travelling forward and down
    poly = fx.ego_shadow_polygon(T_G_c0, sun)
    assert np.allclose(poly[:, 1], 0) and poly[:, 2].max() == pytest.approx(1.4 + 1.45 / np.tan(e), abs=1e-4)
    out = fx.cast_shadows(img, [fx.ego_shadow_darkness(iz, cam.K, np.linalg.inv(T_G_c0), poly, darkness=0.5)])
    ratio = out / np.maximum(img.astype(np.float32), 1)
    fx_, cx, fy, cy = cam.K[0, 0], cam.K[0, 2], cam.K[1, 1], cam.K[1, 2]
    z_far = 1.4 + 1.45 / np.tan(e)
    v_edge = cy + fy * 1.65 / z_far
    u_mid = int(round(cx + fx_ * 0.27 / 7.0))
    column = ratio[:, u_mid]
    first_dark = int(np.argmax(column < 0.75))
    assert abs(first_dark - v_edge) < 1.5, (first_dark, v_edge)
    assert np.allclose(ratio[int(v_edge) + 4:, u_mid], 0.5, atol=0.02)  # inside: half the light
    assert np.allclose(ratio[: int(v_edge) - 4], 1.0, atol=0.01)  # beyond the shadow (and its penumbra): untouched
    v = int(v_edge) + 10
    z = 1.65 * fy / (v - cy)
    u_out = int(cx + fx_ * (-0.63 - 0.5) / z)  # half a metre left of the car's left side
    assert ratio[v, u_out] == pytest.approx(1.0)


def test_ego_shadow_darkens_the_ground_only_and_moves_with_the_car():
    cam, T_G_c0, img, iz = _flat_view()
    e = np.radians(10.0)
    sun = np.array([0.0, np.sin(e), np.cos(e)])
    poly = fx.ego_shadow_polygon(T_G_c0, sun)
    closer = iz.copy()
    closer[165:175, 290:320] *= 1.5  # an object standing in the shadow region, nearer than the ground
    out = fx.cast_shadows(img, [fx.ego_shadow_darkness(closer, cam.K, np.linalg.inv(T_G_c0), poly, darkness=0.5)])
    np.testing.assert_allclose(out[165:175, 290:320], img[165:175, 290:320])
    assert (out[176:, 290:320] < img[176:, 290:320]).all()
    # the same heading anywhere in G: the shadow sits in the same place in the camera
    moved = T_G_c0.copy()
    moved[[0, 2], 3] += [37.0, -12.0]
    poly2 = fx.ego_shadow_polygon(moved, sun)
    in_cam = lambda T, p: (np.linalg.inv(T)[:3, :3] @ p.T).T + np.linalg.inv(T)[:3, 3]
    a, b = in_cam(T_G_c0, poly), in_cam(moved, poly2)
    assert np.allclose(np.sort(a, axis=0), np.sort(b, axis=0), atol=1e-6)
    # a turn of the car swings it round (the sun stays put in G)
    turned = T_G_c0.copy()
    turned[:3, :3] = cv2.Rodrigues(np.array([0.0, 0.5, 0.0]))[0]
    swung = in_cam(turned, fx.ego_shadow_polygon(turned, sun))
    assert np.linalg.norm(swung.mean(axis=0) - a.mean(axis=0)) > 1.0
    with pytest.raises(ValueError, match="elevation"):
        fx.sun_direction(np.random.default_rng(0), 95.0)


def _ray_hits_quad(x: np.ndarray, d: np.ndarray, O, E1, E2) -> bool:
    """Does the ray x + s d (s > 0) cross the parallelogram O + a E1 + b E2 (0 <= a, b <= 1)?"""
    M = np.column_stack([E1, E2, -d])
    if abs(np.linalg.det(M)) < 1e-12:
        return False
    a, b, s = np.linalg.solve(M, x - O)
    return s > 1e-9 and 0 <= a <= 1 and 0 <= b <= 1


def test_scene_shadows_are_where_the_ray_to_the_sun_hits_the_scene(rng):
    """The exact geometry: a ground point lies in one of the shadow parallelograms exactly when the
    ray from it towards the sun crosses a quad of the scene (a box and a slanted board here)."""
    from dpclite.sim_render import QuadBuilder
    qb = QuadBuilder()
    qb.box(np.array([3.0, 10.0]), 0.4, 6.0, 4.0, -7.0, 0.0, "facade_brick", np.random.default_rng(0))
    qb.quad(np.array([-6.0, -2.5, 14.0]), np.array([2.0, 0.0, 1.0]), np.array([0.5, 1.5, -1.0]), (0.0, 0.0, -1.0),
            "car", np.zeros(2))
    qb.quad(np.array([-3.0, -0.001, 2.0]), np.array([0.0, 0.0, 3.0]), np.array([0.12, 0.0, 0.0]), (0.0, -1.0, 0.0),
            "marking", np.zeros(2))  # a road marking: no shadow worth drawing
    scene = qb.scene()
    e, az = np.radians(25.0), 0.7
    sun = np.array([np.cos(e) * np.sin(az), np.sin(e), np.cos(e) * np.cos(az)])
    quads = fx.scene_shadow_quads(scene, sun)
    assert len(quads) == len(scene) - 1 and np.allclose(quads[..., 1], 0)
    inside_any = lambda pt: any(cv2.pointPolygonTest(q[:, [0, 2]].astype(np.float32), (float(pt[0]), float(pt[2])),
                                                     False) > 0 for q in quads)
    pts = np.column_stack([rng.uniform(-8, 18, 3000), np.zeros(3000), rng.uniform(0, 26, 3000)])
    hit = np.array([any(_ray_hits_quad(x, -sun, scene.O[k], scene.E1[k], scene.E2[k]) for k in range(len(scene)))
                    for x in pts])
    inside = np.array([inside_any(x) for x in pts])
    assert hit.sum() > 300 and (~hit).sum() > 300  # both kinds of point are tested
    assert (hit == inside).mean() > 0.998, np.nonzero(hit != inside)[0][:5]  # only points on an edge may differ


def test_scene_shadows_darken_the_ground_only_and_never_twice():
    cam, T_G_c0, img, iz = _flat_view()
    e = np.radians(10.0)
    sun = np.array([0.0, np.sin(e), np.cos(e)])  # from behind the camera
    # a wall 1 m high, 7 m ahead, across the view: its shadow starts 7 m and ends 7 + 1 / tan(e) m ahead
    from dpclite.sim_render import QuadBuilder
    qb = QuadBuilder()
    qb.quad(np.array([-30.0, 0.0, 7.0]), np.array([60.0, 0.0, 0.0]), np.array([0.0, -1.0, 0.0]), (0.0, 0.0, -1.0),
            "facade_brick", np.zeros(2))
    quads = fx.scene_shadow_quads(qb.scene(), sun)
    T_cam_G = np.linalg.inv(T_G_c0)
    out = fx.cast_shadows(img, [fx.scene_shadow_darkness(iz, cam.K, T_cam_G, quads, darkness=0.4)])
    ratio = out / np.maximum(img.astype(np.float32), 1)
    fy, cy, cx = cam.K[1, 1], cam.K[1, 2], cam.K[0, 2]
    row = lambda z: int(cy + fy * 1.65 / z)
    z_end = 7.0 + 1.0 / np.tan(e)
    u = int(cx)
    assert np.allclose(ratio[row(z_end) + 4:row(7.0) - 4, u], 0.6, atol=0.02)  # inside: 40 % less light
    assert np.allclose(ratio[row(7.0) + 4:, u], 1.0, atol=0.01)  # nearer than the wall: in the sun
    assert np.allclose(ratio[:row(z_end) - 4, u], 1.0, atol=0.01)  # beyond the shadow (and the sky)
    closer = iz.copy()
    closer[row(10.5) - 3:row(10.5) + 3, u - 5:u + 5] *= 1.5  # an object in the shadow keeps its shading
    out2 = fx.cast_shadows(img, [fx.scene_shadow_darkness(closer, cam.K, T_cam_G, quads, darkness=0.4)])
    np.testing.assert_allclose(out2[row(10.5) - 3:row(10.5) + 3, u - 5:u + 5],
                               img[row(10.5) - 3:row(10.5) + 3, u - 5:u + 5])
    # with the car's own shadow too (it reaches 1.4 + 1.45 / tan(e) = 9.6 m ahead, into the wall's):
    # where both fall, the darker one counts, not their product
    ego = fx.ego_shadow_polygon(T_G_c0, sun)
    both = fx.cast_shadows(img, [fx.scene_shadow_darkness(iz, cam.K, T_cam_G, quads, 0.4),
                                 fx.ego_shadow_darkness(iz, cam.K, T_cam_G, ego, 0.5)])
    r_ego = (fx.cast_shadows(img, [fx.ego_shadow_darkness(iz, cam.K, T_cam_G, ego, 0.5)])
             / np.maximum(img.astype(np.float32), 1))
    r_both = both / np.maximum(img.astype(np.float32), 1)
    assert r_both[row(8.0), u] == pytest.approx(0.5, abs=0.02) and r_both.min() >= 0.5 - 0.02
    assert np.allclose(np.minimum(ratio, r_ego), r_both, atol=1e-5)


@pytest.mark.slow
def test_frames_with_the_shadow_are_the_plain_ones_darkened():
    """The sun changes no geometry: with only the shadow on, every pixel is at most as bright as
    without, the images stay uint8, and where the shadow falls the ground is darker."""
    kw = dict(n_frames=6, colour=False, seed=21)
    plain = dict(iter_frames(SimParams(**kw), 0))
    p = SimParams(**kw, ego_shadow=0.5, sun_elevation_deg=8.0)
    world = build_world(p, 0)
    world.sun = np.array([0.0, np.sin(np.radians(8.0)), np.cos(np.radians(8.0))])  # behind the car's start
    world.sun = world.drive.poses[0][:3, :3] @ world.sun
    shaded = dict(iter_frames(p, 0, world))
    for i in plain:
        for k in (0, 1):
            assert shaded[i][k].dtype == np.uint8 and (shaded[i][k] <= plain[i][k]).all()
    assert (shaded[0][0][-20:].astype(int) < plain[0][0][-20:].astype(int) - 10).mean() > 0.1  # the car is 1.8 m wide


@pytest.mark.slow
def test_frames_with_the_scene_shadows_are_the_plain_ones_darkened():
    """The scene's shadows change no geometry either: every pixel at most as bright as without them,
    a good part of the road darker, and none of it without the flag (it is in no preset)."""
    kw = dict(n_frames=4, colour=False, seed=21, sun_elevation_deg=30.0)
    plain = dict(iter_frames(SimParams(**kw), 0))
    shaded = dict(iter_frames(SimParams(**kw, scene_shadow=0.5), 0))
    darker = []
    for i in plain:
        for k in (0, 1):
            assert shaded[i][k].dtype == np.uint8 and (shaded[i][k] <= plain[i][k]).all()
            darker.append((shaded[i][k].astype(int) < plain[i][k].astype(int) - 10).mean())
    assert 0.02 < np.mean(darker) < 0.9
    # with no sensor effect, the light before the sensor (chapter 6's picture) is the frame, rounded
    light = radiance_frame(SimParams(**kw, scene_shadow=0.5), 0, 2)[1]
    np.testing.assert_array_equal(np.clip(np.round(light), 0, 255).astype(np.uint8), shaded[2][1])
    assert scale_params("small", "kitti").scene_shadow == 0 and "scene_shadow" not in scale_params("small", "kitti").to_json()
    assert SimParams(scene_shadow=0.5).to_json()["sun_elevation_deg"] == 15.0  # recorded once it matters
    with pytest.raises(ValueError, match="scene_shadow"):
        SimParams(scene_shadow=1.5)


def test_glare_peaks_at_the_sun_and_fades_with_the_angle():
    P, (W, H) = true_projections("half")
    K = P[0][:, :3]
    e = np.radians(5.0)
    to_sun = np.array([np.sin(np.radians(8.0)), -np.sin(e), 1.0])  # ahead, a little right and up (y down)
    to_sun /= np.linalg.norm(to_sun)
    g = fx.glare_image(K, np.eye(4), -to_sun, (H, W), peak=80.0)
    p = K @ to_sun
    u0, v0 = p[:2] / p[2]
    vi, ui = np.unravel_index(np.argmax(g), g.shape)
    assert abs(ui - u0) <= 1 and abs(vi - v0) <= 1 and g.max() == pytest.approx(80.0, rel=0.01)
    # 3 degrees away: half the peak; the far corner (about 25 degrees away): under 2 %
    r3 = K[0, 0] * np.tan(np.radians(3.0))
    assert g[int(round(v0)), int(round(u0 - r3))] == pytest.approx(40.0, rel=0.05)
    assert g[-1, 0] < 0.02 * 80.0
    # the sun behind the camera: almost nothing reaches the image
    assert fx.glare_image(K, np.eye(4), to_sun, (H, W), peak=80.0).max() < 1.0


def test_glare_of_each_camera_uses_its_own_rays():
    """The rays are cached per camera: two intrinsics or sizes in turn each give the glare of the angle
    computed directly for that camera, pixel by pixel."""
    P, (W, H) = true_projections("half")
    K = P[0][:, :3]
    K2 = K.copy()
    K2[0, 2] += 40.0
    sun = -np.array([0.1, -0.05, 1.0]) / np.linalg.norm([0.1, -0.05, 1.0])
    for Km, shape in ((K, (H, W)), (K2, (H, W)), (K, (H // 2, W // 2)), (K, (H, W))):
        g = fx.glare_image(Km, np.eye(4), sun, shape, peak=80.0)
        assert g.shape == shape
        for v, u in ((0, 0), (shape[0] // 2, shape[1] // 3), (shape[0] - 1, shape[1] - 1)):
            ray = np.linalg.solve(Km, [u, v, 1.0])
            theta = np.degrees(np.arccos(np.clip(ray @ -sun / np.linalg.norm(ray), -1, 1)))
            assert g[v, u] == pytest.approx(80.0 / (1 + (theta / 3.0) ** 2), rel=1e-5)


def test_sun_in_view_only_on_the_sky_inside_the_frame():
    cam, T_G_c0, img, iz = _flat_view()
    T = np.linalg.inv(T_G_c0)
    up_ahead = -np.array([0.0, -np.sin(np.radians(5.0)), np.cos(np.radians(5.0))])  # sunlight towards -z, from ahead
    assert fx.sun_in_view(cam.K, T, up_ahead, iz)
    below_ahead = np.array([0.0, -np.sin(np.radians(5.0)), -np.cos(np.radians(5.0))])  # its image on the road
    assert not fx.sun_in_view(cam.K, T, below_ahead, iz)
    behind = np.array([0.0, np.sin(np.radians(5.0)), np.cos(np.radians(5.0))])
    assert not fx.sun_in_view(cam.K, T, behind, iz)
    hidden = iz.copy()
    hidden[:] = 0.05  # a wall in front of everything
    assert not fx.sun_in_view(cam.K, T, up_ahead, hidden)
