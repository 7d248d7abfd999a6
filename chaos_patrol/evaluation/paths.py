"""Geometric reference paths of the controller evaluation: closed curves and cornered paths.

The chaotic references measure tracking on the package's own paths; these measure it on the
kinds of path a controller meets anywhere, at a constant speed along the path:

* ``circle`` (radius ``size_m[0]``), ``ellipse`` (semi-axes ``size_m``) and ``lissajous``
  (x = a sin(f_x u + pi/2), y = b sin(f_y u); ``frequencies`` [1, 2] is a figure eight):
  smooth closed curves;
* ``polygon``: the closed polyline through ``vertices_m`` (relative to the centre), with
  instant corners.

Each seed turns the curve by a random angle about its centre, starts it at a random point and
runs it either way round (``randomize``), so that paired seeds are different paths. A curve
must fit in its area whatever the angle: its farthest point from the centre plus ``margin_m``
lies inside the area. Pure numpy; no ROS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from chaos_patrol.config import ConfigError, param
from chaos_patrol.reference import Sample

#: Independent random stream of the curve draws (numpy SeedSequence entropy [seed, stream]).
STREAM_CURVE = 4

CURVE_KINDS = ('circle', 'ellipse', 'lissajous', 'polygon')


@dataclass(frozen=True)
class CurveConfig:
    """A geometric reference path (see the module docstring)."""

    kind: str = param('circle', 'circle, ellipse, lissajous or polygon', choices=CURVE_KINDS)
    centre_m: tuple = param([5.0, 5.0], 'centre of the curve (x, y) [m]', low=-1e4, high=1e4)
    size_m: tuple = param([2.0, 2.0], 'semi-axes (a, b) of the circle (a), ellipse or '
                          'lissajous curve [m]', low=0.05, high=1e3)
    frequencies: tuple = param([1, 2], 'lissajous frequencies (f_x, f_y)', low=1, high=10)
    vertices_m: tuple = param([], 'polygon vertices x0, y0, x1, y1, ... relative to the '
                              'centre [m]', low=-1e3, high=1e3, kind=float)
    speed_mps: float = param(0.15, 'constant speed along the path [m/s]', low=0.001,
                             high=5.0)
    sample_period_s: float = param(0.02, 'spacing of the path samples [s]', low=0.001,
                                   high=1.0)
    randomize: bool = param(True, 'per seed: a random turn about the centre, a random start '
                            'point and direction')
    area_width_m: float = param(10.0, 'patrol area extent along x, from x = 0 [m]',
                                low=0.5, high=1e4)
    area_height_m: float = param(10.0, 'patrol area extent along y, from y = 0 [m]',
                                 low=0.5, high=1e4)
    margin_m: float = param(0.5, 'distance the curve keeps from the area border [m]',
                            low=0.0, high=100.0)

    def __post_init__(self):
        if len(self.centre_m) != 2 or len(self.size_m) != 2 or len(self.frequencies) != 2:
            raise ConfigError('centre_m, size_m, frequencies: need 2 values each')
        if self.kind == 'polygon':
            v = self.vertices_m
            if len(v) < 6 or len(v) % 2:
                raise ConfigError(f'vertices_m: a polygon needs >= 3 (x, y) pairs, got '
                                  f'{list(v)}')
        reach = float(np.max(np.hypot(*outline(self).T)) - 0.0)
        cx, cy = self.centre_m
        if (cx - reach < self.margin_m or cy - reach < self.margin_m
                or cx + reach > self.area_width_m - self.margin_m
                or cy + reach > self.area_height_m - self.margin_m):
            raise ConfigError(f'{self.kind}: turned about ({cx}, {cy}) it reaches {reach:.2f} '
                              f'm, beyond the area {self.area_width_m} x '
                              f'{self.area_height_m} m less margin_m {self.margin_m}')

    @property
    def area_m(self) -> tuple[float, float, float, float]:
        """[x_min, y_min, x_max, y_max] of the patrol area [m]."""
        return (0.0, 0.0, self.area_width_m, self.area_height_m)


def outline(config: CurveConfig, n: int = 4096) -> np.ndarray:
    """The closed curve relative to its centre, before any turn: (n, 2) points [m]."""
    if config.kind == 'polygon':
        v = np.asarray(config.vertices_m, dtype=float).reshape(-1, 2)
        return v
    u = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    a, b = config.size_m
    if config.kind == 'circle':
        b = a
    if config.kind == 'lissajous':
        fx, fy = config.frequencies
        return np.column_stack([a * np.sin(fx * u + math.pi / 2), b * np.sin(fy * u)])
    return np.column_stack([a * np.cos(u), b * np.sin(u)])


def curve_samples(config: CurveConfig, seed: int, duration_s: float) -> list[Sample]:
    """Samples of the seed's curve from t = 0 to at least ``duration_s``, at constant speed.

    The mode of a sample is the index of the polygon leg it lies on (0 for smooth curves), so
    the per-mode errors of a polygon are per leg.
    """
    pts = outline(config)
    rng = np.random.default_rng([seed, STREAM_CURVE])
    turn, start, backwards = rng.uniform(0, 2 * math.pi), rng.uniform(0, 1), rng.random() < .5
    if not config.randomize:
        turn, start, backwards = 0.0, 0.0, False
    if backwards:
        pts = pts[::-1]
    c, s = math.cos(turn), math.sin(turn)
    pts = pts @ np.array([[c, s], [-s, c]]) + np.asarray(config.centre_m, dtype=float)
    closed = np.vstack([pts, pts[:1]])
    seg = np.hypot(*np.diff(closed, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    length = arc[-1]
    n = int(math.ceil(duration_s / config.sample_period_s)) + 1
    t = config.sample_period_s * np.arange(n)
    along = (start * length + config.speed_mps * t) % length
    x = np.interp(along, arc, closed[:, 0])
    y = np.interp(along, arc, closed[:, 1])
    if config.kind == 'polygon':
        leg = np.searchsorted(arc, along, side='right') - 1
        if backwards:
            leg = len(pts) - 1 - leg
    else:
        leg = np.zeros(n, dtype=int)
    return [Sample(float(t[k]), float(x[k]), float(y[k]), int(leg[k]), 0.0) for k in range(n)]


__all__ = ['CURVE_KINDS', 'CurveConfig', 'curve_samples', 'outline']
