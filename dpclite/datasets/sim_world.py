"""The synthetic world (chapter 4): a road network, the scene along it, and a drive through it.

- :func:`road_grid` builds a residential street grid: straight streets between
  intersections, some of them bowed into gentle curves.
- :func:`populate` lines any set of road centrelines with buildings (facade textures),
  parked cars, poles, trees and bushes, and dashed lane markings; objects that would stand
  on another road are dropped. Everything is a planar quad of :mod:`dpclite.sim_render`.
- :func:`random_route` and :func:`drive` pick a route through the grid (straights, corners,
  closed loops) and drive it at 10 Hz with a speed profile (0-15 m/s, limited lateral and
  longitudinal acceleration, stops at some intersections) and small pitch, roll and bounce
  that follow the accelerations, like a car's suspension.

World frame ``G``: x, z horizontal, y down, ground at y = 0; camera poses ``T_G_c`` are
camera-to-world (camera axes as KITTI's: x right, y down, z forward).
All randomness comes from the ``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dpclite.geometry.lie import so3_exp
from dpclite.datasets.sim_render import MATERIALS, QuadBuilder, Scene

CAMERA_HEIGHT = 1.65  # m, KITTI's camera 0 above the road
LANE_OFFSET = 1.8  # m, the car drives this far right of the centreline
FRAME_RATE = 10.0  # Hz, KITTI's


# ----------------------------------------------------------------------------- roads
@dataclass
class RoadGrid:
    """Street grid: node positions [n, n, 2] (x, z) and edges (node a, node b, bow amplitude in m)."""

    nodes: np.ndarray
    edges: list[tuple[tuple[int, int], tuple[int, int], float]]

    def edge_points(self, a, b, step: float = 0.5) -> np.ndarray:
        """Dense centreline from node ``a`` to node ``b`` ([m, 2]); a bowed edge is a half sine."""
        for (p, q, bow) in self.edges:
            if (p, q) == (a, b) or (q, p) == (a, b):
                sign = 1.0 if (p, q) == (a, b) else -1.0
                break
        else:
            raise KeyError(f"no edge between {a} and {b}")
        A, B = self.nodes[a], self.nodes[b]
        length = np.linalg.norm(B - A)
        s = np.linspace(0, 1, max(int(length / step), 2) + 1)
        d = (B - A) / length
        n = np.array([d[1], -d[0]])
        return A + s[:, None] * (B - A) + (sign * bow * np.sin(np.pi * s))[:, None] * n

    def neighbours(self, a) -> list[tuple[int, int]]:
        out = []
        for p, q, _ in self.edges:
            if p == a:
                out.append(q)
            elif q == a:
                out.append(p)
        return out

    def centrelines(self, step: float = 0.5) -> list[np.ndarray]:
        return [self.edge_points(p, q, step) for p, q, _ in self.edges]


def road_grid(rng: np.random.Generator, n: int = 5, block: tuple[float, float] = (60.0, 95.0),
              curved_fraction: float = 0.3, bow: tuple[float, float] = (4.0, 10.0)) -> RoadGrid:
    """An ``n`` x ``n`` street grid with block sizes in ``block`` (m); ``curved_fraction`` of the streets bow."""
    xs = np.concatenate([[0.0], np.cumsum(rng.uniform(*block, n - 1))])
    zs = np.concatenate([[0.0], np.cumsum(rng.uniform(*block, n - 1))])
    xs -= xs[n // 2]
    zs -= zs[n // 2]
    nodes = np.stack(np.meshgrid(xs, zs, indexing="ij"), axis=-1)
    edges = []
    for i in range(n):
        for j in range(n):
            for di, dj in ((1, 0), (0, 1)):
                if i + di < n and j + dj < n:
                    amp = rng.uniform(*bow) * rng.choice([-1, 1]) if rng.random() < curved_fraction else 0.0
                    edges.append(((i, j), (i + di, j + dj), float(amp)))
    return RoadGrid(nodes, edges)


# ----------------------------------------------------------------------------- scene
def _min_distance(points: np.ndarray, road_pts: np.ndarray) -> np.ndarray:
    """Distance of each point [m, 2] to the nearest road point [k, 2] (chunked brute force)."""
    out = np.empty(len(points))
    for s in range(0, len(points), 256):
        d = points[s:s + 256, None, :] - road_pts[None, :, :]
        out[s:s + 256] = np.sqrt((d ** 2).sum(-1)).min(1)
    return out


def populate(rng: np.random.Generator, roads: list[np.ndarray], density: float = 1.0,
             markings: bool = True, ground_y=None) -> Scene:
    """Line the road centrelines (list of [m, 2] polylines, x-z) with buildings, cars, poles, trees, bushes.

    ``density`` scales the number of small objects. ``ground_y`` (optional) maps [m, 2] x-z points
    to the terrain height y there (default: flat ground y = 0); objects stand on it.
    Returns a :class:`Scene` of quads.
    """
    qb = QuadBuilder()
    road_pts = np.concatenate([r[::2] for r in roads])
    facades = ["facade_brick", "facade_plaster", "facade_panel"]
    candidates = []  # (kind, footprint points for the clearance test, required clearance, builder)

    for road in roads:
        seg = np.diff(road, axis=0)
        seglen = np.linalg.norm(seg, axis=1)
        s_of = np.concatenate([[0], np.cumsum(seglen)])
        total = s_of[-1]

        def frame_at(s):
            k = int(np.clip(np.searchsorted(s_of, s) - 1, 0, len(seg) - 1))
            tang = seg[k] / max(seglen[k], 1e-9)
            p = road[k] + tang * (s - s_of[k])
            return p, tang, np.array([tang[1], -tang[0]])  # right-hand normal (x right when z forward)

        clear = 12.0  # keep intersections free
        for side in (-1.0, 1.0):
            # buildings
            s = clear + rng.uniform(0, 6)
            while s < total - clear - 8:
                length = rng.uniform(8, 20)
                if s + length > total - clear:
                    break
                setback, depth, height = rng.uniform(8, 12), rng.uniform(8, 14), rng.uniform(5, 13)
                p, tang, nrm = frame_at(s + length / 2)
                front = p + side * setback * nrm
                centre = front + side * depth / 2 * nrm
                heading = np.arctan2(tang[0], tang[1])
                corners = [centre + sx * length / 2 * tang + sy * depth / 2 * nrm for sx in (-1, 1) for sy in (-1, 1)]
                mat = str(rng.choice(facades))
                candidates.append((np.array(corners + [front]), setback - 0.5,
                                   ("box", centre, heading, length, depth, -height, 0.0, mat, True, False)))
                s += length + rng.uniform(1, 7)
            # parked cars
            s = clear + rng.uniform(0, 10)
            while s < total - clear:
                if rng.random() < 0.45 * density:
                    p, tang, nrm = frame_at(s)
                    off = rng.uniform(4.3, 4.9)
                    centre = p + side * off * nrm
                    heading = np.arctan2(tang[0], tang[1]) + rng.normal(0, 0.03)
                    fp = [centre + sx * 2.1 * tang + sy * 0.9 * nrm for sx in (-1, 1) for sy in (-1, 1)]
                    candidates.append((np.array(fp), off - 1.2,
                                       ("box", centre, heading, 4.2, 1.8, -rng.uniform(1.4, 1.6), 0.0, "car", True, False)))
                s += rng.uniform(5.5, 9)
            # poles, trees, bushes
            s = clear + rng.uniform(0, 10)
            while s < total - clear:
                p, tang, nrm = frame_at(s)
                kind = rng.choice(["pole", "tree", "bush", "none"], p=[0.3, 0.3, 0.25, 0.15])
                heading = np.arctan2(tang[0], tang[1])
                if kind == "pole":
                    off = rng.uniform(5.6, 6.2)
                    c = p + side * off * nrm
                    candidates.append((c[None], off - 0.3,
                                       ("box", c, heading, 0.18, 0.18, -rng.uniform(4, 7), 0.0, "pole", True, False)))
                elif kind == "tree":
                    off = rng.uniform(6.3, 7.2)
                    c = p + side * off * nrm
                    crown_bottom = rng.uniform(2.2, 3.0)
                    crown = rng.uniform(2.0, 3.2)
                    candidates.append((c[None], off - crown / 2 - 0.3,
                                       ("box", c, heading, 0.3, 0.3, -crown_bottom, 0.0, "pole", False, False)))
                    candidates.append((c[None], off - crown / 2 - 0.3,
                                       ("box", c, heading + rng.uniform(0, 1.5), crown, crown,
                                        -crown_bottom - rng.uniform(2, 3.5), -crown_bottom, "foliage", True, True)))
                elif kind == "bush":
                    off = rng.uniform(6.4, 7.3)
                    c = p + side * off * nrm
                    size = rng.uniform(0.8, 2.2)
                    candidates.append((c[None], off - size / 2 - 0.2,
                                       ("box", c, heading + rng.uniform(0, 1.5), size, rng.uniform(0.6, 1.2),
                                        -rng.uniform(0.5, 1.4), 0.0, "foliage", True, False)))
                s += rng.uniform(6, 14) / max(density, 1e-3)
        # dashed centre line: 3 m dashes every 9 m (decals 1 mm above the ground)
        if markings:
            s = clear
            while s < total - clear - 3:
                p0, tang, nrm = frame_at(s)
                p1, _, _ = frame_at(s + 3.0)
                O = np.array([p0[0] - 0.06 * nrm[0], -0.001, p0[1] - 0.06 * nrm[1]])
                E1 = np.array([p1[0] - p0[0], 0.0, p1[1] - p0[1]])
                E2 = np.array([0.12 * nrm[0], 0.0, 0.12 * nrm[1]])
                qb.quad(O, E1, E2, (0.0, -1.0, 0.0), "marking", rng.uniform(0, 200, 2))
                s += 9.0

    # drop objects that would stand on another road (intersections, bowed streets, replayed paths)
    pts = np.concatenate([c[0] for c in candidates]) if candidates else np.zeros((0, 2))
    dist = _min_distance(pts, road_pts) if len(pts) else np.zeros(0)
    centres = np.array([c[2][1] for c in candidates]) if candidates else np.zeros((0, 2))
    base = ground_y(centres) if ground_y is not None and len(centres) else np.zeros(len(centres))
    k = 0
    for n_obj, (footprint, required, spec) in enumerate(candidates):
        m = len(footprint)
        ok = dist[k:k + m].min() >= required
        k += m
        if ok:
            _, centre, heading, length, width, y_top, y_bottom, mat, top, bottom = spec
            y0 = base[n_obj] + (0.3 if y_bottom == 0.0 and ground_y is not None else 0.0)  # sink into sloped ground
            qb.box(centre, heading, length, width, y_top + base[n_obj], y_bottom + y0, mat, rng, top=top, bottom=bottom)
    return qb.scene()


def terrain(path_xz: np.ndarray, path_ground_y: np.ndarray, radius: float = 60.0, cell: float = 8.0,
            sigma: float = 12.0):
    """Terrain for a replayed drive: a height field that follows the path's ground height.

    Returns ``(scene, ground_y)``: tilted ground tiles (parallelograms on a ``cell`` m grid,
    within ``radius`` m of the path, enlarged 3 % so that neighbours overlap instead of leaving
    cracks) and the function mapping x-z points to the terrain height, a Gaussian-weighted
    (``sigma`` m) mean of the path's ground heights. The ground texture is anchored to world x-z.
    """
    pts = np.asarray(path_xz, float)[::4]
    hs = np.asarray(path_ground_y, float)[::4]

    def ground_y(q: np.ndarray) -> np.ndarray:
        # Gaussian-weighted local plane fit h ~ a + g . (p - q): exact on a planar slope, also at the
        # ends of the path; a small ridge on the gradient g keeps it defined along a straight path.
        q = np.atleast_2d(q)
        out = np.empty(len(q))
        for s in range(0, len(q), 256):
            d = pts[None] - q[s:s + 256, None, :]  # [b, m, 2]
            d2 = (d ** 2).sum(-1)
            w = np.exp(-(d2 - d2.min(1, keepdims=True)) / (2 * sigma ** 2))
            X = np.concatenate([np.ones_like(d[..., :1]), d], axis=-1)  # [b, m, 3]
            A = np.einsum("bm,bmi,bmj->bij", w, X, X) + np.diag([0.0, 1.0, 1.0]) * 1e-2 * w.sum(1)[:, None, None]
            rhs = np.einsum("bm,bmi,bm->bi", w, X, np.broadcast_to(hs, w.shape))
            out[s:s + 256] = np.linalg.solve(A, rhs[..., None])[:, 0, 0]
        return out

    lo, hi = pts.min(0) - radius - cell, pts.max(0) + radius + cell
    xs, zs = np.arange(lo[0], hi[0], cell), np.arange(lo[1], hi[1], cell)
    gx, gz = np.meshgrid(xs, zs, indexing="ij")
    nodes = np.stack([gx.ravel(), gz.ravel()], 1)
    near = _min_distance(nodes + cell / 2, pts) < radius
    heights = ground_y(nodes).reshape(gx.shape)
    near = near.reshape(gx.shape)
    qb = QuadBuilder()
    texel = MATERIALS["ground"][1]
    grow = 1.03
    for i in range(len(xs) - 1):
        for j in range(len(zs) - 1):
            if not near[i, j]:
                continue
            O = np.array([xs[i], heights[i, j], zs[j]])
            E1 = (np.array([xs[i + 1], heights[i + 1, j], zs[j]]) - O) * grow
            E2 = (np.array([xs[i], heights[i, j + 1], zs[j + 1]]) - O) * grow
            normal = np.cross(E1, E2)
            normal = normal if normal[1] < 0 else -normal  # facing up (y is down)
            qb.quad(O, E1, E2, normal / np.linalg.norm(normal), "ground", (xs[i] / texel, zs[j] / texel))
    return qb.scene(), ground_y


def add_markers(scene: Scene, positions: np.ndarray, facing: np.ndarray) -> Scene:
    """Add square marker boards (a Gaussian spot on a dark board) centred at ``positions`` [m, 3] (G).

    ``facing`` [m, 2] is the horizontal (x, z) direction each board faces. The board spans the
    marker texture exactly, so the spot's centre is the board's centre: a test projects it and
    finds it in the image.
    """
    qb = QuadBuilder()
    shape, texel = MATERIALS["marker"]
    size = shape[0] * texel  # the board spans the marker texture exactly (square)
    for p, f in zip(np.asarray(positions, float), np.asarray(facing, float)):
        f = f / np.linalg.norm(f)
        right = np.array([-f[1], 0.0, f[0]])  # seen from the front, E1 to the right
        n = np.array([f[0], 0.0, f[1]])
        if np.dot(np.cross([0, 1.0, 0], right), n) < 0:
            right = -right
        O = p - 0.5 * size * right - np.array([0, 0.5 * size, 0])
        # texture: the board spans exactly the marker texture, so its centre texel is the board's centre
        E1, E2 = size * right, np.array([0, size, 0])
        qb.quad(O, E1, E2, n, "marker", (-0.5, -0.5))
    return Scene.concat([scene, qb.scene()])


# ----------------------------------------------------------------------------- routes and drives
def random_route(rng: np.random.Generator, grid: RoadGrid, length: float) -> list[tuple[int, int]]:
    """A random walk over the grid's nodes, never turning back, at least ``length`` metres long.

    Straight on is twice as likely as each turn, so the route mixes long straights, corners and
    (on a finite grid) closed loops through places already visited.
    """
    n = grid.nodes.shape[0]
    node = (int(rng.integers(1, n - 1)), int(rng.integers(1, n - 1)))
    prev = None
    route, total = [node], 0.0
    while total < length:
        options = [q for q in grid.neighbours(node) if q != prev] or grid.neighbours(node)
        if prev is not None:
            d_in = np.subtract(node, prev)
            weights = np.array([2.0 if tuple(np.subtract(q, node)) == tuple(d_in) else 1.0 for q in options])
        else:
            weights = np.ones(len(options))
        q = options[int(rng.choice(len(options), p=weights / weights.sum()))]
        total += np.linalg.norm(grid.nodes[q] - grid.nodes[node])
        prev, node = node, q
        route.append(node)
    return route


def _smooth(path: np.ndarray, window_m: float, step: float) -> np.ndarray:
    k = max(int(window_m / step), 1)
    kernel = np.ones(2 * k + 1) / (2 * k + 1)
    padded = np.concatenate([np.repeat(path[:1], k, 0), path, np.repeat(path[-1:], k, 0)])
    return np.stack([np.convolve(padded[:, i], kernel, mode="valid") for i in range(2)], axis=1)


def resample_path(path: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Resample a polyline [m, 2] every ``step`` metres of arc length; returns (points, arc lengths)."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    keep = np.concatenate([[True], seg > 1e-9])
    s, path = s[keep], path[keep]
    s_new = np.arange(0, s[-1], step)
    return np.stack([np.interp(s_new, s, path[:, i]) for i in range(2)], axis=1), s_new


@dataclass
class Drive:
    """A drive: camera-0 poses ``T_G_c`` [N, 4, 4] at 10 Hz, speeds (m/s), and the car's path (x, z)."""

    poses: np.ndarray
    speed: np.ndarray
    path: np.ndarray


def route_path(grid: RoadGrid, route: list[tuple[int, int]], step: float = 0.25) -> np.ndarray:
    """The route's centreline, corners rounded (two moving averages over 5 m), resampled every ``step`` m."""
    pts = np.concatenate([grid.edge_points(a, b, step)[:-1] for a, b in zip(route[:-1], route[1:])])
    smooth = _smooth(_smooth(pts, 5.0, step), 5.0, step)
    path, _ = resample_path(smooth, step)
    return path


def drive(rng: np.random.Generator, centreline: np.ndarray, n_frames: int, *, v_max: float = 14.0,
          stop_every_m: float = 250.0, a_lat: float = 2.0, a_acc: float = 1.5, a_dec: float = 2.5,
          step: float = 0.25, lane_offset: float = LANE_OFFSET) -> Drive:
    """Drive along ``centreline`` ([m, 2], x-z, sampled every ``step`` m) for ``n_frames`` frames at 10 Hz.

    Speed profile: a cruise speed that changes every 100-200 m (7 m/s .. ``v_max``), limited by
    the lateral acceleration ``a_lat`` on curves, rising with at most ``a_acc`` and falling with
    at most ``a_dec`` (m/s^2); it starts from rest and stops (1-4 s) about every
    ``stop_every_m`` metres. Pitch follows the longitudinal acceleration, roll the lateral one,
    plus small smooth noise (at most about a degree). Raises ValueError when the path is too short.
    """
    tang = np.gradient(centreline, step, axis=0)
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    normal = np.stack([tang[:, 1], -tang[:, 0]], axis=1)
    lane = centreline + lane_offset * normal
    heading = np.unwrap(np.arctan2(tang[:, 0], tang[:, 1]))
    kappa = np.gradient(heading, step)
    kappa = np.convolve(kappa, np.ones(9) / 9, mode="same")
    m = len(lane)
    s = np.arange(m) * step
    # cruise speeds per stretch
    v_lim = np.empty(m)
    i = 0
    while i < m:
        j = min(i + int(rng.uniform(100, 200) / step), m)
        v_lim[i:j] = rng.uniform(7.0, v_max)
        i = j
    v_lim = np.minimum(v_lim, np.sqrt(a_lat / np.maximum(np.abs(kappa), 1e-6)))
    stops = []
    pos = rng.uniform(0.5, 1.5) * stop_every_m
    while pos < s[-1]:
        stops.append(int(pos / step))
        pos += rng.uniform(0.5, 1.5) * stop_every_m
    v_lim[0] = 0.0
    v_lim[stops] = 0.0
    v = v_lim.copy()
    for k in range(1, m):
        v[k] = min(v[k], np.sqrt(v[k - 1] ** 2 + 2 * a_acc * step))
    for k in range(m - 2, -1, -1):
        v[k] = min(v[k], np.sqrt(v[k + 1] ** 2 + 2 * a_dec * step))
    # integrate in time (10 Hz); dwell at stops
    dt = 1.0 / FRAME_RATE
    stop_set = sorted(stops)
    s_frames, t_stop, pos, dwell, si = [], [], 0.0, 0, 0
    for _ in range(n_frames):
        s_frames.append(pos)
        if dwell > 0:
            dwell -= 1
            continue
        vel = max(np.interp(pos, s, v), 0.4)
        new = pos + vel * dt
        if si < len(stop_set) and new >= stop_set[si] * step:
            new = stop_set[si] * step
            dwell = int(rng.integers(10, 41))
            si += 1
        pos = new
        if pos >= s[-1] - step:
            raise ValueError(f"the route ({s[-1]:.0f} m) is too short for {n_frames} frames")
    s_frames = np.array(s_frames)
    speed = np.gradient(s_frames, dt)
    acc_long = np.gradient(speed, dt)
    k_frames = np.interp(s_frames, s, kappa)
    acc_lat = speed ** 2 * k_frames

    def smooth_noise(sigma, corr_frames):
        a = np.exp(-1.0 / corr_frames)
        x = np.zeros(n_frames)
        e = rng.normal(0, sigma * np.sqrt(1 - a * a), n_frames)
        for k in range(1, n_frames):
            x[k] = a * x[k - 1] + e[k]
        return x

    moving = np.clip(speed / 5.0, 0, 1)
    pitch = np.clip(0.006 * acc_long, -0.02, 0.02) + moving * smooth_noise(0.002, 5)
    roll = np.clip(-0.006 * acc_lat, -0.02, 0.02) + moving * smooth_noise(0.002, 5)
    bounce = moving * smooth_noise(0.005, 3)
    xz = np.stack([np.interp(s_frames, s, lane[:, 0]), np.interp(s_frames, s, lane[:, 1])], axis=1)
    psi = np.interp(s_frames, s, heading)
    R = so3_exp(np.stack([np.zeros(n_frames), psi, np.zeros(n_frames)], 1)) \
        @ so3_exp(np.stack([pitch, np.zeros(n_frames), np.zeros(n_frames)], 1)) \
        @ so3_exp(np.stack([np.zeros(n_frames), np.zeros(n_frames), roll], 1))
    poses = np.tile(np.eye(4), (n_frames, 1, 1))
    poses[:, :3, :3] = R
    poses[:, 0, 3] = xz[:, 0]
    poses[:, 1, 3] = -CAMERA_HEIGHT + bounce
    poses[:, 2, 3] = xz[:, 1]
    return Drive(poses, speed, lane)


def replay(poses_0i: np.ndarray) -> Drive:
    """Turn a given trajectory (KITTI ``T_0i``, camera 0) into a drive in ``G``: frame 0 level, 1.65 m up."""
    T_G_0 = np.eye(4)
    T_G_0[1, 3] = -CAMERA_HEIGHT
    poses = T_G_0 @ np.asarray(poses_0i, float)
    speed = np.linalg.norm(np.gradient(poses[:, :3, 3], axis=0), axis=1) * FRAME_RATE
    return Drive(poses, speed, poses[:, [0, 2], 3])
