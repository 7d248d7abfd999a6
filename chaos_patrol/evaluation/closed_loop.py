"""The headless closed loop: reference, controller and simulated base without ROS.

One control step does what the three nodes do between them, with the same core code:

1. the odometry pose is the true pose of :class:`~chaos_patrol.robot.DiffDriveSim` plus the
   seed's measurement noise (sim_base_node publishes a localised pose the same way);
2. the preview ``ref`` comes from :class:`~chaos_patrol.reference.ReferenceBuffer` over the
   :class:`~chaos_patrol.reference.SecureReference` of the seed's key (reference_node);
3. the controller of :func:`~chaos_patrol.control.registry.make_controller` turns pose and
   preview into ``[v, w]`` through :class:`~chaos_patrol.control.base.SafeController`, the
   same step controller_node runs: the command is limited, and a non-finite measurement, a
   non-finite output or a controller error give a zero command and reset the controller;
4. the serial bridge maps the twist to wheel rates with the *nominal* wheel radius and track
   (the true, mismatched ones are unknown to it) and the simulator integrates one period.

All controllers of a paired run (:func:`run_paired`) see the same reference samples, the same
true robot and the same noise draws. Pure numpy/stdlib; no ROS, no plotting.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

from chaos_patrol.config import check
from chaos_patrol.control.base import SafeController, TrackingController
from chaos_patrol.control.registry import ControllerSuiteConfig, make_controller
from chaos_patrol.evaluation.paths import curve_samples
from chaos_patrol.evaluation.scenario import (STREAM_ROBOT, NamedReference, Scenario,
                                              apply_variant, noise_draws, reference_key,
                                              true_robot)
from chaos_patrol.governor import ProgressGovernor, buffer_path
from chaos_patrol.reference import ReferenceBuffer, ReferenceConfig, Sample, SecureReference
from chaos_patrol.robot import DiffDriveSim, wheel_rates_from_twist


class RecordedReference:
    """Replays the samples of a :class:`SecureReference` through the generator interface.

    :class:`ReferenceBuffer` only uses ``config`` and ``advance(t)``; this class answers both
    exactly as the generator it recorded would have, so one generated path serves every
    controller of a paired run at no extra cost.

    Parameters
    ----------
    config
        The generator's configuration.
    samples
        Its samples from t = 0, in order.
    """

    def __init__(self, config: ReferenceConfig, samples: Sequence[Sample]):
        self.config = config
        self._samples = list(samples)
        self._k = 0

    @classmethod
    def record(cls, generator: SecureReference, duration_s: float) -> RecordedReference:
        """Run a fresh ``generator`` up to ``duration_s`` and keep its samples."""
        return cls(generator.config, generator.advance(duration_s))

    def fresh(self) -> RecordedReference:
        """A replay from the start (the recorded samples are shared, not copied)."""
        return RecordedReference(self.config, self._samples)

    @property
    def samples(self) -> list[Sample]:
        """All recorded samples (do not modify)."""
        return self._samples

    def advance(self, t: float) -> list[Sample]:
        """Return the samples up to the first one at or after ``t`` not returned before."""
        start = self._k
        n = len(self._samples)
        while self._k == 0 or self._samples[self._k - 1].t < t:
            if self._k >= n:
                raise RuntimeError(f'recorded reference ends at {self._samples[-1].t:.3f} s, '
                                   f'asked for {t:.3f} s')
            self._k += 1
        return self._samples[start:self._k]


def modes_at(recorded: RecordedReference, times: np.ndarray) -> np.ndarray:
    """The active mode at each of ``times``, as :meth:`ReferenceBuffer.mode_at` gives it.

    The mode of the last sample at or before t (the first sample before the path starts),
    vectorised over the whole run instead of one look-up per step.
    """
    st = np.array([s.t for s in recorded.samples])
    sm = np.array([s.mode for s in recorded.samples], dtype=int)
    i = np.clip(np.searchsorted(st, times, side='right') - 1, 0, len(st) - 1)
    return sm[i]


@dataclass
class RunRecord:
    """Everything one closed-loop run recorded, one row per control step.

    Attributes
    ----------
    t : (n,) control instants [s]
    ref : (n, 2) reference point at t (preview row 0) [m]
    mode : (n,) active switching mode
    pose : (n, 3) true pose (x, y, phi) before the step [m, m, rad]
    measured : (n, 3) the odometry pose handed to the controller
    raw_command : (n, 2) controller output [v, w] (NaN where it was not called)
    command : (n, 2) the limited command sent to the plant [m/s, rad/s]
    step_time_s : (n,) wall time of ``controller.step`` (NaN where not called) [s]
    estimate : (n, 2) the controller's estimator output (NaN if it has none) [m]
    stopped : (n,) a zero command was sent because of a problem
    point_offset_m : distance ahead of the axle of the point the controller tracks and
        estimates (the offset point P of METHOD.md section 6 for the fuzzy and predictive
        controllers, 0 for the axle trackers) [m]
    path_time : (n,) path time of the reference at each step (= t without a governor) [s]
    condition : the name of the robot condition
    stress : the reference is a stress case (jumps)
    v_max_mps : the linear velocity limit of the run [m/s]
    """

    controller: str
    reference: str
    seed: int
    sigma_m: float
    dt: float
    t: np.ndarray
    ref: np.ndarray
    mode: np.ndarray
    pose: np.ndarray
    measured: np.ndarray
    raw_command: np.ndarray
    command: np.ndarray
    step_time_s: np.ndarray
    estimate: np.ndarray
    stopped: np.ndarray
    wall_time_s: float = 0.0
    state_finite: bool = True
    point_offset_m: float = 0.0
    path_time: np.ndarray | None = None
    condition: str = 'base'
    stress: bool = False
    v_max_mps: float = 0.3

    @property
    def has_estimate(self) -> bool:
        """True if the controller exposed an estimate at some step."""
        return bool(np.any(np.isfinite(self.estimate[:, 0])))


def seeded_suite(config: ControllerSuiteConfig, seed: int) -> ControllerSuiteConfig:
    """Offset the ``seed`` of every controller section that has one by the run seed."""
    changes = {}
    for f in dataclasses.fields(config):
        section = getattr(config, f.name)
        if dataclasses.is_dataclass(section) and any(
                g.name == 'seed' for g in dataclasses.fields(section)):
            changes[f.name] = check(section, 'seed', (int(section.seed) + seed) % (2**31 - 1))
    return dataclasses.replace(config, **changes) if changes else config


def build_controller(scenario: Scenario, name: str, seed: int,
                     reference: NamedReference | None = None) -> TrackingController:
    """The controller ``name`` (or variant) of the scenario for run ``seed``.

    The controllers' ``patrol_area_m`` is the reference's area, as a user sets it to the
    patrol area.
    """
    suite = scenario.control
    if reference is not None:
        suite = check(suite, 'patrol_area_m', list(reference.area_m))
    variant = scenario.variant(name)
    if variant is not None:
        suite = apply_variant(suite, variant)
    if scenario.controller_seed_per_run:
        suite = seeded_suite(suite, seed)
    controller = make_controller(suite, variant.controller if variant else name)
    if variant is not None:
        controller.name = variant.name
    return controller


def record_reference(scenario: Scenario, reference: NamedReference, seed: int
                     ) -> RecordedReference:
    """Generate the seed's reference path once, long enough for a run and its preview."""
    horizon = scenario.duration_s + scenario.preview_s + 3.0 * reference.config.sample_period_s
    if reference.is_curve:
        return RecordedReference(reference.config,
                                 curve_samples(reference.config, seed, horizon))
    generator = SecureReference(reference.config, reference_key(seed))
    return RecordedReference.record(generator, horizon)


def point_offset(controller: TrackingController) -> float:
    """Distance ahead of the axle of the point a controller tracks and estimates [m].

    The fuzzy predictive controllers and the NPC steer (and estimate) the offset point P
    (``config.offset_m``); a controller without an ``offset_m`` setting tracks the axle.
    """
    value = getattr(getattr(controller, 'config', None), 'offset_m', 0.0)
    return float(value) if isinstance(value, (int, float)) else 0.0


def _read_estimate(controller: TrackingController) -> np.ndarray | None:
    est = getattr(controller, 'estimate', None)
    if est is None:
        return None
    est = np.asarray(est, dtype=float).ravel()
    return est[:2] if est.size >= 2 else None


def run_closed_loop(scenario: Scenario, reference: NamedReference, seed: int, sigma_m: float,
                    controller: TrackingController | str, *,
                    recorded: RecordedReference | None = None,
                    noise: tuple[np.ndarray, np.ndarray] | None = None,
                    name: str | None = None) -> RunRecord:
    """Run one controller on one reference, seed and noise level.

    Parameters
    ----------
    scenario
        Duration, rate, robot, mismatch, noise and limits.
    reference
        The reference path (its generator config).
    seed
        The paired seed: reference key, parameter mismatch and noise draws follow from it.
    sigma_m
        Standard deviation of the position noise [m].
    controller
        A controller name (built with :func:`build_controller`) or a controller object.
    recorded, noise
        The seed's reference samples and noise draws, when the caller shares them between
        controllers (:func:`run_paired`); generated here otherwise.
    name
        Controller name for the record (default: the controller's ``name``).
    """
    if isinstance(controller, str):
        controller = build_controller(scenario, controller, seed, reference)
    name = name or getattr(controller, 'name', type(controller).__name__)
    recorded = recorded.fresh() if recorded is not None else record_reference(
        scenario, reference, seed)
    z, nonfinite = noise if noise is not None else noise_draws(scenario, seed)
    dt, n = scenario.dt, scenario.n_steps
    limits = scenario.control.limits
    nominal = scenario.robot
    r_nom, l_nom = nominal.wheel_radius_m, nominal.half_track_m
    heading_sigma = scenario.noise.heading_sigma_rad

    governor = ProgressGovernor(scenario.governor)
    buffer = ReferenceBuffer(recorded, keep_s=scenario.governor.search_back_s
                             + scenario.preview_s + 1.0)
    rc = reference.config
    if reference.is_curve:
        first, second = recorded.samples[0], recorded.samples[1]
        start = (first.x + scenario.start_offset_m[0], first.y + scenario.start_offset_m[1],
                 math.atan2(second.y - first.y, second.x - first.x) + scenario.start_yaw_rad)
    else:
        start = (rc.start_x_m + scenario.start_offset_m[0],
                 rc.start_y_m + scenario.start_offset_m[1], scenario.start_yaw_rad)
    n_preview = int(round(scenario.preview_s / dt)) + 1
    sim = DiffDriveSim(true_robot(scenario, seed), np.random.default_rng([seed, STREAM_ROBOT]),
                       start)
    controller.reset()

    rec_t = dt * np.arange(n)
    rec_ref = np.full((n, 2), np.nan)
    rec_mode = np.zeros(n, dtype=int)
    rec_pose = np.full((n, 3), np.nan)
    rec_meas = np.full((n, 3), np.nan)
    rec_raw = np.full((n, 2), np.nan)
    rec_cmd = np.zeros((n, 2))
    rec_step = np.full(n, np.nan)
    rec_est = np.full((n, 2), np.nan)
    rec_stop = np.zeros(n, dtype=bool)
    rec_path_t = np.full(n, np.nan)

    safe = SafeController(controller, limits)
    state_finite = True
    wall0 = time.perf_counter()
    for k in range(n):
        t = rec_t[k]
        pose = sim.pose
        if not np.all(np.isfinite(pose)):
            state_finite = False
            break
        rec_pose[k] = pose
        meas = pose.copy()
        meas[0] += sigma_m * z[k, 0]
        meas[1] += sigma_m * z[k, 1]
        meas[2] = math.remainder(meas[2] + heading_sigma * z[k, 2], 2.0 * math.pi)
        if nonfinite[k]:
            meas[:] = np.nan
        rec_meas[k] = meas
        if scenario.governor.enabled:
            governor.observe(meas[:2], buffer_path(buffer, governor.search_times()))
            ref = buffer_path(buffer, governor.preview_times(n_preview, dt))
        else:
            _, ref = buffer.window(t, scenario.preview_s, dt)
        rec_ref[k] = ref[0]
        rec_path_t[k] = governor.path_time_s

        result = safe.step(meas, ref, dt)
        rec_step[k] = result.step_time_s
        rec_raw[k] = result.raw
        if not math.isnan(result.step_time_s):
            est = _read_estimate(controller)
            if est is not None:
                rec_est[k] = est
        cmd = result.command
        rec_stop[k] = result.problem is not None
        rec_cmd[k] = cmd
        sim.set_wheel_rates(*wheel_rates_from_twist(cmd[0], cmd[1], r_nom, l_nom))
        sim.step(dt)
        governor.advance(dt)
    wall = time.perf_counter() - wall0
    rec_mode[:] = modes_at(recorded, np.where(np.isfinite(rec_path_t), rec_path_t, rec_t))
    return RunRecord(name, reference.name, seed, float(sigma_m), dt, rec_t, rec_ref, rec_mode,
                     rec_pose, rec_meas, rec_raw, rec_cmd, rec_step, rec_est, rec_stop,
                     wall, state_finite, point_offset(controller), rec_path_t,
                     scenario.condition_name, reference.stress, limits.v_max_mps)


def run_paired(scenario: Scenario, reference: NamedReference, seed: int,
               controllers: Iterable[str] | None = None,
               sigmas: Iterable[float] | None = None) -> list[RunRecord]:
    """Run every controller at every noise level on one seed's shared path and draws.

    Returns one record per (sigma, controller), sigma-major.
    """
    controllers = list(controllers if controllers is not None else scenario.controllers)
    sigmas = list(sigmas if sigmas is not None else scenario.noise.position_sigmas_m)
    recorded = record_reference(scenario, reference, seed)
    noise = noise_draws(scenario, seed)
    return [run_closed_loop(scenario, reference, seed, sigma, name, recorded=recorded,
                            noise=noise)
            for sigma in sigmas for name in controllers]
