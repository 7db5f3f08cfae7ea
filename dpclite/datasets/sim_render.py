"""Renderer of the synthetic world (chapter 4): textured planar quads, a z-buffer, a pinhole camera.

Every surface of the world is a planar textured quad (the ground is one infinite plane with
a periodic texture). A plane maps onto the image by a homography, so each visible quad is
drawn *exactly* by ``cv2.warpPerspective`` of its texture into the bounding box of its
projection; the inverse depth of a plane is affine in the pixel coordinates, which gives a
cheap exact z-buffer. Pixel convention (OpenCV's and KITTI's): integer coordinates are pixel
centres, ``u = fx x/z + cx``. Textures are generated procedurally once per seed and kept as
mip-map pyramids (``cv2.pyrDown``) so distant surfaces do not alias badly; the pyramid level
changes only the texture's blur, never the geometry.

Frames: the world frame ``G`` has x and z horizontal, y pointing down and the ground at y = 0
(the camera axes of KITTI: x right, y down, z forward). ``T_cam_G`` maps world points into a
camera.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import cv2
import numpy as np

#: Materials: name -> (texture shape (rows, cols), texel size in metres).
MATERIALS = {
    "ground": ((2048, 2048), 0.03),
    "facade_brick": ((1024, 2048), 0.02),
    "facade_plaster": ((1024, 2048), 0.02),
    "facade_panel": ((1024, 2048), 0.02),
    "car": ((512, 1024), 0.01),
    "foliage": ((1024, 1024), 0.015),
    "pole": ((256, 256), 0.01),
    "marking": ((64, 512), 0.01),
    "marker": ((128, 128), 0.01),
    # hard-to-match facades (dpclite.sim_effects.retexture; their own random stream, so the
    # textures above do not change)
    "facade_repeat": ((1024, 2048), 0.02),
    "facade_bland": ((1024, 2048), 0.02),
}
MATERIAL_IDS = {name: i for i, name in enumerate(MATERIALS)}
#: The marker texture: a bright Gaussian spot of this standard deviation (texels) on a dark board.
MARKER_SIGMA_TEXELS = 10.0
MARKER_BACKGROUND = 20

NEAR = 0.1  # m: quads are clipped against the plane z = NEAR in camera coordinates
FAR = 250.0  # m: nothing is drawn beyond this depth (KITTI's range of useful features is far shorter)


# ----------------------------------------------------------------------------- textures
def _noise(rng: np.random.Generator, shape: tuple[int, int], cell: int, periodic: bool = False) -> np.ndarray:
    """Smooth value noise with features about ``cell`` texels wide (float32, std about 1)."""
    h, w = shape
    gh, gw = max(h // cell, 1), max(w // cell, 1)
    grid = rng.standard_normal((gh, gw)).astype(np.float32)
    pad = 2
    grid = np.pad(grid, pad, mode="wrap" if periodic else "reflect")
    up = cv2.resize(grid, ((gw + 2 * pad) * cell, (gh + 2 * pad) * cell), interpolation=cv2.INTER_CUBIC)
    out = up[pad * cell:pad * cell + h, pad * cell:pad * cell + w]
    if out.shape != (h, w):  # when shape is not a multiple of cell
        out = cv2.resize(out, (w, h), interpolation=cv2.INTER_LINEAR)
    return out


def _octaves(rng, shape, cells_amps, periodic=False) -> np.ndarray:
    out = np.zeros(shape, np.float32)
    for cell, amp in cells_amps:
        out += amp * _noise(rng, shape, cell, periodic)
    return out


def _speckles(rng, img: np.ndarray, count: int, radius: tuple[int, int], values: tuple[float, float]) -> None:
    """Draw ``count`` small discs of random value in place (stones, leaves, stains: corner features)."""
    h, w = img.shape[:2]
    xs, ys = rng.integers(0, w, count), rng.integers(0, h, count)
    rs = rng.integers(radius[0], radius[1] + 1, count)
    vs = rng.uniform(values[0], values[1], count)
    for x, y, r, v in zip(xs, ys, rs, vs):
        cv2.circle(img, (int(x), int(y)), int(r), float(v), -1, lineType=cv2.LINE_8)


def _colourise(gray: np.ndarray, rgb: tuple[float, float, float], chroma_noise: np.ndarray | None = None) -> np.ndarray:
    """Turn a gray level image (0..255 floats) into RGB uint8 with a tint."""
    tint = np.asarray(rgb, np.float32) / 255.0
    out = gray[..., None] * tint[None, None, :] / max(tint.mean(), 1e-3)
    if chroma_noise is not None:
        out = out + chroma_noise[..., None] * np.array([1.0, -0.5, -0.5], np.float32)
    return np.clip(out, 0, 255).astype(np.uint8)


def _ground(rng, shape):
    g = 105 + _octaves(rng, shape, [(512, 10), (128, 12), (24, 8), (4, 10), (1, 12)], periodic=True)
    # patches of newer asphalt and stains (periodic placement is not needed: they are small)
    for _ in range(40):
        cx, cy = rng.integers(100, shape[1] - 100), rng.integers(100, shape[0] - 100)
        ax, ay = rng.integers(20, 90), rng.integers(20, 90)
        cv2.ellipse(g, (int(cx), int(cy)), (int(ax), int(ay)), float(rng.uniform(0, 180)), 0, 360,
                    float(rng.uniform(-25, 25)) + 105, -1)
    _speckles(rng, g, 9000, (1, 2), (40, 200))
    for _ in range(60):  # cracks
        pts = np.cumsum(rng.normal(0, 6, (12, 2)), axis=0) + rng.uniform(50, shape[0] - 50, 2)
        cv2.polylines(g, [pts.astype(np.int32)], False, 55.0, 1)
    g += 6 * _noise(rng, shape, 1, periodic=True)
    return _colourise(g, (120, 116, 110), 3 * _noise(rng, shape, 64, periodic=True))


def _windows(rng, g: np.ndarray, pitch_x: int, pitch_y: int, size: tuple[int, int], glass: float, frame: float) -> None:
    h, w = g.shape
    ww, wh = size
    for y0 in range(pitch_y // 3, h - wh, pitch_y):
        for x0 in range(pitch_x // 4, w - ww, pitch_x):
            jitter = int(rng.integers(-3, 4))
            x, y = x0 + jitter, y0
            cv2.rectangle(g, (x - 6, y - 6), (x + ww + 6, y + wh + 6), frame, -1)
            cv2.rectangle(g, (x, y), (x + ww, y + wh), glass + float(rng.uniform(-20, 25)), -1)
            cv2.line(g, (x + ww // 2, y), (x + ww // 2, y + wh), frame, 3)  # mullion
            cv2.line(g, (x, y + wh // 3), (x + ww, y + wh // 3), frame, 3)  # transom
            cv2.rectangle(g, (x - 10, y + wh + 6), (x + ww + 10, y + wh + 14), frame * 0.8, -1)  # sill


def _facade(rng, shape, style: str):
    h, w = shape
    if style == "brick":
        g = 120 + _octaves(rng, shape, [(256, 8), (32, 6), (2, 6)])
        bw, bh = 12, 4
        for row in range(0, h, bh):
            off = (row // bh % 2) * bw // 2
            shade = rng.normal(0, 14, w // bw + 2)
            for k, x in enumerate(range(-off, w, bw)):
                g[row:row + bh - 1, max(x, 0):max(x + bw - 1, 0)] += shade[k]
            g[row + bh - 1:row + bh, :] = 175  # mortar
        g[:, ::bw] = np.minimum(g[:, ::bw], 190)
        _windows(rng, g, 150, 150, (60, 75), 45, 210)
        tint = tuple(rng.uniform([150, 70, 55], [190, 100, 80]))
    elif style == "plaster":
        g = 170 + _octaves(rng, shape, [(512, 10), (64, 8), (8, 5), (1, 4)])
        _speckles(rng, g, 3000, (1, 3), (110, 150))
        _windows(rng, g, 170, 150, (70, 85), 40, 235)
        for y in range(140, h, 150):  # floor bands
            g[y:y + 10] -= 35
        tint = tuple(rng.uniform([170, 160, 120], [230, 210, 170]))
    else:  # panel: siding with vertical joints
        g = 140 + _octaves(rng, shape, [(256, 10), (16, 6), (1, 5)])
        for y in range(0, h, 9):
            g[y:y + 2] -= 30
        for x in range(0, w, 61):
            g[:, x:x + 2] -= 25
        _windows(rng, g, 140, 150, (55, 70), 50, 220)
        tint = tuple(rng.uniform([90, 110, 120], [150, 160, 180]))
    return _colourise(np.clip(g, 0, 255), tint, 4 * _noise(rng, shape, 128))


def _car(rng, shape):
    h, w = shape
    g = 130 + _octaves(rng, shape, [(128, 25), (16, 6), (1, 4)])
    for _ in range(24):  # windows, lights, plates: dark and bright rectangles
        x, y = int(rng.integers(0, w - 60)), int(rng.integers(0, h - 40))
        cv2.rectangle(g, (x, y), (x + int(rng.integers(20, 160)), y + int(rng.integers(10, 60))),
                      float(rng.choice([30, 60, 220])), -1)
    for x in rng.integers(0, w, 20):  # panel joints
        g[:, int(x):int(x) + 2] -= 50
    for _ in range(12):  # wheels
        cv2.circle(g, (int(rng.integers(0, w)), int(rng.integers(0, h))), int(rng.integers(20, 35)), 25.0, -1)
        cv2.circle(g, (int(rng.integers(0, w)), int(rng.integers(0, h))), 12, 160.0, -1)
    colour = _octaves(rng, shape, [(256, 12)])
    return _colourise(np.clip(g, 0, 255), tuple(rng.uniform(60, 220, 3)), colour)


def _foliage(rng, shape):
    g = 90 + _octaves(rng, shape, [(128, 20), (16, 18), (3, 14)])
    _speckles(rng, g, 12000, (2, 5), (30, 170))
    return _colourise(np.clip(g, 0, 255), (70, 120, 50), 6 * _noise(rng, shape, 32))


def _pole(rng, shape):
    g = 150 + _octaves(rng, shape, [(64, 10), (4, 6)])
    for y in range(0, shape[0], 48):
        g[y:y + 6] -= 70  # bands
    _speckles(rng, g, 150, (1, 3), (40, 220))
    return _colourise(np.clip(g, 0, 255), (140, 140, 135))


def _marking(rng, shape):
    g = 225 + _octaves(rng, shape, [(8, 6), (1, 6)])
    return _colourise(np.clip(g, 0, 255), (240, 240, 230))


def _facade_repeat(rng, shape):
    """One window bay (1.5 m x 1.5 m) repeated exactly: every window looks like its neighbours."""
    h, w = shape
    bay = 75  # texels (1.5 m)
    tile = 175 + _octaves(rng, (bay, bay), [(8, 3)], periodic=True)
    cv2.rectangle(tile, (14, 12), (60, 58), 215.0, -1)
    cv2.rectangle(tile, (20, 18), (54, 52), 50.0, -1)
    cv2.line(tile, (37, 18), (37, 52), 215.0, 2)
    g = np.tile(tile, (h // bay + 1, w // bay + 1))[:h, :w]
    return _colourise(np.clip(g, 0, 255), tuple(rng.uniform([170, 160, 140], [220, 210, 190])))


def _facade_bland(rng, shape):
    """Smooth plaster with almost no texture (a few faint stains; no windows)."""
    g = 180 + _octaves(rng, shape, [(512, 6), (128, 2)])
    return _colourise(np.clip(g, 0, 255), tuple(rng.uniform([180, 170, 150], [230, 220, 200])))


def _marker(shape):
    h, w = shape
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    c = (h - 1) / 2.0, (w - 1) / 2.0
    blob = np.exp(-((x - c[1]) ** 2 + (y - c[0]) ** 2) / (2 * MARKER_SIGMA_TEXELS ** 2))
    g = MARKER_BACKGROUND + (255 - MARKER_BACKGROUND) * blob
    return np.repeat(np.clip(np.round(g), 0, 255).astype(np.uint8)[..., None], 3, axis=2)


@dataclass
class Textures:
    """Mip-map pyramids of every material, grayscale and RGB, plus texel sizes (m)."""

    gray: list[list[np.ndarray]]
    rgb: list[list[np.ndarray]]
    texel: np.ndarray  # [n_materials] metres per texel at level 0
    shapes: np.ndarray  # [n_materials, 2] rows, cols at level 0


def _pyramid(img: np.ndarray, min_size: int = 8) -> list[np.ndarray]:
    levels = [img]
    while min(levels[-1].shape[:2]) >= 2 * min_size:
        levels.append(cv2.pyrDown(levels[-1]))
    return levels


@lru_cache(maxsize=4)
def make_textures(seed: int, extra: bool = False) -> Textures:
    """Generate every material's texture from ``seed`` (deterministic; 1-3 s on the 2-core course machine).

    ``extra``: also the hard-to-match facades (their own random stream; without it they are
    placeholders, the plaster facade, never drawn by a scene that does not use them).
    """
    rng = np.random.default_rng([seed, 7919])
    rng_extra = np.random.default_rng([seed, 7920])  # materials added later: the first ones stay the same
    makers = {
        "ground": lambda s: _ground(rng, s),
        "facade_brick": lambda s: _facade(rng, s, "brick"),
        "facade_plaster": lambda s: _facade(rng, s, "plaster"),
        "facade_panel": lambda s: _facade(rng, s, "panel"),
        "car": lambda s: _car(rng, s),
        "foliage": lambda s: _foliage(rng, s),
        "pole": lambda s: _pole(rng, s),
        "marking": lambda s: _marking(rng, s),
        "marker": lambda s: _marker(s),
        "facade_repeat": lambda s: _facade_repeat(rng_extra, s),
        "facade_bland": lambda s: _facade_bland(rng_extra, s),
    }
    gray, rgb = [], []
    for name, (shape, _) in MATERIALS.items():
        if name in ("facade_repeat", "facade_bland") and not extra:
            rgb.append(rgb[MATERIAL_IDS["facade_plaster"]])
            gray.append(gray[MATERIAL_IDS["facade_plaster"]])
            continue
        colour = makers[name](shape)
        rgb.append(_pyramid(colour))
        gray.append([cv2.cvtColor(level, cv2.COLOR_RGB2GRAY) for level in rgb[-1]])
    texel = np.array([t for _, t in MATERIALS.values()])
    shapes = np.array([s for s, _ in MATERIALS.values()])
    return Textures(gray, rgb, texel, shapes)


# ----------------------------------------------------------------------------- scene
@dataclass
class Scene:
    """Planar textured quads: corner ``O``, edges ``E1`` (texture u) and ``E2`` (texture v), outward normal.

    The quad is ``{O + a E1 + b E2 : 0 <= a, b <= 1}``; it is seen only from the side its
    ``normal`` points to. Its texture starts at texel ``tex_origin`` (u, v) of material
    ``material`` and runs at that material's texel size. The ground plane y = 0 is implicit
    (the renderer draws it unless told not to; replayed drives bring their own terrain tiles).
    """

    O: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    E1: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    E2: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    normal: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    material: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    tex_origin: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    _bounds: tuple | None = field(default=None, init=False, repr=False, compare=False)

    def __len__(self) -> int:
        return len(self.O)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounding spheres: centres [N, 3] and radii [N] (half the longer diagonal, plus a
        margin that no rounding can cross). Computed once per scene (the geometry never changes
        after construction) for the renderer's coarse culling."""
        if self._bounds is None:
            centre = self.O + 0.5 * (self.E1 + self.E2)
            radius = 0.5 * np.maximum(np.linalg.norm(self.E1 + self.E2, axis=1), np.linalg.norm(self.E1 - self.E2, axis=1))
            self._bounds = (centre, radius * (1 + 1e-6) + 1e-6)
        return self._bounds

    def subset(self, idx: np.ndarray) -> "Scene":
        """The quads ``idx`` (in that order)."""
        out = Scene(self.O[idx], self.E1[idx], self.E2[idx], self.normal[idx], self.material[idx], self.tex_origin[idx])
        if self._bounds is not None:
            out._bounds = (self._bounds[0][idx], self._bounds[1][idx])
        return out

    @property
    def corners(self) -> np.ndarray:
        """[N, 4, 3] corners in order O, O+E1, O+E1+E2, O+E2."""
        return np.stack([self.O, self.O + self.E1, self.O + self.E1 + self.E2, self.O + self.E2], axis=1)

    @staticmethod
    def concat(scenes: list["Scene"]) -> "Scene":
        out = Scene(*(np.concatenate([getattr(s, k) for s in scenes]) for k in
                      ("O", "E1", "E2", "normal", "material", "tex_origin")))
        # the parts' bounding spheres (a static scene's are computed once): a frame's scene, the static
        # one plus that frame's vehicles, then never recomputes them for every quad
        parts = [s.bounds() for s in scenes]
        out._bounds = tuple(np.concatenate([b[j] for b in parts]) for j in range(2))
        return out


class QuadBuilder:
    """Collects quads (lists), then freezes them into a :class:`Scene`."""

    def __init__(self):
        self.rows: list[tuple] = []

    def quad(self, O, E1, E2, normal, material: str, tex_origin) -> None:
        self.rows.append((np.asarray(O, float), np.asarray(E1, float), np.asarray(E2, float),
                          np.asarray(normal, float), MATERIAL_IDS[material], np.asarray(tex_origin, float)))

    def wall(self, p0, p1, y_top: float, y_bottom: float, centre, material: str, tex_origin, max_width=8.0) -> None:
        """A vertical wall over the horizontal segment p0 -> p1 ((x, z) pairs), facing away from ``centre``.

        Long walls are cut into pieces of at most ``max_width`` metres (finer mip-map choice).
        """
        p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
        n = np.array([p1[1] - p0[1], 0.0, -(p1[0] - p0[0])])
        mid = 0.5 * (p0 + p1)
        if n[0] * (mid[0] - centre[0]) + n[2] * (mid[1] - centre[1]) < 0:  # make it face outward
            p0, p1, n = p1, p0, -n
        n /= np.linalg.norm(n)
        # seen from outside with E1 to the right and E2 down, E2 x E1 points towards the viewer
        pieces = max(int(np.ceil(np.linalg.norm(p1 - p0) / max_width)), 1)
        texel = MATERIALS[material][1]
        for k in range(pieces):
            a, b = p0 + (p1 - p0) * k / pieces, p0 + (p1 - p0) * (k + 1) / pieces
            O = np.array([a[0], y_top, a[1]])
            E1 = np.array([b[0] - a[0], 0.0, b[1] - a[1]])
            E2 = np.array([0.0, y_bottom - y_top, 0.0])
            origin = (tex_origin[0] + k * np.linalg.norm(E1) / texel, tex_origin[1])
            if np.dot(np.cross(E2, E1), n) < 0:
                raise AssertionError("wall orientation")
            self.quad(O, E1, E2, n, material, origin)

    def box(self, centre, heading: float, length: float, width: float, y_top: float, y_bottom: float,
            material: str, rng: np.random.Generator, top: bool = True, bottom: bool = False) -> None:
        """An oriented box: four walls plus optionally its top (y_top) and bottom (y_bottom) faces."""
        c = np.asarray(centre, float)
        d = np.array([np.sin(heading), np.cos(heading)])  # along (x, z)
        l = np.array([np.cos(heading), -np.sin(heading)])
        pts = [c + sx * 0.5 * length * d + sy * 0.5 * width * l for sx, sy in ((1, 1), (1, -1), (-1, -1), (-1, 1))]
        shape, texel = MATERIALS[material]
        for i in range(4):
            origin = rng.uniform(0, 1, 2) * np.array([shape[1], shape[0]]) * 0.5
            self.wall(pts[i], pts[(i + 1) % 4], y_top, y_bottom, c, material, origin)
        for y, normal, flag in ((y_top, (0.0, -1.0, 0.0), top), (y_bottom, (0.0, 1.0, 0.0), bottom)):
            if not flag:
                continue
            p0, p1, p3 = pts[0], pts[1], pts[3]
            O = np.array([p0[0], y, p0[1]])
            E1 = np.array([p1[0] - p0[0], 0, p1[1] - p0[1]])
            E2 = np.array([p3[0] - p0[0], 0, p3[1] - p0[1]])
            origin = rng.uniform(0, 1, 2) * np.array([shape[1], shape[0]]) * 0.5
            self.quad(O, E1, E2, normal, material, origin)

    def scene(self) -> Scene:
        if not self.rows:
            return Scene()
        cols = list(zip(*self.rows))
        return Scene(np.array(cols[0]), np.array(cols[1]), np.array(cols[2]), np.array(cols[3]),
                     np.array(cols[4], int), np.array(cols[5]))


# ----------------------------------------------------------------------------- camera
@dataclass
class Camera:
    """A rectified pinhole camera: intrinsics ``K`` (3x3) and image size (width, height)."""

    K: np.ndarray
    width: int
    height: int


def _sky(cam: Camera, R_cam_G: np.ndarray, colour: bool) -> np.ndarray:
    """A smooth sky: brightness by the elevation of each row's centre ray (almost featureless, like KITTI's)."""
    v = np.arange(cam.height, dtype=np.float64)
    rays = np.stack([np.zeros_like(v), (v - cam.K[1, 2]) / cam.K[1, 1], np.ones_like(v)], axis=1)
    up = -(rays @ R_cam_G)[:, 1] / np.linalg.norm(rays, axis=1)  # world "up" component (y points down)
    t = np.clip(up * 3.0, 0, 1)[:, None]
    low, high = np.array([215.0, 222.0, 230.0]), np.array([150.0, 180.0, 225.0])
    rgb = (1 - t) * low + t * high  # [H, 3]
    if colour:
        return np.broadcast_to(rgb[:, None, :], (cam.height, cam.width, 3)).astype(np.uint8)
    gray = rgb @ np.array([0.299, 0.587, 0.114])
    return np.broadcast_to(gray[:, None], (cam.height, cam.width)).astype(np.uint8)


def _clip_near(poly: np.ndarray, near: float) -> np.ndarray:
    """Sutherland-Hodgman clip of a polygon ([n, 3] camera coordinates) against z >= near."""
    out = []
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        ina, inb = a[2] >= near, b[2] >= near
        if ina:
            out.append(a)
        if ina != inb:
            s = (near - a[2]) / (b[2] - a[2])
            out.append(a + s * (b - a))
    return np.array(out) if out else np.zeros((0, 3))


def _may_be_drawn(scene: Scene, K: np.ndarray, R: np.ndarray, t: np.ndarray, width: int, height: int) -> np.ndarray:
    """Indices of the quads whose bounding sphere is not wholly behind the near plane, beyond
    FAR, or beyond a side of the image (one pixel of margin): the exact culling in
    :func:`render` drops the others or draws none of their pixels, so rendering only these
    gives the same image, faster (one point per quad instead of four)."""
    centre, radius = scene.bounds()
    c = centre @ R.T + t
    x, y, z = c[:, 0], c[:, 1], c[:, 2]
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    keep = (z + radius >= NEAR) & (z - radius <= FAR)
    # each side: the plane through the camera centre and the image line one pixel outside it,
    # inward normal n; the sphere is wholly outside where n . c < -r |n|
    for nx, ny, nz in ((fx, 0.0, cx + 1), (-fx, 0.0, width - cx), (0.0, fy, cy + 1), (0.0, -fy, height - cy)):
        keep &= nx * x + ny * y + nz * z >= -radius * np.sqrt(nx * nx + ny * ny + nz * nz)
    return np.nonzero(keep)[0]


def _ground_distance(T_cam_G: np.ndarray) -> float:
    """``n_c . t``: the signed distance term of the ground plane y = 0 in camera coordinates
    (the plane is ``n_c . X = d`` with ``n_c`` its "up" normal, -y of G, seen from the camera)."""
    n_c = T_cam_G[:3, :3] @ np.array([0.0, -1.0, 0.0])
    return float(n_c @ T_cam_G[:3, 3])


def ground_inverse_depth(K: np.ndarray, T_cam_G: np.ndarray, width: int, height: int) -> np.ndarray | None:
    """Inverse depth ``1/z`` of the ground plane y = 0 of G at every pixel, float32 ``[height,
    width]`` (<= 0 where a pixel's ray misses it; :func:`render` draws the ground from it);
    ``None`` when the camera lies in the plane. ``1/z = n_c . K^-1 [u, v, 1] / d``."""
    d = _ground_distance(T_cam_G)
    if abs(d) <= 1e-9:
        return None
    n_c = T_cam_G[:3, :3] @ np.array([0.0, -1.0, 0.0])
    c = ((np.linalg.inv(np.asarray(K, float)).T @ n_c) / d).astype(np.float32)
    u = np.arange(width, dtype=np.float32)
    v = np.arange(height, dtype=np.float32)
    return (c[0] * u)[None, :] + (c[1] * v)[:, None] + c[2]


def render(scene: Scene, textures: Textures, cam: Camera, T_cam_G: np.ndarray, colour: bool = False,
           return_depth: bool = False, ground_plane: bool = True):
    """Render ``scene`` (plus the ground plane y = 0, unless ``ground_plane`` is False, and the sky)
    seen by ``cam`` at pose ``T_cam_G``.

    Returns a uint8 image (HxW gray or HxWx3 RGB), and with ``return_depth`` also the
    per-pixel inverse depth (1/z, float32; 0 on the sky).
    """
    K = np.asarray(cam.K, float)
    W, H = int(cam.width), int(cam.height)
    R, t = T_cam_G[:3, :3], T_cam_G[:3, 3]
    pyramids = textures.rgb if colour else textures.gray
    img = np.ascontiguousarray(_sky(cam, R, colour))
    Kinv = np.linalg.inv(K)
    u = np.arange(W, dtype=np.float32)
    v = np.arange(H, dtype=np.float32)

    # --- ground plane y = 0 (normal "up" = -y in G), periodic texture
    d = _ground_distance(T_cam_G)
    zbuf = np.zeros((H, W), np.float32)
    gid = MATERIAL_IDS["ground"]
    iz = ground_inverse_depth(K, T_cam_G, W, H) if ground_plane else None
    if iz is not None:
        ground = iz > 1.0 / FAR
        rows = np.nonzero(ground.any(axis=1))[0]
        if len(rows):
            texel = textures.texel[gid]
            H_img_xz = K @ np.column_stack([R[:, 0], R[:, 2], t])
            n_levels = len(pyramids[gid])
            # bands of rows that share a mip level (level from the depth at the band's centre column)
            z_rows = 1.0 / np.maximum(iz[rows, W // 2], 1e-6)
            foot = z_rows / K[0, 0] * np.sqrt(np.maximum(z_rows / max(abs(d), 1e-3), 1.0))
            ratio = np.maximum(foot / texel, 1.0)
            levels = np.minimum(np.floor(np.log2(ratio)), n_levels - 1).astype(int)
            start = 0
            for k in range(1, len(rows) + 1):
                if k == len(rows) or levels[k] != levels[start] or rows[k] != rows[k - 1] + 1:
                    r0, r1, L = rows[start], rows[k - 1] + 1, levels[start]
                    s = texel * 2.0 ** L
                    A = np.diag([1.0 / s, 1.0 / s, 1.0])
                    shift = np.array([[1, 0, 0], [0, 1, -r0], [0, 0, 1.0]])
                    Hm = shift @ H_img_xz @ np.linalg.inv(A)
                    band = cv2.warpPerspective(pyramids[gid][L], Hm, (W, int(r1 - r0)), flags=cv2.INTER_LINEAR,
                                               borderMode=cv2.BORDER_WRAP)
                    m = ground[r0:r1]
                    np.copyto(img[r0:r1], band, where=m[..., None] if colour else m)
                    start = k
            zbuf = np.where(ground, iz, 0).astype(np.float32)

    # --- quads: vectorised culling, then one warp per visible quad
    if len(scene):
        scene = scene.subset(_may_be_drawn(scene, K, R, t, W, H))
    if len(scene):
        corners = scene.corners  # [N, 4, 3] world
        Xc = corners @ R.T + t  # [N, 4, 3]
        C = -R.T @ t  # camera centre in G
        facing = np.einsum("ij,ij->i", C - scene.O, scene.normal) > 1e-6
        z = Xc[..., 2]
        in_front = (z > NEAR).any(axis=1) & (z.min(axis=1) < FAR)
        zc = np.maximum(z, NEAR)
        pu = K[0, 0] * Xc[..., 0] / zc + K[0, 2]
        pv = K[1, 1] * Xc[..., 1] / zc + K[1, 2]
        all_front = (z > NEAR).all(axis=1)
        outside = all_front & ((pu.max(1) < -1) | (pu.min(1) > W) | (pv.max(1) < -1) | (pv.min(1) > H))
        visible = np.nonzero(facing & in_front & ~outside)[0]
        # nearest first, so that hidden quads are skipped by the occlusion test below; a stable sort, so
        # that quads at the same depth (the shared corner of a wall's pieces) keep the scene's order on
        # every CPU (numpy's default sort orders ties by the instruction set it runs on)
        visible = visible[np.argsort(z[visible].min(axis=1), kind="stable")]
        # batched per-quad quantities: texture homographies, inverse-depth planes, mip levels
        Oc, RE1, RE2 = Xc[visible, 0], scene.E1[visible] @ R.T, scene.E2[visible] @ R.T
        H_ab = K @ np.stack([RE1, RE2, Oc], axis=2)  # [n, 3, 3]: (a, b, 1) -> pixel
        mat = scene.material[visible]
        texel = textures.texel[mat]
        z_near = np.maximum(z[visible].min(axis=1), NEAR)
        n_lev = np.array([len(p) for p in pyramids])[mat]
        ratio = z_near / K[0, 0] / texel
        L = np.where(ratio <= 1, 0, np.floor(np.log2(np.maximum(ratio, 1)))).astype(int)
        L = np.minimum(L, n_lev - 1)
        sc = 2.0 ** L
        la = np.linalg.norm(scene.E1[visible], axis=1) / (texel * sc)
        lb = np.linalg.norm(scene.E2[visible], axis=1) / (texel * sc)
        A_inv = np.zeros((len(visible), 3, 3))
        A_inv[:, 0, 0], A_inv[:, 1, 1], A_inv[:, 2, 2] = 1 / la, 1 / lb, 1
        A_inv[:, 0, 2] = -scene.tex_origin[visible, 0] / sc / la
        A_inv[:, 1, 2] = -scene.tex_origin[visible, 1] / sc / lb
        H_all = H_ab @ A_inv
        n_c = scene.normal[visible] @ R.T
        dq = np.einsum("ij,ij->i", n_c, Oc)
        coef = ((n_c @ Kinv) / dq[:, None]).astype(np.float32)  # 1/z = coef . [u, v, 1]
        iz_max = (1.0 / z_near).astype(np.float32)
        front_v = all_front[visible]
        bx0 = np.clip(np.floor(pu[visible].min(1)), 0, W).astype(int).tolist()
        bx1 = np.clip(np.ceil(pu[visible].max(1)) + 1, 0, W).astype(int).tolist()
        by0 = np.clip(np.floor(pv[visible].min(1)), 0, H).astype(int).tolist()
        by1 = np.clip(np.ceil(pv[visible].max(1)) + 1, 0, H).astype(int).tolist()
        L_list, mat_list, iz_list = L.tolist(), mat.tolist(), iz_max.tolist()
        # corners (1/16 px) and homographies relative to each bounding box's corner, for all at once
        corner16 = 16 * np.stack([bx0, by0], axis=1).astype(np.int32)
        pts16 = np.round(np.stack([pu[visible], pv[visible]], axis=-1) * 16).astype(np.int32) - corner16[:, None]
        H_box = H_all.copy()
        H_box[:, 0] -= np.asarray(bx0)[:, None] * H_box[:, 2]
        H_box[:, 1] -= np.asarray(by0)[:, None] * H_box[:, 2]
        for k, i in enumerate(visible.tolist()):
            if front_v[k]:
                x0, x1, y0, y1 = bx0[k], bx1[k], by0[k], by1[k]
                pts, Hm = pts16[k], H_box[k]
            else:
                poly = _clip_near(Xc[i], NEAR)
                if len(poly) < 3:
                    continue
                pu_i = K[0, 0] * poly[:, 0] / poly[:, 2] + K[0, 2]
                pv_i = K[1, 1] * poly[:, 1] / poly[:, 2] + K[1, 2]
                x0, x1 = max(int(np.floor(pu_i.min())), 0), min(int(np.ceil(pu_i.max())) + 1, W)
                y0, y1 = max(int(np.floor(pv_i.min())), 0), min(int(np.ceil(pv_i.max())) + 1, H)
                pts = np.round(np.stack([pu_i - x0, pv_i - y0], axis=1) * 16).astype(np.int32)
                Hm = H_all[k].copy()
                Hm[0] -= x0 * Hm[2]
                Hm[1] -= y0 * Hm[2]
            if x1 <= x0 or y1 <= y0:
                continue
            zroi = zbuf[y0:y1, x0:x1]
            if cv2.minMaxLoc(zroi)[0] >= iz_list[k]:  # everything there is already nearer: hidden
                continue
            w, h = x1 - x0, y1 - y0
            mask = np.zeros((h, w), np.uint8)
            cv2.fillConvexPoly(mask, pts, 1, lineType=cv2.LINE_8, shift=4)
            patch = cv2.warpPerspective(pyramids[mat_list[k]][L_list[k]], Hm, (w, h), flags=cv2.INTER_LINEAR,
                                        borderMode=cv2.BORDER_WRAP)
            c = coef[k]
            iz = (c[0] * u[x0:x1])[None, :] + (c[1] * v[y0:y1])[:, None] + c[2]
            win = iz > zroi
            win &= mask.view(np.bool_)  # the mask holds 0 and 1
            np.copyto(zroi, iz, where=win)
            np.copyto(img[y0:y1, x0:x1], patch, where=win[..., None] if colour else win)
    if return_depth:
        return img, zbuf
    return img
