"""Baseline patrol paths a designer would consider, at the same area and speed.

* :func:`lawnmower` -- boustrophedon rows one footprint apart, back and forth;
* :func:`random_waypoints` -- straight lines between uniformly drawn points;
* :func:`correlated_random_walk` -- constant speed, heading diffusing, mirrored at the border;
* :func:`lorenz_path` -- a single, un-switched Lorenz-63 signal pair mapped into the area.

Every path moves at the constant ``speed_mps`` inside ``[margin, width - margin] x
[margin, height - margin]`` and is returned as ``(t, xy)`` with shapes (n,) and (n, 2) on a
uniform grid of ``dt_s``.

On a map the same patrols run in the reachable free space of a :class:`Space` (the
obstacle-aware versions of issue 10): :func:`space_random_waypoints` draws its points in the
reachable free space and walks the planner's route to each; :func:`space_random_walk` turns
to a fresh free heading whenever the next step would leave the free space;
:func:`space_lawnmower` sweeps lanes one footprint apart (along x or y, whichever gives fewer
runs), each lane's free runs in order, joined by planned routes, up and back down.
:class:`BoxSpace` is the plain rectangle; a map's space comes from :mod:`.patrol_space`.
Pure numpy; no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass

from typing import Protocol

import numpy as np

from chaos_patrol.chaos import integrate
from chaos_patrol.config import ConfigError, param

BASELINES = ('lawnmower', 'random_waypoints', 'correlated_random_walk', 'lorenz')


@dataclass(frozen=True)
class Area:
    """The patrol rectangle and the motion every baseline shares."""

    width_m: float = param(10.0, 'area extent along x [m]', low=0.5, high=1000.0)
    height_m: float = param(10.0, 'area extent along y [m]', low=0.5, high=1000.0)
    margin_m: float = param(0.25, 'distance kept from the border [m]', low=0.0, high=100.0)
    speed_mps: float = param(0.2, 'path speed [m/s]', low=0.001, high=10.0)
    dt_s: float = param(0.02, 'sample spacing [s]', low=0.001, high=10.0)

    def __post_init__(self):
        if 2 * self.margin_m >= min(self.width_m, self.height_m):
            raise ConfigError(f'margin_m: {self.margin_m} leaves no room in a '
                              f'{self.width_m} x {self.height_m} m area')

    @property
    def low(self) -> np.ndarray:
        """Lower corner of the reachable box [m]."""
        return np.array([self.margin_m, self.margin_m])

    @property
    def high(self) -> np.ndarray:
        """Upper corner of the reachable box [m]."""
        return np.array([self.width_m - self.margin_m, self.height_m - self.margin_m])


def along_polyline(points: np.ndarray, speed_mps: float, dt_s: float,
                   duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Walk a polyline at constant speed and sample it every ``dt_s``.

    Parameters
    ----------
    points : ndarray, shape (m, 2)
        Vertices; the polyline must be at least ``speed_mps * duration_s`` long.

    Returns
    -------
    t : ndarray, shape (n,)
    xy : ndarray, shape (n, 2)
    """
    seg = np.hypot(*np.diff(points, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.arange(0.0, duration_s + 0.5 * dt_s, dt_s)
    s = speed_mps * t
    if s[-1] > arc[-1] + 1e-9:
        raise ValueError(f'polyline of {arc[-1]:.1f} m is shorter than the '
                         f'{s[-1]:.1f} m to walk')
    keep = np.concatenate([[True], seg > 0])
    xy = np.column_stack([np.interp(s, arc[keep], points[keep, 0]),
                          np.interp(s, arc[keep], points[keep, 1])])
    return t, xy


def lawnmower(area: Area, duration_s: float, lane_spacing_m: float = 0.5,
              start: str = 'corner') -> tuple[np.ndarray, np.ndarray]:
    """Boustrophedon rows along x, ``lane_spacing_m`` apart, sweeping up and back down.

    ``start='corner'`` starts at the lower-left corner of the reachable box.
    """
    if start != 'corner':
        raise ValueError(f'start: unknown value {start!r}; expected "corner"')
    lo, hi = area.low, area.high
    n_lanes = max(1, int(np.floor((hi[1] - lo[1]) / lane_spacing_m + 1e-9)) + 1)
    ys = lo[1] + lane_spacing_m * np.arange(n_lanes)
    ys = np.minimum(ys, hi[1])
    sweep = []
    for i, y in enumerate(ys):
        xs = (lo[0], hi[0]) if i % 2 == 0 else (hi[0], lo[0])
        sweep += [(xs[0], y), (xs[1], y)]
    sweep = np.array(sweep)
    one = np.vstack([sweep, sweep[::-1][1:]])              # up, then back down
    length = np.sum(np.hypot(*np.diff(one, axis=0).T))
    repeats = int(np.ceil(area.speed_mps * duration_s / max(length, 1e-9))) + 1
    points = np.vstack([one] + [one[1:]] * (repeats - 1))
    return along_polyline(points, area.speed_mps, area.dt_s, duration_s)


def random_waypoints(area: Area, duration_s: float, rng: np.random.Generator
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Straight lines at constant speed between points drawn uniformly in the box."""
    lo, hi = area.low, area.high
    need = area.speed_mps * duration_s
    mean_leg = 0.52 * float(np.hypot(*(hi - lo)))          # mean distance in a square ~0.52 d
    n = int(need / max(mean_leg, 1e-9) * 1.5) + 8
    while True:
        points = lo + rng.uniform(size=(n, 2)) * (hi - lo)
        if np.sum(np.hypot(*np.diff(points, axis=0).T)) > need:
            return along_polyline(points, area.speed_mps, area.dt_s, duration_s)
        n *= 2


def correlated_random_walk(area: Area, duration_s: float, rng: np.random.Generator,
                           turn_std_rad_per_sqrt_s: float = 0.3
                           ) -> tuple[np.ndarray, np.ndarray]:
    """Constant speed, heading a Brownian motion, mirror reflection at the border."""
    lo, hi = area.low, area.high
    t = np.arange(0.0, duration_s + 0.5 * area.dt_s, area.dt_s)
    dphi = rng.normal(0.0, turn_std_rad_per_sqrt_s * np.sqrt(area.dt_s), len(t))
    phi = rng.uniform(0.0, 2 * np.pi) + np.cumsum(dphi)
    step = area.speed_mps * area.dt_s * np.column_stack([np.cos(phi), np.sin(phi)])
    step[0] = 0.0
    free = lo + rng.uniform(size=2) * (hi - lo) + np.cumsum(step, axis=0)
    return t, _fold(free, lo, hi)


def lorenz_path(area: Area, duration_s: float, rng: np.random.Generator,
                chaos_dt: float = 0.005) -> tuple[np.ndarray, np.ndarray]:
    """One un-switched Lorenz-63 (x, z) pair, range-mapped into the box, walked at speed.

    The initial state is drawn near the attractor; the mapped curve is traversed at constant
    ``speed_mps`` (arc-length parametrisation), so only its shape is the Lorenz signal's.
    """
    lo, hi = area.low, area.high
    x0 = np.array([1.0, 1.0, 1.0]) + rng.normal(0.0, 5.0, 3)
    warm = integrate('lorenz63', x0, chaos_dt, int(20.0 / chaos_dt))[-1]
    need = area.speed_mps * duration_s
    n = 20000
    while True:
        run = integrate('lorenz63', warm, chaos_dt, n)
        sig = run[:, [0, 2]]
        frac = (sig - np.array([-20.0, 0.0])) / np.array([40.0, 50.0])
        points = lo + np.clip(frac, 0.0, 1.0) * (hi - lo)
        if np.sum(np.hypot(*np.diff(points, axis=0).T)) > need:
            return along_polyline(points, area.speed_mps, area.dt_s, duration_s)
        n *= 2


def _fold(free: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Mirror unbounded coordinates into ``[lo, hi]`` (a triangle wave of period 2 (hi-lo))."""
    span = hi - lo
    u = np.mod(free - lo, 2 * span)
    return lo + np.where(u > span, 2 * span - u, u)


# ---------------------------------------------------------------------- obstacle-aware
class Space(Protocol):
    """The reachable free space of a patrol area: what an obstacle-aware baseline needs."""

    low: np.ndarray        # (2,) lower corner of its bounding box [m]
    high: np.ndarray       # (2,) upper corner [m]

    def is_free(self, xy: np.ndarray) -> np.ndarray:
        """True where points (n, 2) are reachable free space for the robot's centre."""

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` points drawn uniformly from the reachable free space, (n, 2)."""

    def route(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """A polyline (m, 2) from ``a`` to ``b`` through free space (a and b included)."""


class BoxSpace:
    """The rectangle of an :class:`Area` as a :class:`Space` (straight routes)."""

    def __init__(self, area: Area):
        self.low, self.high = area.low, area.high

    def is_free(self, xy: np.ndarray) -> np.ndarray:
        """Inside the box."""
        xy = np.asarray(xy, dtype=float)
        return np.all((xy >= self.low - 1e-9) & (xy <= self.high + 1e-9), axis=-1)

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Uniform in the box."""
        return self.low + rng.uniform(size=(n, 2)) * (self.high - self.low)

    def route(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """The straight segment."""
        return np.array([a, b], dtype=float)


def _walk_legs(space: Space, first: np.ndarray, points, speed_mps: float, dt_s: float,
               duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Route through ``points`` (an iterator of (2,) goals) until the path is long enough."""
    need = speed_mps * duration_s + speed_mps * dt_s
    legs, length, here = [np.asarray(first, dtype=float)[None]], 0.0, first
    for goal in points:
        leg = space.route(here, goal)
        if leg is None or len(leg) < 2:
            continue
        legs.append(leg[1:])
        length += float(np.sum(np.hypot(*np.diff(leg, axis=0).T)))
        here = leg[-1]
        if length > need:
            break
    return along_polyline(np.vstack(legs), speed_mps, dt_s, duration_s)


def space_random_waypoints(space: Space, start: np.ndarray, speed_mps: float, dt_s: float,
                           duration_s: float, rng: np.random.Generator
                           ) -> tuple[np.ndarray, np.ndarray]:
    """Routes at constant speed to points drawn uniformly from the reachable free space."""
    def goals():
        while True:
            yield from space.sample(rng, 64)
    return _walk_legs(space, start, goals(), speed_mps, dt_s, duration_s)


def space_random_walk(space: Space, start: np.ndarray, speed_mps: float, dt_s: float,
                      duration_s: float, rng: np.random.Generator,
                      turn_std_rad_per_sqrt_s: float = 0.3, tries: int = 64
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Constant speed, heading a Brownian motion; a step that would leave the free space
    is replaced by one along a fresh heading drawn uniformly among the free ones."""
    t = np.arange(0.0, duration_s + 0.5 * dt_s, dt_s)
    n = len(t)
    dphi = rng.normal(0.0, turn_std_rad_per_sqrt_s * np.sqrt(dt_s), n)
    step = speed_mps * dt_s
    xy = np.empty((n, 2))
    xy[0] = start
    phi = rng.uniform(0.0, 2 * np.pi)
    for i in range(1, n):
        phi += dphi[i]
        nxt = xy[i - 1] + step * np.array([np.cos(phi), np.sin(phi)])
        if not space.is_free(nxt[None])[0]:
            cand = rng.uniform(0.0, 2 * np.pi, tries)
            pts = xy[i - 1] + step * np.column_stack([np.cos(cand), np.sin(cand)])
            ok = np.flatnonzero(space.is_free(pts))
            if len(ok):
                phi = float(cand[ok[0]])
                nxt = pts[ok[0]]
            else:
                nxt = xy[i - 1]
        xy[i] = nxt
    return t, xy


def lanes(space: Space, spacing_m: float, sample_m: float = 0.1
          ) -> list[tuple[np.ndarray, np.ndarray]]:
    """The free runs of the lanes one ``spacing_m`` apart, along x or y (fewer runs wins).

    Returns the runs as ``(start, end)`` points, lane by lane, alternating direction.
    """
    best = None
    for axis in (0, 1):
        other = 1 - axis
        across = np.arange(space.low[other], space.high[other] + 1e-9, spacing_m)
        if space.high[other] - across[-1] > 0.25 * spacing_m:
            across = np.append(across, space.high[other])      # a last lane along the edge
        along = np.arange(space.low[axis], space.high[axis] + 1e-9, sample_m)
        runs = []
        for i, c in enumerate(across):
            pts = np.empty((len(along), 2))
            pts[:, axis], pts[:, other] = along, c
            free = space.is_free(pts)
            edges = np.diff(np.concatenate([[0], free.astype(np.int8), [0]]))
            lo, hi = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
            lane = [(pts[a], pts[b]) for a, b in zip(lo, hi) if b > a]
            if i % 2:
                lane = [(b, a) for a, b in reversed(lane)]
            runs += lane
        if runs and (best is None or len(runs) < len(best)):
            best = runs
    if not best:
        raise ValueError('no free lane in the space')
    return best


def space_lawnmower(space: Space, start: np.ndarray, speed_mps: float, dt_s: float,
                    duration_s: float, lane_spacing_m: float = 0.5
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Boustrophedon over the free space: every lane's free runs, routed between, up and
    back down, repeated; starts with a route from ``start`` to the first run."""
    runs = lanes(space, lane_spacing_m)
    sweep = [p for run in runs for p in run]
    cycle = sweep + sweep[::-1][1:]

    def goals():
        while True:
            yield from cycle
    return _walk_legs(space, start, goals(), speed_mps, dt_s, duration_s)
