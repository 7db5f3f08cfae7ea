"""Physical effects of a real camera rig and a real drive, rendered into the synthetic images.

Each effect is a field of :class:`dpclite.sim.SimParams` that is off (its neutral value) in
the ``clean`` preset; ``kitti`` switches a mix on (:data:`PRESETS`). Everything happens in
what the cameras see or in the ground-truth motion itself (so the poses stay exact), never in
the estimator or in a corrupted estimate:

- **rig imperfection** (:func:`rig_projections`): the true cameras differ slightly from the
  rectified model written to ``calib.txt`` (right cameras rotated by ``rig_rotation``, true
  baselines ``rig_baseline_scale`` and focal lengths ``rig_focal_scale`` times the nominal
  ones): a vertical disparity of about ``f * rig_rotation[0]`` px, a disparity offset of about
  ``f * rig_rotation[1]`` px, right rows tilted by ``rig_rotation[2]`` (which the four-number S-VO
  turns into a steady roll, :mod:`dpclite.odometry.rig_bias`), depths and rotations scaled. The
  opposite of the ``calib_*`` options, which write a wrong file.
- **motion blur** (:func:`motion_blur`): the image integrated over ``exposure_ms`` while the
  camera moves; each pixel is averaged along its own flow (from the rendered inverse depth and
  the camera's velocity at that frame), symmetric about the frame time, so a blurred point's
  centroid stays where the ground truth projects it.
- **sensor** (:func:`sensor_image`): vignetting, shot noise (variance ``I / sensor_electrons``)
  plus read noise, and an **auto-exposure** (:func:`auto_exposure_gains`) that follows the
  scene's brightness (which changes with the view and with a drifting illumination,
  :func:`illumination`) with a first-order lag of time constant ``ae_tau_s``.
- **traffic** (:mod:`dpclite.sim_traffic`): vehicles that move on their own.
- **car dynamics** (:func:`add_bumps`): fast pitch oscillations on road bumps, in the poses.
- **hard texture** (:func:`retexture`): repetitive and almost textureless facades.
- **sun and the car's own shadow** (:func:`ego_shadow_polygon`, :func:`ego_shadow_darkness`, :func:`cast_shadows`): a
  low sun (``sun_elevation_deg``, a random azimuth per sequence) casts the car's shadow on the
  road; it moves with the car, so its edge is a feature that does not move with the scene, and
  it swings round in turns. ``ego_shadow`` is the fraction of the light it takes away. When the
  sun is in view (:func:`sun_in_view`: in the frame, on the sky), **glare** (:func:`glare_image`):
  light scattered in the lens round the sun's image, ``glare`` gray levels at the sun and falling
  off with the angle from it, which washes out the corners near it.
- **the scene's shadows** (:func:`scene_shadow_quads`, :func:`scene_shadow_darkness`): the same
  sun throws the shadows of the buildings, trees, poles and vehicles on the ground; each quad's
  shadow is its corners projected along the sunlight onto y = 0 (a parallelogram), so a ground
  point is dark exactly where the ray from it towards the sun hits a quad. ``scene_shadow`` is
  the fraction of the light they take away. The shadows of parked cars and buildings stay put in
  the world (their edges are features like any other), the moving vehicles' move with them. Only
  the ground is darkened: walls and vehicles keep their own shading. Off in both presets (the
  ``kitti`` mix was measured without it); ``--scene-shadow`` turns it on.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import cv2

from dpclite.datasets.sim_render import FAR, _clip_near, ground_inverse_depth
from dpclite.geometry.lie import se3_exp, se3_log, so3_exp

# ----------------------------------------------------------------------------- presets
#: Effect fields of SimParams and their neutral (clean) values.
CLEAN = {
    "rig_rotation": (0.0, 0.0, 0.0),
    "rig_baseline_scale": 1.0,
    "rig_focal_scale": 1.0,
    "exposure_ms": 0.0,
    "sensor_electrons": 0.0,
    "read_noise": 0.0,
    "vignetting": 0.0,
    "light_sigma": 0.0,
    "ae_tau_s": 0.0,
    "traffic": 0.0,
    "bumps_per_km": 0.0,
    "bump_rad": 0.004,
    "repetitive_fraction": 0.0,
    "bland_fraction": 0.0,
    "ego_shadow": 0.0,
    "sun_elevation_deg": 15.0,
    "glare": 0.0,
    "scene_shadow": 0.0,
}

#: Effects that exist but are in no preset's mix (added after the ``kitti`` mix was measured).
NOT_IN_MIX = ("scene_shadow",)

#: Effect fields that matter only when one of the listed fields is on (a manifest records them only then).
ONLY_WITH = {"bump_rad": ("bumps_per_km",), "sun_elevation_deg": ("ego_shadow", "glare", "scene_shadow")}

#: Presets: each maps effect fields to values. ``kitti``'s mix makes the course's S-VO (gray pair)
#: err like stereo VO on real KITTI, in size (1.5-3.5 % and 6-15 millideg/m mean segment errors)
#: and in kind: mostly a steady bias that other drives share, rarely a gross failure
#: (``python -m dpclite decompose``, chapter 6). The bias is the rig's: its right camera is rotated
#: by -0.5 mrad in its own image plane, so the four-number S-VO rolls by about +0.2 mrad every frame
#: (``e_z`` about -0.2 mrad, as libviso2's -0.24 on KITTI; :mod:`dpclite.odometry.rig_bias`), plus a
#: 0.4 mrad toe-in and a 0.1 mrad tilt. The rig was chosen on seed 2018 and checked on seeds 3 and 11;
#: the other effects are as they were tuned earlier (seed 100 and seed 2018's sequences 00-02).
PRESETS = {
    "clean": {},
    "kitti": {
        "rig_rotation": (0.0001, 0.0004, -0.0005),
        "rig_baseline_scale": 1.006,
        "rig_focal_scale": 1.004,
        "exposure_ms": 8.0,
        "sensor_electrons": 30.0,
        "read_noise": 1.5,
        "vignetting": 0.3,
        "light_sigma": 0.15,
        "ae_tau_s": 0.4,
        "traffic": 0.6,
        "bumps_per_km": 20.0,
        "bump_rad": 0.004,
        "repetitive_fraction": 0.25,
        "bland_fraction": 0.2,
        "ego_shadow": 0.5,
        "sun_elevation_deg": 10.0,
        "glare": 80.0,
    },
}
#: What the kitti preset changes in the dataset's size (the small scale; full keeps KITTI lengths).
#: Small: six sequences that end at 850 m (about 1000-1300 frames); full: KITTI-like lengths.
PRESET_SCALE = {"kitti": {"small": {"n_sequences": 6, "n_frames": 1800, "length_m": 850.0, "colour": False},
                          "full": {"n_sequences": 6, "n_frames": 2500, "colour": False}}}


def effects_on(params) -> list[str]:
    """Names of the effect fields of ``params`` that differ from the clean values."""
    return [k for k, v in CLEAN.items() if _as_cmp(getattr(params, k)) != _as_cmp(v)]


def _as_cmp(v):
    return tuple(float(x) for x in v) if isinstance(v, (tuple, list)) else float(v)


# ----------------------------------------------------------------------------- rig
def rig_projections(P_nominal: dict[int, np.ndarray], params) -> dict[int, np.ndarray]:
    """The true cameras (3x4, camera-0 coordinates) when the rig is imperfect.

    Left cameras keep their place; right cameras (1, 3) sit ``rig_baseline_scale`` times as
    far from their left camera and are rotated by ``so3_exp(rig_rotation)`` about their own
    centre; every focal length is ``rig_focal_scale`` times the nominal one. A rotation ``a``
    about x shifts the right image by about ``f tan(a)`` rows: a vertical disparity.
    """
    R_err = so3_exp(np.asarray(params.rig_rotation, float))
    out = {}
    for left, right in ((0, 1), (2, 3)):
        if left not in P_nominal:
            continue
        K = P_nominal[left][:, :3].copy()
        K[0, 0] *= params.rig_focal_scale
        K[1, 1] *= params.rig_focal_scale
        t_left = np.linalg.solve(P_nominal[left][:, :3], P_nominal[left][:, 3])
        t_right = np.linalg.solve(P_nominal[right][:, :3], P_nominal[right][:, 3])
        t_right = t_left + params.rig_baseline_scale * (t_right - t_left)
        out[left] = K @ np.column_stack([np.eye(3), t_left])
        out[right] = K @ R_err @ np.column_stack([np.eye(3), t_right])
    return out


def split_projection(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``P = K [R | t]`` with K upper triangular (positive diagonal): returns (K, T_cam_c0 4x4)."""
    M = P[:, :3]
    # RQ decomposition via QR of the flipped transpose
    flip = np.eye(3)[::-1]
    Q, U = np.linalg.qr((flip @ M).T)
    K = flip @ U.T @ flip
    R = flip @ Q.T
    S = np.diag(np.sign(np.diag(K)))
    K, R = K @ S, S @ R
    if np.linalg.det(R) < 0:  # pragma: no cover - P of a real camera has det(M) > 0
        R = -R
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.linalg.solve(K, P[:, 3])
    return K / K[2, 2], T


# ----------------------------------------------------------------------------- motion blur
def camera_velocity(poses: np.ndarray, i: int, dt: float = 0.1) -> np.ndarray:
    """Camera-0 twist at frame ``i`` (se(3), per second, in frame i): central difference of the poses.

    ``X_{i+s} = exp(-s xi^) X_i`` moves a point of frame i's camera coordinates to time i + s.
    """
    n = len(poses)
    fwd = se3_log(np.linalg.inv(poses[i]) @ poses[min(i + 1, n - 1)]) / dt if i + 1 < n else None
    bwd = -se3_log(np.linalg.inv(poses[i]) @ poses[max(i - 1, 0)]) / dt if i > 0 else None
    if fwd is None and bwd is None:
        return np.zeros(6)
    if fwd is None:
        return bwd
    if bwd is None:
        return fwd
    return 0.5 * (fwd + bwd)


@lru_cache(maxsize=4)
def _pixel_grid(H: int, W: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates u, v (float32 [H, W]; shared, read-only)."""
    u, v = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    u.flags.writeable = v.flags.writeable = False
    return u, v


def _float32s(a: np.ndarray) -> list:
    """The entries of ``a`` (row-major) as float32 scalars."""
    return [np.float32(x) for x in np.ravel(a)]


def blur_flow(inv_depth: np.ndarray, K: np.ndarray, T_move: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel flow (du, dv) of every pixel whose point moves by ``T_move`` (camera coordinates).

    Homogeneous back-projection ``[K^-1 (u, v, 1), 1/z]`` handles the sky (1/z = 0: rotation only).
    Computed in float32 (the scalars too, so that no step widens to float64).
    """
    H, W = inv_depth.shape
    u, v = _pixel_grid(H, W)
    ki, k = _float32s(np.linalg.inv(K)), _float32s(K)
    R, t = _float32s(T_move[:3, :3]), _float32s(T_move[:3, 3])
    x = ki[0] * u + ki[1] * v + ki[2]
    y = ki[4] * v + ki[5]
    X = R[0] * x + R[1] * y + R[2] + t[0] * inv_depth
    Y = R[3] * x + R[4] * y + R[5] + t[1] * inv_depth
    Z = R[6] * x + R[7] * y + R[8] + t[2] * inv_depth
    iZ = 1 / np.maximum(Z, np.float32(1e-3))
    X *= iZ
    Y *= iZ
    du = k[0] * X + k[1] * Y + k[2] - u
    dv = k[4] * Y + k[5] - v
    return du.astype(np.float32, copy=False), dv.astype(np.float32, copy=False)


@lru_cache(maxsize=8)
def _half_exposure_motion(xi: tuple[float, ...], exposure_s: float) -> np.ndarray:
    """Camera 0 at t -> camera 0 at t + exposure / 2 (once per frame for all its cameras)."""
    return se3_exp(-0.5 * exposure_s * np.asarray(xi, float))


def motion_blur(img: np.ndarray, inv_depth: np.ndarray, K: np.ndarray, T_cam_c0: np.ndarray, xi: np.ndarray,
                exposure_s: float, max_samples: int = 9) -> np.ndarray:
    """Average ``img`` along each pixel's flow over the exposure ``[-exposure_s / 2, exposure_s / 2]``.

    ``xi``: the camera-0 twist (per second, :func:`camera_velocity`); ``T_cam_c0`` moves it into
    this camera. The flow at the exposure's end is computed exactly from the rendered inverse
    depth and scaled linearly over the samples (symmetric, so centroids stay put); the number of
    samples grows with the longest flow (one per pixel of smear, at most ``max_samples``).
    Returns float32. The flow is the camera's: vehicles' own motion is not smeared.
    """
    if exposure_s <= 0:
        return img.astype(np.float32)
    half = _half_exposure_motion(tuple(float(x) for x in np.ravel(xi)), float(exposure_s))
    T = T_cam_c0 @ half @ np.linalg.inv(T_cam_c0)
    du, dv = blur_flow(inv_depth, K, T)
    longest = float(cv2.magnitude(du, dv).max()) * 2.0
    n = int(min(max(np.ceil(longest) + 1, 1), max_samples))
    src = img.astype(np.float32)
    if n <= 1:
        return src
    acc = np.zeros_like(src)
    # the point seen at pixel p at time t + s sits at p + flow_s(p) at t: sample there (gather;
    # the maps are displacements from p)
    for a in np.linspace(-1.0, 1.0, n, dtype=np.float32):
        acc += cv2.remap(src, du * -a, dv * -a, cv2.INTER_LINEAR | cv2.WARP_RELATIVE_MAP,
                         borderMode=cv2.BORDER_REPLICATE)
    return acc / n


# ----------------------------------------------------------------------------- sensor
def vignette(shape: tuple[int, int], strength: float, centre: tuple[float, float] | None = None) -> np.ndarray:
    """Relative illumination ``1 - strength * rho^2`` (rho = 1 at the image corners), float32 [H, W]."""
    H, W = shape
    cu, cv_ = centre if centre is not None else ((W - 1) / 2, (H - 1) / 2)
    u, v = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    r2 = (u - cu) ** 2 + (v - cv_) ** 2
    corner = max((cu ** 2 + cv_ ** 2), ((W - 1 - cu) ** 2 + (H - 1 - cv_) ** 2), (cu ** 2 + (H - 1 - cv_) ** 2),
                 ((W - 1 - cu) ** 2 + cv_ ** 2))
    return (1.0 - strength * r2 / corner).astype(np.float32)


def illumination(rng: np.random.Generator, n: int, sigma: float, corr_s: float = 3.0, dt: float = 0.1) -> np.ndarray:
    """Scene illumination per frame: ``exp`` of an AR(1) process (log-std ``sigma``, correlation ``corr_s``)."""
    if sigma == 0:
        return np.ones(n)
    a = np.exp(-dt / corr_s)
    x = np.zeros(n)
    x[0] = rng.normal(0, sigma)
    e = rng.normal(0, sigma * np.sqrt(1 - a * a), n)
    for k in range(1, n):
        x[k] = a * x[k - 1] + e[k]
    return np.exp(x)


def auto_exposure_gains(brightness: np.ndarray, tau_s: float, target: float = 110.0, dt: float = 0.1,
                        max_gain: float = 4.0) -> np.ndarray:
    """Gains of an auto-exposure that lags behind the scene ``brightness`` (mean gray level at gain 1).

    The log gain relaxes towards ``log(target / brightness)`` with time constant ``tau_s``, using
    the frame before (a real auto-exposure meters the last image): after a step in brightness
    at frame k the remaining log-gain error decays as ``exp(-(i - k - 1) dt / tau_s)``.
    ``tau_s = 0``: the gain is right at every frame (no lag).
    """
    b = np.maximum(np.asarray(brightness, float), 1e-3)
    want = np.clip(np.log(target / b), -np.log(max_gain), np.log(max_gain))
    if tau_s <= 0:
        return np.exp(want)
    alpha = 1.0 - np.exp(-dt / tau_s)
    g = np.empty(len(b))
    g[0] = want[0]
    for i in range(1, len(b)):
        g[i] = g[i - 1] + alpha * (want[i - 1] - g[i - 1])
    return np.exp(g)


class AutoExposure:
    """The online form of :func:`auto_exposure_gains` (one frame at a time, while rendering)."""

    def __init__(self, tau_s: float, target: float = 110.0, dt: float = 0.1, max_gain: float = 4.0):
        self.alpha = 1.0 if tau_s <= 0 else 1.0 - np.exp(-dt / tau_s)
        self.target, self.max_gain = target, max_gain
        self.log_gain = None
        self.pending = None  # the last frame's wanted log gain

    def gain(self, brightness: float) -> float:
        """Gain for this frame, given its brightness at gain 1 (metered now, used from the next frame)."""
        want = float(np.clip(np.log(self.target / max(brightness, 1e-3)), -np.log(self.max_gain),
                             np.log(self.max_gain)))
        if self.log_gain is None:
            self.log_gain = want
        elif self.alpha >= 1.0:
            self.log_gain = want
        else:
            self.log_gain += self.alpha * (self.pending - self.log_gain)
        self.pending = want
        return float(np.exp(self.log_gain))


def sensor_image(radiance: np.ndarray, rng: np.random.Generator, gain: float, vignetting: np.ndarray | None,
                 electrons: float, read_noise: float) -> np.ndarray:
    """Expose ``radiance`` (float gray levels at gain 1): vignetting, gain, shot and read noise; uint8.

    Shot noise: variance ``I / electrons`` gray levels^2 at level I (``electrons`` per gray level;
    0 = none), read noise: std ``read_noise`` levels; then rounding and clipping to 0..255.
    """
    out = radiance.astype(np.float32)
    if vignetting is not None:
        out = out * (vignetting if out.ndim == 2 else vignetting[..., None])
    out = out * np.float32(gain)
    var = None
    if electrons > 0:
        var = np.maximum(out, 0) / np.float32(electrons)
    if read_noise > 0:
        var = (var if var is not None else 0) + np.float32(read_noise ** 2)
    if var is not None:
        out = out + rng.standard_normal(out.shape, dtype=np.float32) * np.sqrt(var)
    return np.clip(np.round(out), 0, 255).astype(np.uint8)


# ----------------------------------------------------------------------------- dynamics
def add_bumps(rng: np.random.Generator, poses: np.ndarray, per_km: float, amplitude: float,
              freq_hz: float = 2.5, damping_s: float = 0.25, dt: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """Road bumps: at random places (``per_km`` per km) the car pitches in a damped oscillation.

    Each bump seen at time t_b adds ``A sin(2 pi f (t - t_b)) exp(-(t - t_b) / damping)`` to the
    pitch (about camera x) and a tenth of it as roll; A ~ ``amplitude`` (rad) times U(0.5, 1.5).
    The returned poses are the ground truth (exact). Returns (poses, bump times in s).
    """
    if per_km <= 0:
        return poses, np.zeros(0)
    n = len(poses)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1))])
    t = np.arange(n) * dt
    places, pos = [], rng.exponential(1000.0 / per_km)
    while pos < s[-1]:
        places.append(pos)
        pos += rng.exponential(1000.0 / per_km)
    keep = np.concatenate([[True], np.diff(s) > 1e-9])
    t_b = np.interp(places, s[keep], t[keep]) if places else np.zeros(0)
    pitch, roll = np.zeros(n), np.zeros(n)
    for tb in t_b:
        A = amplitude * rng.uniform(0.5, 1.5) * rng.choice([-1.0, 1.0])
        tau = t - tb
        m = tau > 0
        wave = np.zeros(n)
        wave[m] = A * np.sin(2 * np.pi * freq_hz * tau[m]) * np.exp(-tau[m] / damping_s)
        pitch += wave
        roll += 0.1 * wave * rng.choice([-1.0, 1.0])
    out = poses.copy()
    out[:, :3, :3] = poses[:, :3, :3] @ so3_exp(np.stack([pitch, np.zeros(n), roll], axis=1))
    return out, t_b


# ----------------------------------------------------------------------------- texture
def retexture(rng: np.random.Generator, scene, repetitive: float, bland: float):
    """Give a fraction of the facades a repetitive (``facade_repeat``: one window bay repeated
    exactly) or almost textureless (``facade_bland``) material, 25 m blocks at a time."""
    from dpclite.datasets.sim_render import MATERIAL_IDS

    if repetitive <= 0 and bland <= 0:
        return scene
    facade = np.isin(scene.material, [MATERIAL_IDS[k] for k in ("facade_brick", "facade_plaster", "facade_panel")])
    mat = scene.material.copy()
    idx = np.nonzero(facade)[0]
    # whole buildings (and their neighbours) change together: group facade quads by 25 m cells
    centre = (scene.O + 0.5 * scene.E1 + 0.5 * scene.E2)[idx][:, [0, 2]]
    cells = np.floor(centre / 25.0).astype(np.int64)
    _, group = np.unique(cells, axis=0, return_inverse=True)
    group = group.ravel()
    r = rng.random(group.max() + 1 if len(group) else 0)
    mat[idx[r[group] < repetitive]] = MATERIAL_IDS["facade_repeat"]
    mat[idx[(r[group] >= repetitive) & (r[group] < repetitive + bland)]] = MATERIAL_IDS["facade_bland"]
    from dataclasses import replace

    return replace(scene, material=mat)


# ----------------------------------------------------------------------------- sun, the car's shadow
#: The ego car as a box in camera-0 coordinates (m; x right, y down, z forward): 1.8 m wide and
#: 4.4 m long, its roof 0.2 m below the camera (1.45 m above the road), its underside 0.3 m above
#: the road; camera 0 sits 0.27 m left of the car's centre line, as on KITTI's roof rack.
CAR_BOX = ((-0.63, 1.17), (0.2, 1.35), (-3.0, 1.4))


def sun_direction(rng: np.random.Generator, elevation_deg: float) -> np.ndarray:
    """Direction of the sunlight in G (from the sun to the scene; y down, so its y is positive), at
    ``elevation_deg`` above the horizon and a random azimuth."""
    if not 0 < elevation_deg < 90:
        raise ValueError(f"sun elevation must be in (0, 90) degrees, got {elevation_deg}")
    az = rng.uniform(0.0, 2.0 * np.pi)
    e = np.radians(elevation_deg)
    return np.array([np.cos(e) * np.sin(az), np.sin(e), np.cos(e) * np.cos(az)])


def ego_shadow_polygon(T_G_c0: np.ndarray, sun: np.ndarray) -> np.ndarray:
    """The car's shadow on the ground plane y = 0 of G: the convex hull of the :data:`CAR_BOX`
    corners (at the car's pose ``T_G_c0``) projected along the sunlight ``sun``; ``[m, 3]`` in G."""
    xs, ys, zs = CAR_BOX
    corners = np.array([[x, y, z, 1.0] for x in xs for y in ys for z in zs])
    P = (T_G_c0 @ corners.T).T[:, :3]
    on_ground = P + (-P[:, 1] / sun[1])[:, None] * sun  # P + t sun with y = 0
    hull = cv2.convexHull(on_ground[:, [0, 2]].astype(np.float32)).reshape(-1, 2).astype(np.float64)
    return np.column_stack([hull[:, 0], np.zeros(len(hull)), hull[:, 1]])


def _ground_pixels(inv_depth: np.ndarray, K: np.ndarray, T_cam_G: np.ndarray) -> np.ndarray | None:
    """Pixels that show the ground plane: their rendered inverse depth is the plane's (a vehicle or a
    wall in front of it is not ground). None when the camera lies in the plane and sees no ground."""
    H, W = inv_depth.shape
    iz_ground = ground_inverse_depth(K, T_cam_G, W, H)
    if iz_ground is None:
        return None
    return (iz_ground > 0) & (np.abs(inv_depth - iz_ground) <= 0.02 * np.abs(iz_ground))


def _soft(mask: np.ndarray, penumbra_px: float) -> np.ndarray:
    """A uint8 0/255 polygon mask as float32 0..1, its edge softened by a penumbra of ``penumbra_px``."""
    m = mask.astype(np.float32) / 255.0
    return cv2.GaussianBlur(m, (0, 0), penumbra_px) if penumbra_px > 0 else m


def ego_shadow_darkness(inv_depth: np.ndarray, K: np.ndarray, T_cam_G: np.ndarray, polygon_G: np.ndarray,
                        darkness: float, penumbra_px: float = 1.0) -> np.ndarray | None:
    """The share of the light taken away at each pixel by the car's shadow ``polygon_G``
    (:func:`ego_shadow_polygon`): ``darkness`` inside it on the ground, 0 elsewhere, its edge softened
    by ``penumbra_px``; float32 ``[H, W]``, or None where it takes nothing away."""
    q = _clip_near((T_cam_G[:3, :3] @ polygon_G.T).T + T_cam_G[:3, 3], 0.3)
    if darkness <= 0 or len(q) < 3:
        return None
    uv = (K @ q.T).T
    uv = np.clip(uv[:, :2] / uv[:, 2:3], -1e5, 1e5)
    mask = np.zeros(inv_depth.shape, np.uint8)
    cv2.fillPoly(mask, [np.round(uv * 16).astype(np.int32)], 255, lineType=cv2.LINE_AA, shift=4)
    ground = _ground_pixels(inv_depth, K, T_cam_G) if mask.any() else None
    if ground is None:
        return None
    return float(darkness) * (_soft(mask, penumbra_px) * ground)


def scene_shadow_quads(scene, sun: np.ndarray, min_height: float = 0.05) -> np.ndarray:
    """Shadows on the ground plane y = 0 of G of the quads of ``scene`` under the sunlight ``sun``:
    ``[m, 4, 3]`` parallelograms (each quad's corners moved along ``sun`` to y = 0). Quads lower than
    ``min_height`` m above the ground everywhere (road markings) cast none worth drawing."""
    if len(scene) == 0:
        return np.zeros((0, 4, 3))
    corners = scene.corners  # [N, 4, 3], y down: height above the ground is -y
    c = corners[(-corners[..., 1]).max(axis=1) > min_height]
    t = np.maximum(-c[..., 1] / sun[1], 0.0)  # c + t sun has y = 0 (points under the ground stay put)
    out = c + t[..., None] * np.asarray(sun, float)
    out[..., 1] = 0.0
    return out


def _shadow_pixels(K: np.ndarray, T_cam_G: np.ndarray, quads_G: np.ndarray, W: int, H: int) -> list[np.ndarray]:
    """The shadow parallelograms that can reach the ``W x H`` view, as int32 pixel polygons at 1/16 px:
    those wholly in front projected at once, those crossing the near plane clipped one by one."""
    q = quads_G @ T_cam_G[:3, :3].T + T_cam_G[:3, 3]  # [m, 4, 3] camera coordinates
    z = q[..., 2]
    keep = (z.max(axis=1) > 0.3) & (z.min(axis=1) < FAR)
    fx_, fy_, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    for n in ((fx_, 0.0, cx + 2), (-fx_, 0.0, W + 1 - cx), (0.0, fy_, cy + 2), (0.0, -fy_, H + 1 - cy)):
        keep &= (q @ np.array(n)).max(axis=1) >= 0  # not wholly beyond one side of the view (2 px margin)
    q = q[keep]
    front = q[..., 2].min(axis=1) >= 0.3
    polys = []
    if front.any():
        uv = q[front] @ np.asarray(K, float).T
        uv = uv[..., :2] / uv[..., 2:3]
        seen = ((uv[..., 0].max(axis=1) >= -2) & (uv[..., 0].min(axis=1) <= W + 1)
                & (uv[..., 1].max(axis=1) >= -2) & (uv[..., 1].min(axis=1) <= H + 1))
        polys += list(np.round(np.clip(uv[seen], -1e5, 1e5) * 16).astype(np.int32))
    for poly in q[~front]:
        poly = _clip_near(poly, 0.3)
        if len(poly) >= 3:
            uv = (K @ poly.T).T
            polys.append(np.round(np.clip(uv[:, :2] / uv[:, 2:3], -1e5, 1e5) * 16).astype(np.int32))
    return polys


def scene_shadow_darkness(inv_depth: np.ndarray, K: np.ndarray, T_cam_G: np.ndarray, quads_G: np.ndarray,
                          darkness: float, penumbra_px: float = 1.0) -> np.ndarray | None:
    """The share of the light taken away at each pixel by the shadow parallelograms ``quads_G``
    (:func:`scene_shadow_quads`): ``darkness`` inside any of them on the ground, 0 elsewhere, edges
    softened by ``penumbra_px``; float32 ``[H, W]``, or None where it takes nothing away."""
    H, W = inv_depth.shape
    mask = np.zeros((H, W), np.uint8)
    for uv16 in _shadow_pixels(K, T_cam_G, quads_G, W, H):  # one at a time: their union (cv2.fillPoly of
        cv2.fillConvexPoly(mask, uv16, 255, lineType=cv2.LINE_AA, shift=4)  # several cuts the overlaps out)
    ground = _ground_pixels(inv_depth, K, T_cam_G) if mask.any() else None
    if ground is None:
        return None
    return float(darkness) * _soft(mask, penumbra_px) * ground


def cast_shadows(img: np.ndarray, darkness_maps) -> np.ndarray:
    """``img`` (float32 out) with the light each pixel loses in the shadows: the largest of the
    ``darkness_maps`` (:func:`ego_shadow_darkness`, :func:`scene_shadow_darkness`; None ones skipped)
    counts, as every shadow hides the same sun."""
    out = img.astype(np.float32)
    maps = [d for d in darkness_maps if d is not None]
    if not maps:
        return out
    factor = 1.0 - (maps[0] if len(maps) == 1 else np.maximum.reduce(maps))
    return out * (factor[..., None] if out.ndim == 3 else factor)


def sun_in_view(K: np.ndarray, T_cam_G: np.ndarray, sun: np.ndarray, inv_depth: np.ndarray) -> bool:
    """True when the sun's image falls inside the frame on the sky (inverse depth 0): not behind
    the camera, outside the field of view, or hidden by a building or a vehicle."""
    to_sun = T_cam_G[:3, :3] @ (-np.asarray(sun, float))
    if to_sun[2] <= 1e-6:
        return False
    p = K @ to_sun
    u, v = int(round(p[0] / p[2])), int(round(p[1] / p[2]))
    H, W = inv_depth.shape
    return 0 <= u < W and 0 <= v < H and inv_depth[v, u] == 0


def glare_image(K: np.ndarray, T_cam_G: np.ndarray, sun: np.ndarray, shape: tuple[int, int], peak: float,
                width_deg: float = 3.0) -> np.ndarray:
    """Veiling glare (float32 gray levels to add to the radiance): ``peak / (1 + (theta / width)^2)``
    at a pixel whose ray is ``theta`` away from the direction towards the sun (``-sun``, G). The sun
    is at infinity, so its glare moves with the camera's rotation only; it reaches the image even
    when the sun itself is just outside it, and is ~0 far from it."""
    to_sun = T_cam_G[:3, :3] @ (-np.asarray(sun, float))
    rays = _unit_rays(tuple(np.asarray(K, float).ravel().tolist()), tuple(shape))
    theta = np.degrees(np.arccos(np.clip(rays @ to_sun, -1.0, 1.0)))
    return (peak / (1.0 + (theta / width_deg) ** 2)).astype(np.float32)


@lru_cache(maxsize=4)
def _unit_rays(K_key: tuple, shape: tuple[int, int]) -> np.ndarray:
    """Unit ray of every pixel in camera coordinates (float64 [H, W, 3]; shared, read-only): the
    part of :func:`glare_image` that depends on the camera only, computed once per camera."""
    H, W = shape
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    rays = np.stack([u, v, np.ones_like(u)], axis=-1) @ np.linalg.inv(np.array(K_key).reshape(3, 3)).T
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    rays.flags.writeable = False
    return rays
