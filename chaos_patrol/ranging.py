"""The eight Sharp IR distance sensors: mounting, ray casting and the voltage curve.

Sensors (two on each side, METHOD.md section 1) cast one ray each against the world: the
occupied cells of a map (``map_yaml``, the same Nav2 map the patrol plans on) or, without a map,
the walls of the patrol rectangle; plus the configured circles and axis-aligned boxes, which
can stand for obstacles the map does not know. Following REP 117, a reading closer than the
minimum range is ``-inf`` and nothing within the maximum range is ``+inf``.

:meth:`IRArray.collides` tells whether the robot's footprint (a disc of
``footprint_radius_m``) touches an obstacle: the simulator counts collisions with it.
:func:`hit_points` turns readings back into the points the sensors saw, in base_link or in
the frame of a pose (the local obstacle layer of mapped guidance, the guard's swept footprint).
Pure numpy; no ROS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from chaos_patrol.config import ConfigError, param
from chaos_patrol.maps import OccupancyMap, load_map

#: (name, x [m], y [m], yaw [rad]) in base_link: front, right, back, left; two on each side.
SENSOR_MOUNTS = (
    ('front_left', 0.08, 0.04, 0.0),
    ('front_right', 0.08, -0.04, 0.0),
    ('right_front', 0.04, -0.08, -math.pi / 2),
    ('right_back', -0.04, -0.08, -math.pi / 2),
    ('back_right', -0.08, -0.04, math.pi),
    ('back_left', -0.08, 0.04, math.pi),
    ('left_back', -0.04, 0.08, math.pi / 2),
    ('left_front', 0.04, 0.08, math.pi / 2),
)
SENSOR_NAMES = tuple(m[0] for m in SENSOR_MOUNTS)
SENSOR_YAWS = np.array([m[3] for m in SENSOR_MOUNTS])
SENSOR_XY = np.array([m[1:3] for m in SENSOR_MOUNTS])


def hit_points(ranges, pose=(0.0, 0.0, 0.0), mounts_xy=SENSOR_XY, yaws=SENSOR_YAWS):
    """The points the sensors hit: finite readings only, (m, 2) [m], and their indices (m,).

    ``ranges`` (n,) follow REP 117 (``+inf`` nothing, ``-inf`` too near, NaN no reading: none
    of these gives a point). The points are in the frame of ``pose`` (x, y, yaw of base_link
    in it; default: base_link itself).
    """
    r = np.asarray(ranges, dtype=float).reshape(-1)
    yaws = np.asarray(yaws, dtype=float).reshape(-1)
    if r.shape != yaws.shape:
        raise ValueError(f'ranges: expected {yaws.size} readings, got {r.size}')
    idx = np.flatnonzero(np.isfinite(r) & (r >= 0.0))
    mx, my = np.asarray(mounts_xy, dtype=float)[idx].T
    bx = mx + r[idx] * np.cos(yaws[idx])
    by = my + r[idx] * np.sin(yaws[idx])
    x, y, phi = (float(v) for v in pose[:3])
    c, s = math.cos(phi), math.sin(phi)
    return np.column_stack([x + c * bx - s * by, y + s * bx + c * by]), idx


def beam_segments(ranges, pose=(0.0, 0.0, 0.0), max_range_m=None, mounts_xy=SENSOR_XY,
                  yaws=SENSOR_YAWS):
    """The free stretch each valid reading vouches for: from the sensor to what it hit.

    Returns ``starts`` (m, 2), ``ends`` (m, 2) in the frame of ``pose``, the sensor indices
    (m,) and whether each reading hit something (m,) (a finite range: its end is the point
    :func:`hit_points` gives). A finite reading ends at its range; ``+inf`` (REP 117:
    nothing within range) at ``max_range_m`` (scalar or (n,); None: ``+inf`` vouches for
    nothing); ``-inf`` (too near) and NaN (no reading) give no segment.
    """
    r = np.asarray(ranges, dtype=float).reshape(-1)
    yaws = np.asarray(yaws, dtype=float).reshape(-1)
    if r.shape != yaws.shape:
        raise ValueError(f'ranges: expected {yaws.size} readings, got {r.size}')
    hit = np.isfinite(r)
    if max_range_m is not None:
        reach = np.broadcast_to(np.asarray(max_range_m, dtype=float), r.shape)
        r = np.where(np.isposinf(r), reach, r)
    idx = np.flatnonzero(np.isfinite(r) & (r >= 0.0))
    mxy = np.asarray(mounts_xy, dtype=float)[idx]
    ends = mxy + r[idx, None] * np.column_stack([np.cos(yaws[idx]), np.sin(yaws[idx])])
    x, y, phi = (float(v) for v in pose[:3])
    rot = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
    return mxy @ rot.T + (x, y), ends @ rot.T + (x, y), idx, hit[idx]


@dataclass(frozen=True)
class RangingConfig:
    """Sensor range, noise and the world the rays hit."""

    min_range_m: float = param(0.10, 'shortest distance the Sharp sensor resolves [m]',
                               low=0.0, high=10.0)
    max_range_m: float = param(0.80, 'longest distance the Sharp sensor resolves [m]',
                               low=0.01, high=10.0)
    noise_m: float = param(0.005, 'std of the range noise [m]', low=0.0, high=1.0)
    field_of_view_rad: float = param(0.1, 'field of view reported in sensor_msgs/Range [rad]',
                                     low=0.0, high=3.2)
    map_yaml: str = param('', 'Nav2 map_server YAML of the simulated world (a relative '
                          'path not found from the working directory names a shipped map); '
                          'empty = the walls of the area rectangle', read_only=True)
    area_width_m: float = param(10.0, 'without a map: walls at x = 0 and x = area_width_m '
                                '[m]', low=0.1, high=1000.0)
    area_height_m: float = param(10.0, 'without a map: walls at y = 0 and y = area_height_m '
                                 '[m]', low=0.1, high=1000.0)
    footprint_radius_m: float = param(0.12, 'radius of the robot\'s footprint; touching an '
                                      'obstacle with it is a collision [m]', low=0.01,
                                      high=10.0)
    circle_obstacles: tuple = param([], 'circles as flat triples cx, cy, radius [m]',
                                    low=-1000.0, high=1000.0, kind=float)
    box_obstacles: tuple = param([], 'boxes as flat quadruples xmin, ymin, xmax, ymax [m]',
                                 low=-1000.0, high=1000.0, kind=float)

    def __post_init__(self):
        if self.min_range_m >= self.max_range_m:
            raise ConfigError(f'min_range_m: {self.min_range_m} must be < max_range_m '
                              f'({self.max_range_m})')
        for name, k in (('circle_obstacles', 3), ('box_obstacles', 4)):
            v = getattr(self, name)
            if len(v) % k:
                raise ConfigError(f'{name}: needs a multiple of {k} numbers, got {len(v)}')

    def circles(self) -> np.ndarray:
        """Circle obstacles as an (n, 3) array."""
        v = self.circle_obstacles
        return np.asarray(v, dtype=float).reshape(-1, 3)

    def boxes(self) -> np.ndarray:
        """Box obstacles as an (n, 4) array."""
        v = self.box_obstacles
        return np.asarray(v, dtype=float).reshape(-1, 4)


def _ray_box(ox, oy, dx, dy, xmin, ymin, xmax, ymax, inside: bool) -> np.ndarray:
    """Distance along rays (vectorised) to an axis-aligned box (from inside or outside)."""
    with np.errstate(divide='ignore', invalid='ignore'):
        tx1, tx2 = (xmin - ox) / dx, (xmax - ox) / dx
        ty1, ty2 = (ymin - oy) / dy, (ymax - oy) / dy
    tmin = np.maximum(np.minimum(tx1, tx2), np.minimum(ty1, ty2))
    tmax = np.minimum(np.maximum(tx1, tx2), np.maximum(ty1, ty2))
    if inside:
        return np.where(tmax >= 0.0, tmax, np.inf)
    hit = (tmax >= np.maximum(tmin, 0.0)) & (tmin >= 0.0)
    return np.where(hit, tmin, np.inf)


def _ray_circle(ox, oy, dx, dy, cx, cy, radius) -> np.ndarray:
    fx, fy = ox - cx, oy - cy
    b = fx * dx + fy * dy
    c = fx * fx + fy * fy - radius * radius
    disc = b * b - c
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    return np.where((disc >= 0.0) & (t >= 0.0), t, np.inf)


class IRArray:
    """Ray-cast the eight sensors for a robot pose.

    Parameters
    ----------
    config
        Sensor and world configuration.
    rng
        Generator of the range noise.
    grid
        The world's map (default: ``config.map_yaml`` if set, else the area walls).
    """

    def __init__(self, config: RangingConfig, rng: np.random.Generator | None = None,
                 grid: OccupancyMap | None = None):
        self.config = config
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self._mx = np.array([m[1] for m in SENSOR_MOUNTS])
        self._my = np.array([m[2] for m in SENSOR_MOUNTS])
        self._circles = config.circles()
        self._boxes = config.boxes()
        if grid is None and config.map_yaml:
            grid = load_map(config.map_yaml)
        self.grid = grid
        if grid is not None:
            # a quarter cell between samples: a hit is placed to within 1/4 cell
            step = 0.25 * grid.resolution
            self._t = np.arange(step, config.max_range_m + 2 * step, step)

    def true_distances(self, pose, moving=None) -> np.ndarray:
        """Noise-free distance from each sensor to the first surface along its ray, (8,);
        ``moving`` (k, 3) adds circles cx, cy, radius where they are now (people)."""
        x, y, phi = float(pose[0]), float(pose[1]), float(pose[2])
        c, s = math.cos(phi), math.sin(phi)
        ox = x + c * self._mx - s * self._my
        oy = y + s * self._mx + c * self._my
        dx, dy = np.cos(phi + SENSOR_YAWS), np.sin(phi + SENSOR_YAWS)
        cfg = self.config
        if self.grid is None:
            d = _ray_box(ox, oy, dx, dy, 0.0, 0.0, cfg.area_width_m, cfg.area_height_m, True)
        else:
            d = self._ray_grid(ox, oy, dx, dy)
        for cx, cy, r in self._with(moving):
            d = np.minimum(d, _ray_circle(ox, oy, dx, dy, cx, cy, r))
        for box in self._boxes:
            d = np.minimum(d, _ray_box(ox, oy, dx, dy, *box, False))
        return d

    def _ray_grid(self, ox, oy, dx, dy) -> np.ndarray:
        """Distance along each ray to its first occupied cell (inf beyond the samples)."""
        t = self._t
        pts = np.stack([ox[:, None] + dx[:, None] * t, oy[:, None] + dy[:, None] * t],
                       axis=-1)
        hit = self.grid.occupied_at(pts)
        start = self.grid.occupied_at(np.stack([ox, oy], axis=-1))
        first = np.argmax(hit, axis=1)
        d = np.where(hit.any(axis=1), t[first] - 0.5 * (t[1] - t[0]), np.inf)
        return np.where(start, 0.0, d)

    def _with(self, moving) -> np.ndarray:
        if moving is None or not len(moving):
            return self._circles
        return np.vstack([self._circles, np.asarray(moving, dtype=float).reshape(-1, 3)])

    def collides(self, pose, moving=None) -> bool:
        """True if the footprint disc at ``pose`` touches a map cell, wall or obstacle
        (``moving``: as in :meth:`true_distances`)."""
        x, y = float(pose[0]), float(pose[1])
        r = self.config.footprint_radius_m
        if self.grid is not None:
            if self.grid.footprint_hits((x, y), r):
                return True
        else:
            cfg = self.config
            if x < r or y < r or x > cfg.area_width_m - r or y > cfg.area_height_m - r:
                return True
        for cx, cy, radius in self._with(moving):
            if math.hypot(x - cx, y - cy) < radius + r:
                return True
        for x0, y0, x1, y1 in self._boxes:
            if math.hypot(max(x0 - x, 0.0, x - x1), max(y0 - y, 0.0, y - y1)) < r:
                return True
        return False

    def ranges(self, pose, moving=None) -> np.ndarray:
        """Sensor readings (8,) in metres: noisy, ``-inf`` below and ``+inf`` beyond range
        (``moving``: as in :meth:`true_distances`)."""
        cfg = self.config
        d = self.true_distances(pose, moving) + cfg.noise_m * self.rng.normal(size=8)
        out = np.where(d > cfg.max_range_m, np.inf, d)
        return np.where(out < cfg.min_range_m, -np.inf, out)


# Sharp GP2Y0A21-like output: V = k / (d + d0); 2.3 V at 0.10 m, 0.4 V at 0.80 m.
SHARP_K_VM = 0.33895
SHARP_D0_M = 0.04737


def sharp_voltage(distance_m, k_vm: float = SHARP_K_VM, d0_m: float = SHARP_D0_M):
    """Sensor output voltage for a distance [m] (array-friendly)."""
    return k_vm / (np.asarray(distance_m, dtype=float) + d0_m)


#: Distance of the Sharp curve's peak; closer, the output falls again towards 0 V [m].
SHARP_PEAK_M = 0.065


def sharp_output_v(distance_m, k_vm: float = SHARP_K_VM, d0_m: float = SHARP_D0_M):
    """The sensor's whole output curve [V], the fold-back below :data:`SHARP_PEAK_M`
    included: an object at 3 cm gives the voltage of one at about 25 cm."""
    d = np.asarray(distance_m, dtype=float)
    peak = k_vm / (SHARP_PEAK_M + d0_m)
    return np.where(d >= SHARP_PEAK_M, k_vm / (np.maximum(d, SHARP_PEAK_M) + d0_m),
                    peak * np.clip(d, 0.0, None) / SHARP_PEAK_M)


def sharp_distance(voltage_v, k_vm: float = SHARP_K_VM, d0_m: float = SHARP_D0_M):
    """Inverse of :func:`sharp_voltage`: distance [m] for a voltage (array-friendly)."""
    v = np.asarray(voltage_v, dtype=float)
    with np.errstate(divide='ignore'):
        return np.where(v > 0.0, k_vm / v - d0_m, np.inf)
