"""Traffic for the synthetic world: vehicles that move on their own (``SimParams.traffic``).

Three kinds, all along the drive's own lane (so they follow its corners):

- **leading**: a car in our lane ahead, 1.5-3 s ahead of the car (it is where the car will be
  then) but never nearer than 10-16 m; it stops where the car stops and pulls away first;
- **oncoming**: in the opposite lane (3.6 m to the left), driving towards the car;
- **crossing**: a car crossing the road 35-60 m ahead, perpendicular to it, done before the
  car gets there (one every minute or so).

One oncoming vehicle in ten is a truck (8 x 2.5 x 3.4 m), filling much of the view as it
passes (close passing vehicles are what makes the S-VO fail worst: it follows them). Every vehicle is a rigid box of quads in its
own frame (x right, y down, z forward, origin on the ground under its centre) moved by its
pose ``T_G_v(t)`` (:meth:`Vehicle.pose`), which is exact: a point of the body projects where
``T_G_v(t)`` puts it at the frame's time ``t`` (a test checks it). Parked cars are part of the
static scene (:func:`dpclite.sim_world.populate`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dpclite.datasets.sim_render import QuadBuilder, Scene
from dpclite.geometry.lie import so3_exp

LANE_OFFSET = 1.8  # as dpclite.sim_world
DT = 0.1


@dataclass
class Vehicle:
    """A moving rigid body: quads in the vehicle frame, a path (x-z), and its arc position over time."""

    kind: str
    body: Scene
    path: np.ndarray  # [m, 2] lane polyline (x, z), sampled densely
    path_s: np.ndarray  # [m] arc length at each path point
    times: np.ndarray  # [k] s, increasing
    s_at: np.ndarray  # [k] arc position along the path at those times (or lateral position for crossing)
    offset: float = 0.0  # m to the right of the path (leading/oncoming)
    reverse: bool = False  # heads against the path's direction
    cross_at: float | None = None  # crossing: the arc position where it crosses
    frames: tuple[int, int] = (0, 0)  # frames it exists in [a, b)
    extra: dict = field(default_factory=dict)

    def _point(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        x = np.interp(s, self.path_s, self.path[:, 0])
        z = np.interp(s, self.path_s, self.path[:, 1])
        k = int(np.clip(np.searchsorted(self.path_s, s), 1, len(self.path_s) - 1))
        d = self.path[k] - self.path[k - 1]
        d = d / max(np.linalg.norm(d), 1e-9)
        return np.array([x, z]), d

    def pose(self, t: float, ground_y=None) -> np.ndarray:
        """``T_G_v`` at time ``t`` (s): the body frame in the world."""
        s = float(np.interp(t, self.times, self.s_at))
        if self.cross_at is not None:
            p, d = self._point(self.cross_at)
            n = np.array([d[1], -d[0]])  # right of the road
            pos = p + s * n
            heading_dir = n if self.extra.get("to_right", True) else -n
        else:
            p, d = self._point(s)
            n = np.array([d[1], -d[0]])
            pos = p + self.offset * n
            heading_dir = -d if self.reverse else d
        psi = np.arctan2(heading_dir[0], heading_dir[1])
        T = np.eye(4)
        T[:3, :3] = so3_exp(np.array([0.0, psi, 0.0]))
        y = 0.0 if ground_y is None else float(ground_y(pos[None])[0])
        T[:3, 3] = [pos[0], y, pos[1]]
        return T


def body(rng: np.random.Generator, truck: bool) -> Scene:
    """A vehicle's box (car 4.2 x 1.8 x 1.5 m or truck 8 x 2.5 x 3.4 m), bottom 0.25 m above the road."""
    qb = QuadBuilder()
    if truck:
        length, width, height = rng.uniform(7, 9), 2.5, rng.uniform(3.0, 3.6)
    else:
        length, width, height = rng.uniform(3.9, 4.8), rng.uniform(1.7, 1.9), rng.uniform(1.4, 1.6)
    qb.box(np.zeros(2), 0.0, length, width, -height, -0.25, "car", rng, top=True, bottom=False)
    sc = qb.scene()
    sc.length = length  # type: ignore[attr-defined]
    return sc


def place(vehicle: Vehicle, t: float, ground_y=None) -> Scene:
    """The vehicle's quads in the world at time ``t``."""
    T = vehicle.pose(t, ground_y)
    R, p = T[:3, :3], T[:3, 3]
    b = vehicle.body
    return Scene(b.O @ R.T + p, b.E1 @ R.T, b.E2 @ R.T, b.normal @ R.T, b.material, b.tex_origin)


def car_arc(poses: np.ndarray) -> np.ndarray:
    """The car's arc position (m) along its lane at each frame (cumulative distance of camera 0)."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poses[:, [0, 2], 3], axis=0), axis=1))])


def make_traffic(rng: np.random.Generator, poses: np.ndarray, lane: np.ndarray, density: float) -> list[Vehicle]:
    """Vehicles for a drive (camera-0 poses ``T_G_c`` at 10 Hz along ``lane`` [m, 2]); ``density``
    scales how often each kind appears (1: a leading vehicle about a third of the time, an
    oncoming one every ~8 s, a crossing one every ~60 s)."""
    if density <= 0:
        return []
    n = len(poses)
    t = np.arange(n) * DT
    # the lane polyline, with arc lengths starting where the car starts
    seg = np.linalg.norm(np.diff(lane, axis=0), axis=1)
    path_s = np.concatenate([[0.0], np.cumsum(seg)])
    keep = np.concatenate([[True], seg > 1e-9])
    lane, path_s = lane[keep], path_s[keep]
    d0 = np.linalg.norm(lane - poses[0][[0, 2], 3], axis=1)
    s0 = path_s[int(np.argmin(d0))]
    s_car = s0 + car_arc(poses)
    end = path_s[-1]
    out: list[Vehicle] = []
    t_ext = np.arange(-200, n + 400) * DT  # the car's future (and past) positions, extrapolated at rest
    s_ext = np.interp(t_ext, t, s_car)

    def vehicle(kind, times, s_at, **kw):
        truck = rng.random() < 0.1 and kind == "oncoming"
        return Vehicle(kind, body(rng, truck), lane, path_s, times, s_at, **kw)

    # leading vehicles: episodes
    f = int(rng.exponential(150 / density))
    while f < n - 20:
        length = int(rng.uniform(100, 300))
        a, b = f, min(f + length, n)
        headway, gap = rng.uniform(1.5, 3.0), rng.uniform(10.0, 16.0)
        v = vehicle("leading", t_ext, np.zeros_like(t_ext), frames=(a, b))
        half = v.body.length / 2  # type: ignore[attr-defined]
        s_lead = np.maximum(np.interp(t_ext + headway, t, s_car), s_ext + gap + half)
        s_lead = np.maximum.accumulate(s_lead)  # never reverses
        v.s_at = np.minimum(s_lead, end)
        out.append(v)
        f = b + int(rng.exponential(500 / density))
    # oncoming vehicles
    f = int(rng.exponential(80 / density))
    while f < n - 10:
        speed = rng.uniform(7.0, 12.0)
        start = s_car[f] + rng.uniform(90.0, 140.0)
        times = t_ext
        s_on = start - speed * (t_ext - t[f])
        # exists from frame f until it is 30 m behind the car
        behind = np.nonzero((s_on < np.interp(t_ext, t, s_car) - 30) & (t_ext > t[f]))[0]
        last = int(round(t_ext[behind[0]] / DT)) if len(behind) else n
        out.append(vehicle("oncoming", times, np.clip(s_on, 0, end), offset=-2 * LANE_OFFSET, reverse=True,
                           frames=(f, min(max(last, f + 1), n))))
        f += int(rng.exponential(80 / density)) + 5
    # crossing vehicles
    f = int(rng.exponential(600 / density))
    while f < n - 30:
        ahead = rng.uniform(35.0, 60.0)
        s_c = s_car[f] + ahead
        speed = rng.uniform(4.0, 8.0)
        to_right = bool(rng.random() < 0.5)
        span = 9.0
        dur = 2 * span / speed
        lat = np.clip((t_ext - t[f]) * speed - span, -span, span)
        lat = lat if to_right else -lat
        # done before the car gets within 8 m of the crossing
        arrive = np.nonzero(s_car >= s_c - 8.0)[0]
        if (len(arrive) == 0 or t[arrive[0]] > t[f] + dur) and s_c < end:
            out.append(vehicle("crossing", t_ext, lat, cross_at=s_c, extra={"to_right": to_right},
                               frames=(f, min(f + int(np.ceil(dur / DT)) + 1, n))))
        f += int(rng.exponential(600 / density)) + 30
    return out


def traffic_scene(vehicles: list[Vehicle], i: int, ground_y=None) -> Scene | None:
    """The quads of every vehicle present at frame ``i`` (time ``i * 0.1`` s), or None."""
    here = [place(v, i * DT, ground_y) for v in vehicles if v.frames[0] <= i < v.frames[1]]
    return Scene.concat(here) if here else None
