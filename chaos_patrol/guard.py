"""Safety guard: never drive into what the IR sensors see, whatever the controller asks.

The guard sits between the velocity command and the base (simulated or real). It looks only at
the sensors that face the direction of travel -- those whose mounting yaw is within
``cone_half_angle_rad`` of straight ahead when ``v > 0`` or straight back when ``v < 0`` -- and
takes the nearest reading ``d`` among them:

* ``d <= stop_distance_m``: linear speed 0 (state ``stopped``); turning on the spot is still
  allowed, so the controller can turn away;
* ``stop < d < slowdown_distance_m``: linear speed scaled by ``(d - stop) / (slowdown - stop)``
  but not below ``creep_speed_mps`` (state ``slowing``), so the robot closes in on the stop
  distance instead of stalling short of it;
* otherwise unchanged (state ``clear``).

A stopped direction resumes only when ``d > stop_distance_m + resume_margin_m`` (hysteresis,
so noise at the threshold does not make the robot stutter).

The two forward beams are parallel and narrow: an obstacle approached off-centre, or one beside
the robot that a curve swings into, is not in them. With the sensors' mounting positions
(``sensor_xy_m``) the guard therefore also sweeps the footprint (a disc of
``footprint_radius_m + sweep_margin_m``) along the commanded arc (constant ``v`` and ``w``) for
``slowdown_distance_m`` of travel, against the points every sensor sees (side sensors
included). ``s`` is the travel until the disc first touches a point it is closing in on; it
counts as a reading of ``s + stop_distance_m - sweep_stop_m``, so the footprint stops
``sweep_stop_m`` short of the contact and slows down over the same span as for the beams.
A point the robot moves away from never stops it, so a robot can always back or turn off.
A reading too near to resolve counts as a point at the sensor itself, which stops a side
sensor from being driven into an obstacle at its flank; a sensor latched in the blind zone
(below) counts at the distance it last resolved.

Readings follow REP 117:
``+inf`` = nothing in range, ``-inf`` = closer than the minimum range (treated as 0 m), NaN =
no reading, treated as an obstacle at 0 m when ``unknown_is_obstacle`` (fail safe).

The Sharp sensor's blind zone: below about 7 cm its output voltage falls again, so an object
that comes closer than the minimum range reads as far away (or as nothing), not as near. A
sensor whose reading jumps from near (at most ``blind_zone_m + blind_jump_m``) to more than
``blind_jump_m`` farther in one reading, or that reads "too close" (``-inf``), is therefore
*latched*: it counts as an obstacle at 0 m until the robot has moved away from it, or turned
on the spot at ``blind_release_turn_rps`` or more, for ``blind_release_steps`` of the commands
the guard let through (what was asked for does not count: a controller asks to go on with a
small turn rate, which is neither). Nothing the sensor reads releases it: in the
fold an object creeping from 4 cm to contact reads 13 cm, 16 cm, 20 cm, ... up to "nothing",
exactly like one walking away from 13 cm, so only the robot's own motion tells them apart.
Pure numpy; no ROS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from chaos_patrol.config import ConfigError, param
from chaos_patrol.ranging import hit_points

STATES = ('disabled', 'clear', 'slowing', 'stopped')


@dataclass(frozen=True)
class GuardConfig:
    """Distances and geometry of the safety guard."""

    enabled: bool = param(True, 'apply the IR safety guard to every velocity command')
    slowdown_distance_m: float = param(0.40, 'start slowing down when an obstacle in the '
                                       'direction of travel is nearer than this [m]',
                                       low=0.0, high=10.0)
    stop_distance_m: float = param(0.15, 'stop linear motion when an obstacle in the '
                                   'direction of travel is this near [m]', low=0.0, high=10.0)
    resume_margin_m: float = param(0.05, 'resume only when the obstacle is this much beyond '
                                   'the stop distance (hysteresis) [m]', low=0.0, high=1.0)
    creep_speed_mps: float = param(0.02, 'slowest speed while slowing down [m/s]',
                                   low=0.0, high=1.0)
    cone_half_angle_rad: float = param(0.8, 'sensors within this angle of the direction of '
                                       'travel are considered [rad]', low=0.0, high=math.pi)
    unknown_is_obstacle: bool = param(True, 'treat a NaN (missing) reading in the direction '
                                      'of travel as an obstacle at 0 m')
    blind_zone_m: float = param(0.10, 'the sensor\'s minimum range: closer objects read as '
                                'far (the Sharp curve folds back) [m]', low=0.0, high=1.0)
    blind_jump_m: float = param(0.10, 'a near reading that jumps farther than this in one '
                                'reading latches the sensor as blind-zone obstacle [m]',
                                low=0.01, high=1.0)
    blind_release_steps: int = param(20, 'commands let through that move away from (or '
                                     'turn on the spot before) a latched sensor and release it',
                                     low=1, high=10000)
    blind_release_turn_rps: float = param(0.3, 'the least turn rate on the spot that counts '
                                          'towards releasing a latched sensor [rad/s]',
                                          low=0.0, high=100.0)
    sweep_enabled: bool = param(True, 'also sweep the footprint along the commanded arc '
                                'against the points all sensors see (needs the sensor '
                                'positions)')
    footprint_radius_m: float = param(0.12, 'radius of the robot\'s footprint disc [m]',
                                      low=0.0, high=10.0)
    sweep_margin_m: float = param(0.02, 'margin added to the footprint for the sweep [m]',
                                  low=0.0, high=1.0)
    sweep_stop_m: float = param(0.08, 'stop when the swept footprint would touch a seen point '
                                'within this travel [m]', low=0.0, high=10.0)

    def __post_init__(self):
        if self.stop_distance_m >= self.slowdown_distance_m:
            raise ConfigError(f'stop_distance_m: {self.stop_distance_m} must be smaller than '
                              f'slowdown_distance_m ({self.slowdown_distance_m})')


class SafetyGuard:
    """Filter velocity commands against the IR readings.

    Parameters
    ----------
    config
        Guard distances.
    sensor_angles_rad : array_like, shape (n,)
        Mounting yaw of each sensor in base_link (0 = straight ahead, CCW positive), in the
        order of the ``ranges`` passed to :meth:`filter`.
    sensor_xy_m : array_like, shape (n, 2), optional
        Mounting position of each sensor in base_link [m]; without it, no footprint sweep.

    Attributes
    ----------
    state : str
        One of :data:`STATES` for the last command.
    nearest_m : float
        Nearest reading in the direction of the last command (``inf`` when turning on the
        spot or nothing is in range).
    nearest_index : int
        Sensor index of ``nearest_m`` (-1 if none).
    scale : float
        Factor applied to the linear speed of the last command.
    stops : int
        How many times the guard went into ``stopped``.
    """

    def __init__(self, config: GuardConfig, sensor_angles_rad, sensor_xy_m=None) -> None:
        angles = np.asarray(sensor_angles_rad, dtype=float).reshape(-1)
        if angles.size == 0 or not np.all(np.isfinite(angles)):
            raise ConfigError('sensor_angles_rad: expected a non-empty list of finite angles')
        self.angles = angles
        self.mounts = None
        if sensor_xy_m is not None:
            xy = np.asarray(sensor_xy_m, dtype=float)
            if xy.shape != (angles.size, 2) or not np.all(np.isfinite(xy)):
                raise ConfigError(f'sensor_xy_m: expected {angles.size} finite (x, y) '
                                  f'positions, got shape {xy.shape}')
            self.mounts = xy
        self.swept_m = math.inf
        self.config = config
        self.state = 'clear' if config.enabled else 'disabled'
        self.nearest_m = math.inf
        self.nearest_index = -1
        self.scale = 1.0
        self.stops = 0
        self._blocked = {1: False, -1: False}
        self._last = np.full(angles.shape, np.inf)
        self.latched = np.zeros(angles.shape, dtype=bool)
        self.latch_range_m = np.zeros(angles.shape)
        self._away = np.zeros(angles.shape, dtype=int)
        self._set_cones()

    def _set_cones(self) -> None:
        half = self.config.cone_half_angle_rad
        ahead = np.abs(np.angle(np.exp(1j * self.angles)))
        self._cone = {1: ahead <= half + 1e-9, -1: (math.pi - ahead) <= half + 1e-9}

    def reconfigure(self, config: GuardConfig) -> None:
        """Use new distances (keeps the blocked state)."""
        self.config = config
        self._set_cones()
        if not config.enabled:
            self.state = 'disabled'

    def nearest(self, ranges, direction: int) -> tuple[float, int]:
        """Nearest reading [m] and its sensor index among the sensors facing ``direction``.

        ``direction`` is +1 (forward) or -1 (backward); -inf and (if configured) NaN count as
        0 m, +inf as nothing.
        """
        r = np.asarray(ranges, dtype=float).reshape(-1)
        if r.shape != self.angles.shape:
            raise ValueError(f'ranges: expected {self.angles.size} readings, got {r.size}')
        d = np.where(np.isneginf(r), 0.0, r)
        d = np.where(np.isnan(d), 0.0 if self.config.unknown_is_obstacle else np.inf, d)
        d = np.where(self._cone[direction], d, np.inf)
        i = int(np.argmin(d))
        if not math.isfinite(d[i]):
            return math.inf, -1
        return float(d[i]), i

    def swept_travel(self, ranges, v: float, w: float) -> tuple[float, int]:
        """Travel [m] along the arc of (v, w) before the footprint (plus margin) touches a
        point a sensor sees and that it closes in on, and that sensor's index; (inf, -1) if
        none within ``slowdown_distance_m``."""
        cfg = self.config
        if self.mounts is None or v == 0.0:
            return math.inf, -1
        # too near to resolve: somewhere between the sensor and its minimum range, and the
        # sensor itself is the worst case
        r = np.asarray(ranges, dtype=float)
        pts, idx = hit_points(np.where(np.isneginf(r), 0.0, r), mounts_xy=self.mounts,
                              yaws=self.angles)
        if not len(pts):
            return math.inf, -1
        step = 0.01
        s = np.arange(0.0, cfg.slowdown_distance_m + step, step)
        kappa = w / abs(v)
        sign = 1.0 if v > 0.0 else -1.0
        if abs(kappa) < 1e-9:
            cx, cy = sign * s, np.zeros_like(s)
        else:
            cx = sign * np.sin(kappa * s) / kappa
            cy = sign * (1.0 - np.cos(kappa * s)) / kappa
        d = np.hypot(pts[:, 0, None] - cx[None, :], pts[:, 1, None] - cy[None, :])
        reach = cfg.footprint_radius_m + cfg.sweep_margin_m
        touch = (d[:, 1:] < reach) & (d[:, 1:] < d[:, :-1])
        hit = touch.any(axis=1)
        if not hit.any():
            return math.inf, -1
        first = np.where(hit, np.argmax(touch, axis=1), len(s))
        k = int(np.argmin(first))
        return float(s[first[k]]), int(idx[k])

    def _blind_zone(self, ranges) -> np.ndarray:
        """Readings with latched (blind-zone) sensors at 0 m; latches what it must."""
        cfg = self.config
        r = np.asarray(ranges, dtype=float).reshape(-1)
        if r.shape != self.angles.shape:
            raise ValueError(f'ranges: expected {self.angles.size} readings, got {r.size}')
        near_limit = cfg.blind_zone_m + cfg.blind_jump_m
        far = np.where(np.isnan(r), np.inf, r)
        jumped = (self._last <= near_limit) & (far > self._last + cfg.blind_jump_m)
        # where the sweep places a latched sensor's object: its last resolvable distance
        # (0 = at the sensor, for a reading too near to resolve)
        self.latch_range_m = np.where(jumped & ~self.latched, self._last, self.latch_range_m)
        self.latch_range_m = np.where(np.isneginf(r), 0.0, self.latch_range_m)
        self.latched |= jumped | np.isneginf(r)
        self._last = np.where(np.isneginf(r), 0.0, far)
        return np.where(self.latched, -np.inf, r)

    def _release(self, v: float, w: float) -> tuple[float, float]:
        """Count the command (v, w) the guard lets through towards releasing the latches:
        driving with the sensor outside the cone of travel (the motion leaves its object), or
        turning on the spot fast enough to sweep it off the object. Returns (v, w)."""
        cfg = self.config
        if v != 0.0:    # every sensor outside the cone of travel: the motion leaves it
            away = ~self._cone[1 if v > 0.0 else -1]
        else:
            away = np.full(self.angles.shape, abs(w) >= max(cfg.blind_release_turn_rps, 1e-9))
        self._away = np.where(self.latched & away, self._away + 1, 0)
        self.latched &= ~(self._away >= cfg.blind_release_steps)
        self._away[~self.latched] = 0
        return v, w

    def filter(self, v: float, w: float, ranges) -> tuple[float, float]:
        """Return the command (v [m/s], w [rad/s]) made safe for the readings ``ranges`` (n,).

        Non-finite inputs become 0.
        """
        v = float(v) if math.isfinite(v) else 0.0
        w = float(w) if math.isfinite(w) else 0.0
        cfg = self.config
        if cfg.enabled:
            ranges = self._blind_zone(ranges)
        if not cfg.enabled:
            self.state, self.scale = 'disabled', 1.0
            self.nearest_m, self.nearest_index = math.inf, -1
            return v, w
        if v == 0.0:
            self.state, self.scale = 'clear', 1.0
            self.nearest_m, self.nearest_index = math.inf, -1
            return self._release(v, w)
        direction = 1 if v > 0.0 else -1
        d, i = self.nearest(ranges, direction)
        self.swept_m = math.inf
        if cfg.sweep_enabled:
            # a latched sensor's object stays where the sensor last resolved it
            swept, j = self.swept_travel(np.where(self.latched, self.latch_range_m, ranges),
                                         v, w)
            self.swept_m = swept
            equivalent = swept + cfg.stop_distance_m - cfg.sweep_stop_m
            if equivalent < d:
                d, i = equivalent, j
        self.nearest_m, self.nearest_index = d, i
        if self._blocked[direction]:
            if d > cfg.stop_distance_m + cfg.resume_margin_m:
                self._blocked[direction] = False
        elif d <= cfg.stop_distance_m:
            self._blocked[direction] = True
            self.stops += 1
        if self._blocked[direction]:
            self.state, self.scale = 'stopped', 0.0
            return self._release(0.0, w)
        if d < cfg.slowdown_distance_m:
            span = cfg.slowdown_distance_m - cfg.stop_distance_m
            scale = max(0.0, min(1.0, (d - cfg.stop_distance_m) / span))
            speed = max(abs(v) * scale, min(abs(v), cfg.creep_speed_mps))
            self.state = 'slowing'
            self.scale = speed / abs(v)
            return self._release(direction * speed, w)
        self.state, self.scale = 'clear', 1.0
        return self._release(v, w)

    def status(self) -> dict[str, object]:
        """Key/values for diagnostics."""
        return {'guard_state': self.state, 'guard_nearest_m': self.nearest_m,
                'guard_nearest_sensor': self.nearest_index, 'guard_scale': self.scale,
                'guard_stops': self.stops, 'guard_swept_m': self.swept_m}
