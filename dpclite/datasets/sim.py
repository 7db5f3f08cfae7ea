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

Command line: ``python -m dpclite simulate [--scale small|full] [--name NAME] ...``.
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

from dpclite import paths
from dpclite.datasets import kitti
from dpclite.datasets.sim_render import Camera, Scene, make_textures, render
from dpclite.datasets.sim_world import (CAMERA_HEIGHT, add_markers, drive, populate, random_route, replay, resample_path,
                               road_grid, route_path, terrain)

#: Bump when the generator changes what it writes (invalidates cached datasets).
SIM_VERSION = 1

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
    png_compression: int = 1

    def __post_init__(self):
        if self.resolution not in RESOLUTIONS:
            raise ValueError(f"resolution must be one of {sorted(RESOLUTIONS)}, got {self.resolution!r}")
        if self.n_sequences < 1 or self.n_frames < 2:
            raise ValueError(f"need n_sequences >= 1 and n_frames >= 2, got {self.n_sequences}, {self.n_frames}")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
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

    def to_json(self) -> dict:
        d = asdict(self)
        d["calib_principal_offset"] = list(self.calib_principal_offset)
        d["replay"] = list(self.replay)
        return d


def scale_params(scale: str | None = None) -> SimParams:
    """Default parameters for the budget knob: ``small`` (CI: 3 x 200 frames) or ``full`` (6 x 2500 frames)."""
    scale = scale or paths.scale()
    if scale not in paths.SCALES:
        raise ValueError(f"scale must be one of {paths.SCALES}, got {scale!r}")
    if scale == "small":
        return SimParams()
    return SimParams(n_sequences=6, n_frames=2500)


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
    return World(scene, dr, roads, markers, ground_plane, ground_y)


def _arc_and(path: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Arc length along ``path`` [m, 2] at each point, and ``values`` there (for interpolation by arc length)."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    keep = np.concatenate([[True], np.diff(s) > 1e-9])
    return s[keep], np.asarray(values)[keep]


def render_frame(world: World, textures, cameras: dict[int, Camera], T_cam_c0: dict[int, np.ndarray], i: int):
    """Images of frame ``i`` for every camera in ``cameras`` (cams 0/1 gray HxW, 2/3 RGB HxWx3)."""
    T_c0_G = np.linalg.inv(world.drive.poses[i])
    return {k: render(world.scene, textures, cam, T_cam_c0[k] @ T_c0_G, colour=k >= 2, ground_plane=world.ground_plane)
            for k, cam in cameras.items()}


def generate_sequence(params: SimParams, index: int, root: Path, progress: bool = False) -> dict:
    """Write sequence ``index`` (folder ``NN``) under ``root``; returns a summary for the manifest."""
    seq_id = f"{index:02d}"
    world = build_world(params, index)
    textures = make_textures(params.seed)
    P_true, (W, H) = true_projections(params.resolution)
    cams = [0, 1, 2, 3] if params.colour else [0, 1]
    cameras = {k: Camera(P_true[k][:, :3], W, H) for k in cams}
    T_cc0 = {k: T_cam_cam0(P_true[k]) for k in cams}
    folder = root / "sequences" / seq_id
    for k in cams:
        (folder / f"image_{k}").mkdir(parents=True, exist_ok=True)
    n = len(world.drive.poses)
    noise_rng = np.random.default_rng([params.seed, index, 2])
    gains = exposure_gains(noise_rng, n, params.exposure_sigma)
    flags = [cv2.IMWRITE_PNG_COMPRESSION, int(params.png_compression)]
    t0 = time.perf_counter()

    def write(path: Path, img: np.ndarray) -> None:
        if not cv2.imwrite(str(path), img, flags):
            raise OSError(f"{path}: could not write image")

    # PNG encoding runs in a writer thread (OpenCV releases the GIL) while the next frame renders
    with ThreadPoolExecutor(max_workers=1) as pool:
        pending = []
        for i in range(n):
            images = render_frame(world, textures, cameras, T_cc0, i)
            for k, img in images.items():
                img = apply_nuisances(img, noise_rng, gains[i], params.noise_sigma, params.blur_sigma)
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
    return summary


# ----------------------------------------------------------------------------- dataset
def _params_from(scale: str | None, params: dict) -> SimParams:
    base = scale_params(scale)
    known = {f.name for f in fields(SimParams)}
    unknown = set(params) - known
    if unknown:
        raise TypeError(f"synthetic_dataset: unknown parameter(s) {sorted(unknown)}; known: {sorted(known)}")
    return SimParams(**{**asdict(base), **params})


def dataset_name(scale: str | None, p: SimParams) -> str:
    """``small`` / ``full`` for a scale's defaults, else ``<scale>-<hash of the parameters>``."""
    scale = scale or paths.scale()
    if p.to_json() == scale_params(scale).to_json():
        return scale
    digest = hashlib.sha1(json.dumps(p.to_json(), sort_keys=True).encode()).hexdigest()[:8]
    return f"{scale}-{digest}"


def manifest_for(p: SimParams) -> dict:
    P_true, size = true_projections(p.resolution)
    P_written = written_projections(P_true, p)
    from dpclite.cache import fingerprint

    wanted = {"sim_version": SIM_VERSION, "params": p.to_json(),
              "image_size": list(size),
              "true_calib": {f"P{k}": P_true[k].tolist() for k in range(4)},
              "written_calib": {f"P{k}": P_written[k].tolist() for k in range(4)}}
    # a synthetic dataset is a pure function of its parameters: its key is their fingerprint
    return {**wanted, "fingerprint": fingerprint(wanted)}


def synthetic_dataset(scale: str | None = None, *, name: str | None = None, root: str | Path | None = None,
                      force: bool = False, progress: bool = False, **params) -> Path:
    """Root of the synthetic KITTI-layout dataset for ``scale`` (default: ``$DPCLITE_SCALE``) and ``params``.

    Generated on first call under ``data/synthetic/<name>/`` (or ``root``); a later call with
    the same parameters finds the same ``manifest.json`` and does nothing. ``params`` are the
    fields of :class:`SimParams` (e.g. ``n_frames=100, noise_sigma=2.0``). A folder holding a
    dataset of other parameters is regenerated. Concurrent callers wait for one builder
    (a ``<root>.lock`` file holding its pid; a lock left by a dead process is broken).
    """
    p = _params_from(scale, params)
    if root is None:
        root = paths.data_dir() / "synthetic" / (name or dataset_name(scale, p))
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


def _build(root: Path, p: SimParams, wanted: dict, progress: bool) -> Path:
    manifest_path = root / "manifest.json"
    ours = root / ".dpclite-synthetic"  # written before the first image: a half-built dataset is ours too
    if root.is_dir() and any(root.iterdir()):
        if not (manifest_path.is_file() or ours.is_file()):
            raise FileExistsError(f"{root}: exists, is not empty and is not a synthetic dataset "
                                  "(no manifest.json); not touching it")
        for sub in ("sequences", "poses"):
            shutil.rmtree(root / sub, ignore_errors=True)
        manifest_path.unlink(missing_ok=True)
    root.mkdir(parents=True, exist_ok=True)
    ours.write_text("made by dpclite.sim; safe to delete with the dataset\n")
    t0 = time.perf_counter()
    sequences = {}
    for index in range(p.n_sequences):
        sequences[f"{index:02d}"] = generate_sequence(p, index, root, progress)
        if progress:
            print(f"sequence {index:02d}: {sequences[f'{index:02d}']}", file=sys.stderr)
    manifest = {**wanted, "sequences": sequences, "build_seconds": round(time.perf_counter() - t0, 1)}
    manifest_path.write_text(json.dumps(manifest, indent=1))  # written last: a half-built dataset is rebuilt
    return root


def load_manifest(root: str | Path) -> dict:
    """The ``manifest.json`` of a synthetic dataset root."""
    path = Path(root) / "manifest.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing (not a dataset made by dpclite.sim)")
    return json.loads(path.read_text())


# ----------------------------------------------------------------------------- CLI
CLI_FLAGS = {"n_sequences": "--sequences", "n_frames": "--frames", "noise_sigma": "--noise", "blur_sigma": "--blur",
             "exposure_sigma": "--exposure", "calib_baseline_scale": "--calib-baseline-scale",
             "calib_focal_scale": "--calib-focal-scale", "calib_principal_offset": "--calib-principal-offset",
             "replay": "--replay", "seed": "--seed", "resolution": "--resolution"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    d = SimParams()
    parser.add_argument("--scale", choices=paths.SCALES, default=None, help="budget (default: $DPCLITE_SCALE or small)")
    parser.add_argument("--name", default=None, help="dataset folder name under data/synthetic/ (default: from the parameters)")
    parser.add_argument("--out", default=None, help="write the dataset here instead of data/synthetic/<name>")
    parser.add_argument("--seed", type=int, default=None, help=f"world seed (default {d.seed})")
    parser.add_argument("--sequences", type=int, default=None, dest="n_sequences", help="number of sequences")
    parser.add_argument("--frames", type=int, default=None, dest="n_frames", help="frames per sequence (10 Hz)")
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
    parser.add_argument("--force", action="store_true", help="regenerate even when the cache matches")


def main(args: argparse.Namespace) -> int:
    keys = ("seed", "n_sequences", "n_frames", "resolution", "colour", "noise_sigma", "blur_sigma",
            "exposure_sigma", "calib_baseline_scale", "calib_focal_scale", "calib_principal_offset", "replay")
    params = {k: getattr(args, k) for k in keys if getattr(args, k) is not None}
    if "replay" in params:
        params["replay"] = tuple(params["replay"])
    t0 = time.perf_counter()
    try:
        root = synthetic_dataset(args.scale, name=args.name, root=args.out, force=args.force, progress=True, **params)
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
