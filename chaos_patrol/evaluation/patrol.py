"""Whole patrols headless: reference, controller, IR guard and simulated base on one map.

:func:`run_patrol` does in one process, faster than real time, what reference_node,
controller_node and sim_base_node do between them, with the same core code and the same
parameter files: the reference (with its feedback from the robot, so mapped guidance can
hold and re-plan), :class:`~chaos_patrol.control.base.SafeController`, the IR sensors
ray-cast on the map, the :class:`~chaos_patrol.guard.SafetyGuard` between controller and
wheels, and the simulated robot. The reference also gets the IR readings, placed from the
localised pose (mapped guidance's local obstacle layer). It counts what a patrol must never
do:

* a *collision*: the robot's footprint disc touches an occupied cell or an obstacle (counted
  once per contact);
* a *stuck event*: the robot's position stayed within ``stuck_radius_m`` of where it was
  ``stuck_after_s`` earlier (counted once per episode); ``longest_stuck_s`` is the longest
  time it stayed within ``stuck_radius_m`` of one point, stuck or not.

:class:`Walker` is an obstacle the map lacks that moves (a person crossing a door), seen by
the IR sensors and counted in the collisions like the fixed ones. The obstacle layer's
blocked cells are recorded over time.

Pure numpy; no ROS.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from chaos_patrol.config import ConfigError, build, load_yaml, merge, ros_section
from chaos_patrol.control.base import SafeController
from chaos_patrol.control.registry import ControllerSuiteConfig, make_controller
from chaos_patrol.guard import GuardConfig, SafetyGuard
from chaos_patrol.ranging import SENSOR_XY, SENSOR_YAWS, IRArray, RangingConfig
from chaos_patrol.reference import ReferenceBuffer, ReferenceConfig, SecureReference
from chaos_patrol.robot import DiffDriveSim, RobotParams, wheel_rates_from_twist


@dataclass(frozen=True)
class PatrolSetup:
    """What a patrol runs: the three nodes' sections of a parameter file."""

    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    control: ControllerSuiteConfig = field(default_factory=ControllerSuiteConfig)
    robot: RobotParams = field(default_factory=RobotParams)
    ranging: RangingConfig = field(default_factory=RangingConfig)
    guard: GuardConfig = field(default_factory=GuardConfig)
    rate_hz: float = 50.0
    preview_s: float = 0.6
    ir_rate_hz: float = 20.0
    start: tuple = (1.0, 1.0, 0.0)


def load_setup(files, changes: dict[str, Any] | None = None) -> PatrolSetup:
    """Read the node sections of ROS parameter files (later files win), as the nodes do.

    ``changes`` maps ``reference``, ``control``, ``robot``, ``ranging``, ``guard`` to nested
    overrides, e.g. ``{'reference': {'map': {'yaml_file': 'office.yaml'}}}``.
    """
    ref: dict = {}
    ctl: dict = {}
    sim: dict = {}
    for path in files:
        data = load_yaml(path)
        ref = merge(ref, ros_section(data, 'reference_node'))
        ctl = merge(ctl, ros_section(data, 'controller_node'))
        sim = merge(sim, ros_section(data, 'sim_base_node'))
    changes = dict(changes or {})
    reference = build(ReferenceConfig, merge(ref.get('reference', {}),
                                             changes.pop('reference', {})), 'reference')
    control = build(ControllerSuiteConfig, merge(ctl.get('control', {}),
                                                 changes.pop('control', {})), 'control')
    robot = build(RobotParams, merge(sim.get('robot', {}), changes.pop('robot', {})), 'robot')
    ranging = build(RangingConfig, merge(sim.get('ranging', {}), changes.pop('ranging', {})),
                    'ranging')
    guard = build(GuardConfig, merge(sim.get('guard', {}), changes.pop('guard', {})), 'guard')
    if changes:
        raise ConfigError(f'unknown section(s) {sorted(changes)}; allowed: reference, '
                          'control, robot, ranging, guard')
    start = (float(sim.get('initial_x_m', reference.start_x_m)),
             float(sim.get('initial_y_m', reference.start_y_m)),
             float(sim.get('initial_yaw_rad', 0.0)))
    return PatrolSetup(reference, control, robot, ranging, guard,
                       float(ctl.get('rate_hz', 50.0)), float(ctl.get('preview_s', 0.6)),
                       float(sim.get('ir_rate_hz', 20.0)), start)


#: the people of ``run_patrol(crossings=...)``: radius, how far ahead and to each side [m]
CROSSING_RADIUS_M, CROSSING_AHEAD_M, CROSSING_SIDE_M = 0.2, 1.2, 1.0


@dataclass(frozen=True)
class Walker:
    """A round obstacle of ``radius_m`` moving straight between keypoints ``path``
    ((t [s], x, y [m]), ...: it stands where two follow at one place), there from the first
    keypoint's time to the last's only."""

    radius_m: float
    path: tuple

    def __post_init__(self):
        keys = np.asarray(self.path, dtype=float)
        if keys.ndim != 2 or keys.shape[1] != 3 or len(keys) < 2 or \
                not np.all(np.isfinite(keys)):
            raise ConfigError(f'walker path: needs two or more finite (t, x, y), got '
                              f'{self.path!r}')
        if np.any(np.diff(keys[:, 0]) < 0.0):
            raise ConfigError(f'walker path: times must not decrease, got {keys[:, 0]}')
        if not (math.isfinite(self.radius_m) and self.radius_m > 0.0):
            raise ConfigError(f'walker radius_m: must be > 0, got {self.radius_m}')

    @classmethod
    def parse(cls, text: str) -> 'Walker':
        """From ``R,T,X,Y,T,X,Y[,...]`` (the patrol CLI's ``--walker``)."""
        try:
            v = [float(p) for p in text.split(',')]
        except ValueError:
            v = []
        if len(v) < 7 or (len(v) - 1) % 3:
            raise ConfigError(f'--walker {text!r}: expected R,T,X,Y,T,X,Y[,T,X,Y...]')
        return cls(v[0], tuple(tuple(v[i:i + 3]) for i in range(1, len(v), 3)))

    def at(self, t: float) -> np.ndarray | None:
        """The circle (cx, cy, radius) at time ``t``, or None when it is not there."""
        keys = np.asarray(self.path, dtype=float)
        if not keys[0, 0] <= t <= keys[-1, 0]:
            return None
        return np.array([np.interp(t, keys[:, 0], keys[:, 1]),
                         np.interp(t, keys[:, 0], keys[:, 2]), self.radius_m])


@dataclass
class PatrolResult:
    """What one patrol did.

    ``t`` (n,), ``pose`` (n, 3), ``ref`` (n, 2), ``state`` (n,), ``blocked_cells`` (n,)
    (the obstacle layer's) and ``watched`` (n, k) (whether each watched point is blocked)
    are recorded every ``record_period_s``; the counts cover the whole run.
    """

    duration_s: float
    t: np.ndarray
    pose: np.ndarray
    ref: np.ndarray
    state: np.ndarray
    collisions: int
    collision_time_s: float
    stuck_events: int
    longest_stuck_s: float
    guard_stops: int
    guard_stopped_s: float
    replans: int
    blocked_episodes: int
    sharp_corners: int
    wall_time_s: float
    diversions: int = 0
    error_m: np.ndarray = field(default_factory=lambda: np.empty(0))
    collision_at: list = field(default_factory=list)
    blocked_cells: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    watched: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=bool))
    ir_cleared: int = 0
    returns: int = 0

    def summary(self) -> dict[str, Any]:
        """Counts and figures for reports (JSON-friendly)."""
        err = self.error_m
        return {
            'duration_s': self.duration_s, 'collisions': self.collisions,
            'collision_time_s': round(self.collision_time_s, 3),
            'stuck_events': self.stuck_events, 'longest_stuck_s': round(self.longest_stuck_s, 2),
            'guard_stops': self.guard_stops, 'guard_stopped_s': round(self.guard_stopped_s, 2),
            'replans': self.replans, 'blocked_episodes': self.blocked_episodes,
            'sharp_corners': self.sharp_corners, 'diversions': self.diversions,
            'ir_cleared': self.ir_cleared, 'returns': self.returns,
            'blocked_cells_mean': round(float(self.blocked_cells.mean()), 1)
            if self.blocked_cells.size else 0.0,
            'blocked_cells_max': int(self.blocked_cells.max()) if self.blocked_cells.size
            else 0,
            'blocked_cells_10s': [int(b) for b in
                                  self.blocked_cells[np.isclose(np.mod(self.t + 1e-9, 10.0),
                                                                0.0, atol=1e-6)]],
            'collision_at': self.collision_at[:20],
            'tracking_error_p50_m': float(np.median(err)) if err.size else math.nan,
            'tracking_error_p99_m': float(np.quantile(err, 0.99)) if err.size else math.nan,
            'distance_m': float(np.hypot(*np.diff(self.pose[:, :2], axis=0).T).sum()),
            'real_time_factor': round(self.duration_s / max(self.wall_time_s, 1e-9), 1),
        }


def run_patrol(setup: PatrolSetup, key: bytes, duration_s: float, controller: str = '',
               seed: int = 0, record_period_s: float = 0.5, stuck_after_s: float = 30.0,
               stuck_radius_m: float = 0.1, grid=None, prepared=None, walkers=(),
               watch=None, crossings=(), crossing_speed_mps: float = 1.0) -> PatrolResult:
    """Run one patrol of ``duration_s`` on the setup's map with ``key``.

    ``controller`` overrides ``control.controller``; ``seed`` drives the sensor noise;
    ``grid``/``prepared`` reuse an already loaded map and planning grid (see
    :class:`~chaos_patrol.reference.SecureReference`); ``walkers`` are moving obstacles
    (:class:`Walker`); ``watch`` (k, 2) are points whose blocking is recorded.
    ``crossings`` are times [s] at which a person (radius 0.2 m) appears 1 m to the robot's
    left and 1.2 m ahead of it and walks straight across its way at ``crossing_speed_mps``
    to 1 m to its right, then is gone (someone stepping out of a door in front of it).
    """
    dt = 1.0 / setup.rate_hz
    n = int(round(duration_s / dt))
    rng = np.random.default_rng([seed, 11])
    sim = DiffDriveSim(setup.robot, rng, setup.start)
    ir = IRArray(setup.ranging, rng)
    guard = SafetyGuard(setup.guard, SENSOR_YAWS, SENSOR_XY)
    name = controller or setup.control.controller
    ctl = make_controller(setup.control, name)
    safe = SafeController(ctl, setup.control.limits)
    gen = SecureReference(setup.reference, key, b'', setup.start, grid=grid,
                          prepared=prepared)
    buffer = ReferenceBuffer(gen)
    r_nom, l_nom = setup.robot.wheel_radius_m, setup.robot.half_track_m
    ir_every = max(1, int(round(setup.rate_hz / setup.ir_rate_hz)))
    rec_every = max(1, int(round(record_period_s / dt)))
    n_rec = n // rec_every + 1
    rec_t, rec_pose = np.zeros(n_rec), np.zeros((n_rec, 3))
    rec_ref, rec_state = np.zeros((n_rec, 2)), np.zeros(n_rec, dtype='<U10')
    err = np.zeros(n_rec)
    watch = np.zeros((0, 2)) if watch is None else np.asarray(watch, dtype=float).reshape(-1, 2)
    rec_blocked = np.zeros(n_rec, dtype=int)
    rec_watched = np.zeros((n_rec, len(watch)), dtype=bool)
    moving = None
    walkers = list(walkers)
    crossings = sorted(float(c) for c in crossings)
    ranges = ir.ranges(sim.pose)
    collisions, in_collision, collision_time = 0, False, 0.0
    collision_at: list = []
    stuck_events, longest_stuck, stuck_since = 0, 0.0, None
    anchor_t, anchor_xy = 0.0, sim.pose[:2].copy()
    guard_stopped_s = 0.0
    blocked_episodes, last_state = 0, 'patrolling'
    wall0 = time.perf_counter()
    j = 0
    for k in range(n):
        t = k * dt
        pose = sim.pose
        meas = sim.measured_pose()
        _, ref = buffer.window(t, setup.preview_s, dt)
        result = safe.step(meas, ref, dt)
        v, w = result.command
        while crossings and crossings[0] <= t:
            crossings.pop(0)
            x, y, yaw = (float(v) for v in pose[:3])
            ahead = np.array([x, y]) + CROSSING_AHEAD_M * np.array([math.cos(yaw), math.sin(yaw)])
            side = CROSSING_SIDE_M * np.array([-math.sin(yaw), math.cos(yaw)])
            walk_s = 2.0 * CROSSING_SIDE_M / crossing_speed_mps
            walkers.append(Walker(CROSSING_RADIUS_M, ((t, *(ahead + side)),
                                                      (t + walk_s, *(ahead - side)))))
        if walkers:
            here = [c for c in (w.at(t) for w in walkers) if c is not None]
            moving = np.array(here).reshape(-1, 3)
        if k % ir_every == 0:
            ranges = ir.ranges(pose, moving)
            # hit points placed from the localised pose
            gen.sense(t, meas, ranges, setup.ranging.max_range_m)
        v, w = guard.filter(v, w, ranges)
        stopped = guard.state == 'stopped'
        if stopped:
            guard_stopped_s += dt
        lag = float(np.hypot(*(ref[0] - meas[:2])))
        gen.observe(t, meas, lag, stopped)
        state = gen.guidance.status().get('guidance_state', 'patrolling')
        if state == 'blocked' and last_state != 'blocked':
            blocked_episodes += 1
        last_state = state
        if k % rec_every == 0 and j < n_rec:
            rec_t[j], rec_pose[j], rec_ref[j], rec_state[j] = t, pose, ref[0], state
            err[j] = float(np.hypot(*(ref[0] - pose[:2])))
            layer = getattr(gen.guidance, 'layer', None)
            if layer is not None:
                rec_blocked[j] = layer.count(gen.guidance.t)
                rec_watched[j] = layer.blocked_at(watch, gen.guidance.t)
            j += 1
        sim.set_wheel_rates(*wheel_rates_from_twist(v, w, r_nom, l_nom))
        sim.step(dt)
        hit = ir.collides(sim.pose, moving)
        if hit:
            collision_time += dt
            if not in_collision:
                collisions += 1
                collision_at.append((round(t, 2), round(float(sim.pose[0]), 3),
                                     round(float(sim.pose[1]), 3)))
        in_collision = hit
        # stuck: no more than stuck_radius_m from where it was stuck_after_s ago
        xy = sim.pose[:2]
        if math.hypot(*(xy - anchor_xy)) > stuck_radius_m:
            anchor_t, anchor_xy, stuck_since = t, xy.copy(), None
        else:
            longest_stuck = max(longest_stuck, t + dt - anchor_t)
            if stuck_since is None and t + dt - anchor_t >= stuck_after_s:
                stuck_since = anchor_t
                stuck_events += 1
    end = n * dt
    status = gen.guidance.status()
    return PatrolResult(end, rec_t[:j], rec_pose[:j], rec_ref[:j], rec_state[:j], collisions,
                        collision_time, stuck_events, longest_stuck, guard.stops,
                        guard_stopped_s, int(status.get('replans', 0)), blocked_episodes,
                        int(status.get('sharp_corners', 0)), time.perf_counter() - wall0,
                        int(status.get('diversions', 0)), err[:j], collision_at,
                        rec_blocked[:j], rec_watched[:j], int(status.get('ir_cleared', 0)),
                        int(status.get('returns', 0)))
