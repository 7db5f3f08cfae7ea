"""The embedded default dataset: a synthetic KITTI-like stereo world (chapter 4).

``synthetic_dataset()`` returns the root of a cached dataset in the official KITTI odometry
layout (``sequences/NN/image_0..3``, ``calib.txt``, ``times.txt``, ``poses/NN.txt``) under
``data/synthetic/<name>/``, generating it on first use; every later chapter reads it with
:class:`dpclite.kitti.Sequence`, exactly like real KITTI. The world is built by
:mod:`dpclite.sim_world` (roads, scene, drive) and drawn by :mod:`dpclite.sim_render`.

Camera model: the rectified calibration of KITTI sequence 06 (``P0``..``P3``: focal length,
principal point, the grayscale baseline and the colour cameras' offsets), at full
(1226 x 370) or half (613 x 185) resolution. Ground truth is exact: ``poses/NN.txt`` lists
the very poses the images were rendered from.

Nuisances (each off by default) let later chapters study what an estimator gets wrong:
sensor noise, blur, exposure changes between frames, and a calibration file that differs
from the true camera (the images always use the true one; the manifest records both).

Physical effects (:mod:`dpclite.sim_effects`, :mod:`dpclite.sim_traffic`; each off in the
``clean`` preset, which is the default): an imperfect rig (true cameras slightly off the
rectified model that ``calib.txt`` states), motion blur, shot and read noise, vignetting, a
lagging auto-exposure under changing light, moving traffic, road bumps (in the exact poses),
repetitive and bland facades. The ``kitti`` preset turns on a mix under which the course's
S-VO errs about as much as S-VOs do on real KITTI (``synthetic_dataset(preset="kitti")``:
six sequences of about a kilometre). :func:`effect_datasets` builds one dataset per effect.

Command line: ``python -m dpclite simulate [--scale small|full] [--preset clean|kitti] [--name NAME] ...``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import cv2
import numpy as np

from dpclite import parallel, paths
from dpclite.datasets import kitti
from dpclite.datasets import sim_effects as fx
from dpclite.datasets.sim_render import Camera, Scene, render
from dpclite.datasets.texture_cache import textures as cached_textures
from dpclite.datasets.sim_traffic import make_traffic, traffic_scene
from dpclite.datasets.sim_world import (CAMERA_HEIGHT, add_markers, drive, populate, random_route, replay, resample_path,
                               road_grid, route_path, terrain)

#: Bump when the generator changes what it writes (invalidates cached datasets). 2: the renderer's stable
#: depth order and float32 motion blur (2026-12-17) changed a few pixels; worlds of version 1 are rebuilt.
SIM_VERSION = 2

#: Rectified projection matrices of KITTI odometry sequence 06 (its calib.txt), full resolution.
KITTI06_P = {
    0: np.array([[707.0912, 0.0, 601.8873, 0.0], [0.0, 707.0912, 183.1104, 0.0], [0.0, 0.0, 1.0, 0.0]]),
    1: np.array([[707.0912, 0.0, 601.8873, -379.8145], [0.0, 707.0912, 183.1104, 0.0], [0.0, 0.0, 1.0, 0.0]]),
    2: np.array([[707.0912, 0.0, 601.8873, 46.88783], [0.0, 707.0912, 183.1104, 0.1178601],
                 [0.0, 0.0, 1.0, 0.006203223]]),
    3: np.array([[707.0912, 0.0, 601.8873, -333.4597], [0.0, 707.0912, 183.1104, 1.93013],
                 [0.0, 0.0, 1.0, 0.003318498]]),
}
KITTI06_SIZE = (1226, 370)  # width, height
RESOLUTIONS = {"full": 1.0, "half": 0.5}


@dataclass
class SimParams:
    """Everything that determines a synthetic dataset (stored in its ``manifest.json``)."""

    seed: int = 2018
    n_sequences: int = 3
    n_frames: int = 200
    resolution: str = "half"
    colour: bool = True
    v_max: float = 14.0  # m/s, the fastest cruise speed (the profile stays within 0..15 m/s)
    stop_every_m: float = 250.0  # mean distance between stops
    density: float = 1.0  # scales the number of cars, poles, trees, bushes
    length_m: float = 0.0  # > 0: end each drive at the first frame this far along (at most n_frames frames)
    # nuisances (off by default)
    noise_sigma: float = 0.0  # gray levels, additive Gaussian sensor noise
    blur_sigma: float = 0.0  # px, Gaussian blur
    exposure_sigma: float = 0.0  # std of the log exposure gain (slow drift + frame-to-frame jitter)
    calib_baseline_scale: float = 1.0  # the written calib.txt's baselines are this times the true ones
    calib_focal_scale: float = 1.0  # ... its focal lengths this times the true ones
    calib_principal_offset: tuple[float, float] = (0.0, 0.0)  # ... its principal point shifted (px)
    # optional
    replay: tuple[str, ...] = ()  # KITTI pose files to replay (one sequence each) instead of random drives
    markers: int = 0  # marker boards along the route (for the geometry check); 0 = none
    png_compression: int = kitti.PNG_COMPRESSION  # zlib level of the written PNGs (0: stored)
    # physical effects (dpclite.sim_effects; all off = the clean preset)
    rig_rotation: tuple[float, float, float] = (0.0, 0.0, 0.0)  # rad, right cameras' true rotation (about x, y, z)
    rig_baseline_scale: float = 1.0  # true baselines = this x the nominal (calib.txt) ones
    rig_focal_scale: float = 1.0  # true focal lengths = this x the nominal ones
    exposure_ms: float = 0.0  # motion blur: exposure time (ms) over which the moving camera integrates
    sensor_electrons: float = 0.0  # shot noise: electrons per gray level (variance I / this); 0 = none
    read_noise: float = 0.0  # read noise std (gray levels)
    vignetting: float = 0.0  # fraction of light lost at the image corners (1 - v rho^2)
    light_sigma: float = 0.0  # log-std of a drifting scene illumination (clouds; 3 s correlation)
    ae_tau_s: float = 0.0  # auto-exposure time constant (s); 0 = no auto-exposure (gain 1)
    traffic: float = 0.0  # moving vehicles: 1 = a leading one a third of the time, an oncoming one every ~8 s
    bumps_per_km: float = 0.0  # road bumps (pitch oscillations in the ground-truth poses)
    bump_rad: float = 0.004  # their pitch amplitude (rad)
    repetitive_fraction: float = 0.0  # facades replaced by an exactly repeating window bay
    bland_fraction: float = 0.0  # facades replaced by almost textureless plaster
    ego_shadow: float = 0.0  # light taken away in the car's own shadow on the road; 0 = no sun
    sun_elevation_deg: float = 15.0  # the sun's elevation (deg; its azimuth is random per sequence)
    glare: float = 0.0  # lens glare round the sun when it is in view (gray levels at the sun); 0 = none
    scene_shadow: float = 0.0  # light taken away in the shadows the scene casts on the ground; 0 = none

    def __post_init__(self):
        if self.resolution not in RESOLUTIONS:
            raise ValueError(f"resolution must be one of {sorted(RESOLUTIONS)}, got {self.resolution!r}")
        if self.n_sequences < 1 or self.n_frames < 2:
            raise ValueError(f"need n_sequences >= 1 and n_frames >= 2, got {self.n_sequences}, {self.n_frames}")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        if self.length_m < 0:
            raise ValueError(f"length_m must be >= 0, got {self.length_m}")
        if not 0 < self.v_max <= 15:
            raise ValueError(f"v_max must be in (0, 15] m/s (KITTI-like speeds), got {self.v_max}")
        for name in ("noise_sigma", "blur_sigma", "exposure_sigma"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.calib_baseline_scale <= 0 or self.calib_focal_scale <= 0:
            raise ValueError("calib_baseline_scale and calib_focal_scale must be > 0")
        self.calib_principal_offset = tuple(float(x) for x in self.calib_principal_offset)
        if len(self.calib_principal_offset) != 2:
            raise ValueError("calib_principal_offset must be two numbers (du, dv) in pixels")
        if isinstance(self.replay, (str, Path)):
            self.replay = (self.replay,)
        self.replay = tuple(str(Path(p).resolve()) for p in self.replay)
        for p in self.replay:
            if not Path(p).is_file():
                raise FileNotFoundError(f"replay: pose file {p} does not exist")
        if self.replay:
            self.n_sequences = len(self.replay)
        self.rig_rotation = tuple(float(x) for x in self.rig_rotation)
        if len(self.rig_rotation) != 3:
            raise ValueError("rig_rotation must be three angles (rad) about x, y, z")
        if self.rig_baseline_scale <= 0 or self.rig_focal_scale <= 0:
            raise ValueError("rig_baseline_scale and rig_focal_scale must be > 0")
        for name in ("exposure_ms", "sensor_electrons", "read_noise", "light_sigma", "ae_tau_s", "traffic",
                     "bumps_per_km", "bump_rad"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0 < self.sun_elevation_deg < 90:
            raise ValueError(f"sun_elevation_deg must be in (0, 90), got {self.sun_elevation_deg}")
        if self.glare < 0:
            raise ValueError(f"glare must be >= 0, got {self.glare}")
        for name in ("vignetting", "repetitive_fraction", "bland_fraction", "ego_shadow", "scene_shadow"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.repetitive_fraction + self.bland_fraction > 1:
            raise ValueError("repetitive_fraction + bland_fraction must be <= 1")

    def to_json(self) -> dict:
        """The parameters; effects at their clean values are left out (so clean manifests stay as they were)."""
        d = asdict(self)
        d["calib_principal_offset"] = list(self.calib_principal_offset)
        d["replay"] = list(self.replay)
        active = set(fx.effects_on(self))
        on = (active - set(fx.ONLY_WITH)) | {k for k, needs in fx.ONLY_WITH.items() if active & set(needs)}
        if self.length_m == 0:
            d.pop("length_m")  # not recorded at its default (older manifests do not have it)
        for k in fx.CLEAN:
            if k in on:
                d[k] = list(getattr(self, k)) if isinstance(getattr(self, k), tuple) else getattr(self, k)
            else:
                d.pop(k)
        return d


def scale_params(scale: str | None = None, preset: str | None = None) -> SimParams:
    """Default parameters for the budget knob and a preset.

    ``clean`` (default): ``small`` 3 x 200 frames, ``full`` 6 x 2500. ``kitti``: the effects of
    :data:`dpclite.sim_effects.PRESETS` and six gray-only sequences, 1100 frames each
    (about 0.8-1 km) at ``small`` and 2500 at ``full``. The seed is the course's (2018) unless
    ``$DPCLITE_WORLD_SEED`` names another world (:func:`dpclite.paths.world_seed`).
    """
    scale = scale or paths.scale()
    if scale not in paths.SCALES:
        raise ValueError(f"scale must be one of {paths.SCALES}, got {scale!r}")
    preset = preset or "clean"
    if preset not in fx.PRESETS:
        raise ValueError(f"preset must be one of {sorted(fx.PRESETS)}, got {preset!r}")
    base = {} if scale == "small" else {"n_sequences": 6, "n_frames": 2500}
    base.update(fx.PRESET_SCALE.get(preset, {}).get(scale, {}))
    if paths.world_seed() is not None:  # another world of the same kind ($DPCLITE_WORLD_SEED)
        base["seed"] = paths.world_seed()
    return SimParams(**base, **fx.PRESETS[preset])


# ----------------------------------------------------------------------------- cameras
def true_projections(resolution: str = "half") -> tuple[dict[int, np.ndarray], tuple[int, int]]:
    """KITTI-06 projections scaled to ``resolution`` and the image size (width, height).

    Scaling by s keeps pixel centres consistent: ``u' = s (u + 0.5) - 0.5``.
    """
    s = RESOLUTIONS[resolution]
    S = np.array([[s, 0, 0.5 * (s - 1)], [0, s, 0.5 * (s - 1)], [0, 0, 1.0]])
    size = (int(round(KITTI06_SIZE[0] * s)), int(round(KITTI06_SIZE[1] * s)))
    return {k: S @ P for k, P in KITTI06_P.items()}, size


def written_projections(P_true: dict[int, np.ndarray], params: SimParams) -> dict[int, np.ndarray]:
    """The calib.txt projections: the true ones, or deliberately wrong (focal, principal point, baselines)."""
    out = {}
    for left, right in ((0, 1), (2, 3)):
        K = P_true[left][:, :3].copy()
        K[0, 0] *= params.calib_focal_scale
        K[1, 1] *= params.calib_focal_scale
        K[0, 2] += params.calib_principal_offset[0]
        K[1, 2] += params.calib_principal_offset[1]
        t_left = np.linalg.solve(P_true[left][:, :3], P_true[left][:, 3])
        t_right = np.linalg.solve(P_true[right][:, :3], P_true[right][:, 3])
        t_right = t_left + params.calib_baseline_scale * (t_right - t_left)
        out[left] = K @ np.column_stack([np.eye(3), t_left])
        out[right] = K @ np.column_stack([np.eye(3), t_right])
    return out


def T_cam_cam0(P: np.ndarray) -> np.ndarray:
    """Rectified camera: ``P = K [I | t]``, so camera coordinates are camera-0 ones plus ``t``."""
    T = np.eye(4)
    T[:3, 3] = np.linalg.solve(P[:, :3], P[:, 3])
    return T


# ----------------------------------------------------------------------------- images
def apply_nuisances(img: np.ndarray, rng: np.random.Generator, gain: float, noise_sigma: float,
                    blur_sigma: float) -> np.ndarray:
    """Blur (optics), exposure gain, additive Gaussian noise; returns uint8."""
    if blur_sigma == 0 and gain == 1 and noise_sigma == 0:
        return img
    out = img.astype(np.float32)
    if blur_sigma > 0:
        out = cv2.GaussianBlur(out, (0, 0), blur_sigma)
    out *= gain
    if noise_sigma > 0:
        out += rng.normal(0, noise_sigma, out.shape).astype(np.float32)
    return np.clip(np.round(out), 0, 255).astype(np.uint8)


def exposure_gains(rng: np.random.Generator, n: int, sigma: float) -> np.ndarray:
    """Per-frame exposure gains: a slow drift (AR(1), 20 frames) plus frame-to-frame jitter, log-std ``sigma``."""
    if sigma == 0:
        return np.ones(n)
    a = np.exp(-1 / 20)
    x = np.zeros(n)
    x[0] = rng.normal(0, sigma)
    e = rng.normal(0, sigma * np.sqrt(1 - a * a), n)
    for k in range(1, n):
        x[k] = a * x[k - 1] + e[k]
    return np.exp(x + rng.normal(0, sigma / 3, n))


# ----------------------------------------------------------------------------- one sequence
@dataclass
class World:
    """One sequence's world: the scene, the drive (``T_G_c0`` poses) and its road centrelines."""

    scene: object
    drive: object
    roads: list = field(default_factory=list)
    markers: np.ndarray | None = None  # [m, 3] marker centres in G
    ground_plane: bool = True  # False when the scene brings its own terrain (replayed drives)
    ground_y: object = None  # terrain height y at x-z points (replayed drives); None: flat, y = 0
    vehicles: list = field(default_factory=list)  # moving traffic (dpclite.sim_traffic.Vehicle)
    sun: np.ndarray | None = None  # direction of the sunlight in G (sim_effects.sun_direction); None: no sun
    ego_shadow: float = 0.0  # light taken away in the car's shadow
    glare: float = 0.0  # lens glare at the sun (gray levels)
    scene_shadow: float = 0.0  # light taken away in the scene's shadows on the ground

    def scene_at(self, i: int):
        """The scene at frame ``i``: the static one plus the vehicles there then."""
        moving = traffic_scene(self.vehicles, i, self.ground_y) if self.vehicles else None
        return self.scene if moving is None else Scene.concat([self.scene, moving])


def build_world(params: SimParams, index: int) -> World:
    """The scene and the drive of sequence ``index`` (deterministic from ``params.seed`` and ``index``)."""
    rng = np.random.default_rng([params.seed, index, 1])
    ground_plane, ground_y = True, None
    if params.replay:
        poses = kitti.read_poses(params.replay[index])[: params.n_frames]
        dr = replay(poses)
        if np.linalg.norm(np.diff(dr.path, axis=0), axis=1).sum() < 1.0:
            raise ValueError(f"{params.replay[index]}: the trajectory does not move; nothing to build a road along")
        road = resample_path(dr.path, 0.5)[0]
        roads = [road]
        # real trajectories climb and descend: the ground follows the path, 1.65 m below the camera
        cam_y = np.interp(resample_path(dr.path, 0.5)[1], *_arc_and(dr.path, dr.poses[:, 1, 3]))
        tiles, ground_y = terrain(road, cam_y + CAMERA_HEIGHT)
        scene = Scene.concat([tiles, populate(rng, roads, params.density, markings=False, ground_y=ground_y)])
        ground_plane = False
    else:
        grid = road_grid(rng)
        roads = grid.centrelines()
        scene = populate(rng, roads, params.density)
        length = params.n_frames * params.v_max / 10.0 * 1.2 + 150
        for attempt in range(6):
            route = random_route(rng, grid, length)
            try:
                dr = drive(rng, route_path(grid, route), params.n_frames, v_max=params.v_max,
                           stop_every_m=params.stop_every_m)
                break
            except ValueError:
                length *= 1.5
        else:  # pragma: no cover - the route grows geometrically
            raise RuntimeError("could not build a long enough route")
        if params.length_m > 0:  # end the drive once it is long enough
            dist = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dr.poses[:, :3, 3], axis=0), axis=1))])
            n = int(np.searchsorted(dist, params.length_m)) + 1
            dr = type(dr)(dr.poses[:n], dr.speed[:n], dr.path)
    markers = None
    if params.markers:
        lane = dr.poses[:, [0, 2], 3]
        idx = np.linspace(10, len(lane) - 1, params.markers).astype(int)
        tang = np.gradient(lane, axis=0)[idx]
        tang /= np.maximum(np.linalg.norm(tang, axis=1, keepdims=True), 1e-9)
        right = np.stack([tang[:, 1], -tang[:, 0]], axis=1)
        xz = lane[idx] + 1.2 * right
        markers = np.stack([xz[:, 0], np.full(len(idx), -2.6), xz[:, 1]], axis=1)
        scene = add_markers(scene, markers, -tang)
    # effects: each from its own random stream, so that switching one on changes nothing else
    if params.bumps_per_km > 0:
        poses, _ = fx.add_bumps(np.random.default_rng([params.seed, index, 3]), dr.poses, params.bumps_per_km,
                                params.bump_rad)
        dr = type(dr)(poses, dr.speed, dr.path)
    if params.repetitive_fraction > 0 or params.bland_fraction > 0:
        scene = fx.retexture(np.random.default_rng([params.seed, index, 5]), scene, params.repetitive_fraction,
                             params.bland_fraction)
    vehicles = []
    if params.traffic > 0:
        vehicles = make_traffic(np.random.default_rng([params.seed, index, 6]), dr.poses, dr.path, params.traffic)
    sun = None
    if (params.ego_shadow > 0 or params.glare > 0 or params.scene_shadow > 0) and ground_plane:  # (replayed drives: no sun)
        sun = fx.sun_direction(np.random.default_rng([params.seed, index, 7]), params.sun_elevation_deg)
    return World(scene, dr, roads, markers, ground_plane, ground_y, vehicles, sun, params.ego_shadow, params.glare,
                 params.scene_shadow)


def _arc_and(path: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Arc length along ``path`` [m, 2] at each point, and ``values`` there (for interpolation by arc length)."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    keep = np.concatenate([[True], np.diff(s) > 1e-9])
    return s[keep], np.asarray(values)[keep]


def render_frame(world: World, textures, cameras: dict[int, Camera], T_cam_c0: dict[int, np.ndarray], i: int,
                 exposure_s: float = 0.0):
    """Images of frame ``i`` for every camera in ``cameras`` (cams 0/1 gray HxW, 2/3 RGB HxWx3).

    ``exposure_s > 0``: motion blur over that exposure (float32 images, :func:`sim_effects.motion_blur`).
    """
    T_c0_G = np.linalg.inv(world.drive.poses[i])
    scene = world.scene_at(i)
    shadow = world.sun is not None and world.ego_shadow > 0
    glare = world.sun is not None and world.glare > 0
    scene_shadow = world.sun is not None and world.scene_shadow > 0
    if exposure_s <= 0 and not shadow and not glare and not scene_shadow:
        return {k: render(scene, textures, cam, T_cam_c0[k] @ T_c0_G, colour=k >= 2, ground_plane=world.ground_plane)
                for k, cam in cameras.items()}
    xi = fx.camera_velocity(world.drive.poses, i) if exposure_s > 0 else None
    polygon = fx.ego_shadow_polygon(world.drive.poses[i], world.sun) if shadow else None
    quads = fx.scene_shadow_quads(scene, world.sun) if scene_shadow else None  # the frame's scene: vehicles too
    out = {}
    for k, cam in cameras.items():
        T_cam_G = T_cam_c0[k] @ T_c0_G
        img, iz = render(scene, textures, cam, T_cam_G, colour=k >= 2, ground_plane=world.ground_plane,
                         return_depth=True)
        if shadow or scene_shadow:  # in the light that reaches the sensor, before the exposure integrates it
            img = fx.cast_shadows(img, [
                fx.ego_shadow_darkness(iz, cam.K, T_cam_G, polygon, world.ego_shadow) if shadow else None,
                fx.scene_shadow_darkness(iz, cam.K, T_cam_G, quads, world.scene_shadow) if scene_shadow else None])
        if glare and fx.sun_in_view(cam.K, T_cam_G, world.sun, iz):
            g = fx.glare_image(cam.K, T_cam_G, world.sun, iz.shape, world.glare)
            img = img.astype(np.float32) + (g[..., None] if img.ndim == 3 else g)
        out[k] = fx.motion_blur(img, iz, cam.K, T_cam_c0[k], xi, exposure_s) if exposure_s > 0 else img
    return out


def render_setup(params: SimParams):
    """The cameras the images are rendered with: ``(cameras, T_cam_c0, P_render, P_nominal, size)``.

    ``P_nominal``: the rectified model (before any ``calib_*`` change); ``P_render``: the true
    cameras, which differ from it only with a rig imperfection (:func:`sim_effects.rig_projections`).
    """
    P_nom, (W, H) = true_projections(params.resolution)
    cams = [0, 1, 2, 3] if params.colour else [0, 1]
    rig = params.rig_rotation != (0.0, 0.0, 0.0) or params.rig_baseline_scale != 1 or params.rig_focal_scale != 1
    P_render = fx.rig_projections(P_nom, params) if rig else P_nom
    cameras, T_cc0 = {}, {}
    for k in cams:
        if rig:
            K, T = fx.split_projection(P_render[k])
        else:
            K, T = P_nom[k][:, :3], T_cam_cam0(P_nom[k])
        cameras[k], T_cc0[k] = Camera(K, W, H), T
    return cameras, T_cc0, P_render, P_nom, (W, H)


def world_textures(params: SimParams):
    """The textures a world of ``params`` is rendered with (the hard facades' extra ones when used),
    generated once per seed and kept on disk (:mod:`dpclite.datasets.texture_cache`)."""
    return cached_textures(params.seed, extra=bool(params.repetitive_fraction or params.bland_fraction))


def iter_frames(params: SimParams, index: int, world: World | None = None, sensor: "Sensor | None" = None,
                stop: int | None = None):
    """``(i, {camera: uint8 image})`` for frames 0, 1, ... of sequence ``index``, exactly as written
    (gray HxW, colour RGB HxWx3); ``stop`` ends early (the auto-exposure needs the frames before)."""
    world = world if world is not None else build_world(params, index)
    textures = world_textures(params)
    cameras, T_cc0, _, P_true, (W, H) = render_setup(params)
    n = len(world.drive.poses) if stop is None else min(stop, len(world.drive.poses))
    noise_rng = np.random.default_rng([params.seed, index, 2])
    gains = exposure_gains(noise_rng, len(world.drive.poses), params.exposure_sigma)
    sensor = sensor if sensor is not None else Sensor(params, index, len(world.drive.poses), (H, W), P_true[0])
    for i in range(n):
        images = render_frame(world, textures, cameras, T_cc0, i, params.exposure_ms / 1000.0)
        if sensor.on:
            images = sensor.expose(images, i, gains[i], noise_rng)
        else:
            images = {k: apply_nuisances(img, noise_rng, gains[i], params.noise_sigma, params.blur_sigma)
                      for k, img in images.items()}
        yield i, images


def radiance_frame(params: SimParams, index: int, i: int, world: World | None = None) -> dict:
    """The light of frame ``i`` of sequence ``index`` before the sensor (``{camera: image}``, float32
    with any light effect on): what :func:`iter_frames` exposes, without the frames before it that
    the auto-exposure needs. For looking at one effect's light (chapter 6)."""
    world = world if world is not None else build_world(params, index)
    textures = world_textures(params)
    cameras, T_cc0 = render_setup(params)[:2]
    return render_frame(world, textures, cameras, T_cc0, i, params.exposure_ms / 1000.0)


def generate_sequence(params: SimParams, index: int, root: Path, progress: bool = False) -> dict:
    """Write sequence ``index`` (folder ``NN``) under ``root``; returns a summary for the manifest."""
    seq_id = f"{index:02d}"
    world = build_world(params, index)
    cameras, T_cc0, _, P_true, (W, H) = render_setup(params)
    cams = list(cameras)
    folder = root / "sequences" / seq_id
    for k in cams:
        (folder / f"image_{k}").mkdir(parents=True, exist_ok=True)
    n = len(world.drive.poses)
    sensor = Sensor(params, index, n, (H, W), P_true[0])
    t0 = time.perf_counter()

    def write(path: Path, img: np.ndarray) -> None:
        kitti.write_png(path, img, params.png_compression)

    # PNG encoding runs in a writer thread (OpenCV releases the GIL) while the next frame renders
    with ThreadPoolExecutor(max_workers=1) as pool:
        pending = []
        for i, images in iter_frames(params, index, world, sensor):
            for k, img in images.items():
                if k >= 2:
                    img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)  # cv2 writes BGR; Sequence reads back RGB
                pending.append(pool.submit(write, folder / f"image_{k}" / f"{i:06d}.png", img))
            if len(pending) > 64:
                for fut in pending:
                    fut.result()
                pending = []
            if progress and (i + 1) % 100 == 0:
                print(f"  sequence {seq_id}: {i + 1}/{n} frames, {(i + 1) / (time.perf_counter() - t0):.1f} frames/s",
                      file=sys.stderr)
        for fut in pending:
            fut.result()
    poses_0i = np.linalg.inv(world.drive.poses[0]) @ world.drive.poses
    kitti.write_poses(root / "poses" / f"{seq_id}.txt", poses_0i)
    kitti.write_times(folder / "times.txt", np.arange(n) / 10.0)
    P_written = written_projections(P_true, params)
    kitti.write_calib(folder / "calib.txt", {f"P{k}": P_written[k] for k in range(4)})
    steps = np.linalg.norm(np.diff(poses_0i[:, :3, 3], axis=0), axis=1)
    summary = {"n_frames": n, "length_m": float(steps.sum()), "max_speed_m_s": float(steps.max() * 10),
               "n_quads": len(world.scene), "seconds": round(time.perf_counter() - t0, 1)}
    if world.markers is not None:
        T_0G = np.linalg.inv(world.drive.poses[0])
        summary["markers_cam0"] = (world.markers @ T_0G[:3, :3].T + T_0G[:3, 3]).tolist()
    if world.vehicles:
        summary["vehicles"] = {k: sum(v.kind == k for v in world.vehicles) for k in ("leading", "oncoming", "crossing")}
    if sensor.on:
        summary["mean_gain"] = round(float(np.mean(sensor.gains)), 3) if sensor.gains else 1.0
    return summary


class Sensor:
    """Illumination, vignetting, auto-exposure, shot and read noise of one sequence (sim_effects)."""

    def __init__(self, params: SimParams, index: int, n: int, shape: tuple[int, int], P0: np.ndarray):
        p = params
        self.p = p
        self.on = bool(p.sensor_electrons > 0 or p.read_noise > 0 or p.vignetting > 0 or p.light_sigma > 0
                       or p.ae_tau_s > 0 or p.exposure_ms > 0 or p.ego_shadow > 0 or p.glare > 0
                       or p.scene_shadow > 0)  # float radiance in
        self.light = fx.illumination(np.random.default_rng([p.seed, index, 4]), n, p.light_sigma)
        self.rng = np.random.default_rng([p.seed, index, 7])
        self.vig = fx.vignette(shape, p.vignetting, (P0[0, 2], P0[1, 2])) if p.vignetting > 0 else None
        self.ae = fx.AutoExposure(p.ae_tau_s) if p.ae_tau_s > 0 else None
        self.gains: list[float] = []

    def expose(self, images: dict, i: int, extra_gain: float, noise_rng) -> dict:
        """Radiance images of frame ``i`` (any dtype) -> uint8 sensor images (same keys)."""
        p = self.p
        rad = {k: img.astype(np.float32) * np.float32(self.light[i]) for k, img in images.items()}
        if p.blur_sigma > 0:
            rad = {k: cv2.GaussianBlur(r, (0, 0), p.blur_sigma) for k, r in rad.items()}
        gain = 1.0
        if self.ae is not None:
            ref = rad[0] if self.vig is None else rad[0] * self.vig
            gain = self.ae.gain(float(ref.mean()))
        self.gains.append(gain)
        out = {}
        for k, r in rad.items():
            img = fx.sensor_image(r, self.rng, gain * extra_gain, self.vig, p.sensor_electrons, p.read_noise)
            if p.noise_sigma > 0:
                img = np.clip(np.round(img + noise_rng.normal(0, p.noise_sigma, img.shape)), 0, 255).astype(np.uint8)
            out[k] = img
        return out


# ----------------------------------------------------------------------------- dataset
def _params_from(scale: str | None, params: dict, preset: str | None = None) -> SimParams:
    base = scale_params(scale, preset)
    known = {f.name for f in fields(SimParams)}
    unknown = set(params) - known
    if unknown:
        raise TypeError(f"synthetic_dataset: unknown parameter(s) {sorted(unknown)}; known: {sorted(known)}")
    return SimParams(**{**asdict(base), **params})


def dataset_name(scale: str | None, p: SimParams, preset: str | None = None) -> str:
    """``small`` / ``full`` for a scale's defaults (``small-kitti`` for a preset's), else
    ``<scale>[-<preset>]-<hash of the parameters>``."""
    scale = scale or paths.scale()
    preset = preset or "clean"
    prefix = scale if preset == "clean" else f"{scale}-{preset}"
    if p.seed != SimParams.seed:  # another world seed ($DPCLITE_WORLD_SEED): a folder of its own
        prefix = f"{prefix}-seed{p.seed}"
    if p.to_json() == scale_params(scale, preset).to_json():
        return prefix
    digest = hashlib.sha1(json.dumps(p.to_json(), sort_keys=True).encode()).hexdigest()[:8]
    return f"{prefix}-{digest}"


def manifest_for(p: SimParams) -> dict:
    P_nominal, size = true_projections(p.resolution)
    P_written = written_projections(P_nominal, p)
    P_true = render_setup(p)[2]  # the cameras the images come from (differs with a rig imperfection)
    from dpclite.cache import fingerprint

    wanted = {"sim_version": SIM_VERSION, "params": p.to_json(),
              "image_size": list(size),
              "true_calib": {f"P{k}": P_true[k].tolist() for k in range(4)},
              "written_calib": {f"P{k}": P_written[k].tolist() for k in range(4)}}
    # a synthetic dataset is a pure function of its parameters: its key is their fingerprint
    return {**wanted, "fingerprint": fingerprint(wanted)}


def synthetic_dataset(scale: str | None = None, *, preset: str | None = None, name: str | None = None,
                      root: str | Path | None = None, force: bool = False, progress: bool = False, **params) -> Path:
    """Root of the synthetic KITTI-layout dataset for ``scale`` (default: ``$DPCLITE_SCALE``) and ``params``.

    Generated on first call under ``data/synthetic/<name>/`` (or ``root``); a later call with
    the same parameters finds the same ``manifest.json`` and does nothing. ``params`` are the
    fields of :class:`SimParams` (e.g. ``n_frames=100, noise_sigma=2.0``) and override the
    ``preset`` (``clean``, the default, or ``kitti``: :func:`scale_params`). A folder holding a
    dataset of other parameters is regenerated. Concurrent callers wait for one builder
    (a ``<root>.lock`` file holding its pid; a lock left by a dead process is broken).
    """
    p = _params_from(scale, params, preset)
    if root is None:
        root = paths.data_dir() / "synthetic" / (name or dataset_name(scale, p, preset))
    root = Path(root)
    wanted = manifest_for(p)
    manifest_path = root / "manifest.json"

    def cached() -> bool:
        try:
            found = json.loads(manifest_path.read_text())
        except (OSError, json.JSONDecodeError):
            return False
        return all(found.get(k) == v for k, v in wanted.items())

    if cached() and not force:
        return root
    with _build_lock(root):  # another process may be building the same dataset right now
        if cached() and not force:
            return root
        return _build(root, p, wanted, progress)


@contextmanager
def _build_lock(root: Path, timeout_s: float = 3600.0):
    """An exclusive lock file beside ``root`` (``<root>.lock`` holding the builder's pid); stale locks are broken."""
    lock = root.parent / f"{root.name}.lock"
    lock.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    while True:
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            os.write(fd, str(os.getpid()).encode())
            os.close(fd)
            break
        except FileExistsError:
            try:
                pid = int(lock.read_text().strip() or 0)
                os.kill(pid, 0)  # raises when the builder is gone
            except (ValueError, ProcessLookupError, FileNotFoundError):
                lock.unlink(missing_ok=True)  # stale
                continue
            except PermissionError:
                pass
            if time.monotonic() - t0 > timeout_s:
                raise TimeoutError(f"{lock}: another process (pid {pid}) has been building {root} for too long")
            time.sleep(1.0)
    try:
        yield
    finally:
        lock.unlink(missing_ok=True)


def _generate_in_subprocess(p: SimParams, index: int, root: Path, progress: bool) -> dict:
    """:func:`generate_sequence` in a fresh Python process (:mod:`dpclite.parallel`); its summary."""
    job = json.dumps({"params": asdict(p), "index": index, "root": str(root), "progress": progress})
    code = "import sys; from dpclite.datasets.sim import _subprocess_main; _subprocess_main(sys.stdin.read())"
    out = parallel.python_process(code, stdin=job, what=f"{root}: rendering sequence {index:02d}")
    return json.loads(out.strip().splitlines()[-1])


def _subprocess_main(job: str) -> None:
    job = json.loads(job)
    summary = generate_sequence(SimParams(**job["params"]), job["index"], Path(job["root"]), job["progress"])
    print(json.dumps(summary))


def _build(root: Path, p: SimParams, wanted: dict, progress: bool) -> Path:
    manifest_path = root / "manifest.json"
    ours = root / ".dpclite-synthetic"  # written before the first image: a half-built dataset is ours too
    if not paths.may_build_in(root, ours.name):
        raise FileExistsError(f"{root}: exists, is not empty and is not a synthetic dataset "
                              "(no manifest.json); not touching it")
    for sub in ("sequences", "poses"):
        shutil.rmtree(root / sub, ignore_errors=True)
    manifest_path.unlink(missing_ok=True)
    root.mkdir(parents=True, exist_ok=True)
    ours.write_text("made by dpclite.sim; safe to delete with the dataset\n")
    t0 = time.perf_counter()
    sequences = {}
    n_workers = paths.workers(p.n_sequences)
    if n_workers == 1:
        for index in range(p.n_sequences):
            sequences[f"{index:02d}"] = generate_sequence(p, index, root, progress)
            if progress:
                print(f"sequence {index:02d}: {sequences[f'{index:02d}']}", file=sys.stderr)
    else:  # sequences are independent (own seeds): one process per core, the same bytes as one process
        done = parallel.side_by_side(lambda index: _generate_in_subprocess(p, index, root, progress),
                                     range(p.n_sequences), n_workers)
        for index, summary in enumerate(done):
            sequences[f"{index:02d}"] = summary
            if progress:
                print(f"sequence {index:02d}: {summary}", file=sys.stderr)
    manifest = {**wanted, "sequences": sequences, "build_seconds": round(time.perf_counter() - t0, 1)}
    manifest_path.write_text(json.dumps(manifest, indent=1))  # written last: a half-built dataset is rebuilt
    return root


def load_manifest(root: str | Path) -> dict:
    """The ``manifest.json`` of a synthetic dataset root."""
    path = Path(root) / "manifest.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing (not a dataset made by dpclite.sim)")
    return json.loads(path.read_text())


# ----------------------------------------------------------------------------- one dataset per effect
#: Effect groups (one dataset each in :func:`effect_datasets`) and the fields each switches on.
EFFECT_GROUPS = {
    "rig": ("rig_rotation", "rig_baseline_scale", "rig_focal_scale"),
    "motion_blur": ("exposure_ms",),
    "sensor": ("sensor_electrons", "read_noise", "vignetting"),
    "exposure": ("light_sigma", "ae_tau_s"),
    "traffic": ("traffic",),
    "bumps": ("bumps_per_km", "bump_rad"),
    "texture": ("repetitive_fraction", "bland_fraction"),
    "sun": ("ego_shadow", "sun_elevation_deg", "glare"),
}


def effect_params(effect: str, scale: str | None = None, preset: str = "kitti") -> dict:
    """Keyword arguments of :func:`synthetic_dataset` for ``effect``: the preset's dataset size, only
    that effect group at the preset's values (``clean``: none, ``kitti``: all)."""
    kitti_p = scale_params(scale, preset).to_json()
    clean = scale_params(scale, "clean")
    size = {k: kitti_p.get(k, getattr(clean, k)) for k in ("n_sequences", "n_frames", "colour", "length_m")}
    if effect == preset:
        return {"preset": preset}
    if effect == "clean":
        return {"preset": "clean", **size}
    if effect not in EFFECT_GROUPS:
        raise ValueError(f"effect must be one of {['clean', *EFFECT_GROUPS, preset]}, got {effect!r}")
    on = {k: getattr(scale_params(scale, preset), k) for k in EFFECT_GROUPS[effect]}
    return {"preset": "clean", **size, **on}


def effect_datasets(effects=None, scale: str | None = None, preset: str = "kitti", progress: bool = False,
                    **overrides) -> dict[str, Path]:
    """One dataset per effect (the ablation): ``{"clean": root, "rig": root, ..., "kitti": root}``.

    Each has the ``preset``'s size and seed and only that effect group switched on at the
    preset's values (:data:`EFFECT_GROUPS`); ``clean`` has none and ``kitti`` all of them.
    ``overrides`` (e.g. ``n_sequences=2``) apply to every dataset. Cached like any dataset.
    """
    effects = list(effects) if effects is not None else ["clean", *EFFECT_GROUPS, preset]
    out = {}
    for e in effects:
        kw = effect_params(e, scale, preset)
        out[e] = synthetic_dataset(scale, progress=progress, **{**kw, **overrides})
    return out


# ----------------------------------------------------------------------------- CLI
EFFECT_FLAGS = {  # field: (flag, type, nargs, help)
    "rig_rotation": ("--rig-rotation", float, 3, "true right cameras rotated by these angles (rad, about x y z): vertical disparity (x), a disparity offset (y), tilted rows (z: a steady roll of the S-VO)"),
    "rig_baseline_scale": ("--rig-baseline-scale", float, None, "true baselines = this x the calib.txt ones"),
    "rig_focal_scale": ("--rig-focal-scale", float, None, "true focal lengths = this x the calib.txt ones"),
    "exposure_ms": ("--exposure-ms", float, None, "motion blur: exposure time (ms)"),
    "sensor_electrons": ("--sensor-electrons", float, None, "shot noise: electrons per gray level (0 = none)"),
    "read_noise": ("--read-noise", float, None, "read noise std (gray levels)"),
    "vignetting": ("--vignetting", float, None, "fraction of light lost in the image corners"),
    "light_sigma": ("--light", float, None, "log-std of the drifting illumination"),
    "ae_tau_s": ("--ae-tau", float, None, "auto-exposure time constant (s); 0 = none"),
    "traffic": ("--traffic", float, None, "moving traffic density (1: a leading vehicle a third of the time, an oncoming one every ~8 s)"),
    "bumps_per_km": ("--bumps", float, None, "road bumps per km (pitch oscillations, in the poses)"),
    "bump_rad": ("--bump-rad", float, None, "bump pitch amplitude (rad)"),
    "repetitive_fraction": ("--repetitive", float, None, "fraction of facades with an exactly repeating pattern"),
    "bland_fraction": ("--bland", float, None, "fraction of almost textureless facades"),
    "ego_shadow": ("--ego-shadow", float, None, "light taken away in the car's own shadow (0 = no sun)"),
    "sun_elevation_deg": ("--sun-elevation", float, None, "the sun's elevation (deg), azimuth random per sequence"),
    "glare": ("--glare", float, None, "lens glare round the sun when in view (gray levels at the sun)"),
    "scene_shadow": ("--scene-shadow", float, None, "light taken away in the shadows of buildings, trees and "
                     "vehicles on the ground (0 = none; in no preset)"),
}
CLI_FLAGS = {  # SimParams field -> command-line flag, to name the flag in error messages
    "n_sequences": "--sequences",
    "n_frames": "--frames",
    "length_m": "--length",
    "noise_sigma": "--noise",
    "blur_sigma": "--blur",
    "exposure_sigma": "--exposure",
    "calib_baseline_scale": "--calib-baseline-scale",
    "calib_focal_scale": "--calib-focal-scale",
    "calib_principal_offset": "--calib-principal-offset",
    "replay": "--replay",
    "seed": "--seed",
    "resolution": "--resolution",
    **{name: spec[0] for name, spec in EFFECT_FLAGS.items()},
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    d = SimParams()
    parser.add_argument("--scale", choices=paths.SCALES, default=None, help="budget (default: $DPCLITE_SCALE or small)")
    parser.add_argument("--preset", choices=sorted(fx.PRESETS), default=None,
                        help="clean (default: no physical effects) or kitti (a mix under which the S-VO errs like on KITTI)")
    parser.add_argument("--name", default=None, help="dataset folder name under data/synthetic/ (default: from the parameters)")
    parser.add_argument("--out", default=None, help="write the dataset here instead of data/synthetic/<name>")
    parser.add_argument("--seed", type=int, default=None, help=f"world seed (default {d.seed})")
    parser.add_argument("--sequences", type=int, default=None, dest="n_sequences", help="number of sequences")
    parser.add_argument("--frames", type=int, default=None, dest="n_frames", help="frames per sequence (10 Hz)")
    parser.add_argument("--length", type=float, default=None, dest="length_m",
                        help="end each drive once it is this long (m), within --frames")
    parser.add_argument("--resolution", choices=sorted(RESOLUTIONS), default=None, help="image resolution (default half)")
    parser.add_argument("--no-colour", dest="colour", action="store_const", const=False, default=None,
                        help="skip the colour cameras 2/3 (faster)")
    parser.add_argument("--noise", type=float, default=None, dest="noise_sigma", help="sensor noise std (gray levels)")
    parser.add_argument("--blur", type=float, default=None, dest="blur_sigma", help="Gaussian blur std (px)")
    parser.add_argument("--exposure", type=float, default=None, dest="exposure_sigma", help="log exposure-gain std")
    parser.add_argument("--calib-baseline-scale", type=float, default=None, dest="calib_baseline_scale",
                        help="calib.txt baselines = this x the true ones")
    parser.add_argument("--calib-focal-scale", type=float, default=None, dest="calib_focal_scale",
                        help="calib.txt focal lengths = this x the true ones")
    parser.add_argument("--calib-principal-offset", type=float, nargs=2, default=None, dest="calib_principal_offset",
                        metavar=("DU", "DV"), help="calib.txt principal point shift (px)")
    parser.add_argument("--replay", nargs="+", default=None, metavar="POSES.txt",
                        help="replay these KITTI pose files (one sequence each) instead of random drives")
    for field_name, (flag, typ, nargs, text) in EFFECT_FLAGS.items():
        parser.add_argument(flag, type=typ, nargs=nargs, default=None, dest=field_name, help=text)
    parser.add_argument("--force", action="store_true", help="regenerate even when the cache matches")


def main(args: argparse.Namespace) -> int:
    keys = ("seed", "n_sequences", "n_frames", "length_m", "resolution", "colour", "noise_sigma", "blur_sigma",
            "exposure_sigma", "calib_baseline_scale", "calib_focal_scale", "calib_principal_offset", "replay")
    keys = keys + tuple(EFFECT_FLAGS)
    params = {k: getattr(args, k, None) for k in keys if getattr(args, k, None) is not None}
    for k in ("replay", "rig_rotation"):
        if k in params:
            params[k] = tuple(params[k])
    t0 = time.perf_counter()
    try:
        root = synthetic_dataset(args.scale, preset=getattr(args, "preset", None), name=args.name, root=args.out,
                                 force=args.force, progress=True, **params)
    except ValueError as err:  # name the command-line flags, not the SimParams fields
        message = str(err)
        for field_name, flag in CLI_FLAGS.items():
            message = message.replace(field_name, flag)
        raise ValueError(message) from None
    manifest = load_manifest(root)
    for seq, info in manifest["sequences"].items():
        print(f"{seq}: {info['n_frames']} frames, {info['length_m']:.0f} m")
    print(f"{root}  ({time.perf_counter() - t0:.1f} s)")
    return 0
