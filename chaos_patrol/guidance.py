"""Guidance strategies: how the chaotic signals become a path the robot can drive.

The chaotic core (:mod:`chaos_patrol.reference`: systems, switching, key derivation) offers
each strategy the same view (:class:`ChaosView`): the active mode, its signal pair mapped to
the patrol rectangle, and the quantiles in [0, 1) of the mode's x and y signals and of the
switching signal. Each strategy has its own parameter section:

* ``track`` (:class:`TrackGuidance`, the paper): the path follows the mapped signal pair
  between switches; a mode change jumps or moves bumplessly. Rectangle only: it knows
  nothing of obstacles and is refused when a map is given.
* ``waypoint`` (:class:`WaypointGuidance`): the signal quantiles pick the next waypoint among
  the least recently visited cells at a preferred distance; the path walks a straight leg to
  it. Rectangle only, like ``track``.
* ``mapped`` (:class:`MappedGuidance`): the waypoints are chosen the same way (the
  ``waypoint`` section) among the reachable free cells of a map or, for the share
  ``target_fraction`` of the legs that the switching signal's quantile picks, at a point
  within ``target_radius_m`` of one of the map's targets (the signals pick the target among
  the ``target_idle_fraction`` longest unvisited, and the point among the stalest half of
  those near it); a map without targets has coverage legs only. Each leg is planned
  around the obstacles (:mod:`chaos_patrol.planning`), pulled tight and rounded into arcs
  whose turn rate at the path speed stays within ``turn_rate_max_rps``. The path runs at a
  constant speed along the curve, ramps up and down at ``accel_max_mps2``, never reverses
  and never stops at a corner. When the robot does not follow (the IR guard stopped it, or it
  made no progress for ``progress_timeout_s`` while the path ran away), the path holds
  (state ``blocked``) for ``hold_s``; then it re-plans from the robot around an obstacle of
  ``block_radius_m`` assumed just ahead of it (the cells within that radius plus the
  inflation stay blocked in the obstacle layer for ``block_memory_s``), or picks another
  waypoint when the old one cannot be reached any more (state ``re-planned``).
  The IR readings (:meth:`MappedGuidance.sense`) feed a short-memory obstacle layer
  (:class:`~chaos_patrol.planning.ObstacleLayer`): a point a sensor hits that the map does not
  explain blocks the cells within the inflation around it for ``ir_memory_s``. When newly
  blocked cells touch the curve or the route ahead, the path brakes onto a short straight
  lead-in and plans the rest of the leg around them at once (a *diversion*), before the robot
  gets there. A new map (:meth:`MappedGuidance.set_map`) re-plans the same way.

Pure numpy; no ROS.
"""

from __future__ import annotations

import abc
import math
from collections import deque
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from chaos_patrol import planning, ranging
from chaos_patrol.config import ConfigError, param
from chaos_patrol.maps import OccupancyMap

GUIDANCE_STATES = ('patrolling', 'blocked', 're-planned')
#: speed through a corner no rounded arc fits [m/s]
CRAWL_MPS = 0.02
#: spacing of the stored points of straight pieces (arcs are stored far more densely) [m]
LINE_SPACING_M = 0.25


class ChaosView(Protocol):
    """What the chaotic core offers a guidance strategy at each sample."""

    mode: int

    def mapped_pair(self) -> np.ndarray:
        """The active mode's signal pair mapped into the patrol rectangle, (2,) [m]."""

    def quantiles(self) -> tuple[float, float, float]:
        """Quantiles in [0, 1) of the mode's x signal, y signal and the switching signal."""


# ---------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class TrackConfig:
    """The paper's law: follow the mapped signal pair (``reference.track``)."""

    switching: str = param('bumpless', 'jump: follow the new signal at once (the paper); '
                           'bumpless: move towards it at speed_cap_mps',
                           choices=('jump', 'bumpless'), read_only=True)
    speed_cap_mps: float = param(0.25, 'hard cap on the path speed outside jumps [m/s]',
                                 low=0.001, high=10.0, read_only=True)


@dataclass(frozen=True)
class WaypointConfig:
    """How the chaotic signals choose waypoints (``reference.waypoint``; waypoint and mapped
    guidance)."""

    chaos_time_per_switch: float = param(1.0, 'chaos time run per switching period when '
                                         'time_scale is 0', low=0.01, high=100.0,
                                         read_only=True)
    cell_m: float = param(0.5, 'cell size of the visit memory [m]', low=0.05, high=100.0,
                          read_only=True)
    stale_fraction: float = param(0.2, 'waypoints are drawn among this fraction of the least '
                                  'recently visited cells', low=0.001, high=1.0,
                                  read_only=True)
    min_distance_m: float = param(2.0, 'nearest waypoint distance preferred [m]', low=0.0,
                                  high=1000.0, read_only=True)
    max_distance_m: float = param(6.0, 'farthest waypoint distance preferred [m]', low=0.0,
                                  high=1000.0, read_only=True)
    long_fraction: float = param(0.2, 'share of waypoints, chosen by the switching signal, '
                                 'drawn at the long-leg distances instead', low=0.0,
                                 high=1.0, read_only=True)
    long_min_distance_m: float = param(6.0, 'nearest distance of a long leg [m]', low=0.0,
                                       high=1000.0, read_only=True)
    long_max_distance_m: float = param(14.0, 'farthest distance of a long leg [m]',
                                       low=0.0, high=1000.0, read_only=True)
    retarget_on_switch: bool = param(False, 'a mode change draws a new waypoint from the new '
                                     'mode, redirecting the path', read_only=True)

    def __post_init__(self):
        if self.max_distance_m < self.min_distance_m:
            raise ConfigError(f'max_distance_m: {self.max_distance_m} must be >= '
                              f'min_distance_m ({self.min_distance_m})')
        if self.long_max_distance_m < self.long_min_distance_m:
            raise ConfigError(f'long_max_distance_m: {self.long_max_distance_m} must be >= '
                              f'long_min_distance_m ({self.long_min_distance_m})')


@dataclass(frozen=True)
class MappedConfig:
    """Legs planned through the map's free space (``reference.mapped``)."""

    lattice_m: float = param(0.1, 'node spacing of the planning lattice [m]', low=0.01,
                             high=5.0, read_only=True)
    comfort_m: float = param(0.3, 'clearance beyond the inflation a pulled-tight leg keeps '
                             'where the planned one had it [m]', low=0.0, high=10.0,
                             read_only=True)
    corner_radius_m: float = param(0.6, 'preferred radius of a rounded corner; tighter ones '
                                   'are used where it does not fit [m]', low=0.01, high=100.0,
                                   read_only=True)
    turn_rate_max_rps: float = param(1.0, 'largest turn rate the path asks for at full speed; '
                                     'tighter corners are driven slower [rad/s]', low=0.05,
                                     high=20.0, read_only=True)
    accel_max_mps2: float = param(0.3, 'largest change of the path speed (start, holds, '
                                  'tight corners) [m/s^2]', low=0.01, high=20.0,
                                  read_only=True)
    max_corner_rad: float = param(2.4, 'sharpest corner accepted where two legs meet; a '
                                  'sharper one draws another waypoint [rad]', low=0.1,
                                  high=math.pi, read_only=True)
    progress_timeout_s: float = param(3.0, 'the robot is blocked when it has moved less than '
                                      'progress_m in this time while lag_m behind [s]',
                                      low=0.1, high=600.0, read_only=True)
    progress_m: float = param(0.05, 'least movement that counts as progress [m]', low=0.0,
                              high=10.0, read_only=True)
    lag_m: float = param(0.4, 'distance behind the path from which a robot without progress '
                         'is blocked [m]', low=0.01, high=100.0, read_only=True)
    hold_s: float = param(2.0, 'how long the path holds for a blocked robot before it '
                          're-plans [s]', low=0.0, high=600.0, read_only=True)
    block_radius_m: float = param(0.35, 'radius of the obstacle assumed just ahead of a '
                                  'stuck robot; the path keeps the inflation from it [m]',
                                  low=0.01, high=10.0, read_only=True)
    block_memory_s: float = param(60.0, 'how long blocked cells stay out of the plans [s]',
                                  low=0.0, high=1e6, read_only=True)
    ir_memory_s: float = param(60.0, 'how long cells around an IR hit the map does not '
                               'explain stay out of the plans; 0 = ignore the IR [s]',
                               low=0.0, high=1e6, read_only=True)
    ir_map_tolerance_m: float = param(0.1, 'an IR hit this near an occupied map cell is the '
                                      'map itself (localisation and range error) [m]',
                                      low=0.0, high=10.0, read_only=True)
    ir_obstacle_radius_m: float = param(0.15, 'an IR hit is taken as the near side of a round '
                                        'obstacle of this radius behind it (a beam samples '
                                        'one point of an object) [m]', low=0.0, high=10.0,
                                        read_only=True)
    ir_clearing: bool = param(True, 'a reading that sees through an IR obstacle (its beam '
                              'passes within ir_obstacle_radius_m of the centre and ends '
                              'ir_map_tolerance_m beyond its far side; +inf: nothing up to '
                              'the max range) clears it at once', read_only=True)
    target_fraction: float = param(0.3, 'share of legs, chosen by the switching signal, that '
                                   'go to one of the map\'s targets instead of a stale cell '
                                   '(0: the targets are ignored)', low=0.0, high=1.0,
                                   read_only=True)
    target_idle_fraction: float = param(0.6, 'a target leg picks among this fraction of the '
                                        'targets longest unvisited (1: any target, the one '
                                        'just left included)', low=0.01, high=1.0,
                                        read_only=True)
    target_idle_power: float = param(0.0, 'a target leg draws among the '
                                     'target_idle_fraction stalest with weights (time since '
                                     'the last visit) ** this, the target a planned leg heads '
                                     'to counting as visited; 0: uniformly', low=0.0,
                                     high=10.0, read_only=True)
    target_radius_m: float = param(1.0, 'a target leg ends at a point within this distance '
                                   'of the target, drawn by the signals; being this close '
                                   'counts as a visit [m]', low=0.05, high=100.0,
                                   read_only=True)


# ---------------------------------------------------------------------- strategies
class Guidance(abc.ABC):
    """Base of the strategies: one ``step`` per path sample, in the reference's time."""

    name = ''
    #: chaos time per second when the configuration leaves time_scale at 0 (None = derive
    #: from the path speed, the track law's rule)
    chaos_time_per_s: float | None = None

    @abc.abstractmethod
    def step(self, view: ChaosView, t: float, jumped: bool) -> np.ndarray:
        """Return the path point (2,) at sample time ``t``."""

    def observe(self, t: float, pose, lag_m: float, guard_stopped: bool = False,
                held_back: bool = False) -> None:
        """Feedback from the robot (pose in the path's frame); ignored by default."""

    def sense(self, t: float, pose, ranges, max_range_m=None) -> None:
        """The IR readings (8,) [m, REP 117] at the robot's pose, and the sensors' maximum
        range (scalar or (8,), what ``+inf`` means; None: unknown); ignored by default."""

    def status(self) -> dict[str, object]:
        """Key/values for diagnostics (never anything secret)."""
        return {}


class TrackGuidance(Guidance):
    """The paper's law (see the module docstring)."""

    name = 'track'

    def __init__(self, config: TrackConfig, start, sample_period_s: float):
        self.config = config
        self.out = np.asarray(start, dtype=float)[:2].copy()
        self.dt = sample_period_s
        self.k = 0

    def step(self, view: ChaosView, t: float, jumped: bool) -> np.ndarray:
        target = view.mapped_pair()
        if self.config.switching == 'jump' and jumped and self.k > 0:
            self.out = target  # the start is no jump: the path leaves from the start point
        else:
            d = target - self.out
            dist = float(np.hypot(d[0], d[1]))
            max_step = self.config.speed_cap_mps * self.dt
            self.out = target if dist <= max_step else self.out + d * (max_step / dist)
        self.k += 1
        return self.out


class VisitMemory:
    """When each cell of a grid over the patrol area was last visited, and the waypoint draw.

    Parameters
    ----------
    lo, hi : (2,)
        Corners of the box the cells cover [m].
    config
        The waypoint section.
    candidates : (n, 2) or None
        Usable points (e.g. reachable lattice nodes); a cell is a waypoint cell when it holds
        one, and its waypoint is one of them. None: every cell of the box, any point in it.
    origin : (2,) or None
        Corner of the cell grid (default: ``lo`` rounded down to whole cells).
    """

    def __init__(self, lo, hi, config: WaypointConfig, candidates: np.ndarray | None = None,
                 origin=None):
        self.config = config
        cell = config.cell_m
        self.lo, self.hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        self.origin = np.floor(self.lo / cell) * cell if origin is None else \
            np.asarray(origin, dtype=float)
        n = np.maximum(1, np.ceil((self.hi - self.origin) / cell - 1e-9)).astype(int)
        self.n = n
        if candidates is None:
            i, j = np.meshgrid(np.arange(n[0]), np.arange(n[1]), indexing='ij')
            corner = self.origin + np.column_stack([i.ravel(), j.ravel()]) * cell
            inside = np.all((corner < self.hi) & (corner + cell > self.lo), axis=1)
            self.cell_id = (i.ravel() * n[1] + j.ravel())[inside]
            self.corner = corner[inside]
            self.centre = np.clip(self.corner + 0.5 * cell, self.lo, self.hi)
            self.points = None
        else:
            ij = np.floor((candidates - self.origin) / cell).astype(int)
            flat = ij[:, 0] * n[1] + ij[:, 1]
            order = np.argsort(flat, kind='stable')
            flat_sorted = flat[order]
            self.cell_id, first = np.unique(flat_sorted, return_index=True)
            self.points = candidates[order]
            self.first = first
            self.count = np.diff(np.append(first, len(order)))
            self.corner = self.origin + np.column_stack(
                [self.cell_id // n[1], self.cell_id % n[1]]) * cell
            # the waypoint cell's position for the distance band: its usable points' mean
            self.centre = np.add.reduceat(self.points, first) / self.count[:, None]
        self.slot = np.full(int(n[0] * n[1]), -1)
        self.slot[self.cell_id] = np.arange(len(self.cell_id))
        self.last_visit = np.full(len(self.cell_id), -np.inf)

    def visit(self, xy, t: float) -> None:
        """Mark the cell of ``xy`` visited at ``t``."""
        ij = np.floor((np.asarray(xy) - self.origin) / self.config.cell_m).astype(int)
        if 0 <= ij[0] < self.n[0] and 0 <= ij[1] < self.n[1]:
            s = self.slot[ij[0] * self.n[1] + ij[1]]
            if s >= 0:
                self.last_visit[s] = t

    def draw(self, here, ux: float, uy: float, us: float, exclude=None) -> np.ndarray:
        """The waypoint the quantiles ``ux, uy`` (cell, point) and ``us`` (band) choose.

        The switching quantile ``us`` picks the distance band (a long leg with probability
        ``long_fraction``); among the cells in that band, the stalest ``stale_fraction`` are
        candidates, ordered by index; ``ux`` picks the cell and ``uy`` (with the rest of
        ``ux``) the point inside it. ``exclude`` (bool per cell) removes cells.
        """
        c = self.config
        if us < c.long_fraction:
            near, far = c.long_min_distance_m, c.long_max_distance_m
        else:
            near, far = c.min_distance_m, c.max_distance_m
        d = np.hypot(*(self.centre - np.asarray(here, dtype=float)).T)
        usable = np.ones(len(d), dtype=bool) if exclude is None else ~exclude
        ring = np.flatnonzero((d >= near) & (d <= far) & usable)
        if len(ring) == 0:
            ring = np.flatnonzero(usable)
            if len(ring) == 0:
                ring = np.arange(len(d))
        age = self.last_visit[ring]
        limit = np.quantile(age, c.stale_fraction, method='lower')
        cand = ring[age <= limit]
        pos = min(ux, 1.0 - 1e-12) * len(cand)
        slot = cand[min(int(pos), len(cand) - 1)]
        uy = min(uy, 1.0 - 1e-12)
        if self.points is None:
            offset = np.array([pos - math.floor(pos), uy]) * c.cell_m
            return np.clip(self.corner[slot] + offset, self.lo, self.hi)
        return self.points[self.first[slot] + int(uy * self.count[slot])].copy()


class WaypointGuidance(Guidance):
    """Straight legs between chaotically drawn waypoints in the rectangle."""

    name = 'waypoint'

    def __init__(self, config: WaypointConfig, lo, hi, start, speed_mps: float,
                 sample_period_s: float, switching_period_s: float):
        self.config = config
        self.memory = VisitMemory(lo, hi, config, origin=(0.0, 0.0))
        self.out = np.asarray(start, dtype=float)[:2].copy()
        self.step_m = speed_mps * sample_period_s
        self.chaos_time_per_s = config.chaos_time_per_switch / switching_period_s
        self.waypoint: np.ndarray | None = None
        self.k = 0

    def _pick(self, view: ChaosView) -> np.ndarray:
        ux, uy, us = view.quantiles()
        return self.memory.draw(self.out, ux, uy, us)

    def step(self, view: ChaosView, t: float, jumped: bool) -> np.ndarray:
        if self.waypoint is None or (jumped and self.config.retarget_on_switch):
            self.waypoint = self._pick(view)
        if self.k > 0:
            d = self.waypoint - self.out
            dist = math.hypot(d[0], d[1])
            if dist <= self.step_m:
                self.out = self.waypoint.copy()
                self.memory.visit(self.out, t)
                self.waypoint = self._pick(view)
            else:
                self.out = self.out + d * (self.step_m / dist)
        self.memory.visit(self.out, t)
        self.k += 1
        return self.out


class MappedGuidance(Guidance):
    """Planned, rounded legs through a map's free space (see the module docstring).

    Parameters
    ----------
    config, waypoint
        The ``mapped`` and ``waypoint`` sections.
    grid
        The patrol area (keep-out and zones applied).
    inflation_m
        Least clearance of the path from obstacles [m].
    start, heading
        Where the path starts (the robot's position) and the robot's heading [rad]. The path
        starts at rest; the first waypoint is drawn again (up to seven times) while the first
        leg turns more than ``max_corner_rad`` from the heading. None: any first leg.
    speed_mps, sample_period_s, switching_period_s
        Path speed, sample spacing, chaos switching period.
    prepared
        The map's :class:`~chaos_patrol.planning.PlanningGrid`, if already prepared.

    Attributes
    ----------
    goal : (2,) or None
        The waypoint of the last planned leg.
    state : str
        One of :data:`GUIDANCE_STATES`.
    """

    name = 'mapped'

    def __init__(self, config: MappedConfig, waypoint: WaypointConfig, grid: OccupancyMap,
                 inflation_m: float, start, heading: float | None, speed_mps: float,
                 sample_period_s: float, switching_period_s: float,
                 prepared: planning.PlanningGrid | None = None):
        self.config, self.waypoint = config, waypoint
        self.planner = prepared if prepared is not None else planning.prepare(
            grid, inflation_m, config.lattice_m)
        pg = self.planner
        start = np.asarray(start, dtype=float)[:2].copy()
        node = pg.nearest_node(start, max_m=max(1.0, 4 * pg.lattice_m))
        if node < 0 or grid.occupied_at(start):
            raise ConfigError(f'start position ({start[0]:.2f}, {start[1]:.2f}) is on an '
                              f'occupied or unknown cell of map {grid.name!r}, or not within '
                              f'1 m of free space that keeps {pg.inflation_m} m from its '
                              'obstacles (is the robot localised in the map frame?)')
        self.component = int(pg.component[node])
        reachable = pg.component == self.component
        self.reachable = reachable
        x0, y0, x1, y1 = grid.bounds()
        self.memory = VisitMemory((x0, y0), (x1, y1), waypoint, pg.node_xy[reachable])
        self.target_xy = np.zeros((0, 2))
        self.target_visit = np.zeros(0)
        self.target_claim = np.zeros(0)
        self._set_targets(grid)
        self.target_legs = 0
        self._to_target = False
        self._leg_target = self._drawn_target = -1
        self.speed = speed_mps
        self.dt = sample_period_s
        self.chaos_time_per_s = waypoint.chaos_time_per_switch / switching_period_s
        self.r_min = speed_mps / config.turn_rate_max_rps
        radii = [config.corner_radius_m]
        while radii[-1] / 2.0 > self.r_min:
            radii.append(radii[-1] / 2.0)
        radii.append(self.r_min)
        # tighter than r_min is driven slower, down to a crawl
        radii += [self.r_min / 2.0, self.r_min / 4.0, self.r_min / 8.0]
        self.radii = sorted(set(radii), reverse=True)
        # arcs stored at about one sample's travel, so the samples turn smoothly
        self.spacing = max(1e-3, min(0.005, speed_mps * sample_period_s))
        self.layer = planning.ObstacleLayer(grid)
        self._layer_seen = 0
        self._map_changed = False
        self._blocked_cache: tuple | None = None
        self.heading0 = heading
        # walker: dense committed points ahead, cumulative length, speed limits
        self.pts = start[None, :].copy()
        self.cum = np.zeros(1)
        self.limits: deque = deque()   # (s_from, s_to, v_max) along the committed curve
        self.s = 0.0                    # arc length walked since the (re)start [m]
        self.v = 0.0
        self.route: list[np.ndarray] = [start.copy()]
        self.goal: np.ndarray | None = None
        self.out = start.copy()
        self.t = 0.0
        self.state = 'patrolling'
        self.state_since = 0.0
        self.replans = 0
        self.redraws = 0
        self.sharp_corners = 0
        self.legs = 0
        self.failed_plans = 0
        self.forgotten = 0
        self.diversions = 0
        self.ir_hits = 0
        self._cleared_before = 0   # stamps cleared by beams on the layers of earlier maps
        self.history: deque = deque()
        self.hold = False
        self._replan_from: tuple | None = None
        # the waypoint a diversion gave up (cut off by blocks), and the layer's clearings seen
        self._dropped_goal: np.ndarray | None = None
        self._detour_end: np.ndarray | None = None   # until the path gets there
        self._cleared_seen = 0
        self.returns = 0   # re-plans back to a dropped waypoint once beams cleared the way

    def _set_targets(self, grid: OccupancyMap) -> None:
        """The map's targets a leg can end at: the reachable nodes near each (targets with
        none are left out of the draw). A target at the place of one before keeps its last
        visit and claim."""
        nodes = self.planner.node_xy[self.reachable]
        old_xy, old_visit = self.target_xy, self.target_visit
        old_claim = self.target_claim
        self.target_xy = np.zeros((0, 2))
        self.target_points: list[np.ndarray] = []
        for g in grid.targets if self.config.target_fraction > 0.0 else ():
            xy = np.array([g.x, g.y])
            close = nodes[np.hypot(*(nodes - xy).T) <= self.config.target_radius_m]
            if len(close):
                self.target_xy = np.vstack([self.target_xy, xy])
                self.target_points.append(close)
        self.target_visit = np.full(len(self.target_xy), -np.inf)
        self.target_claim = np.full(len(self.target_xy), -np.inf)   # planned legs' targets
        for i, xy in enumerate(self.target_xy):
            same = np.flatnonzero(np.hypot(*(old_xy - xy).T) < 1e-6) if len(old_xy) else []
            if len(same):
                self.target_visit[i] = old_visit[same[0]]
                self.target_claim[i] = old_claim[same[0]]
        self.target_slots = [self.memory.slot[self._cell_indices(p)] for p in self.target_points]

    # ------------------------------------------------------------------ planning
    def blocked_nodes(self) -> np.ndarray:
        """Bool per lattice node: left out of the plans now (the obstacle layer)."""
        # cached until the layer changes or its next block expires (status asks every step)
        key = (id(self.layer), self.layer.version)
        cache = self._blocked_cache
        if cache is None or cache[0] != key or not cache[1] <= self.t < cache[2]:
            until = self.layer.until[np.ix_(self.planner.node_rows, self.planner.node_cols)]
            until = until.reshape(-1)
            mask = until > self.t
            expiry = float(until[mask].min()) if mask.any() else math.inf
            cache = self._blocked_cache = (key, self.t, expiry, mask)
        return cache[3]

    def _blocked_nodes(self) -> np.ndarray | None:
        blocked = self.blocked_nodes()
        return blocked if blocked.any() else None

    def _in_block(self, points) -> np.ndarray:
        """True for points (n, 2) on cells that are still remembered as blocked."""
        return self.layer.blocked_at(np.asarray(points, dtype=float).reshape(-1, 2), self.t)

    def _usable(self, points) -> bool:
        """All points keep the inflation and stay out of the blocked areas."""
        return bool(self.planner.is_free(points).all() and not self._in_block(points).any())

    def _plan_leg(self, view: ChaosView, origin, heading) -> np.ndarray | None:
        """Draw waypoints until one gives a leg that leaves ``origin`` gently; its vertices."""
        blocked = self._blocked_nodes()
        exclude = None
        fallback = None
        ux, uy, us = view.quantiles()
        # the switching quantile chooses the kind of leg: a target or a stale cell (whose
        # band the rest of the quantile chooses)
        frac = self.config.target_fraction if len(self.target_xy) else 0.0
        to_target = us < frac
        self._to_target = to_target
        us = us / frac if to_target else (us - frac) / (1.0 - frac)
        self._leg_target = -1
        fallback_target = -1
        for attempt in range(8):
            ux, uy, _ = view.quantiles()
            if attempt:  # later draws: shift the quantiles by the golden ratio
                ux = (ux + 0.6180339887 * attempt) % 1.0
                uy = (uy + 0.3819660113 * attempt) % 1.0
            if to_target:
                goal = self._draw_target(ux, uy)
                self._leg_target = self._drawn_target
            else:
                goal = self.memory.draw(origin, ux, uy, us, exclude)
            path = self.planner.plan(origin, goal, blocked)
            if path is None:
                self.failed_plans += 1
                cell = self.memory.slot[self._cell_index(goal)]
                if cell >= 0 and not to_target:
                    exclude = np.zeros(len(self.memory.cell_id), dtype=bool) \
                        if exclude is None else exclude
                    exclude[cell] = True
                continue
            legs = planning.shortcut(self.planner, path, self.config.comfort_m,
                                     self._in_block if blocked is not None else None)
            if len(legs) < 2:
                continue
            if fallback is None:
                fallback, fallback_target = legs, self._leg_target
            if heading is None:
                return legs
            d = legs[1] - legs[0]
            turn = abs(math.remainder(math.atan2(d[1], d[0]) - heading, 2 * math.pi))
            if turn <= self.config.max_corner_rad:
                return legs
            self.redraws += 1
        self._leg_target = fallback_target
        return fallback

    def _draw_target(self, ux: float, uy: float) -> np.ndarray:
        """A point near the target that ``ux`` picks among the ``target_idle_fraction``
        longest unvisited ones, uniformly or (``target_idle_power`` > 0) weighted by their
        idle time, a target the planned path already heads to counting as visited when that
        leg was planned; ``uy`` picks the point."""
        visit = np.maximum(self.target_visit, self.target_claim)
        order = np.argsort(visit, kind='stable')
        n = max(1, math.ceil(self.config.target_idle_fraction * len(order) - 1e-9))
        power = self.config.target_idle_power
        if power > 0.0:
            idle = self.t - np.maximum(visit[order[:n]], 0.0) + 1.0
            weight = np.cumsum(idle ** power)
            k = order[min(int(np.searchsorted(weight / weight[-1], ux, side='right')), n - 1)]
        else:
            k = order[min(int(ux * n), n - 1)]
        self._drawn_target = int(k)
        points = self.target_points[k]
        # among the stalest half of the points near it (the visit also covers)
        age = self.memory.last_visit[self.target_slots[k]]
        stale = points[age <= np.quantile(age, 0.5, method='lower')]
        return stale[min(int(uy * len(stale)), len(stale) - 1)].copy()

    def _cell_indices(self, xy) -> np.ndarray:
        """Flat visit-memory cell index of each point (n, 2) (clipped to the grid)."""
        ij = np.floor((np.asarray(xy) - self.memory.origin) / self.waypoint.cell_m).astype(int)
        n = self.memory.n
        return np.clip(ij[:, 0], 0, n[0] - 1) * n[1] + np.clip(ij[:, 1], 0, n[1] - 1)

    def _cell_index(self, xy) -> int:
        ij = np.floor((np.asarray(xy) - self.memory.origin) / self.waypoint.cell_m).astype(int)
        return int(np.clip(ij[0], 0, self.memory.n[0] - 1) * self.memory.n[1] +
                   np.clip(ij[1], 0, self.memory.n[1] - 1))

    def _extend_route(self, view: ChaosView) -> bool:
        """Append the next leg to the route; False if no waypoint can be reached."""
        origin = self.route[-1]
        heading = None
        if len(self.route) >= 2:
            d = self.route[-1] - self.route[-2]
            heading = math.atan2(d[1], d[0])
        elif self.heading0 is not None:
            heading = self.heading0
        legs = self._plan_leg(view, origin, heading)
        if legs is None and self._blocked_nodes() is not None:
            # walled in by remembered blocks: forget them rather than stand still for good
            self.layer.clear()
            self._layer_seen = self.layer.version
            self.forgotten += 1
            legs = self._plan_leg(view, origin, heading)
        if legs is None:
            return False
        self.legs += 1
        self.target_legs += int(self._to_target)
        if self._to_target and self._leg_target >= 0 and self.config.target_idle_power > 0.0:
            # the weighted draw would pick this, the stalest, again before the robot is there
            self.target_claim[self._leg_target] = self.t
        self.goal = legs[-1]
        self.route.extend(legs[1:])
        return True

    def _append(self, points: np.ndarray, v_max: float) -> None:
        if not len(points):
            return
        seg = np.hypot(*np.diff(np.vstack([self.pts[-1:], points]), axis=0).T)
        s0 = self.cum[-1]
        cum = s0 + np.cumsum(seg)
        self.pts = np.vstack([self.pts, points])
        self.cum = np.concatenate([self.cum, cum])
        if v_max < self.speed:
            self.limits.append((s0, cum[-1], v_max))

    def _commit(self, view: ChaosView) -> bool:
        """Commit the next straight piece and rounded corner to the walker's curve."""
        while len(self.route) < 3:
            if not self._extend_route(view):
                return False
        a, v, b = self.route[0], self.route[1], self.route[2]
        room_in = float(np.hypot(*(v - a)))
        room_out = 0.5 * float(np.hypot(*(b - v)))
        done = None
        for radius in self.radii:
            f = planning.fillet(a, v, b, radius, room_in, room_out)
            if f is None:
                continue
            p_in, p_out, centre, turn = f
            if centre is None:
                done = (p_in, p_out, None, radius)
                break
            arc = planning.arc_points(p_in, centre, turn, radius, self._arc_spacing(radius))
            if self._usable(arc):
                done = (p_in, p_out, arc, radius)
                break
        if done is None:
            pivot = self._pivot(a, v, b)
            if pivot is not None:
                arc, radius = pivot
                self._append(planning.line_points(self.pts[-1], v, LINE_SPACING_M), self.speed)
                self._append(arc[1:], min(self.speed, self.config.turn_rate_max_rps * radius))
                self.route = [arc[-1].copy()] + self.route[2:]
                return True
            # no arc fits at all: crawl through the corner point itself
            self.sharp_corners += 1
            self._append(planning.line_points(self.pts[-1], v, LINE_SPACING_M), self.speed)
            self.limits.append((self.cum[-1] - 1e-3, self.cum[-1] + 1e-3, CRAWL_MPS))
            self.route = [np.asarray(v, dtype=float)] + self.route[2:]
            return True
        p_in, p_out, arc, radius = done
        self._append(planning.line_points(self.pts[-1], p_in, LINE_SPACING_M), self.speed)
        if arc is not None:
            self._append(arc[1:], min(self.speed, self.config.turn_rate_max_rps * radius))
        self.route = [np.asarray(p_out, dtype=float)] + self.route[2:]
        return True

    def _arc_spacing(self, radius: float) -> float:
        """Spacing of an arc's stored points: at most one sample's travel at the arc's speed
        (a tight arc is driven slower), so the heading turns at every sample, not in steps."""
        v = min(self.speed, self.config.turn_rate_max_rps * radius)
        return max(1e-4, min(self.spacing, v * self.dt))

    def _pivot(self, a, v, b):
        """A turn that starts at the corner ``v`` itself and swings out (a U-turn at a dead
        end): the arc and its radius, or None if none is free.

        The arc turns until it heads straight at ``b`` (a few fixed-point steps).
        """
        u1 = (v - a) / max(float(np.hypot(*(v - a))), 1e-12)
        heading = math.atan2(u1[1], u1[0])
        d = b - v
        turn = math.remainder(math.atan2(d[1], d[0]) - heading, 2 * math.pi)
        for radius in self.radii:
            side = math.copysign(1.0, turn) if turn else 1.0
            centre = v + side * radius * np.array([-u1[1], u1[0]])
            phi = turn
            for _ in range(4):
                a0 = heading - side * math.pi / 2
                end = centre + radius * np.array([math.cos(a0 + phi), math.sin(a0 + phi)])
                d = b - end
                if float(np.hypot(*d)) < 2 * radius:
                    break
                phi = math.remainder(math.atan2(d[1], d[0]) - heading, 2 * math.pi)
                if phi * side < 0:
                    phi += side * 2 * math.pi
            else:
                arc = planning.arc_points(v, centre, phi, radius,
                                          self._arc_spacing(radius))
                if self._usable(arc) and \
                        self.planner.segment_clearance(arc[-1], b) >= self.planner.inflation_m:
                    return arc, radius
        return None

    # ------------------------------------------------------------------ walking
    def _speed_cap(self, s: float) -> float:
        """Largest speed at arc length ``s`` that can still meet every limit ahead."""
        a = self.config.accel_max_mps2
        cap = self.speed
        for s0, s1, v_lim in self.limits:
            if s1 < s:
                continue
            if s0 <= s:
                cap = min(cap, v_lim)
            else:
                cap = min(cap, math.sqrt(v_lim * v_lim + 2.0 * a * (s0 - s)))
        return cap

    def step(self, view: ChaosView, t: float, jumped: bool) -> np.ndarray:
        self.t = t
        if self._replan_from is not None:
            self._restart(view, *self._replan_from)
            self._replan_from = None
        elif jumped and self.waypoint.retarget_on_switch and len(self.route) > 2:
            self.route = self.route[:2]   # the next corner stays; the rest is redrawn
        if self._map_changed or self.layer.version != self._layer_seen:
            self._layer_seen = self.layer.version
            if self._map_changed or self._ahead_blocked():
                self._divert(view)
            elif self.layer.cleared != self._cleared_seen and self._dropped_goal is not None:
                self._return_to_dropped_goal(view)
            self._cleared_seen = self.layer.cleared
            self._map_changed = False
        a = self.config.accel_max_mps2
        horizon = self.speed * 1.0 + 0.5
        while self.cum[-1] - self.s < horizon:
            if not self._commit(view):
                break
        target_v = 0.0 if self.hold else self._speed_cap(self.s)
        self.v = min(target_v, self.v + a * self.dt) if target_v >= self.v else \
            max(target_v, self.v - a * self.dt)
        self.s = min(self.s + self.v * self.dt, self.cum[-1])
        k = int(np.searchsorted(self.cum, self.s, side='right'))
        if k >= len(self.cum):
            self.out = self.pts[-1].copy()
        else:
            k = max(k, 1)
            f = (self.s - self.cum[k - 1]) / max(self.cum[k] - self.cum[k - 1], 1e-12)
            self.out = self.pts[k - 1] + f * (self.pts[k] - self.pts[k - 1])
        self._trim(k)
        if self._dropped_goal is not None and (self._detour_end is None or float(np.hypot(
                *(self.out - self._detour_end))) <= self.planner.lattice_m):
            self._dropped_goal = None   # the detour is done: the patrol goes on from here
        self.memory.visit(self.out, t)
        if len(self.target_xy):
            d = np.hypot(*(self.target_xy - self.out).T)
            self.target_visit[d <= self.config.target_radius_m] = t
        return self.out

    def _trim(self, k: int) -> None:
        """Forget the curve behind the walker (memory stays bounded)."""
        if k > 2000:
            cut = k - 1
            self.pts = self.pts[cut:]
            self.cum = self.cum[cut:]
            while self.limits and self.limits[0][1] < self.cum[0]:
                self.limits.popleft()

    def _restart(self, view: ChaosView, xy, heading: float) -> None:
        """Start a new route at the robot's position (after a block)."""
        xy = np.asarray(xy, dtype=float)
        self.pts = xy[None, :].copy()
        self.cum = np.zeros(1)
        self.limits.clear()
        self.s = 0.0
        self.v = 0.0
        self.route = [xy]
        self.heading0 = None   # the robot faces what blocked it: any way out will do
        self.out = xy.copy()
        self._dropped_goal = None

    # ------------------------------------------------------------------ diversions
    def _ahead_blocked(self) -> bool:
        """True if the committed curve ahead of the walker or the route after it touches a
        blocked cell (or, after a map change, leaves the free space)."""
        k = max(int(np.searchsorted(self.cum, self.s, side='right')) - 1, 0)
        pts = [self.pts[k:]]
        for a, b in zip(self.route[:-1], self.route[1:]):
            pts.append(planning._samples(a, b, self.planner.grid.resolution))
        pts = np.vstack(pts)
        return bool(self._in_block(pts).any() or not self.planner.is_free(pts).all())

    def _truncate(self, s_cut: float) -> None:
        """End the committed curve at arc length ``s_cut``."""
        j = int(np.searchsorted(self.cum, s_cut, side='right'))
        if j >= len(self.cum):
            return
        j = max(j, 1)
        f = (s_cut - self.cum[j - 1]) / max(self.cum[j] - self.cum[j - 1], 1e-12)
        end = self.pts[j - 1] + f * (self.pts[j] - self.pts[j - 1])
        self.pts = np.vstack([self.pts[:j], end])
        self.cum = np.append(self.cum[:j], s_cut)
        self.limits = deque((a, min(b, s_cut), v) for a, b, v in self.limits if a < s_cut)

    def _return_to_dropped_goal(self, view: ChaosView) -> None:
        """Beams cleared blocks: if the waypoint a diversion gave up can be reached again,
        re-plan the rest of the leg back to it (through the door that was blocked)."""
        goal = self._dropped_goal
        if not self._usable(goal[None, :]) or self.planner.nearest_node(
                goal, self.component, max_m=0.5 * self.planner.lattice_m) < 0 or \
                self.planner.plan(self.pts[-1], goal, self._blocked_nodes()) is None:
            return   # still cut off: the next clearing tries again, while the detour lasts
        self._dropped_goal = None
        self.returns += 1
        self._divert(view, goal, cut=True)

    def _divert(self, view: ChaosView, goal: np.ndarray | None = None,
                cut: bool = False) -> None:
        """Re-plan the rest of the leg from just ahead of the walker, around what is blocked
        now: brake onto the committed curve, run a short straight lead-in along its tangent
        (so the first new corner is rounded), then plan to the same waypoint (``goal`` if
        given; another one when it cannot be reached). ``cut``: end the committed curve as
        soon as the brakes allow even where it is free (turning back to ``goal``)."""
        a = self.config.accel_max_mps2
        k = max(int(np.searchsorted(self.cum, self.s, side='right')) - 1, 0)
        ahead = self.pts[k:]
        bad = self._in_block(ahead) | ~self.planner.is_free(ahead)
        if bad.any() or cut:
            # stop short of the first blocked point if the brakes allow; never behind the walker
            brake = self.v * self.v / (2.0 * a) + self.v * self.dt
            self._truncate(self.s + brake)
        origin = self.pts[-1].copy()
        d = self.pts[-1] - self.pts[-2] if len(self.pts) >= 2 else None
        heading = None
        if d is not None and float(np.hypot(*d)) > 1e-9:
            heading = math.atan2(d[1], d[0])
        if goal is None:
            goal = self.goal if len(self.route) > 1 else None   # the waypoint still ahead
        wanted = goal
        if goal is not None and (not self._usable(goal[None, :]) or self.planner.nearest_node(
                goal, self.component, max_m=0.5 * self.planner.lattice_m) < 0):
            # drawn on the old map (now in an obstacle, or cut off from here), or blocked
            # now: the leg draws another
            goal = None
        self.route = [origin]
        if heading is not None:
            u = np.array([math.cos(heading), math.sin(heading)])
            for lead in (0.4, 0.2, 0.1):
                end = origin + lead * u
                if self._usable(planning._samples(origin, end, self.planner.grid.resolution)):
                    self.route.append(end)
                    break
        lead_in = len(self.route) > 1
        start = self.route[-1]
        legs = None
        if goal is not None and float(np.hypot(*(goal - start))) > self.planner.lattice_m:
            blocked = self._blocked_nodes()
            path = self.planner.plan(start, goal, blocked)
            if path is not None:
                legs = planning.shortcut(self.planner, path, self.config.comfort_m,
                                         self._in_block if blocked is not None else None)
                if len(legs) < 2:
                    legs = None
        if legs is None:
            legs = self._plan_leg(view, start, heading)
        if legs is None and self._blocked_nodes() is not None:
            self.layer.clear()
            self._layer_seen = self.layer.version
            self.forgotten += 1
            legs = self._plan_leg(view, start, heading)
        if legs is not None:
            self.goal = legs[-1]
            self.route.extend(legs[1:])
        # a waypoint given up for blocks (the first, if detours follow one another): beams
        # that clear them may lead back to it
        if wanted is not None and self._dropped_goal is None and (
                legs is None or float(np.hypot(*(legs[-1] - wanted))) > 1e-9):
            self._dropped_goal = wanted.copy()
        self._detour_end = self.goal
        if heading is not None and not lead_in:
            # no lead-in: the turn onto the new leg happens at the origin, crawled through
            self.limits.append((self.cum[-1] - 1e-3, self.cum[-1] + 1e-3, CRAWL_MPS))
        self.diversions += 1

    def sense(self, t: float, pose, ranges, max_range_m=None) -> None:
        """IR readings (8,) [m, REP 117] at the robot's pose (x, y, yaw) in the map frame.

        Hits farther than ``ir_map_tolerance_m`` from every occupied map cell are obstacles
        the map lacks. Each is taken as the near side of a round obstacle of
        ``ir_obstacle_radius_m``; the cells within that radius plus the inflation of its
        centre are blocked for ``ir_memory_s`` (never the robot's own place: the radius
        stays a lattice step short of it).

        With ``ir_clearing``, first every valid reading clears the IR obstacles it sees
        through: its beam passes within ``ir_obstacle_radius_m`` of one's centre and ends
        ``ir_map_tolerance_m`` beyond that disc (``+inf`` ends at ``max_range_m``; ``-inf``
        and NaN clear nothing). A beam beside an obstacle, through its inflation only,
        clears nothing, nor does any beam clear an obstacle that a reading of the same set
        hits, or the blocks where the robot got stuck (no beam saw those).
        """
        c = self.config
        pose = np.asarray(pose, dtype=float)
        if c.ir_memory_s <= 0.0 or not np.all(np.isfinite(pose[:3])):
            return
        starts, ends, idx, hit = ranging.beam_segments(ranges, pose, max_range_m)
        pts, idx = ends[hit], idx[hit]      # the hit points (as ranging.hit_points gives)
        if len(pts):
            new = self.planner.clearance_at(pts) > c.ir_map_tolerance_m
            pts, idx = pts[new], idx[new]
        now = max(t, self.t)   # blocks expire on the path's clock, which runs ahead
        if c.ir_clearing and len(self.layer) and len(starts):
            # an obstacle a reading hits now stays, whatever the other beams see
            self.layer.clear_beams(starts, ends, c.ir_map_tolerance_m, now, pts)
        if not len(pts):
            return
        self.ir_hits += len(pts)
        # the obstacle's assumed centre: its radius further along the beam
        yaw = pose[2] + ranging.SENSOR_YAWS[idx]
        centres = pts + c.ir_obstacle_radius_m * np.column_stack([np.cos(yaw), np.sin(yaw)])
        gap = np.hypot(centres[:, 0] - pose[0], centres[:, 1] - pose[1]) - \
            self.planner.lattice_m
        radius = np.minimum(c.ir_obstacle_radius_m + self.planner.inflation_m, gap)
        self.layer.mark(centres, radius, now + c.ir_memory_s, now, c.ir_obstacle_radius_m)

    def set_map(self, grid: OccupancyMap, prepared: planning.PlanningGrid | None = None
                ) -> None:
        """Patrol ``grid`` from now on: the rest of the current leg is re-planned at the
        next step. Raises ConfigError (and keeps the old map) if the path's current point
        is not near the new map's free space."""
        pg = prepared if prepared is not None else planning.prepare(
            grid, self.planner.inflation_m, self.config.lattice_m)
        node = pg.nearest_node(self.out, max_m=max(1.0, 4 * pg.lattice_m))
        if node < 0:
            raise ConfigError(f'map {grid.name!r}: the path\'s point ({self.out[0]:.2f}, '
                              f'{self.out[1]:.2f}) is not within 1 m of its free space')
        old = self.memory
        self.planner = pg
        self.component = int(pg.component[node])
        self.reachable = pg.component == self.component
        x0, y0, x1, y1 = grid.bounds()
        self.memory = VisitMemory((x0, y0), (x1, y1), self.waypoint, pg.node_xy[self.reachable])
        # the visits so far carry over, cell by cell
        for i, centre in enumerate(self.memory.centre):
            ij = np.floor((centre - old.origin) / self.waypoint.cell_m).astype(int)
            if 0 <= ij[0] < old.n[0] and 0 <= ij[1] < old.n[1]:
                slot = old.slot[ij[0] * old.n[1] + ij[1]]
                if slot >= 0:
                    self.memory.last_visit[i] = old.last_visit[slot]
        self._set_targets(grid)
        layer = planning.ObstacleLayer(grid)
        layer.carry_over(self.layer, self.t)
        self._cleared_before += self.layer.cleared
        self._cleared_seen = 0
        self.layer = layer
        self._layer_seen = self.layer.version
        self._map_changed = True

    # ------------------------------------------------------------------ feedback
    def observe(self, t: float, pose, lag_m: float, guard_stopped: bool = False,
                held_back: bool = False) -> None:
        """Robot pose (x, y, yaw) at time ``t`` and its distance ``lag_m`` from the path.

        ``guard_stopped``: the IR guard stops the robot; ``held_back``: a progress governor
        holds the path back for the robot (the lag then shows as a slowed path, not as
        distance). Drives the state machine patrolling -> blocked -> re-planned ->
        patrolling.
        """
        c = self.config
        pose = np.asarray(pose, dtype=float)
        if not np.all(np.isfinite(pose[:2])):
            return
        self.history.append((t, pose[0], pose[1]))
        while len(self.history) > 2 and self.history[1][0] <= t - c.progress_timeout_s:
            self.history.popleft()
        t0, x0, y0 = self.history[0]
        window = t - t0 >= c.progress_timeout_s - 1e-9
        moved = math.hypot(pose[0] - x0, pose[1] - y0)
        stalled = window and moved < c.progress_m
        if self.state in ('patrolling', 're-planned'):
            # after a re-plan the robot first turns away: the guard may stop its forward
            # motion meanwhile, so for progress_timeout_s only a lack of progress counts
            grace = self.state == 're-planned' and t - self.state_since < c.progress_timeout_s
            if self.state == 're-planned' and not grace and lag_m < c.lag_m:
                self._set_state('patrolling', t)
            if (guard_stopped and not grace) or (stalled and (lag_m > c.lag_m or held_back)):
                self.hold = True
                self._set_state('blocked', t)
        elif self.state == 'blocked':
            if lag_m < 0.5 * c.lag_m and not guard_stopped and not held_back:
                self.hold = False
                self._set_state('patrolling', t)
            elif t - self.state_since >= c.hold_s:
                heading = float(pose[2]) if len(pose) > 2 else 0.0
                centre = pose[:2] + (self.planner.inflation_m + c.block_radius_m) * \
                    np.array([math.cos(heading), math.sin(heading)])
                reach = c.block_radius_m + self.planner.inflation_m
                now = max(t, self.t)
                self.layer.mark(centre[None, :], reach, now + c.block_memory_s, now)
                self._layer_seen = self.layer.version   # the restart avoids them anyway
                self._replan_from = (pose[:2].copy(), heading)
                self.replans += 1
                self.hold = False
                self.history.clear()
                self._set_state('re-planned', t)

    def _set_state(self, state: str, t: float) -> None:
        self.state, self.state_since = state, t

    def status(self) -> dict[str, object]:
        return {'guidance_state': self.state, 'replans': self.replans,
                'legs': self.legs, 'target_legs': self.target_legs,
                'sharp_corners': self.sharp_corners,
                'blocked_nodes': int(self.blocked_nodes().sum()),
                'diversions': self.diversions, 'returns': self.returns,
                'ir_hits': self.ir_hits,
                'ir_cleared': self.layer.cleared + self._cleared_before}
