"""Security evaluation: coverage and unpredictability of the secure path against baselines.

For a given area, speed, footprint and duration the evaluation generates, for each of
``n_keys`` evaluation keys (derived from ``seed``; they are test keys, not secrets), the
secure chaotic path and each baseline, and reports

* coverage over time, mean and worst idleness, occupancy entropy (:mod:`.coverage`);
* the skill of the observers of :mod:`.observers` at each horizon;
* the key sensitivity: one flipped key bit, and how soon the two paths are a quarter of the
  area apart;
* the capture probability of the weakest target against each intruder of :mod:`.intruders`
  and against the best of them, for each attack duration, with 95 % intervals over the keys
  (the adversarial-patrolling view; the observer skills above are the secondary view).

Nothing here reads a key file: the reported numbers are statistics of paths, never keys,
initial conditions or tables. Pure numpy/scipy; plotting lives in :mod:`.security_cli`.
"""

from __future__ import annotations

import dataclasses
import functools
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, TextIO

import numpy as np

from chaos_patrol import keys
from chaos_patrol.config import ConfigError, build, load_yaml, merge, param, ros_section, to_dict
from chaos_patrol.evaluation import baselines as bl
from chaos_patrol.evaluation import coverage as cov
from chaos_patrol.evaluation import intruders as itr
from chaos_patrol.evaluation import observers as obs
from chaos_patrol.evaluation import reach
from chaos_patrol.maps import resolve_map_file, shipped_map_dirs
from chaos_patrol.reference import ReferenceConfig, SecureReference

CHAOTIC = 'chaotic'


#: What the issue-5 rectangle scenario changes in the shipped design (config/sim.yaml's
#: reference section): straight legs in the rectangle instead of planned ones on a map, and a
#: margin of half a footprint. Everything else (chaos, switching, waypoint section) is the
#: shipped design's.
RECTANGLE_CHANGES: dict[str, Any] = {'guidance': 'waypoint', 'margin_m': 0.25}


def shipped_file(name: str) -> Path | None:
    """The package's parameter file ``name`` (config/ next to the shipped maps), or None."""
    for folder in shipped_map_dirs():
        if (folder.parent / name).is_file():
            return folder.parent / name
    return None


def design_files(map_file: str = '') -> list[str]:
    """The parameter files whose reference_node section is the shipped design on
    ``map_file``: config/sim.yaml, and the overlay config/sim_<map>.yaml that a shipped map
    has (``scripts/dev.sh demo --params config/sim.yaml --params config/sim_office.yaml``)
    when its ``reference.map.yaml_file`` is that same map."""
    base = shipped_file('sim.yaml')
    if base is None:
        raise ConfigError('config/sim.yaml: not found next to the shipped maps '
                          f'{[str(d) for d in shipped_map_dirs()]}')
    files = [str(base)]
    if map_file:
        overlay = shipped_file(f'sim_{Path(map_file).stem}.yaml')
        if overlay is not None:
            named = ros_section(load_yaml(overlay), 'reference_node').get(
                'reference', {}).get('map', {}).get('yaml_file', '')
            if named and resolve_map_file(named).resolve() == \
                    resolve_map_file(map_file).resolve():
                files.append(str(overlay))
    return files


def shipped_design(files) -> tuple[dict[str, Any], tuple[float, float]]:
    """The reference section that reference_node gets from the ROS parameter ``files``
    (later files win, merged as rcl does: :func:`~chaos_patrol.evaluation.patrol.load_setup`)
    and the start, sim_base_node's initial pose."""
    from chaos_patrol.evaluation.patrol import load_setup
    setup = load_setup(files)
    return to_dict(setup.reference), (float(setup.start[0]), float(setup.start[1]))


def rectangle_design() -> dict[str, Any]:
    """The issue-5 rectangle design: config/sim.yaml's reference section without its map,
    with :data:`RECTANGLE_CHANGES`."""
    design, _ = shipped_design(design_files())
    design.pop('map')
    return merge(design, RECTANGLE_CHANGES)


def secure_patrol_reference(**changes: Any) -> ReferenceConfig:
    """The rectangle design (:func:`rectangle_design`) with ``changes``.

    A change of a nested section (``waypoint={...}``) updates single keys of it.
    """
    return build(ReferenceConfig, merge(rectangle_design(), changes), 'reference')


@dataclass(frozen=True)
class SecurityConfig:
    """One security evaluation (section ``security`` of an evaluation file)."""

    map_file: str = param('', 'Nav2 map_server YAML: every path patrols its reachable free '
                          'space (the chaotic one with mapped guidance) and the intruders go '
                          'for its targets; empty = the map of params, else the area '
                          'rectangle')
    params: tuple = param([], 'ROS parameter files (later ones win) whose reference_node '
                          'section is the chaotic design and whose sim_base_node pose is the '
                          'start; empty = config/sim.yaml with the map\'s shipped overlay '
                          '(config/sim_<map>.yaml) on a map, the rectangle design without',
                          kind=str)
    area_width_m: float = param(10.0, 'patrol area extent along x [m]', low=0.5, high=1000.0)
    area_height_m: float = param(10.0, 'patrol area extent along y [m]', low=0.5, high=1000.0)
    speed_mps: float = param(0.2, 'patrol speed of every path [m/s]', low=0.001, high=10.0)
    footprint_m: float = param(0.5, 'robot footprint = coverage cell size [m]',
                               low=0.01, high=100.0)
    duration_s: float = param(1800.0, 'length of every path [s]', low=10.0, high=1.0e6)
    sample_period_s: float = param(0.02, 'sample spacing of the evaluated tracks [s]',
                                   low=0.001, high=1.0)
    n_keys: int = param(20, 'evaluation keys (for baselines: seeds)', low=1, high=10000)
    n_model_keys: int = param(6, 'keys the model-aware observer simulates for its library',
                              low=1, high=1000)
    seed: int = param(1, 'seed of the evaluation keys, noise and baselines', low=0,
                      high=2 ** 62)
    flip_window_s: float = param(60.0, 'window in which a flipped key bit must separate the '
                                 'paths [s]', low=1.0, high=1.0e5)
    flip_distance_fraction: float = param(0.25, 'separation to reach, as a fraction of the '
                                          'smaller area side', low=0.01, high=1.0)
    restart_window_s: float = param(600.0, 'length of the paths compared by the restart '
                                    'check [s]', low=10.0, high=1.0e5)
    coverage_target: float = param(0.9, 'coverage a path must reach by the end', low=0.0,
                                   high=1.0)
    skill_horizon_s: float = param(20.0, 'horizons from this one up are compared with random '
                                   'waypoints [s]', low=0.0, high=3600.0)
    paths: tuple = param([CHAOTIC, *bl.BASELINES], 'paths to evaluate',
                         choices=(CHAOTIC, *bl.BASELINES))
    observer_skill: bool = param(True, 'also score the observers of issue 5 (the secondary '
                                 'view)')
    observer: obs.ObserverConfig = field(default_factory=obs.ObserverConfig)
    intrusion: itr.IntrusionConfig = field(default_factory=itr.IntrusionConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)

    def __post_init__(self):
        margin = self.reference.margin_m
        if 2 * margin >= min(self.area_width_m, self.area_height_m):
            raise ConfigError(f'reference.margin_m: {margin} leaves no room in a '
                              f'{self.area_width_m} x {self.area_height_m} m area')
        if max(self.observer.horizons_s) * 4 > self.duration_s:
            raise ConfigError(f'duration_s: {self.duration_s} is too short for a horizon of '
                              f'{max(self.observer.horizons_s)} s (needs 4x)')
        if len(set(self.paths)) != len(self.paths):
            raise ConfigError(f'paths: duplicates in {list(self.paths)}')
        if self.map_file and 'lorenz' in self.paths:
            raise ConfigError('paths: lorenz is a rectangle-only baseline; leave it out with '
                              'map_file')

    def generator_config(self) -> ReferenceConfig:
        """The reference configuration with this evaluation's area, speed and sampling
        (mapped guidance on ``map_file`` if one is given)."""
        r = self.reference
        if self.map_file:
            r = dataclasses.replace(r, guidance='mapped',
                                    map=dataclasses.replace(r.map, yaml_file=self.map_file))
        return dataclasses.replace(
            r, area_width_m=self.area_width_m, area_height_m=self.area_height_m,
            max_speed_mps=self.speed_mps,
            track=dataclasses.replace(r.track,
                                      speed_cap_mps=max(r.track.speed_cap_mps, self.speed_mps)),
            sample_period_s=self.sample_period_s)

    def space(self):
        """The map's reachable free space (:class:`.patrol_space.MapSpace`), None without."""
        if not self.map_file:
            return None
        r = self.reference
        return _map_space(self.map_file, tuple(r.map.keep_out), tuple(r.map.patrol_zones),
                          r.map.inflation_m, r.mapped.lattice_m, (r.start_x_m, r.start_y_m))

    def start(self) -> np.ndarray:
        """Where every path starts: the configured start, moved into the free space on a map."""
        r = self.reference
        space = self.space()
        here = np.array([r.start_x_m, r.start_y_m])
        return here if space is None else space.start_point(here)

    def extent(self) -> tuple[float, float, float, float]:
        """``(x0, y0, width, height)`` of the patrol area [m]: the map's or the rectangle."""
        space = self.space()
        if space is None:
            return 0.0, 0.0, self.area_width_m, self.area_height_m
        x0, y0, x1, y1 = space.grid.bounds()
        return x0, y0, x1 - x0, y1 - y0

    def coverage_grid(self) -> cov.Grid:
        """Footprint cells of the area; on a map only the reachable ones count."""
        space = self.space()
        if space is None:
            return cov.Grid(self.area_width_m, self.area_height_m, self.footprint_m)
        return space.coverage_grid(self.footprint_m)

    def generator(self, key: bytes, nonce: bytes = b'') -> SecureReference:
        """A fresh chaotic generator of this evaluation for ``key`` (and a start nonce)."""
        space = self.space()
        if space is None:
            return SecureReference(self.generator_config(), key, nonce, self.start())
        return SecureReference(self.generator_config(), key, nonce, self.start(),
                               grid=space.grid, prepared=space.planner)

    @property
    def track_s(self) -> float:
        """Length of every generated track: enough for coverage and for the intruders [s]."""
        return max(self.duration_s, self.intrusion.duration_s)

    def targets(self) -> np.ndarray:
        """The intruders' targets, (K, 2): configured, else a 3 x 3 grid over the area."""
        given = self.intrusion.targets()
        if given is not None:
            return given
        space = self.space()
        if space is not None and space.grid.targets:
            return np.array([(g.x, g.y) for g in space.grid.targets])
        x0, y0, w, h = self.extent()
        return itr.grid_targets(w, h) + [x0, y0]

    def target_names(self) -> list[str]:
        """Names of :meth:`targets` (the map's, else ``t0``, ``t1``, ...)."""
        space = self.space()
        if self.intrusion.targets() is None and space is not None and space.grid.targets:
            return [g.name for g in space.grid.targets]
        return [f't{i}' for i in range(len(self.targets()))]

    def area(self) -> bl.Area:
        """The shared area/speed of the baselines (same margin as the generator)."""
        return bl.Area(self.area_width_m, self.area_height_m, self.reference.margin_m,
                       self.speed_mps, self.sample_period_s)


@functools.lru_cache(maxsize=4)
def _map_space(map_file: str, keep_out: tuple, zones: tuple, inflation_m: float,
               lattice_m: float, start: tuple):
    """Load and prepare a map once per evaluation (keep-out and zone polygons applied)."""
    from chaos_patrol.evaluation.patrol_space import MapSpace
    from chaos_patrol.maps import load_map, parse_polygon
    grid = load_map(map_file)
    if keep_out or zones:
        grid = grid.with_polygons([parse_polygon(p) for p in keep_out],
                                  [parse_polygon(p) for p in zones])
    return MapSpace(grid, inflation_m, start, lattice_m)


def load_config(mapping: dict[str, Any] | None) -> SecurityConfig:
    """Build a :class:`SecurityConfig`; its ``reference`` section overrides the shipped design.

    On a map (``map_file``, or ``params`` whose reference names one) the design is the
    reference_node section of ``params`` (default :func:`design_files`: sim.yaml and the
    map's overlay), the start sim_base_node's initial pose; on the rectangle it is
    :func:`rectangle_design`.

    Raises
    ------
    ConfigError
        Naming the unknown key or the bad value.
    """
    mapping = dict(mapping or {})
    reference = mapping.get('reference', {})
    if not isinstance(reference, dict):
        raise ConfigError(f'security.reference: expected a mapping, got {reference!r}')
    files = mapping.get('params') or []
    if isinstance(files, str):
        files = [files]
    map_file = mapping.get('map_file') or ''
    if files or map_file:
        files = [str(f) for f in files] or design_files(str(map_file))
        design, start = shipped_design(files)
        design['start_x_m'], design['start_y_m'] = start
        if not map_file:
            named = design['map']['yaml_file']
            if not named:
                raise ConfigError(f'security.params: {files} name no map '
                                  '(reference.map.yaml_file); give map_file')
            mapping['map_file'] = str(resolve_map_file(named))
        mapping['params'] = files
    else:
        design = rectangle_design()
    mapping['reference'] = merge(design, reference)
    return build(SecurityConfig, mapping, 'security')


def evaluation_key(seed: int, index: int, purpose: str = 'eval') -> bytes:
    """Public, reproducible test key number ``index`` (never a deployment key)."""
    return keys.hkdf(int(seed).to_bytes(8, 'big'), f'{purpose} key {index}'.encode(),
                     keys.KEY_BYTES, salt=b'chaos_patrol evaluation keys')


def flip_bit(key: bytes, bit: int) -> bytes:
    """Return ``key`` with bit ``bit`` (0 = most significant of byte 0) inverted."""
    out = bytearray(key)
    out[bit // 8] ^= 0x80 >> (bit % 8)
    return bytes(out)


def make_track(cfg: SecurityConfig, path: str, index: int, purpose: str = 'eval',
               key: bytes | None = None, duration_s: float | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
    """Generate path ``path`` number ``index``; return ``(t, xy)`` shapes (n,), (n, 2).

    ``key`` replaces the evaluation key of the chaotic path (a deployment key under test);
    ``duration_s`` defaults to :attr:`SecurityConfig.track_s`.
    """
    duration = cfg.track_s if duration_s is None else duration_s
    if path == CHAOTIC:
        if key is None:
            key = evaluation_key(cfg.seed, index, purpose)
        t, xy, _ = cfg.generator(key).trajectory(duration)
        return t, xy
    seed = int.from_bytes(evaluation_key(cfg.seed, index, f'{purpose}/{path}')[:8], 'big')
    rng = np.random.default_rng(seed)
    space = cfg.space()
    if space is not None:
        move = (space, cfg.start(), cfg.speed_mps, cfg.sample_period_s, duration)
        if path == 'lawnmower':
            return bl.space_lawnmower(*move, lane_spacing_m=cfg.footprint_m)
        if path == 'random_waypoints':
            return bl.space_random_waypoints(*move, rng)
        if path == 'correlated_random_walk':
            return bl.space_random_walk(*move, rng)
        raise ConfigError(f'paths: {path!r} has no obstacle-aware version')
    area = cfg.area()
    if path == 'lawnmower':
        return bl.lawnmower(area, duration, lane_spacing_m=cfg.footprint_m)
    if path == 'random_waypoints':
        return bl.random_waypoints(area, duration, rng)
    if path == 'correlated_random_walk':
        return bl.correlated_random_walk(area, duration, rng)
    if path == 'lorenz':
        return bl.lorenz_path(area, duration, rng)
    raise ConfigError(f'paths: unknown path {path!r}')


def first_separation(t: np.ndarray, a: np.ndarray, b: np.ndarray, distance: float) -> float:
    """First time the two tracks are more than ``distance`` apart (inf if never)."""
    far = np.flatnonzero(np.hypot(*(a - b).T) > distance)
    return float(t[far[0]]) if len(far) else float('inf')


def key_sensitivity(cfg: SecurityConfig, progress: Callable[[str], None] | None = None,
                    key: bytes | None = None) -> dict[str, Any]:
    """Flip one bit of each evaluation key and time the separation of the two paths.

    ``key``, if given, replaces evaluation key 0.
    """
    distance = cfg.flip_distance_fraction * min(cfg.extent()[2:])
    rng = np.random.default_rng(cfg.seed + 7)
    times, bits = [], []
    for i in range(cfg.n_keys):
        base = key if (key is not None and i == 0) else evaluation_key(cfg.seed, i)
        bit = int(rng.integers(0, 8 * keys.KEY_BYTES))
        t, a, _ = cfg.generator(base).trajectory(cfg.flip_window_s)
        _, b, _ = cfg.generator(flip_bit(base, bit)).trajectory(cfg.flip_window_s)
        times.append(first_separation(t, a, b, distance))
        bits.append(bit)
        if progress:
            progress(f'key sensitivity {i + 1}/{cfg.n_keys}')
    times_a = np.array(times)
    return {'distance_m': distance, 'window_s': cfg.flip_window_s, 'bits': bits,
            'separation_time_s': [None if not np.isfinite(x) else x for x in times],
            'fraction_separated': float(np.mean(np.isfinite(times_a))),
            'worst_separation_time_s': (float(times_a.max()) if np.all(np.isfinite(times_a))
                                        else None)}


def _head(t: np.ndarray, xy: np.ndarray, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The part of a track up to ``duration_s``."""
    keep = t <= duration_s + 1e-9
    return t[keep], xy[keep]


def _watch(cfg: SecurityConfig, t: np.ndarray, xy: np.ndarray, targets: np.ndarray,
           rng: np.random.Generator) -> itr.Watch:
    """What an intruder sees of a track (section ``intrusion``: period, noise)."""
    ic = cfg.intrusion
    t_obs, _, z = obs.observe(t, xy, ic.observation_period_s, ic.noise_m, rng)
    return itr.watch(t_obs, z, targets, ic.radius_m, cfg.speed_mps, ic.memory_s)


def capture_summary(cfg: SecurityConfig, per_key: list[dict]) -> dict[str, Any]:
    """Weakest-target capture probabilities over keys, per intruder and for the best one.

    ``per_key`` holds, per key, :func:`.intruders.capture_probabilities` (K values per
    intruder and duration). Returns per duration ``{'intruders': {name: stats}, 'best':
    stats}`` where stats are the mean over keys with its 95 % interval and the per-key
    values, plus (best) how often each intruder and each target was the weakest point, and
    (``mean_target_best``) the capture probability of the typical target: at each target
    the best intruder there, averaged over the targets.
    """
    ic = cfg.intrusion
    out: dict[str, Any] = {}
    for d in ic.attack_durations_s:
        weakest = {n: [float(np.nanmin(p[(n, d)])) for p in per_key] for n in ic.intruders}
        best = np.min(np.array([weakest[n] for n in ic.intruders]), axis=0)
        who = np.argmin(np.array([weakest[n] for n in ic.intruders]), axis=0)
        where = [int(np.nanargmin(np.min([p[(n, d)] for n in ic.intruders], axis=0)))
                 for p in per_key]
        # per target the best intruder there, averaged over the targets: the typical target
        typical = [float(np.nanmean(np.min([p[(n, d)] for n in ic.intruders], axis=0)))
                   for p in per_key]
        out[f'{d:g}'] = {
            'mean_target_best': _stats(typical),
            'intruders': {n: _stats(v) for n, v in weakest.items()},
            'best': {**_stats(best.tolist()),
                     'intruder_counts': {n: int(np.sum(who == i))
                                         for i, n in enumerate(ic.intruders)},
                     'weakest_target_counts': {str(k): where.count(k)
                                               for k in sorted(set(where))}}}
    return out


def _stats(values: list[float]) -> dict[str, Any]:
    mean, low, high = itr.interval(values)
    return {'mean': mean, 'ci95': [low, high], 'per_key': values}


def start_nonce(seed: int, index: int, start: int) -> bytes:
    """Public, reproducible test start nonce ``start`` of key ``index`` (never a real one)."""
    return keys.hkdf(int(seed).to_bytes(8, 'big'), f'start {index}/{start}'.encode(),
                     keys.START_NONCE_BYTES, salt=b'chaos_patrol evaluation nonces')


def restart_independence(cfg: SecurityConfig, progress: Callable[[str], None] | None = None,
                         key: bytes | None = None) -> dict[str, Any]:
    """Are two starts with one key as unrelated as two keys (issue 11)?

    For each evaluation key: the path of one start (nonce 0), of a second start of the same
    key (nonce 1) and of a start of another key (nonce 0), all from the same point, over
    ``restart_window_s``. Reported per pair: the mean distance between the two paths and
    the fraction of time they are within ``intrusion.radius_m`` of each other, with 95 %
    intervals over the keys, and the Welch interval of the difference same-key minus
    other-key mean distance. As a check that the yardstick can fail, the same two starts
    with one nonce (what every start did before the start nonce) are measured too.
    """
    window = cfg.restart_window_s
    r = cfg.intrusion.radius_m
    rows = {'same_key': [], 'other_key': [], 'same_nonce': []}
    close = {name: [] for name in rows}
    for i in range(cfg.n_keys):
        base = key if (key is not None and i == 0) else evaluation_key(cfg.seed, i, 'restart')
        other = evaluation_key(cfg.seed, i, 'restart/other')
        n0, n1 = start_nonce(cfg.seed, i, 0), start_nonce(cfg.seed, i, 1)
        t, a, _ = cfg.generator(base, n0).trajectory(window)
        pairs = {'same_key': cfg.generator(base, n1), 'other_key': cfg.generator(other, n0),
                 'same_nonce': cfg.generator(base, n0)}
        for name, gen in pairs.items():
            _, b, _ = gen.trajectory(window)
            d = np.hypot(*(a - b).T)
            rows[name].append(float(d.mean()))
            close[name].append(float(np.mean(d <= r)))
        if progress:
            progress(f'restarts {i + 1}/{cfg.n_keys}')
    diff, low, high = itr.difference_interval(rows['same_key'], rows['other_key'])
    return {'window_s': window,
            'mean_distance_m': {n: _stats(v) for n, v in rows.items()},
            'fraction_within_radius': {n: _stats(v) for n, v in close.items()},
            'difference_m': {'mean': diff, 'ci95': [low, high]}}


def evaluate_path(cfg: SecurityConfig, path: str,
                  progress: Callable[[str], None] | None = None,
                  key: bytes | None = None) -> dict[str, Any]:
    """Coverage, idleness, entropy, observer skills and capture probabilities of one path.

    Over ``n_keys`` runs; ``key``, if given, replaces evaluation key 0 of the chaotic path.
    Coverage and the observers see the first ``duration_s`` of each track, the intruders
    the first ``intrusion.duration_s``.
    """
    grid = cfg.coverage_grid()
    oc, ic = cfg.observer, cfg.intrusion
    targets = cfg.targets()
    noise = np.random.default_rng([cfg.seed, 11, cfg.paths.index(path)])
    library, watched = [], []
    for j in range(cfg.n_model_keys):
        t, xy = make_track(cfg, path, j, purpose='observer')
        library.append(obs.observe(*_head(t, xy, cfg.duration_s), oc.observation_period_s,
                                   oc.noise_m, noise)[2])
        watched.append(_watch(cfg, *_head(t, xy, ic.duration_s), targets, noise))
    observers = obs.default_observers(library) if cfg.observer_skill else []
    curve_t = np.linspace(0.0, cfg.duration_s, 61)
    curves, finals, idle_mean, idle_worst, entropy, capture = [], [], [], [], [], []
    whole, speed = [], []
    skills = {o.name: {h: [] for h in oc.horizons_s} for o in observers}
    errors = {o.name: {h: [] for h in oc.horizons_s} for o in observers}
    mean_guess = {h: [] for h in oc.horizons_s}
    for i in range(cfg.n_keys):
        t_all, xy_all = make_track(cfg, path, i, key=key if i == 0 else None)
        t, xy = _head(t_all, xy_all, cfg.duration_s)
        curves.append(cov.coverage_curve(t, xy, grid, curve_t)[1])
        finals.append(cov.coverage(xy, grid))
        m, w = cov.idleness(t, xy, grid)
        idle_mean.append(m)
        idle_worst.append(w)
        entropy.append(cov.occupancy_entropy(xy, grid))
        whole.append(cov.coverage(xy_all, grid))
        speed.append(float(np.sum(np.hypot(*np.diff(xy_all, axis=0).T)) / t_all[-1]))
        _, truth, observed = obs.observe(t, xy, oc.observation_period_s, oc.noise_m, noise)
        for r in obs.skill_table(observers, truth, observed, oc) if observers else []:
            skills[r.observer][r.horizon_s].append(r.skill)
            errors[r.observer][r.horizon_s].append(r.mse)
            if r.observer == observers[0].name:
                mean_guess[r.horizon_s].append(r.mse_mean)
        ti, xyi = _head(t_all, xy_all, ic.duration_s)
        seen = _watch(cfg, ti, xyi, targets, noise)
        attack = itr.plan_attacks(ic, seen, watched, 0.5 * ic.duration_s, float(ti[-1]))
        capture.append(itr.capture_probabilities(ic, ti, xyi, targets, attack))
        if progress:
            progress(f'{path} {i + 1}/{cfg.n_keys}')
    mean_skill = {o: {h: float(np.mean(v)) for h, v in per.items()} for o, per in skills.items()}
    best = ({h: max(mean_skill[o][h] for o in mean_skill) for h in oc.horizons_s}
            if observers else {})
    return {
        'coverage': {'mean': float(np.mean(finals)), 'min': float(np.min(finals)),
                     'curve_t_s': curve_t.tolist(),
                     'curve_mean': np.mean(curves, axis=0).tolist(),
                     'whole_track_s': cfg.track_s, 'whole_track_mean': float(np.mean(whole))},
        'mean_speed_mps': float(np.mean(speed)),
        'idleness_mean_s': float(np.mean(idle_mean)),
        'idleness_worst_s': float(np.mean(idle_worst)),
        'entropy': float(np.mean(entropy)),
        'capture': capture_summary(cfg, capture),
        'skill': {o: {str(h): s for h, s in per.items()} for o, per in mean_skill.items()},
        'skill_std': {o: {str(h): float(np.std(v)) for h, v in per.items()}
                      for o, per in skills.items()},
        'best_skill': {str(h): s for h, s in best.items()},
        'mse_m2': {o: {str(h): float(np.mean(v)) for h, v in per.items()}
                   for o, per in errors.items()},
        'mse_mean_guess_m2': {str(h): float(np.mean(v)) for h, v in mean_guess.items()
                              if v},
    }


def run(cfg: SecurityConfig, progress: Callable[[str], None] | None = None,
        key: bytes | None = None) -> dict[str, Any]:
    """Run the whole evaluation and return a JSON-ready result with the target checks.

    ``key``, if given, replaces evaluation key 0 of the chaotic path; the result holds only
    path statistics, never the key or anything derived from it.
    """
    results = {p: evaluate_path(cfg, p, progress, key) for p in cfg.paths}
    out: dict[str, Any] = {'config': to_dict(cfg), 'targets_xy_m': cfg.targets().tolist(),
                           'target_names': cfg.target_names(), 'paths': results}
    if cfg.map_file:
        out['bounds'] = physical_bounds(cfg)
    if CHAOTIC in cfg.paths:
        out['key_sensitivity'] = key_sensitivity(cfg, progress, key)
        out['restart'] = restart_independence(cfg, progress, key)
        out['targets'] = check_targets(cfg, out)
    return out


def physical_bounds(cfg: SecurityConfig) -> list[dict[str, Any]]:
    """Per attack duration, what no patrol of one robot at ``speed_mps`` can beat on the
    map (:mod:`.reach`): the reach and visit bounds on the weakest-target capture
    probability."""
    space, ic = cfg.space(), cfg.intrusion
    rows = reach.bounds(space.planner, space.nodes, cfg.targets(), ic.radius_m,
                        cfg.speed_mps, ic.attack_durations_s, ic.attack_fraction)
    return [{**dataclasses.asdict(b), 'bound': b.bound, 'n_targets': len(cfg.targets())}
            for b in rows]


def check_targets(cfg: SecurityConfig, result: dict[str, Any]) -> dict[str, Any]:
    """The targets: coverage, key sensitivity and, per attack duration, the weakest-target
    capture probability against the best intruder above random waypoints' (the 95 % Welch
    interval of the difference above 0). The issue-5 skill comparison is kept as a
    secondary view, outside ``all_met``."""
    chaotic = result['paths'][CHAOTIC]
    targets: dict[str, Any] = {
        'coverage': {'value': chaotic['coverage']['mean'], 'min': chaotic['coverage']['min'],
                     'target': cfg.coverage_target, 'secondary': cfg.coverage_target == 0.0,
                     'met': chaotic['coverage']['mean'] >= cfg.coverage_target}}
    rwp = result['paths'].get('random_waypoints')
    bound = {b['attack_s']: b['bound'] for b in result.get('bounds', [])}
    if rwp is not None:
        rows = []
        for d, ours in chaotic['capture'].items():
            theirs = rwp['capture'][d]['best']
            diff, low, high = itr.difference_interval(ours['best']['per_key'],
                                                      theirs['per_key'])
            rows.append({'attack_s': float(d), 'chaotic': ours['best']['mean'],
                         'chaotic_ci95': ours['best']['ci95'],
                         'random_waypoints': theirs['mean'],
                         'random_waypoints_ci95': theirs['ci95'],
                         'difference_ci95': [low, high], 'met': bool(low > 0.0),
                         # no patrol can beat another where the bound is 0
                         'possible': bound.get(float(d), 1.0) > 0.0})
        targets['capture_vs_random_waypoints'] = {
            'rows': rows, 'met': all(r['met'] for r in rows),
            'met_where_possible': all(r['met'] for r in rows if r['possible'])}
        rows = []
        for h in cfg.observer.horizons_s if cfg.observer_skill else ():
            if h < cfg.skill_horizon_s:
                continue
            ours, theirs = chaotic['best_skill'][str(h)], rwp['best_skill'][str(h)]
            rows.append({'horizon_s': h, 'chaotic': ours, 'random_waypoints': theirs,
                         'met': ours <= theirs})
        targets['skill_vs_random_waypoints'] = {'rows': rows, 'secondary': True,
                                                'met': all(r['met'] for r in rows)}
    ks = result['key_sensitivity']
    targets['key_sensitivity'] = {'fraction_separated': ks['fraction_separated'],
                                  'worst_separation_time_s': ks['worst_separation_time_s'],
                                  'met': ks['fraction_separated'] == 1.0}
    rs = result['restart']
    targets['restart_independence'] = {
        'same_key_m': rs['mean_distance_m']['same_key']['mean'],
        'other_key_m': rs['mean_distance_m']['other_key']['mean'],
        'difference_ci95': rs['difference_m']['ci95'],
        'met': bool(rs['difference_m']['ci95'][1] >= 0.0)}
    targets['all_met'] = all(v['met'] for v in targets.values()
                             if isinstance(v, dict) and not v.get('secondary'))
    return targets


def capture_markdown(result: dict[str, Any]) -> str:
    """The weakest-target capture probabilities as a markdown table (one row per path, D),
    with the typical target's (the best intruder at each target, averaged over targets)."""
    paths = result['paths']
    names = list(next(iter(next(iter(paths.values()))['capture'].values()))['intruders'])
    target_names = result.get('target_names')
    lines = ['| path | D [s] | best intruder | ' + ' | '.join(names)
             + ' | weakest target (keys) | typical target |',
             '|---|---|---|' + '---|' * (len(names) + 2)]
    for path, r in paths.items():
        for d, row in r['capture'].items():
            cells = [_ci(row['intruders'][n]) for n in names]
            counts = row['best']['weakest_target_counts']
            top = max(counts, key=counts.get)
            label = target_names[int(top)] if target_names else top
            lines.append(f'| {path} | {d} | **{_ci(row["best"])}** | ' + ' | '.join(cells)
                         + f' | {label} ({counts[top]}) | {_ci(row["mean_target_best"])} |')
    return '\n'.join(lines) + '\n'


def bounds_markdown(result: dict[str, Any]) -> list[str]:
    """The physical bounds of :func:`physical_bounds` as markdown lines (none without)."""
    rows = result.get('bounds')
    if not rows:
        return []
    lines = ['Physical bounds for any patrol of one robot (`reach`; 0: no patrol can beat '
             'another):', '',
             '| D [s] | v D [m] | a point with every target in reach | least out-of-reach '
             'time of the worst target f* | reach bound | discs one D can meet | visit bound '
             '| bound |', '|---|---|---|---|---|---|---|---|']
    for b in rows:
        lines.append(f'| {b["attack_s"]:g} | {b["budget_m"]:.1f} | '
                     f'{_yes(b["all_in_reach"])} | {b["least_unreachable"]:.3f} | '
                     f'{b["reach_bound"]:.3f} | {b["most_discs"]} of {b["n_targets"]} | '
                     f'{b["visit_bound"]:.3f} | **{b["bound"]:.3f}** |')
    return lines + ['']


def _ci(s: dict[str, Any]) -> str:
    low, high = s['ci95']
    return f'{s["mean"]:.3f} [{low:.3f}, {high:.3f}]'


def markdown(result: dict[str, Any]) -> str:
    """Render the result as markdown tables (one row per path)."""
    paths = result['paths']
    horizons = list(next(iter(paths.values()))['best_skill'])
    lines = ['Weakest-target capture probability (mean over keys [95 % interval]):', '',
             capture_markdown(result),
             *bounds_markdown(result),
             f'| path | mean speed [m/s] | coverage at {result["config"]["duration_s"]:g} s '
             '(min) | coverage at '
             f'{next(iter(paths.values()))["coverage"]["whole_track_s"]:g} s | idleness mean '
             '/ worst [s] | entropy |'
             + ''.join(f' best skill h={float(h):g} s |' for h in horizons),
             '|---|---|---|---|---|---|' + '---|' * len(horizons)]
    for name, r in paths.items():
        c = r['coverage']
        lines.append(f'| {name} | {r["mean_speed_mps"]:.3f} | {100 * c["mean"]:.1f} % '
                     f'({100 * c["min"]:.1f} %) | {100 * c["whole_track_mean"]:.1f} % | '
                     f'{r["idleness_mean_s"]:.0f} / {r["idleness_worst_s"]:.0f} | '
                     f'{r["entropy"]:.3f} |'
                     + ''.join(f' {r["best_skill"][h]:.3f} |' for h in horizons))
    if horizons:
        lines += ['', 'Skill per observer (mean over keys/seeds):', '',
                  '| path | observer | ' + ' | '.join(f'h={float(h):g} s' for h in horizons)
                  + ' |', '|---|---|' + '---|' * len(horizons)]
        for name, r in paths.items():
            for o, per in r['skill'].items():
                lines.append(f'| {name} | {o} | '
                             + ' | '.join(f'{per[h]:.3f}' for h in horizons) + ' |')
        lines += ['', 'Smallest observer error and the error of guessing the mean position '
                  '[m^2] (the skill is one minus their ratio):', '',
                  '| path | ' + ' | '.join(f'h={float(h):g} s' for h in horizons) + ' |',
                  '|---|' + '---|' * len(horizons)]
        for name, r in paths.items():
            cells = [f'{min(per[h] for per in r["mse_m2"].values()):.2f} / '
                     f'{r["mse_mean_guess_m2"][h]:.2f}' for h in horizons]
            lines.append(f'| {name} | ' + ' | '.join(cells) + ' |')
    if 'targets' in result:
        t = result['targets']
        c = t['coverage']
        lines += ['', '| target | measured | met |', '|---|---|---|',
                  f'| coverage >= {100 * c["target"]:.0f} % | {100 * c["value"]:.1f} % (min '
                  f'{100 * c["min"]:.1f} %) | '
                  f'{"(figure only)" if c["secondary"] else _yes(c["met"])} |']
        for row in t.get('capture_vs_random_waypoints', {}).get('rows', []):
            low, high = row['difference_ci95']
            met = _yes(row['met']) if row.get('possible', True) else \
                f'{_yes(row["met"])} (impossible: bound 0)'
            lines.append(f'| capture, D={row["attack_s"]:g} s, best intruder: above random '
                         f'waypoints | {row["chaotic"]:.3f} vs {row["random_waypoints"]:.3f}'
                         f' (difference [{low:.3f}, {high:.3f}]) | {met} |')
        for row in t.get('skill_vs_random_waypoints', {}).get('rows', []):
            lines.append(f'| (secondary) best skill at h={row["horizon_s"]:g} s <= random '
                         f'waypoints | '
                         f'{row["chaotic"]:.3f} vs {row["random_waypoints"]:.3f} | '
                         f'{_yes(row["met"])} |')
        ks = t['key_sensitivity']
        worst = ks['worst_separation_time_s']
        lines.append(f'| one flipped key bit: > {result["key_sensitivity"]["distance_m"]:g} m '
                     f'apart within {result["key_sensitivity"]["window_s"]:g} s | '
                     f'{100 * ks["fraction_separated"]:.0f} % of keys'
                     + (f', worst {worst:.1f} s' if worst is not None else '')
                     + f' | {_yes(ks["met"])} |')
        rs = t['restart_independence']
        low, high = rs['difference_ci95']
        lines.append(f'| two starts of one key no closer than two keys (mean distance over '
                     f'{result["restart"]["window_s"]:g} s, 95 % interval of the difference '
                     f'reaches 0) | {rs["same_key_m"]:.2f} m vs '
                     f'{rs["other_key_m"]:.2f} m (difference [{low:.2f}, {high:.2f}]); one '
                     f'nonce: {result["restart"]["mean_distance_m"]["same_nonce"]["mean"]:.2f}'
                     f' m | {_yes(rs["met"])} |')
    return '\n'.join(lines) + '\n'


def _yes(flag: bool) -> str:
    return 'yes' if flag else 'no'


def stderr_progress(stream: TextIO = sys.stderr) -> Callable[[str], None]:
    """A progress callback that rewrites one status line on ``stream``."""
    def report(message: str) -> None:
        """Show ``message`` as the current status."""
        stream.write(f'\r[security] {message:<60}')
        stream.flush()
    return report
