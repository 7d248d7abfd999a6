"""Scenario files of the headless evaluation: what is run, on which robot, under which noise.

A scenario is a YAML mapping (schema in ``docs/evaluation.md``)::

    name: example3
    references: [example1, example2]     # shipped examples, or {name, base, config} mappings
    robot: {delay_s: 0.06, fault_wheel: right, fault_start_s: 20.0}    # RobotParams keys
    mismatch: {fraction: 0.3}            # +-30 % on the physical parameters, drawn per seed
    noise: {position_sigmas_m: [0.0, 0.01, 0.02, 0.05]}
    duration_s: 60.0
    rate_hz: 50.0
    settle_s: 5.0
    controllers: [kanayama, pure_pursuit]
    seeds: 20
    control: {limits: {v_max_mps: 0.3}}  # ControllerSuiteConfig keys

:func:`load_scenario` builds the frozen :class:`Scenario` through
:func:`chaos_patrol.config.build`, so unknown keys and bad values are rejected with the key's
name. Pure numpy/stdlib; no ROS.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from chaos_patrol import examples, keys
from chaos_patrol.config import (ConfigError, build, check, coerce, load_yaml, merge, param,
                                 to_dict)
from chaos_patrol.control.registry import CONTROLLER_NAMES, ControllerSuiteConfig
from chaos_patrol.evaluation.paths import CurveConfig
from chaos_patrol.governor import GovernorConfig
from chaos_patrol.reference import ReferenceConfig
from chaos_patrol.robot import RobotParams

#: The paper's examples (one definition: :mod:`chaos_patrol.examples`, which also generates
#: ``config/example1.yaml`` and ``example2.yaml``). The evaluation switches bumplessly
#: (the shipped files jump, as the paper does): after a jump every controller drives at its
#: speed limit for seconds, which measures the limits, not the tracking; a scenario can ask
#: for jumps with ``{name: ..., base: example1, config: {track: {switching: jump}}}``.
EXAMPLE_1: dict[str, Any] = examples.reference_section('example1', track={'switching': 'bumpless'})
EXAMPLE_2: dict[str, Any] = examples.reference_section('example2', track={'switching': 'bumpless'})

EXAMPLES: dict[str, dict[str, Any]] = {'example1': EXAMPLE_1, 'example2': EXAMPLE_2}

#: Physical parameters of :class:`RobotParams` that ``mismatch`` may perturb, in the fixed order
#: of the per-seed draw (adding one to the list does not change the others' factors).
MISMATCHABLE = ('wheel_radius_m', 'half_track_m', 'mass_kg', 'inertia_kgm2',
                'platform_mass_kg', 'com_offset_m', 'motor_lag_s', 'traction_gain_nms',
                'traction_torque_max_nm', 'viscous_friction_nms', 'coulomb_friction_nm')

#: Robot keys the scenario sets itself: measurement noise comes from ``noise`` so that every
#: controller of a paired run sees the same draws.
_ROBOT_NOISE_KEYS = {'position_noise_m': 'noise.position_sigmas_m',
                     'heading_noise_rad': 'noise.heading_sigma_rad'}

#: Independent random streams of one seed (numpy SeedSequence entropy ``[seed, stream]``).
STREAM_MISMATCH = 1
STREAM_NOISE = 2
STREAM_ROBOT = 3


@dataclass(frozen=True)
class NamedReference:
    """One reference path of a scenario: a name for reports and its generator config.

    ``config`` is a :class:`ReferenceConfig` (the chaotic generator) or a
    :class:`~chaos_patrol.evaluation.paths.CurveConfig` (a geometric path). ``stress`` marks
    a reference whose jumps no robot can follow (jump switching): its error is scored
    outside the recovery after each jump, and it is reported apart.
    """

    name: str
    config: ReferenceConfig | CurveConfig
    stress: bool = False

    @property
    def is_curve(self) -> bool:
        """True for a geometric path."""
        return isinstance(self.config, CurveConfig)

    @property
    def area_m(self) -> tuple[float, float, float, float]:
        """The patrol area [x_min, y_min, x_max, y_max] of the path [m]."""
        c = self.config
        return (0.0, 0.0, float(c.area_width_m), float(c.area_height_m))


@dataclass(frozen=True)
class MismatchConfig:
    """Random parameter mismatch between the true robot and its nominal values, per seed."""

    fraction: float = param(0.0, 'each listed parameter is scaled by a factor drawn '
                            'uniformly in [1 + bias - fraction, 1 + bias + fraction], once '
                            'per seed', low=0.0, high=0.9)
    bias: float = param(0.0, 'centre of the factors less 1: -0.15 with fraction 0.15 draws '
                        'in [0.7, 1] (every parameter lower), 0.15 in [1, 1.3]',
                        low=-0.9, high=0.9)
    parameters: tuple = param(list(MISMATCHABLE[:8]), 'RobotParams fields the mismatch '
                              'applies to', choices=MISMATCHABLE)

    def __post_init__(self):
        if abs(self.bias) + self.fraction > 0.9:
            raise ConfigError(f'mismatch.bias: |bias| + fraction must be <= 0.9 (factors '
                              f'above 0.1), got bias {self.bias} with fraction '
                              f'{self.fraction}')


@dataclass(frozen=True)
class NoiseConfig:
    """Measurement noise on the odometry pose, the same draws for every controller."""

    position_sigmas_m: tuple = param([0.0], 'standard deviations of the Gaussian position '
                                     'noise, one evaluation per value [m]', low=0.0, high=1.0)
    heading_sigma_rad: float = param(0.0, 'standard deviation of the Gaussian heading noise '
                                     '[rad]', low=0.0, high=1.0)
    nonfinite_rate: float = param(0.0, 'fraction of measurements replaced by NaN (a fault '
                                  'injection: such steps must command zero)',
                                  low=0.0, high=1.0)

    def __post_init__(self):
        if not self.position_sigmas_m:
            raise ConfigError('noise.position_sigmas_m: needs at least one value')
        if len(set(self.position_sigmas_m)) != len(self.position_sigmas_m):
            raise ConfigError(f'noise.position_sigmas_m: values must be distinct, got '
                              f'{list(self.position_sigmas_m)}')


@dataclass(frozen=True)
class Condition:
    """One condition of the robot: its parameters, their mismatch and the measurement noise."""

    name: str
    robot: RobotParams
    mismatch: MismatchConfig
    noise: NoiseConfig


@dataclass(frozen=True)
class Variant:
    """A named controller variant (an ablation): a base controller with changed settings."""

    name: str
    controller: str
    overrides: tuple        # ((section, key, value), ...) of the ControllerSuiteConfig


@dataclass(frozen=True)
class ScenarioGovernorConfig(GovernorConfig):
    """The progress governor of a scenario's reference; off unless the scenario turns it on
    (the paper's Example 3 runs the reference on the patrol clock)."""

    enabled: bool = param(False, 'time-scale the reference by the robot\'s progress along it '
                          '(chaos_patrol.governor)')


@dataclass(frozen=True)
class Scenario:
    """A headless evaluation scenario (see the module docstring and ``docs/evaluation.md``)."""

    name: str = param('scenario', 'name used in reports and output files')
    description: str = param('', 'one line for the report')
    duration_s: float = param(60.0, 'simulated time of each run [s]', low=0.1, high=86400.0)
    rate_hz: float = param(50.0, 'control rate [Hz]', low=1.0, high=1000.0)
    settle_s: float = param(5.0, 'start of the steady-state window [s]', low=0.0, high=86400.0)
    preview_s: float = param(0.6, 'reference preview handed to the controller [s]',
                             low=0.0, high=10.0)
    start_offset_m: tuple = param([0.0, 0.0], 'initial robot position relative to the '
                                  'reference start (x, y) [m]', low=-100.0, high=100.0)
    start_yaw_rad: float = param(0.0, 'initial robot heading [rad]', low=-math.pi, high=math.pi)
    divergence_error_m: float = param(1.0, 'a run diverges if its steady-state tracking error '
                                      'exceeds this, or its state becomes non-finite [m]',
                                      low=0.01, high=1000.0)
    controllers: tuple = param(list(CONTROLLER_NAMES), 'controllers compared on the same '
                               'draws: the package\'s own or a name of ``variants``')
    seeds: int = param(1, 'number of paired seeds', low=1, high=100000)
    first_seed: int = param(0, 'first seed; seeds are first_seed, first_seed + 1, ...',
                            low=0, high=2**31 - 1)
    controller_seed_per_run: bool = param(True, 'set the seed field of a randomised '
                                          'controller (if it has one) to the run seed')
    plot_sigma_m: float = param(-1.0, 'noise level whose first-seed runs are plotted; '
                                'negative = the median of position_sigmas_m [m]',
                                low=-1.0, high=1.0)
    robot: RobotParams = field(default_factory=RobotParams)
    mismatch: MismatchConfig = field(default_factory=MismatchConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    control: ControllerSuiteConfig = field(default_factory=ControllerSuiteConfig)
    jump_recovery_s: float = param(1.0, 'after a jump of the reference (a step longer than '
                                   '2 v_max dt) the error is not scored for the jump '
                                   'distance / v_max plus this long [s]', low=0.0, high=60.0)
    governor: ScenarioGovernorConfig = field(default_factory=ScenarioGovernorConfig)
    references: tuple = field(default=(), metadata={
        'description': 'reference paths: a shipped example name, {name, base, config, '
                       'stress} or {name, curve}'})
    conditions: tuple = field(default=(), metadata={
        'description': 'robot conditions {name, robot, mismatch, noise}, each section '
                       'overriding the scenario\'s own; empty = the scenario\'s own only'})
    variants: tuple = field(default=(), metadata={
        'description': 'controller variants {name: {controller, <suite section>: {...}}}'})

    def __post_init__(self):
        if len(self.start_offset_m) != 2:
            raise ConfigError(f'start_offset_m: expected [x, y], got {list(self.start_offset_m)}')
        if self.settle_s >= self.duration_s:
            raise ConfigError(f'settle_s: {self.settle_s} leaves no steady-state window in a '
                              f'{self.duration_s} s run')
        if not self.controllers:
            raise ConfigError('controllers: needs at least one controller')
        if len(set(self.controllers)) != len(self.controllers):
            raise ConfigError(f'controllers: listed twice in {list(self.controllers)}')
        known = set(CONTROLLER_NAMES) | {v.name for v in self.variants}
        unknown = [c for c in self.controllers if c not in known]
        if unknown:
            raise ConfigError(f'controllers: {unknown} are neither controllers '
                              f'{list(CONTROLLER_NAMES)} nor variants')
        cnames = [c.name for c in self.conditions]
        if len(set(cnames)) != len(cnames):
            raise ConfigError(f'conditions: names must be distinct, got {cnames}')
        levels = sorted({s for c in self.condition_list for s in c.noise.position_sigmas_m})
        if self.plot_sigma_m >= 0.0 and self.plot_sigma_m not in levels:
            raise ConfigError(f'plot_sigma_m: {self.plot_sigma_m} is not one of the noise '
                              f'levels {levels}')
        names = [r.name for r in self.references]
        if len(set(names)) != len(names):
            raise ConfigError(f'references: names must be distinct, got {names}')

    @property
    def condition_list(self) -> list[Condition]:
        """The conditions run (the scenario's own sections when none are listed)."""
        return list(self.conditions) or [Condition('base', self.robot, self.mismatch,
                                                   self.noise)]

    def at(self, condition: Condition) -> Scenario:
        """This scenario under one condition (its robot, mismatch and noise)."""
        plot = self.plot_sigma_m if self.plot_sigma_m in condition.noise.position_sigmas_m \
            else -1.0
        return dataclasses.replace(self, robot=condition.robot, mismatch=condition.mismatch,
                                   noise=condition.noise, conditions=(condition,),
                                   plot_sigma_m=plot)

    @property
    def condition_name(self) -> str:
        """The name of the condition of a scenario made by :meth:`at` ('base' otherwise)."""
        return self.conditions[0].name if len(self.conditions) == 1 else 'base'

    def variant(self, name: str) -> Variant | None:
        """The variant called ``name``, or None."""
        return next((v for v in self.variants if v.name == name), None)

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return 1.0 / self.rate_hz

    @property
    def n_steps(self) -> int:
        """Control steps per run."""
        return int(round(self.duration_s * self.rate_hz))

    @property
    def seed_list(self) -> list[int]:
        """The paired seeds."""
        return list(range(self.first_seed, self.first_seed + self.seeds))

    @property
    def plot_sigma(self) -> float:
        """The noise level of the plotted runs [m]."""
        if self.plot_sigma_m >= 0.0:
            return self.plot_sigma_m
        sigmas = sorted(self.noise.position_sigmas_m)
        return sigmas[(len(sigmas) - 1) // 2]

    def replace(self, **changes) -> Scenario:
        """Return a copy with ``changes`` applied together, each value checked by name."""
        fields = {f.name: f for f in dataclasses.fields(self)}
        checked = {}
        for name, value in changes.items():
            if name not in fields:
                raise ConfigError(f'unknown key {name!r}')
            if name in ('references', 'conditions', 'variants') \
                    or dataclasses.is_dataclass(value):
                checked[name] = value
            else:
                checked[name] = coerce('', fields[name], value)
        return dataclasses.replace(self, **checked)


def parse_reference(item: Any, where: str) -> NamedReference:
    """Build one entry of ``references``: an example name, or ``{name, base, config}``.

    ``base`` (default ``none``: the ReferenceConfig defaults) names a shipped example whose
    values ``config`` overrides.
    """
    if isinstance(item, str):
        if item not in EXAMPLES:
            raise ConfigError(f'{where}: {item!r} is not a shipped example; known: '
                              f'{sorted(EXAMPLES)} (or give {{name, base, config}})')
        return NamedReference(item, build(ReferenceConfig, EXAMPLES[item], where))
    if not isinstance(item, Mapping):
        raise ConfigError(f'{where}: expected an example name or a mapping, got {item!r}')
    unknown = sorted(set(item) - {'name', 'base', 'config', 'curve', 'stress'})
    if unknown:
        raise ConfigError(f'{where}: unknown key(s) {unknown}; allowed: [base, config, curve, '
                          'name, stress]')
    name = item.get('name')
    if not isinstance(name, str) or not name:
        raise ConfigError(f'{where}.name: expected a non-empty string, got {name!r}')
    stress = item.get('stress', False)
    if not isinstance(stress, bool):
        raise ConfigError(f'{where}.stress: expected true or false, got {stress!r}')
    if 'curve' in item:
        if 'base' in item or 'config' in item:
            raise ConfigError(f'{where}: a curve takes no base or config')
        return NamedReference(name, build(CurveConfig, item['curve'] or {}, f'{where}.curve'),
                              stress)
    base = item.get('base', 'none')
    if base != 'none' and base not in EXAMPLES:
        raise ConfigError(f'{where}.base: {base!r} is not one of {["none", *sorted(EXAMPLES)]}')
    overrides = item.get('config') or {}
    if not isinstance(overrides, Mapping):
        raise ConfigError(f'{where}.config: expected a mapping, got {overrides!r}')
    merged = merge(EXAMPLES.get(base, {}), overrides)
    return NamedReference(name, build(ReferenceConfig, merged, f'{where}.config'), stress)


def parse_conditions(raw: Any, base: Mapping[str, Any]) -> tuple[Condition, ...]:
    """Build ``conditions``: each {name, robot, mismatch, noise} overrides ``base``'s sections."""
    if raw is None:
        return ()
    if not isinstance(raw, (list, tuple)):
        raise ConfigError(f'conditions: expected a list, got {raw!r}')
    out = []
    for i, item in enumerate(raw):
        where = f'conditions[{i}]'
        if not isinstance(item, Mapping):
            raise ConfigError(f'{where}: expected a mapping, got {item!r}')
        unknown = sorted(set(item) - {'name', 'robot', 'mismatch', 'noise'})
        if unknown:
            raise ConfigError(f'{where}: unknown key(s) {unknown}; allowed: [mismatch, name, '
                              'noise, robot]')
        name = item.get('name')
        if not isinstance(name, str) or not name:
            raise ConfigError(f'{where}.name: expected a non-empty string, got {name!r}')
        sections = {}
        for key, cls in (('robot', RobotParams), ('mismatch', MismatchConfig),
                         ('noise', NoiseConfig)):
            merged = dict(base.get(key) or {})
            merged.update(item.get(key) or {})
            if key == 'robot':
                for bad, instead in _ROBOT_NOISE_KEYS.items():
                    if bad in merged:
                        raise ConfigError(f'{where}.robot.{bad}: set {instead} instead')
            sections[key] = build(cls, merged, f'{where}.{key}')
        out.append(Condition(name, **sections))
    return tuple(out)


def parse_variants(raw: Any) -> tuple[Variant, ...]:
    """Build ``variants``: {name: {controller, <suite section>: {key: value}}}."""
    if raw is None:
        return ()
    if not isinstance(raw, Mapping):
        raise ConfigError(f'variants: expected a mapping of name -> settings, got {raw!r}')
    out = []
    sections = ('limits', 'fpc', 'npc', 'kanayama', 'pure_pursuit')
    for name, item in raw.items():
        where = f'variants.{name}'
        if not isinstance(item, Mapping) or item.get('controller') not in CONTROLLER_NAMES:
            raise ConfigError(f'{where}.controller: expected one of {list(CONTROLLER_NAMES)}')
        if name in CONTROLLER_NAMES:
            raise ConfigError(f'{where}: a variant may not take a controller\'s own name')
        overrides = []
        for section, values in item.items():
            if section == 'controller':
                continue
            if section not in sections or not isinstance(values, Mapping):
                raise ConfigError(f'{where}.{section}: expected a mapping for one of '
                                  f'{sorted(sections)}')
            for key, value in values.items():
                overrides.append((section, key, value))
        variant = Variant(str(name), item['controller'], tuple(overrides))
        apply_variant(ControllerSuiteConfig(), variant)          # checks every key now
        out.append(variant)
    return tuple(out)


def apply_variant(suite: ControllerSuiteConfig, variant: Variant) -> ControllerSuiteConfig:
    """The controller suite with the variant's settings; errors name the key."""
    changed = {}
    for section, key, value in variant.overrides:
        current = changed.get(section, getattr(suite, section))
        try:
            changed[section] = check(current, key, value)
        except ConfigError as exc:
            raise ConfigError(f'variants.{variant.name}.{section}: {exc}') from None
    return dataclasses.replace(suite, **changed)


def scenario_from_mapping(mapping: Mapping[str, Any]) -> Scenario:
    """Build a :class:`Scenario` from a mapping; raise ConfigError naming the bad key."""
    if not isinstance(mapping, Mapping):
        raise ConfigError(f'scenario: expected a mapping, got {mapping!r}')
    data = dict(mapping)
    conditions = parse_conditions(data.pop('conditions', None), data)
    variants = parse_variants(data.pop('variants', None))
    controllers = data.pop('controllers', None)
    plot_sigma = data.pop('plot_sigma_m', None)
    raw_refs = data.pop('references', ['example1'])
    if not isinstance(raw_refs, (list, tuple)) or not raw_refs:
        raise ConfigError(f'references: expected a non-empty list, got {raw_refs!r}')
    refs = tuple(parse_reference(item, f'references[{i}]') for i, item in enumerate(raw_refs))
    robot = data.get('robot')
    if isinstance(robot, Mapping):
        for key, instead in _ROBOT_NOISE_KEYS.items():
            if key in robot:
                raise ConfigError(f'robot.{key}: set {instead} instead (the measurement noise '
                                  'is drawn once per seed and shared by every controller)')
    scenario = dataclasses.replace(build(Scenario, data), references=refs)
    changes: dict[str, Any] = {'conditions': conditions, 'variants': variants}
    if controllers is not None:
        if not isinstance(controllers, (list, tuple)):
            raise ConfigError(f'controllers: expected a list, got {controllers!r}')
        changes['controllers'] = tuple(str(c) for c in controllers)
    if plot_sigma is not None:
        changes['plot_sigma_m'] = coerce('', _field(Scenario, 'plot_sigma_m'), plot_sigma)
    try:
        return dataclasses.replace(scenario, **changes)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(str(exc)) from None


def _field(cls, name: str) -> dataclasses.Field:
    return next(f for f in dataclasses.fields(cls) if f.name == name)


def load_scenario(path: str | Path) -> Scenario:
    """Read and build a scenario YAML file; errors name the file and the key."""
    try:
        return scenario_from_mapping(load_yaml(path))
    except ConfigError as exc:
        if str(exc).startswith(str(path)):
            raise
        raise ConfigError(f'{path}: {exc}') from None


def scenario_to_dict(scenario: Scenario) -> dict[str, Any]:
    """Return a plain (JSON/YAML-friendly) mapping of a scenario, references included."""
    out = {}
    for f in dataclasses.fields(scenario):
        value = getattr(scenario, f.name)
        if f.name == 'references':
            out[f.name] = [{'name': r.name, 'stress': r.stress,
                            ('curve' if r.is_curve else 'config'): to_dict(r.config)}
                           for r in value]
        elif f.name == 'conditions':
            out[f.name] = [{'name': c.name, 'robot': to_dict(c.robot),
                            'mismatch': to_dict(c.mismatch), 'noise': to_dict(c.noise)}
                           for c in value]
        elif f.name == 'variants':
            out[f.name] = {v.name: {'controller': v.controller,
                                    **{f'{s}.{k}': val for s, k, val in v.overrides}}
                           for v in value}
        elif dataclasses.is_dataclass(value):
            out[f.name] = to_dict(value)
        elif isinstance(value, tuple):
            out[f.name] = list(value)
        else:
            out[f.name] = value
    return out


def true_robot(scenario: Scenario, seed: int) -> RobotParams:
    """The robot of one seed: the scenario's robot with the seed's parameter mismatch.

    The measurement noise of the simulator is switched off; the closed loop adds the paired
    noise of :func:`noise_draws` itself.
    """
    nominal = dataclasses.replace(scenario.robot, position_noise_m=0.0, heading_noise_rad=0.0)
    m = scenario.mismatch
    if m.fraction == 0.0 and m.bias == 0.0:
        return nominal
    rng = np.random.default_rng([seed, STREAM_MISMATCH])
    draws = rng.uniform(-1.0, 1.0, len(MISMATCHABLE))
    factors = dict(zip(MISMATCHABLE, 1.0 + m.bias + m.fraction * draws))
    changes = {name: getattr(nominal, name) * float(factors[name]) for name in m.parameters}
    true = nominal
    for name, value in changes.items():
        try:
            true = check(true, name, value)
        except ConfigError as exc:
            raise ConfigError(f'mismatch: robot.{name} x {factors[name]:.3f}: {exc}') \
                from None
    return true


def noise_draws(scenario: Scenario, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Standard-normal measurement noise and the non-finite mask of one seed.

    Returns
    -------
    z : ndarray, shape (n_steps, 3)
        Unit Gaussian draws for (x, y, heading); the loop scales the first two by the
        position sigma, the third by ``noise.heading_sigma_rad``. Identical for every
        controller and every sigma of the seed (common random numbers).
    nonfinite : ndarray of bool, shape (n_steps,)
        Steps whose measurement is replaced by NaN.
    """
    rng = np.random.default_rng([seed, STREAM_NOISE])
    n = scenario.n_steps
    z = rng.standard_normal((n, 3))
    nonfinite = rng.random(n) < scenario.noise.nonfinite_rate
    return z, nonfinite


def reference_key(seed: int) -> bytes:
    """The reference key of one seed, derived from the public demo key.

    Each seed patrols a different path (initial conditions follow the key); every controller
    of the seed follows the same one.
    """
    return keys.hkdf(keys.DEMO_KEY, f'chaos_patrol evaluation seed {seed}'.encode(), 32)
