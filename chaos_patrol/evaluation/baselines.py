"""Baseline patrol paths a designer would consider, at the same area and speed.

* :func:`lawnmower` -- boustrophedon rows one footprint apart, back and forth;
* :func:`random_waypoints` -- straight lines between uniformly drawn points;
* :func:`correlated_random_walk` -- constant speed, heading diffusing, mirrored at the border;
* :func:`lorenz_path` -- a single, un-switched Lorenz-63 signal pair mapped into the area.

Every path moves at the constant ``speed_mps`` inside ``[margin, width - margin] x
[margin, height - margin]`` and is returned as ``(t, xy)`` with shapes (n,) and (n, 2) on a
uniform grid of ``dt_s``. Pure numpy; no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass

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
