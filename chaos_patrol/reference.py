"""The multi-switching chaotic reference path (METHOD.md section 2): the chaotic core.

Several chaotic systems run in parallel in *chaos time*. Every ``switching_period_s`` seconds
the value of one of their signals (the switching signal) selects a mode from a threshold table;
a mode names one signal for x and one for y. Initial conditions (and, optionally, the table and
the thresholds) derive from a secret key, so knowing the equations does not let an observer
predict the path.

This module is the core: the systems, the switching and the key derivation. How the active
mode's signals become a path is a guidance strategy of :mod:`chaos_patrol.guidance`, chosen by
``guidance`` and tuned in its own section (``track``, ``waypoint``, ``mapped``); the patrol area
is the ``area_*`` rectangle or, for ``mapped`` guidance, the map of the ``map`` section.

Pure numpy; no ROS.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from chaos_patrol import keys
from chaos_patrol.chaos import RK4, SYSTEMS, get_system
from chaos_patrol.config import ConfigError, param
from chaos_patrol.guidance import (Guidance, MappedConfig, MappedGuidance, TrackConfig,
                                   TrackGuidance, WaypointConfig, WaypointGuidance)
from chaos_patrol.maps import MapConfig, OccupancyMap, load_map, parse_polygon
from chaos_patrol.planning import PlanningGrid


def parse_signal(name: str, n_systems: int, dims: list[int]) -> tuple[int, int]:
    """Parse a signal name ``'i.j'`` (state j of system i, 1-based like the paper's zeta_ij).

    Returns the 0-based (system, state) pair; raises ConfigError on a bad name.
    """
    parts = name.split('.')
    try:
        i, j = int(parts[0]), int(parts[1])
        if len(parts) != 2:
            raise ValueError
    except (ValueError, IndexError):
        raise ConfigError(f'signal {name!r}: expected "system.state", e.g. "1.3" for '
                          'state 3 of system 1') from None
    if not 1 <= i <= n_systems:
        raise ConfigError(f'signal {name!r}: system {i} does not exist (have {n_systems})')
    if not 1 <= j <= dims[i - 1]:
        raise ConfigError(f'signal {name!r}: system {i} has states 1..{dims[i - 1]}')
    return i - 1, j - 1


@dataclass(frozen=True)
class ReferenceConfig:
    """Configuration of the secure reference generator (ROS parameters of reference_node)."""

    systems: tuple = param(['hyper_lorenz'], 'chaotic systems run in parallel, in order',
                           choices=sorted(SYSTEMS), read_only=True)
    switching_signal: str = param('1.1', 'signal sampled at each switching instant, '
                                  '"i.j" = state j of system i (zeta_ij)', read_only=True)
    mode_thresholds: tuple = param([0.0], 'increasing thresholds on the switching signal; '
                                   'a value equal to a threshold selects the lower mode',
                                   read_only=True)
    mode_x_signals: tuple = param(['1.4', '1.3'], 'x signal of each mode, lowest mode first',
                                  read_only=True)
    mode_y_signals: tuple = param(['1.3', '1.4'], 'y signal of each mode, lowest mode first',
                                  read_only=True)
    switching_period_s: float = param(5.0, 'time between switching instants [s]',
                                      low=0.1, high=3600.0, read_only=True)
    area_width_m: float = param(10.0, 'patrol rectangle extent along x, from x = 0 (track '
                                'and waypoint guidance; mapped guidance without a map) [m]',
                                low=0.5, high=1000.0, read_only=True)
    area_height_m: float = param(10.0, 'patrol area extent along y, from y = 0 [m]',
                                 low=0.5, high=1000.0, read_only=True)
    margin_m: float = param(1.0, 'distance the track and waypoint paths keep from the '
                            'rectangle border [m]',
                            low=0.0, high=100.0, read_only=True)
    mapping: str = param('linear', 'signal to position map: linear (attractor range) or '
                         'quantile (attractor distribution, spreads the path evenly)',
                         choices=('linear', 'quantile'), read_only=True)
    max_speed_mps: float = param(0.12, 'typical (95th percentile) path speed that sets the '
                                 'time scale [m/s]', low=0.001, high=10.0, read_only=True)
    time_scale: float = param(0.0, 'chaos time per second; 0 = derive from max_speed_mps',
                              low=0.0, high=100.0, read_only=True)
    sample_period_s: float = param(0.02, 'spacing of the generated path samples [s]',
                                   low=0.001, high=1.0, read_only=True)
    chaos_step: float = param(0.005, 'largest RK4 step in chaos time', low=1e-5, high=0.05,
                              read_only=True)
    start_x_m: float = param(1.0, 'x of the start (dock) position the path leaves from [m]',
                             low=-1000.0, high=1000.0, read_only=True)
    start_y_m: float = param(1.0, 'y of the start (dock) position the path leaves from [m]',
                             low=-1000.0, high=1000.0, read_only=True)
    key_ic_spread: float = param(0.2, 'key-derived initial-condition spread, as a fraction '
                                 'of each state range', low=0.0, high=1.0, read_only=True)
    key_burn_in: float = param(20.0, 'largest key-derived burn-in, in chaos time',
                               low=0.0, high=1000.0, read_only=True)
    randomize_table: bool = param(False, 'permute the signals of the mode table from the key',
                                  read_only=True)
    randomize_thresholds: bool = param(False, 'shift the mode thresholds by key-derived '
                                       'amounts within threshold_jitter of their gaps',
                                       read_only=True)
    threshold_jitter: float = param(0.25, 'largest key-derived threshold shift, as a '
                                    'fraction of the gap to the neighbouring threshold',
                                    low=0.0, high=0.45, read_only=True)
    rekey_period_s: float = param(0.0, 'derive fresh chaotic states (and table, thresholds) '
                                  'from key + epoch every this many seconds; 0 = never [s]',
                                  low=0.0, high=1.0e6, read_only=True)
    guidance: str = param('track', 'track: the path follows the mapped signal pair (the '
                          'paper; rectangle only); waypoint: straight legs to waypoints the '
                          'signals pick among the least recently visited cells (rectangle '
                          'only); mapped: the same waypoints in the free space of a map, '
                          'joined by planned, rounded legs',
                          choices=('track', 'waypoint', 'mapped'), read_only=True)
    track: TrackConfig = field(default_factory=TrackConfig)
    waypoint: WaypointConfig = field(default_factory=WaypointConfig)
    mapped: MappedConfig = field(default_factory=MappedConfig)
    map: MapConfig = field(default_factory=MapConfig)

    def __post_init__(self):
        dims = [get_system(s).dim for s in self.systems]
        n = len(self.systems)
        parse_signal(self.switching_signal, n, dims)
        n_modes = len(self.mode_thresholds) + 1
        for name in ('mode_x_signals', 'mode_y_signals'):
            signals = getattr(self, name)
            if len(signals) != n_modes:
                raise ConfigError(f'{name}: needs {n_modes} entries (one more than '
                                  f'mode_thresholds), got {len(signals)}')
            for s in signals:
                parse_signal(s, n, dims)
        th = np.asarray(self.mode_thresholds)
        if np.any(np.diff(th) <= 0) or not np.all(np.isfinite(th)):
            raise ConfigError(f'mode_thresholds: must be finite and strictly increasing, '
                              f'got {list(self.mode_thresholds)}')
        if 2 * self.margin_m >= min(self.area_width_m, self.area_height_m):
            raise ConfigError(f'margin_m: {self.margin_m} leaves no room in a '
                              f'{self.area_width_m} x {self.area_height_m} m area')
        if self.track.speed_cap_mps < self.max_speed_mps:
            raise ConfigError(f'track.speed_cap_mps: {self.track.speed_cap_mps} must be >= '
                              f'max_speed_mps ({self.max_speed_mps})')
        uses_map = self.map.yaml_file or self.map.use_map_topic or self.map.patrol_zones or \
            self.map.keep_out
        if uses_map and self.guidance != 'mapped':
            raise ConfigError(f'guidance: {self.guidance} guidance knows only the area '
                              'rectangle and would run through the obstacles of a map; use '
                              '"guidance: mapped" with map.yaml_file, map.use_map_topic, '
                              'map.patrol_zones or map.keep_out')
        if 0.0 < self.rekey_period_s < self.switching_period_s:
            raise ConfigError(f'rekey_period_s: {self.rekey_period_s} must be 0 or >= '
                              f'switching_period_s ({self.switching_period_s})')

    @property
    def n_modes(self) -> int:
        """Number of modes of the switching table."""
        return len(self.mode_thresholds) + 1


class Calibration(NamedTuple):
    """Attractor statistics of one system from a long run from its default initial state."""

    low: np.ndarray        # (dim,) lower range of each state
    high: np.ndarray       # (dim,) upper range of each state
    quantiles: np.ndarray  # (n_q, dim) sorted values, for the quantile map
    speed_p95: np.ndarray  # (dim,) 95th percentile of |d state / d chaos time|
    samples: np.ndarray    # (n, dim) the run itself (every 10th step)
    sample_dt: float = 0.05  # chaos time between two rows of ``samples``


@functools.lru_cache(maxsize=None)
def calibrate(system_name: str, duration: float = 100.0, dt: float = 0.01) -> Calibration:
    """Run ``system_name`` from its default initial state and measure its attractor.

    The run starts from the public default initial state, never from key material. A
    100-unit run at step 0.01 (about 70 Lyapunov times of the slowest system here) gives the
    ranges and quantiles to well under a percent and keeps start-up fast.
    """
    system = get_system(system_name)
    stepper = RK4(system.rhs, system.x0, dt, system.params)
    for _ in range(int(round(10.0 / dt))):
        stepper.step()
    n = int(round(duration / dt))
    run = np.empty((n, system.dim))
    for i in range(n):
        run[i] = stepper.step()
    deriv = np.abs(np.diff(run, axis=0)) / dt
    low, high = run.min(axis=0), run.max(axis=0)
    pad = 0.02 * (high - low)
    q = np.quantile(run, np.linspace(0.0, 1.0, 513), axis=0)
    return Calibration(low - pad, high + pad, q, np.quantile(deriv, 0.95, axis=0), run[::10],
                       10 * dt)


class Sample(NamedTuple):
    """One point of the reference path."""

    t: float
    x: float
    y: float
    mode: int
    switching_value: float


class SecureReference:
    """Generate the secure multi-switching path, sample by sample, with a preview.

    Parameters
    ----------
    config
        The generator configuration.
    key
        The 256-bit secret key (bytes). Initial conditions and, if configured, the switching
        table, the thresholds and the re-keying epochs derive from it; none of them is
        exposed by this class.
    nonce
        The start nonce (:func:`chaos_patrol.keys.new_start_nonce`); everything above then
        derives from :func:`chaos_patrol.keys.start_key` of key and nonce, so every start
        gives a new path. Empty (the default): from the key alone, reproducibly.
    start
        ``(x, y)`` or ``(x, y, yaw)`` the path starts from, normally the robot's current
        pose; default ``(start_x_m, start_y_m)`` of the configuration.
    grid
        The patrol map for ``mapped`` guidance (e.g. received on the ``map`` topic); default:
        ``map.yaml_file``, or the area rectangle when that is empty.
    prepared
        A :class:`~chaos_patrol.planning.PlanningGrid` of that map to reuse (it must have
        been prepared with this configuration's inflation and lattice).

    Notes
    -----
    Time ``t`` is seconds since the start of the patrol. Samples lie on the grid
    ``k * sample_period_s``. The strategy (``self.guidance``) turns the active mode's signals
    into the path; see :mod:`chaos_patrol.guidance`. Track guidance steps the chaos with the
    samples (its map from signal to position sets the time scale); waypoint and mapped
    guidance read it only at switching instants and arrivals and run it at
    ``waypoint.chaos_time_per_switch`` per switching period on its own grid of
    ``chaos_step``, far faster than a position-tracking map allows, so successive waypoints
    are decorrelated.
    """

    def __init__(self, config: ReferenceConfig, key: bytes, nonce: bytes = b'', start=None,
                 grid: OccupancyMap | None = None, prepared: PlanningGrid | None = None):
        self.config = config
        c = config
        systems = [get_system(s) for s in c.systems]
        self._systems = systems
        dims = [s.dim for s in systems]
        n = len(systems)
        self._switch = parse_signal(c.switching_signal, n, dims)
        self._base_x = [parse_signal(s, n, dims) for s in c.mode_x_signals]
        self._base_y = [parse_signal(s, n, dims) for s in c.mode_y_signals]
        self._cal = [calibrate(s.name) for s in systems]
        self._base_thresholds = np.asarray(c.mode_thresholds, dtype=float)
        self._secret = keys.start_key(key, nonce)
        self._epoch = 0
        self._derive_table(self._secret)

        lo = np.array([c.margin_m, c.margin_m])
        hi = np.array([c.area_width_m - c.margin_m, c.area_height_m - c.margin_m])
        self._box_lo, self._box_hi = lo, hi
        if start is None:
            start = (c.start_x_m, c.start_y_m)
        start = np.asarray(start, dtype=float).reshape(-1)
        if start.size not in (2, 3) or not np.all(np.isfinite(start)):
            raise ConfigError(f'start pose {tuple(start)!r}: expected finite (x, y) or '
                              '(x, y, yaw)')
        heading = float(start[2]) if start.size == 3 else None
        self.guidance = self._make_guidance(start[:2], heading, grid, prepared)
        if c.time_scale > 0.0:
            self.time_scale = c.time_scale
        elif self.guidance.chaos_time_per_s is not None:
            self.time_scale = self.guidance.chaos_time_per_s
        else:
            self.time_scale = self._auto_time_scale()
        chaos_per_sample = self.time_scale * c.sample_period_s
        self._chaos_per_sample = chaos_per_sample
        self._substeps = max(1, math.ceil(chaos_per_sample / c.chaos_step - 1e-9))
        # Track guidance steps the chaos with the samples; the others only read it at
        # switching instants and arrivals, so it runs on its own grid of chaos_step.
        self._per_sample = c.guidance == 'track'
        h = chaos_per_sample / self._substeps if self._per_sample else c.chaos_step
        self._chaos_steps = 0

        self._steppers = []
        for idx, (system, cal) in enumerate(zip(systems, self._cal)):
            x0, burn = keys.derive_initial_state(self._secret, f'ic/{idx}/{system.name}',
                                                 np.array(system.x0), cal.low, cal.high,
                                                 c.key_ic_spread)
            stepper = RK4(system.rhs, x0, 0.005, system.params)
            for _ in range(int(burn * c.key_burn_in / 0.005)):
                stepper.step()
            if not np.all(np.isfinite(stepper.x)):  # pragma: no cover - guarded by tests
                raise RuntimeError(f'system {system.name} diverged during burn-in')
            stepper.dt = h
            self._steppers.append(stepper)

        self._steps_per_switch = max(1, round(c.switching_period_s / c.sample_period_s))
        self._steps_per_epoch = (round(c.rekey_period_s / c.sample_period_s)
                                 if c.rekey_period_s > 0.0 else 0)
        self._k = 0
        self.mode = 0
        self._switch_value = 0.0
        self._last: Sample | None = None
        self._pending: list[Sample] = []

    def __repr__(self) -> str:
        c = self.config
        return (f'SecureReference({len(c.systems)} systems, {c.n_modes} modes, '
                f'{c.guidance} guidance, t = {self._k * c.sample_period_s:.2f} s)')

    def _make_guidance(self, start, heading, grid, prepared) -> Guidance:
        c = self.config
        if c.guidance == 'track':
            return TrackGuidance(c.track, start, c.sample_period_s)
        if c.guidance == 'waypoint':
            return WaypointGuidance(c.waypoint, self._box_lo, self._box_hi, start,
                                    c.max_speed_mps, c.sample_period_s, c.switching_period_s)
        grid = load_patrol_map(c, grid)
        return MappedGuidance(c.mapped, c.waypoint, grid, c.map.inflation_m, start, heading,
                              c.max_speed_mps, c.sample_period_s, c.switching_period_s,
                              prepared)

    # ------------------------------------------------------------------ key material
    def _derive_table(self, key: bytes) -> None:
        """Set the mode table and thresholds of the current epoch from its key."""
        c = self.config
        x_sig, y_sig = list(self._base_x), list(self._base_y)
        if c.randomize_table:
            rng = keys.derive_rng(key, 'table')
            x_sig = [x_sig[i] for i in rng.permutation(len(x_sig))]
            y_sig = [y_sig[i] for i in rng.permutation(len(y_sig))]
        self._x_sig, self._y_sig = x_sig, y_sig
        th = self._base_thresholds
        if c.randomize_thresholds:
            si, sj = self._switch
            cal = self._cal[si]
            th = keys.derive_thresholds(key, 'thresholds', th, c.threshold_jitter,
                                        float(cal.low[sj]), float(cal.high[sj]))
        self._thresholds = th

    def _rekey(self, epoch: int) -> None:
        """Enter re-keying epoch ``epoch``: fresh table, thresholds and chaotic states.

        The chaotic states get a key-derived kick of ``key_ic_spread`` of their range and a
        short settling run; the path itself stays continuous (the bumpless law and the
        waypoint and mapped walks never jump).
        """
        c = self.config
        ek = keys.epoch_key(self._secret, epoch)
        self._derive_table(ek)
        for idx, (system, cal, stepper) in enumerate(zip(self._systems, self._cal,
                                                         self._steppers)):
            kicked, _ = keys.derive_initial_state(ek, f'ic/{idx}/{system.name}', stepper.x,
                                                  cal.low, cal.high, c.key_ic_spread)
            dt = stepper.dt
            stepper.x = kicked
            stepper.dt = 0.005
            for _ in range(200):
                stepper.step()
            if not np.all(np.isfinite(stepper.x)):  # pragma: no cover - guarded by tests
                raise RuntimeError(f'system {system.name} diverged after re-keying')
            stepper.dt = dt
        self._epoch = epoch

    # ------------------------------------------------------------------ mapping
    def _frac(self, system: int, state: int, value: float) -> float:
        """Normalise a signal value to [0, 1] with the configured map."""
        cal = self._cal[system]
        if self.config.mapping == 'quantile':
            frac = np.interp(value, cal.quantiles[:, state],
                             np.linspace(0.0, 1.0, cal.quantiles.shape[0]))
        else:
            frac = (value - cal.low[state]) / (cal.high[state] - cal.low[state])
        return float(np.clip(frac, 0.0, 1.0))

    def _map(self, system: int, state: int, value: float, axis: int) -> float:
        lo, hi = self._box_lo[axis], self._box_hi[axis]
        return float(lo + self._frac(system, state, value) * (hi - lo))

    def _auto_time_scale(self) -> float:
        """Chaos time per second that puts the 95th-percentile path speed at max_speed_mps."""
        speeds = []
        for (sx, jx), (sy, jy) in zip(self._x_sig, self._y_sig):
            cal_x, cal_y = self._cal[sx], self._cal[sy]
            n = min(len(cal_x.samples), len(cal_y.samples))
            px = np.array([self._map(sx, jx, v, 0) for v in cal_x.samples[:n, jx]])
            py = np.array([self._map(sy, jy, v, 1) for v in cal_y.samples[:n, jy]])
            step = np.hypot(np.diff(px), np.diff(py)) / cal_x.sample_dt
            speeds.append(np.quantile(step, 0.95))
        return self.config.max_speed_mps / max(max(speeds), 1e-9)

    # ------------------------------------------------------------------ the guidance's view
    def quantiles(self) -> tuple[float, float, float]:
        """Quantiles in [0, 1) of the active mode's x and y signals and the switching signal.

        What waypoint and mapped guidance draw their waypoints from.
        """
        (sx, jx), (sy, jy) = self._x_sig[self.mode], self._y_sig[self.mode]
        si, sj = self._switch
        return (min(self._frac(sx, jx, self._steppers[sx].x[jx]), 1.0 - 1e-12),
                min(self._frac(sy, jy, self._steppers[sy].x[jy]), 1.0 - 1e-12),
                self._frac(si, sj, self._steppers[si].x[sj]))

    def mapped_pair(self) -> np.ndarray:
        """The active mode's signal pair mapped into the patrol rectangle (the track law)."""
        (sx, jx), (sy, jy) = self._x_sig[self.mode], self._y_sig[self.mode]
        return np.array([self._map(sx, jx, self._steppers[sx].x[jx], 0),
                         self._map(sy, jy, self._steppers[sy].x[jy], 1)])

    def observe(self, t: float, pose, lag_m: float, guard_stopped: bool = False,
                held_back: bool = False) -> None:
        """Feedback from the robot for the guidance (see :meth:`Guidance.observe`)."""
        self.guidance.observe(t, pose, lag_m, guard_stopped, held_back)

    def sense(self, t: float, pose, ranges, max_range_m=None) -> None:
        """IR readings at the robot's pose for the guidance (see :meth:`Guidance.sense`)."""
        self.guidance.sense(t, pose, ranges, max_range_m)

    # ------------------------------------------------------------------ generation
    def _generate(self) -> Sample:
        c = self.config
        t = self._k * c.sample_period_s
        if self._per_sample:
            if self._k > 0:
                for stepper in self._steppers:
                    for _ in range(self._substeps):
                        stepper.step()
        else:
            due = math.floor(self._k * self._chaos_per_sample / c.chaos_step + 1e-9)
            for _ in range(due - self._chaos_steps):
                for stepper in self._steppers:
                    stepper.step()
            self._chaos_steps = max(due, self._chaos_steps)
        if self._steps_per_epoch and self._k > 0 and self._k % self._steps_per_epoch == 0:
            self._rekey(self._k // self._steps_per_epoch)
        jumped = False
        if self._k % self._steps_per_switch == 0:
            si, sj = self._switch
            self._switch_value = float(self._steppers[si].x[sj])
            new_mode = int(np.searchsorted(self._thresholds, self._switch_value, side='left'))
            jumped = new_mode != self.mode or self._k == 0
            self.mode = new_mode
        out = self.guidance.step(self, t, jumped)
        self._k += 1
        return Sample(t, float(out[0]), float(out[1]), self.mode, self._switch_value)

    def _ensure(self, t: float) -> None:
        while self._last is None or self._last.t < t:
            self._last = self._generate()
            self._pending.append(self._last)

    def advance(self, t: float) -> list[Sample]:
        """Generate up to time ``t`` and return the samples produced since the last call."""
        self._ensure(t)
        out, self._pending = self._pending, []
        return out

    def trajectory(self, duration_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(t, xy, mode)`` on the sample grid from 0 to ``duration_s``.

        Only for a fresh generator (offline evaluation); shapes (n,), (n, 2), (n,).
        """
        if self._k != 0:
            raise RuntimeError('trajectory() needs a fresh generator')
        samples = self.advance(duration_s)
        t = np.array([s.t for s in samples])
        xy = np.array([(s.x, s.y) for s in samples])
        mode = np.array([s.mode for s in samples])
        return t, xy, mode


def load_patrol_map(config: ReferenceConfig, grid: OccupancyMap | None = None
                    ) -> OccupancyMap:
    """The patrol area of ``config`` as a map, with its zones and keep-out polygons applied.

    ``grid`` (e.g. received on the ``map`` topic) comes first, then ``map.yaml_file``, then
    the ``area_*`` rectangle.
    """
    m = config.map
    if grid is None:
        if m.yaml_file:
            grid = load_map(m.yaml_file)
        elif m.use_map_topic:
            raise ConfigError('map.use_map_topic: the map has not been received yet')
        else:
            grid = OccupancyMap.rectangle(config.area_width_m, config.area_height_m)
    if m.keep_out or m.patrol_zones:
        grid = grid.with_polygons([parse_polygon(p) for p in m.keep_out],
                                  [parse_polygon(p) for p in m.patrol_zones])
    return grid


class ReferenceBuffer:
    """A sliding window over a :class:`SecureReference` for online use with a preview.

    Keeps only the samples between ``t - keep_s`` and the preview horizon, so memory stays
    constant however long the patrol runs.
    """

    def __init__(self, generator: SecureReference, keep_s: float = 1.0):
        self.generator = generator
        self.dt = generator.config.sample_period_s
        self.keep_s = keep_s
        self._t = np.empty(0)
        self._xy = np.empty((0, 2))
        self._mode = np.empty(0, dtype=int)
        self._value = np.empty(0)

    def _extend(self, t_end: float) -> None:
        new = self.generator.advance(t_end)
        if new:
            self._t = np.concatenate([self._t, [s.t for s in new]])
            self._xy = np.concatenate([self._xy, [(s.x, s.y) for s in new]])
            self._mode = np.concatenate([self._mode, [s.mode for s in new]])
            self._value = np.concatenate([self._value, [s.switching_value for s in new]])

    def window(self, t: float, horizon_s: float, dt: float
               ) -> tuple[np.ndarray, np.ndarray]:
        """Return the path at ``t, t+dt, ..., t+horizon_s``: times (n,) and points (n, 2)."""
        self._extend(t + horizon_s + self.dt)
        keep = self._t >= t - self.keep_s
        if not keep.all():
            self._t, self._xy = self._t[keep], self._xy[keep]
            self._mode, self._value = self._mode[keep], self._value[keep]
        times = t + dt * np.arange(int(round(horizon_s / dt)) + 1)
        pts = np.column_stack([np.interp(times, self._t, self._xy[:, 0]),
                               np.interp(times, self._t, self._xy[:, 1])])
        return times, pts

    def mode_at(self, t: float) -> tuple[int, float]:
        """Return the active mode and the switching value at time ``t``."""
        self._extend(t)
        i = int(np.clip(np.searchsorted(self._t, t, side='right') - 1, 0, len(self._t) - 1))
        return int(self._mode[i]), float(self._value[i])
