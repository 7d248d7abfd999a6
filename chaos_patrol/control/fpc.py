"""The fuzzy fractional predictive controller (T3FPC, and T2FPC with ``fuzzy_type='t2'``).

METHOD.md section 6 and the control law of section 4, per output channel (x and y of the
point P a distance d_p ahead of the wheel axle), vectorised over both channels; the
identifier is :mod:`chaos_patrol.control.estimator` (section 4), the horizon prediction and
the BBO tuning are :mod:`chaos_patrol.control.horizon` (section 5).

* channel units: positions are divided by the length unit ``ell = U * 1 s`` (U the bound of
  |u|, m/s), so that the nominal kinematics of P, dP/dt = u, read D^1 xi = u/U -- the form
  of the fractional model of section 4;
* the reference of P: each preview point moved d_p along the path's direction there, the
  direction taken as the chord of the path over +-``corner_lookahead_s`` around it
  (:func:`lead_reference_centred`). On a straight line and a circle run at constant speed
  this is the tangent, so the axle lies on the path; at a corner the direction turns over
  the look-ahead window before and after it, so P's reference stays continuous instead of
  jumping by 2 d_p sin(angle / 2), and the robot starts turning before the corner;
* cross-track correction (``cross_track_gain``, a deviation: METHOD tracks P alone): P's
  reference is moved across the path against the axle's cross-track error, so that the
  axle, which follows P only through the offset point's internal dynamics (a heading
  error that decays at v / d_p), returns (1 + gain) times faster after a corner
  (:meth:`FuzzyPredictiveController._towards_path`);
* feed-forward: the velocity of P's reference over the coming period (the preview's own
  speed and, through the moving lead direction, its curvature), u_ff = (P_d(t+h) - P_d(t))
  / h, enters every candidate's control and the applied one: u = u_ff + U (u_p + u_c)/U,
  saturated at U per channel. The predictive and compensating parts then correct only what
  the feed-forward misses (model error, faults, the start), so they no longer lag on fast
  and curved sections;
* compensator: ``u_c = U [xi_bar + f_bar + u_p_bar/U + delta_bar |e_hat|/(|e|+eps)]
  e/(|e|+eps)`` (sign(e) smoothed), with f_bar and u_p_bar the projection bounds of the two
  consequent vectors (|f| <= max|theta| since the regressor sums to 1) and xi_bar the bound
  of the reference rate not fed forward;
* predictive part: u_p = g[X_g, theta_g], X_g = [xi, e, D^q e, D^-q e], tuned by BBO over
  the horizon (:func:`~chaos_patrol.control.horizon.tune_population`);
* type-3 contains type-2 (a deviation from METHOD.md section 3 in the parameterisation of
  g, not in its form): the type-3 g is ``g = theta_2 . xi_2(X_g) + theta_3 . xi_3(X_g)``,
  the type-2 system at ``t2_alpha`` plus a type-3 system of per-slice offsets, clipped to
  the consequent bound. The offsets start at 0 and only the mutation moves them
  (``type3_offset_scale``); theta_2 is drawn, migrated and mutated with exactly the
  random numbers of the type-2 controller of the same seed. So with the offsets held at 0
  the type-3 controller *is* the type-2 one, and with them it searches a superset of the
  type-2 controller's functions at the same budget: type-3 can only add. (With per-slice
  consequents alone, METHOD's layout, the type-2 system is not reachable: the slices weigh
  the memberships at other levels, and BBO spread the same budget over 128 consequents
  instead of 32.);
* input scaling: the position inputs span the patrol area (``patrol_area_m`` of the
  controller suite, passed as ``area``) unless ``position_center_m`` /
  ``position_halfspan_m`` are set, and the D^q e input scales with U;
* noise-adaptive estimator (a deviation from METHOD.md's fixed k_o and mu,
  ``noise_adaptive``): the estimator's gains are scaled down while the innovation is white
  measurement noise and back up when it is coloured by model error
  (:class:`~chaos_patrol.control.estimator.InnovationBandwidth`); without noise they are
  the configured ones;
* loop delay: the measured pose is predicted D ahead along the velocities the robot
  delivers for the commands already sent (:mod:`chaos_patrol.control.delay`: a Smith
  predictor with an online fit of delivered per commanded velocities);
* saturation: u is clipped to 0 <= v <= U along the heading (``reverse``: |v| <= U) and,
  on its own, to d_p |w| <= d_p w_max across it (:func:`saturate_in_heading_frame`), in
  the applied control and in BBO's candidates alike; METHOD's per-channel "saturate u at
  U" (``saturate_in_robot_frame: false``) cut v whenever the robot turned;
* forward only (``reverse: false``, a deviation: METHOD's M(phi)^-1 gives any sign of v):
  before the clip, a demand with a part against the heading is turned across it, its size
  kept, to one side held until the demand is ahead again (:func:`drop_backward`,
  :func:`backward_side`), in the applied control and in BBO's candidates. Where the
  reference doubles back on itself (the cusps of the paper's track law) or turns by more
  than 90 degrees, P's lead swings behind the robot; reversing there, the robot settled
  driving backwards with P trailing, 2 d_p off the path (stable: the mirror of the forward
  equilibrium), and never turned round. Clipping v at 0 alone leaves a demand straight
  behind with nothing across: the robot stood still. Now it turns on the spot;
* mapping (section 6): [v, w] = M(phi)^-1 [u_x, u_y], then :func:`limit_command`.

Pure numpy; no ROS.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np

from chaos_patrol.config import ConfigError, param
from chaos_patrol.control.base import Limits, PreviewSanitizer, limit_command
from chaos_patrol.control.bbo import BBO
from chaos_patrol.control.delay import (DeliveredMotionFit, LoopDelayEstimator,
                                        LoopDelayPredictor, MotionHistory)
from chaos_patrol.control.estimator import FractionalEstimator, InnovationBandwidth
from chaos_patrol.control.fractional import GLOperator
from chaos_patrol.control.fuzzy import N_INPUTS, make_fls
from chaos_patrol.control.horizon import HorizonPredictor, tune_population

#: The patrol area assumed when neither the caller nor the configuration gives one
#: (the default ReferenceConfig area) [x_min, y_min, x_max, y_max] [m].
DEFAULT_AREA_M = (0.0, 0.0, 10.0, 10.0)

#: Weight of the BBO cost's tie-break: the squared demand beyond the limits (the g bound and
#: the saturation), in channel units. Clipped candidates that apply the same control cost
#: the same, and which of them survives then hung on rounding (numpy against compiled sums);
#: this weight is far below any cost difference that moves the control.
TIE_BREAK = 1e-6


@dataclass(frozen=True)
class FPCConfig:
    """Tunables of the fuzzy fractional predictive controller (METHOD.md sections 3-6)."""

    fractional_order: float = param(0.95, 'fractional order q of the model, the adaptation '
                                    'law and the error operators (0 < q <= 1)',
                                    low=0.05, high=1.0)
    delay_samples: int = param(5, 'delay tau between the inputs of X_f [samples]',
                               low=1, high=200)
    horizon_steps: int = param(10, 'prediction horizon pi [control periods]', low=1, high=100)
    population: int = param(20, 'BBO population size N', low=2, high=500)
    generations: int = param(2, 'BBO generations per control step', low=0, high=50)
    migration_eta: float = param(0.5, 'BBO migration step eta, P_j + eta (P_j\' - P_j)',
                                 low=0.01, high=1.0)
    mutation_rate: float = param(0.2, 'probability that a BBO row is mutated per generation',
                                 low=0.0, high=1.0)
    mutation_scale: float = param(0.3, 'BBO mutation step, fraction of the consequent bound',
                                  low=0.0, high=2.0)
    type3_offset_scale: float = param(1.0, 'mutation step of the type-3 offsets of g '
                                      'relative to that of the type-2 consequents, at equal '
                                      'output spread; 0 = offsets held at 0 (g is then the '
                                      'type-2 system the type-3 one contains)',
                                      low=0.0, high=10.0)
    init_spread: float = param(0.2, 'initial population: uniform within this fraction of '
                               'the consequent bound', low=0.0, high=1.0)
    adaptation_rate: float = param(2.5, 'adaptation rate mu of D^q theta_f = mu e_hat xi_f '
                                   '/ |xi_f|^2, the rate of f per unit estimation error '
                                   '[1/s^q] (see chaos_patrol.control.estimator)',
                                   low=0.0, high=1000.0)
    observer_gain: float = param(4.0, 'output injection k_o of the estimator model '
                                 '[1/s^q]; 0 = METHOD.md model verbatim', low=0.0, high=100.0)
    noise_adaptive: bool = param(True, 'scale the observer gain by lambda and the '
                                 'adaptation rate by lambda^2, lambda in [bandwidth_min, 1] '
                                 'set online from the innovation: down while it is white '
                                 '(measurement noise), up when it is coloured (model error) '
                                 '(chaos_patrol.control.estimator.InnovationBandwidth); '
                                 'false: the fixed gains')
    bandwidth_min: float = param(0.3, 'smallest bandwidth scale lambda of the estimator '
                                 '(noise_adaptive)', low=0.01, high=1.0)
    noise_window_s: float = param(2.0, 'time constant of the noise-level and colour '
                                  'statistics of noise_adaptive [s]', low=0.05, high=60.0)
    colour_window_s: float = param(0.5, 'time constant of the mean innovation whose power '
                                   'tells model error from noise (noise_adaptive) [s]',
                                   low=0.02, high=10.0)
    colour_ratio: float = param(1.0, 'power of the mean innovation, relative to what white '
                                'noise of the estimated level gives, at which lambda holds '
                                '(noise_adaptive): lower keeps the gains higher',
                                low=0.1, high=100.0)
    noise_free_sigma_m: float = param(0.002, 'measurement noise the observer gain and the '
                                      'adaptation rate are for: above it lambda <= '
                                      'sqrt(this / the estimated noise) (noise_adaptive) [m]',
                                      low=0.0, high=1.0)
    bandwidth_rate_s: float = param(1.0, 'time for lambda to fall by a factor e '
                                    '(noise_adaptive; it may rise 4 times faster) [s]',
                                    low=0.01, high=60.0)
    theta_f_bound: float = param(1.0, 'projection box |theta_f| <= bound of the estimator '
                                 'consequents [channel units / s^q]', low=0.01, high=100.0)
    theta_g_bound: float = param(1.0, 'box |theta_g| <= bound of the predictive consequents '
                                 '(u_p / U)', low=0.01, high=10.0)
    ref_rate_bound: float = param(0.5, 'xi_bar, bound of |D^q xi_d| in channel units',
                                  low=0.0, high=100.0)
    approx_error_bound: float = param(0.1, 'delta_bar, bound of the approximation error',
                                      low=0.0, high=100.0)
    eps_m: float = param(0.2, 'eps of the smoothed sign e/(|e|+eps) [m]', low=1e-4, high=10.0)
    u_bound_mps: float = param(0.0, 'U, bound of each channel velocity |u| [m/s]; '
                               '0 = the linear velocity limit', low=0.0, high=10.0)
    alpha_levels: tuple = param([0.2, 0.5, 0.5, 0.9], 'type-3 slice levels as (lo, hi) pairs, '
                                'n_alpha = len / 2', low=0.01, high=1.0)
    t2_alpha: float = param(0.5, 'level of the footprint of the type-2 counterpart',
                            low=0.01, high=1.0)
    mf_half_width: float = param(2.0, 'half-width of the two MFs on the normalised input',
                                 low=1.05, high=10.0)
    memory_window: int = param(50, 'short-memory window of the Grünwald–Letnikov operators '
                               '[samples]', low=1, high=1000)
    position_center_m: tuple = param([], 'centre of the position inputs, x and y channel '
                                     '[m]; empty = the centre of the patrol area',
                                     low=-1e4, high=1e4, kind=float)
    position_halfspan_m: float = param(0.0, 'half-span of the position inputs [m]; 0 = half '
                                       'the larger side of the patrol area plus 1 m',
                                       low=0.0, high=1e4)
    error_scale_m: float = param(0.2, 'scale of the tracking-error input e [m]',
                                 low=1e-4, high=100.0)
    error_rate_scale: float = param(0.0, 'scale of the D^q e input [m/s^q]; 0 = U',
                                    low=0.0, high=100.0)
    error_integral_scale: float = param(0.2, 'scale of the D^-q e input [m s^q]',
                                        low=1e-4, high=100.0)
    feed_forward: bool = param(True, 'add the velocity of the reference of P from the '
                               'preview to the control (false: METHOD.md u = u_p + u_c)')
    corner_lookahead_s: float = param(0.4, 'half-window of the chord that gives the path '
                                      'direction for the lead of P: corners are taken over '
                                      '+- this much path time [s]; 0 = forward difference',
                                      low=0.0, high=5.0)
    predictive_part: str = param('bbo', 'u_p: bbo (tuned over the horizon), fixed (the '
                                 'initial population, never tuned) or off (u_p = 0)',
                                 choices=('bbo', 'fixed', 'off'))
    loop_delay_s: float = param(0.05, 'loop delay D, transport delay plus motor lag: the '
                                'pose is predicted D ahead with the commands already sent '
                                'and steered to the reference of t + D (a Smith predictor, '
                                'chaos_patrol.control.delay); 0 = off [s]',
                                low=0.0, high=1.0)
    loop_delay_estimate: bool = param(True, 'estimate the loop delay online from the '
                                      'commands and the measured heading, starting at '
                                      'loop_delay_s (chaos_patrol.control.delay)')
    loop_delay_max_s: float = param(0.25, 'largest loop delay the online estimate may '
                                    'find [s]', low=0.0, high=1.0)
    loop_delay_delivered: bool = param(True, 'predict over the loop delay with the '
                                       'velocities the robot delivers, fitted online '
                                       '(chaos_patrol.control.delay.DeliveredMotionFit); '
                                       'false: with the commanded ones')
    saturate_in_robot_frame: bool = param(True, 'saturate u in the robot frame: |v| <= U '
                                          'along the heading, d_p |w| <= d_p w_max across '
                                          'it, each clipped on its own (false: at U per '
                                          'world axis, x and y)')
    reverse: bool = param(False, 'let u drive the robot backwards (v < 0); false: v >= 0, '
                          'a demand behind the robot turns it on the spot (a reference that '
                          'doubles back, a corner sharper than 90 degrees: reversing there '
                          'lost the corner, or settled driving backwards along the path)')
    cross_track_gain: float = param(1.0, 'the reference of P moved towards the path by this '
                                    'times the axle\'s cross-track error (from the estimate, '
                                    'low-passed over cross_track_filter_s), so that the axle '
                                    'returns to the path at (1 + gain) v / d_p instead of '
                                    'v / d_p; scaled by noise_free_sigma_m / the estimated '
                                    'noise above it (noise_adaptive); 0 = off', low=0.0,
                                    high=5.0)
    cross_track_filter_s: float = param(0.2, 'time constant of the low-pass of the axle\'s '
                                        'cross-track error for cross_track_gain [s]',
                                        low=0.0, high=5.0)
    offset_m: float = param(0.2, 'distance d_p of the controlled point ahead of the axle [m]',
                            low=0.005, high=2.0)
    nominal_period_s: float = param(0.02, 'control period assumed when a step gets no valid '
                                    'dt [s]', low=1e-4, high=1.0)
    seed: int = param(0, 'seed of the BBO random generator', low=0, high=2**31 - 1)

    def __post_init__(self):
        levels = self.alpha_levels
        if len(levels) < 2 or len(levels) % 2:
            raise ConfigError(f'alpha_levels: needs (lo, hi) pairs, got {list(levels)}')
        for k in range(0, len(levels), 2):
            if not 0.0 < levels[k] < levels[k + 1] <= 1.0:
                raise ConfigError(f'alpha_levels: slice {k // 2} needs 0 < lo < hi <= 1, '
                                  f'got ({levels[k]}, {levels[k + 1]})')
        if len(self.position_center_m) not in (0, 2):
            raise ConfigError(f'position_center_m: needs 2 values (x, y) or none, got '
                              f'{list(self.position_center_m)}')
        if 0.0 < self.position_halfspan_m < 0.01:
            raise ConfigError(f'position_halfspan_m: expected 0 (auto) or >= 0.01, got '
                              f'{self.position_halfspan_m}')
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            values = value if isinstance(value, tuple) else (value,)
            for v in values:
                if isinstance(v, float) and not math.isfinite(v):
                    raise ConfigError(f'{f.name}: expected a finite number, got {v!r}')

    @property
    def alpha_slices(self) -> tuple:
        """The (lo, hi) pairs of ``alpha_levels``."""
        lv = self.alpha_levels
        return tuple((lv[k], lv[k + 1]) for k in range(0, len(lv), 2))


class FuzzyPredictiveController:
    """Type-3 (or type-2) fuzzy fractional predictive controller of the offset point.

    Parameters
    ----------
    config : FPCConfig
    limits : Limits
        Velocity limits; the command is limited with :func:`limit_command`.
    fuzzy_type : {'t3', 't2'}
        The only difference between T3FPC and T2FPC.
    area : sequence of 4 floats, optional
        The patrol area [x_min, y_min, x_max, y_max] [m] that the position inputs span
        (unless the configuration sets them); default :data:`DEFAULT_AREA_M`.

    Attributes
    ----------
    name : str
        ``'t3fpc'`` or ``'t2fpc'``.
    estimate : ndarray, shape (2,)
        The estimator's xi_hat of the x and y channel at the last step, as positions of the
        offset point [m] (NaN before the first valid pose).
    measured : ndarray, shape (2,)
        The measured offset point used at the last step [m] (NaN when missing).
    population : ndarray, shape (2, N, P_g)
        The BBO population of theta_g per channel, best first: type-2 P_g = 32; type-3
        P_g = 32 + 128, the contained type-2 consequents then the type-3 offsets.
    u_feed_forward, u_predictive, u_compensator : ndarray, shape (2,)
        u_ff, u_p and u_c of the last step per channel [m/s] (before the saturation at U).
    """

    def __init__(self, config: FPCConfig | None = None, limits: Limits | None = None,
                 fuzzy_type: str = 't3', area=None):
        self.config = config if config is not None else FPCConfig()
        self.limits = limits if limits is not None else Limits()
        if fuzzy_type not in ('t3', 't2'):
            raise ConfigError(f"fuzzy_type: expected 't3' or 't2', got {fuzzy_type!r}")
        cfg = self.config
        self.fuzzy_type = fuzzy_type
        self.name = fuzzy_type + 'fpc'
        self.fls = make_fls(fuzzy_type, cfg.alpha_slices, cfg.t2_alpha, cfg.mf_half_width)
        # the type-2 system that the type-3 g contains (None for type-2 itself)
        self.g_type2 = (make_fls('t2', (), cfg.t2_alpha, cfg.mf_half_width)
                        if fuzzy_type == 't3' else None)
        same = np.nonzero(self.fls.levels == cfg.t2_alpha)[0]
        self._t2_level = int(same[0]) if self.g_type2 is not None and same.size else None
        self.u_bound = cfg.u_bound_mps if cfg.u_bound_mps > 0.0 else self.limits.v_max_mps
        if not self.u_bound > 0.0:
            raise ConfigError('u_bound_mps: the channel bound U must be > 0 (set it or a '
                              'positive v_max_mps)')
        self.length_unit = self.u_bound * 1.0
        # across the heading P moves d_p w: the turn-rate limit bounds it (robot frame)
        self._across_bound = max(1.0, cfg.offset_m * self.limits.w_max_rps / self.u_bound)
        ell = self.length_unit
        q = cfg.fractional_order
        centre_m, halfspan_m = position_inputs(cfg, area)
        self.position_center_m, self.position_halfspan_m = centre_m, halfspan_m
        centre = centre_m / ell
        pos_scale = halfspan_m / ell
        rate_scale = cfg.error_rate_scale if cfg.error_rate_scale > 0.0 else self.u_bound
        self._g_center = np.zeros((2, N_INPUTS))
        self._g_center[:, 0] = centre
        self._g_inv_scale = 1.0 / np.array([pos_scale, cfg.error_scale_m / ell,
                                            rate_scale / ell, cfg.error_integral_scale / ell])
        self._eps = cfg.eps_m / ell
        self._z_g = np.zeros((2, N_INPUTS))
        predictive_bound = cfg.theta_g_bound if cfg.predictive_part != 'off' else 0.0
        self._comp_gain = cfg.ref_rate_bound + cfg.theta_f_bound + predictive_bound
        self.horizon = HorizonPredictor(self.fls, q, cfg.horizon_steps, cfg.delay_samples)
        self.horizon.set_inputs(centre, pos_scale)
        self.estimator = FractionalEstimator(
            self.fls, self.horizon.memberships, 2, q, cfg.memory_window, cfg.delay_samples,
            cfg.adaptation_rate, cfg.observer_gain, cfg.theta_f_bound,
            InnovationBandwidth(cfg.noise_window_s, cfg.colour_window_s, cfg.colour_ratio,
                                cfg.bandwidth_min, cfg.bandwidth_rate_s,
                                cfg.noise_free_sigma_m / self.length_unit)
            if cfg.noise_adaptive else None)
        self._preview_rows = cfg.horizon_steps + 1
        self._max_delay_s = (max(cfg.loop_delay_max_s, cfg.loop_delay_s)
                             if cfg.loop_delay_estimate else cfg.loop_delay_s)
        self.delay = LoopDelayPredictor(cfg.loop_delay_s, self._max_delay_s)
        self.delay_estimator = None
        self.motion_fit = None
        self.motion_history = None      # the commands and poses both of them read
        self.output_spread = output_spread(self.fls, cfg.t2_alpha, cfg.mf_half_width)
        self.reset()

    def reset(self) -> None:
        """Forget all internal state (start of a run); reseeds the optimiser."""
        cfg = self.config
        q = cfg.fractional_order
        rng = np.random.default_rng(cfg.seed)
        spread = min(1.0, cfg.init_spread) * cfg.theta_g_bound
        if self.g_type2 is None:
            self.bbo = BBO(cfg.population, -cfg.theta_g_bound, cfg.theta_g_bound,
                           cfg.migration_eta, cfg.mutation_rate, cfg.mutation_scale, rng)
            self.population = rng.uniform(-spread, spread, (2, cfg.population,
                                                            self.fls.n_params))
        else:
            # the type-2 consequents exactly as the type-2 controller draws them, the
            # offsets at 0 and mutated from a generator of their own
            P2, P3 = self.g_type2.n_params, self.fls.n_params
            scale = np.full(P2 + P3, cfg.mutation_scale)
            scale[P2:] *= cfg.type3_offset_scale * self.output_spread
            self.bbo = BBO(cfg.population, -cfg.theta_g_bound, cfg.theta_g_bound,
                           cfg.migration_eta, cfg.mutation_rate, scale, rng,
                           primary_dims=P2,
                           extra_seed=np.random.default_rng((cfg.seed, 3)))
            self.population = np.zeros((2, cfg.population, P2 + P3))
            self.population[..., :P2] = rng.uniform(-spread, spread,
                                                    (2, cfg.population, P2))
        self.estimator.reset()
        self.delay.reset()
        self.delay.delay_s = cfg.loop_delay_s
        if self.motion_history is not None:
            self.motion_history.reset()
        if self.delay_estimator is not None:
            self.delay_estimator.reset()
        if self.motion_fit is not None:
            self.motion_fit.reset()
        self.delay.gain = np.eye(2)
        self._pose_values = None
        self._lead_shift = np.zeros(2)
        self._cross_track = 0.0
        self._de_op = GLOperator(q, cfg.memory_window, (2,))
        self._ie_op = GLOperator(-q, cfg.memory_window, (2,))
        self._dt = cfg.nominal_period_s
        self.horizon.set_step(self._dt)
        self._prev_cmd = np.zeros(2)
        self._turn_side = 0.0       # reverse off: the side a demand behind is turned to
        self._phi = None
        self._lookahead_rows = 0
        self._preview = None
        self._past = None
        self.estimate = np.full(2, np.nan)
        self.measured = np.full(2, np.nan)
        self.u_feed_forward = np.zeros(2)
        self.u_predictive = np.zeros(2)
        self.u_compensator = np.zeros(2)

    def _set_period(self, h: float) -> None:
        """Rebuild what depends on the control period: ABM tables and the look-ahead rows."""
        self._dt = h
        self.horizon.set_step(h)
        cfg = self.config
        rows = int(round(cfg.corner_lookahead_s / h))
        fit = cfg.loop_delay_delivered and self._max_delay_s > 0.0
        if (cfg.loop_delay_estimate or fit) and (self.motion_history is None
                                                 or self.motion_history.period_s != h):
            self.motion_history = MotionHistory(h)
            if cfg.loop_delay_estimate:
                self.delay_estimator = LoopDelayEstimator(
                    cfg.loop_delay_s, cfg.loop_delay_max_s, h, history=self.motion_history)
                self.delay.delay_s = cfg.loop_delay_s
            if fit:
                self.motion_fit = DeliveredMotionFit(h, self._max_delay_s,
                                                     history=self.motion_history)
                self.delay.gain = np.eye(2)
        # the horizon model moves a held nu by (x h)^q / Gamma(q + 1) in x steps, the
        # kinematics of P (dP/dt = u) by x h: the feed-forward's excess in the model
        q = self.config.fractional_order
        x_h = h * np.arange(1, self.config.horizon_steps + 1)
        self._ff_model_excess = x_h ** q / math.gamma(q + 1.0) - x_h
        n = self._preview_rows + rows + math.ceil(self._max_delay_s / h - 1e-9) + 1
        if self._preview is None or n != self._preview.n:
            self._lookahead_rows = rows
            self._preview = PreviewSanitizer(n)
            self._past = None

    def step(self, pose, ref, dt: float) -> np.ndarray:
        """Return the limited command [v, w] (see :meth:`_step`); records it for the delay."""
        cmd = self._step(pose, ref, dt)
        self.delay.push(cmd, self._dt)
        if self.motion_history is not None:
            self.motion_history.observe(self._pose_values if self._pose_ok else None)
            if self.delay_estimator is not None:
                self.delay.delay_s = self.delay_estimator.update()
            if self.motion_fit is not None:
                self.delay.gain = self.motion_fit.update(self.delay.delay_s)
            self.motion_history.push(cmd)
        return cmd

    def _step(self, pose, ref, dt: float) -> np.ndarray:
        """Return the limited command [v, w] for the measured pose and the reference preview.

        Parameters
        ----------
        pose : array_like, shape (3,)
            [x, y, phi] [m, m, rad]; non-finite values mean "no measurement" (the estimator
            then runs on its model).
        ref : array_like, shape (H+1, 2)
            Reference points of the axle at t + k dt [m]; non-finite rows are held from the
            last finite one. P tracks them led by ``offset_m`` along the path
            (:func:`lead_reference_centred`), so the axle follows the path. Rows beyond
            ``horizon_steps`` feed the corner look-ahead; the preview is read from
            t + ``loop_delay_s`` on (the last row held where it is too short).
        dt : float
            Time since the previous step [s]; an invalid dt reuses the previous one.
        """
        cfg = self.config
        ell = self.length_unit
        est = self.estimator
        if self._preview is None:
            self._set_period(self._dt)
        if isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0:
            if abs(dt - self._dt) > 1e-9 * self._dt:
                self._set_period(float(dt))
        h = self._dt
        values = np.asarray(pose, dtype=float).reshape(-1).tolist()
        pose_ok = len(values) == 3 and all(map(math.isfinite, values))
        self._pose_ok = pose_ok
        if pose_ok:
            self._pose_values = values
            d = cfg.offset_m
            measured = np.array([values[0] + d * math.cos(values[2]),
                                 values[1] + d * math.sin(values[2])])
            px, py, phi = self.delay.predict(values)
            self._phi = phi
            point = np.array([px + d * math.cos(phi), py + d * math.sin(phi)])
            self._lead_shift = point - measured
            xi = point / ell
            if not est.started:
                est.start(xi)
            self.measured = measured
        else:
            self.measured = np.full(2, np.nan)
            if not est.started:
                return self._command(np.zeros(2), h)
            xi = None
        xi_hat = est.xi_hat
        self.estimate = xi_hat * ell - self._lead_shift
        preview = shift_preview(self._preview(ref, xi_hat * ell), self.delay.delay_s / h,
                                self._preview_rows + self._lookahead_rows)
        m = self._lookahead_rows
        if self._past is None:
            self._past = np.repeat(preview[:1], m, axis=0)
        path = np.concatenate([self._past, preview]) if m else preview
        if m:
            self._past[:-1] = self._past[1:]
            self._past[-1] = preview[0]
        # the last row of path that is the given preview (not held by the sanitizer)
        given = (len(ref) if np.ndim(ref) == 2 else 1) - 1
        last = m + max(0, math.floor(min(given, self._preview.n - 1) - self.delay.delay_s / h
                                     + 1e-9))
        lead = lead_reference_centred(path, m, self._preview_rows, cfg.offset_m, self._phi,
                                      last_row=last)
        if cfg.cross_track_gain > 0.0:
            lead = self._towards_path(lead, path[m], xi_hat * ell, h)
        ref_n = lead / ell                                          # (pi + 1, 2)
        nu_ff = ((lead[1] - lead[0]) / (h * self.u_bound) if cfg.feed_forward
                 else np.zeros(2))                                 # u_ff / U

        e_hat = est.correct(xi, h, self.measured / ell if pose_ok else None)
        f0 = est.f0

        # tracking error, its fractional derivative and integral, the regressor of g
        e = ref_n[0] - xi_hat
        de = self._de_op.step(e, h)
        ie = self._ie_op.step(e, h)
        z_g = self._z_g
        z_g[:, 0] = xi_hat if xi is None else xi
        z_g[:, 1] = e
        z_g[:, 2] = de
        z_g[:, 3] = ie
        z_g -= self._g_center
        z_g *= self._g_inv_scale
        xi_g = self.g_regressor(z_g)                              # (2, P_g)
        g_bound = cfg.theta_g_bound

        # compensator, sign(e) smoothed by e / (|e| + eps)
        ae = np.abs(e) + self._eps
        nu_c = (self._comp_gain + cfg.approx_error_bound * np.abs(e_hat) / ae) * e / ae
        nu_fixed = nu_c + nu_ff

        # predictive tuning of g by BBO over the horizon
        if cfg.predictive_part == 'bbo':
            self.horizon.prepare(est.theta, est.hist_memb)
            # the feed-forward moves P by the exact kinematics, the fractional model
            # predicts the rest: compare the model with the reference plus the model's own
            # excess motion under the feed-forward, so u_p does not undo the feed-forward
            target = ref_n[1:] + self._ff_model_excess[:, None] * nu_ff   # (pi, 2)
            f_bound = cfg.theta_f_bound

            robot_frame = cfg.saturate_in_robot_frame
            forward = not cfg.reverse
            side = self._turn_side

            def cost(g_values: np.ndarray, used=None) -> np.ndarray:
                nu = np.maximum(g_values, -g_bound)    # np.clip without its overhead
                np.minimum(nu, g_bound, out=nu)
                nu += nu_fixed[:, None]
                if robot_frame:      # (turns a demand behind as drop_backward does)
                    nu = saturate_in_heading_frame(nu, self._phi, self._across_bound,
                                                   cfg.reverse, side)
                else:
                    if forward:
                        nu = drop_backward(nu, self._phi, side)
                    np.minimum(nu, 1.0, out=nu)
                    np.maximum(nu, -1.0, out=nu)
                # candidates that differ only beyond the limits apply the same control and
                # tie; the least demand beyond them wins (0 inside, so ties only move)
                return self.horizon.tracking_cost(xi_hat, f0, nu, target, f_bound,
                                                  g_values + nu_fixed[:, None], TIE_BREAK,
                                                  used)

            self.population, _ = tune_population(self.bbo, self.population, xi_g, cost,
                                                 cfg.generations, partial_cost=True)
        if cfg.predictive_part == 'off':
            u_p = np.zeros(2)
        else:
            u_p = np.minimum(np.maximum(np.einsum('cp,cp->c', self.population[:, 0], xi_g),
                                        -g_bound), g_bound)
        nu = u_p + nu_fixed
        if not cfg.reverse:
            # a demand behind the robot turns it on the spot, to one side until it is ahead
            # again (each step's own side would chatter where the demand is straight behind)
            self._turn_side = backward_side(nu, self._phi, self._turn_side)
        if cfg.saturate_in_robot_frame:
            nu = saturate_in_heading_frame(nu, self._phi, self._across_bound, cfg.reverse,
                                           self._turn_side)
        else:
            if not cfg.reverse:
                nu = drop_backward(nu, self._phi, self._turn_side)
            nu = np.minimum(np.maximum(nu, -1.0), 1.0)
        self.u_feed_forward = nu_ff * self.u_bound
        self.u_predictive = u_p * self.u_bound
        self.u_compensator = nu_c * self.u_bound
        cmd = self._command(nu * self.u_bound, h)

        # model step with the control actually applied (after limiting): xi_hat(t + h)
        c, s = math.cos(self._phi), math.sin(self._phi)
        d = cfg.offset_m
        applied = np.array([c * cmd[0] - d * s * cmd[1], s * cmd[0] + d * c * cmd[1]])
        est.advance(applied / self.u_bound, e_hat, h)
        return cmd

    def _towards_path(self, lead: np.ndarray, base: np.ndarray, point: np.ndarray,
                      h: float) -> np.ndarray:
        """P's reference rows ``lead`` moved (in place) across the path by -gain c, c the
        axle's cross-track error (low-passed; the axle from the estimated point ``point``
        and the heading, the path point ``base`` of row 0).

        With P on its reference the axle comes back to the path only through the offset
        point's internal dynamics: a heading error c / d_p that decays at v / d_p (1.4 s at
        0.14 m/s after a corner; docs/evaluation.md, cause 5). P's reference moved by
        -gain c turns the heading by (1 + gain) c / d_p, so c decays (1 + gain) times
        faster. The estimate's noise enters c; above ``noise_free_sigma_m`` the gain is
        scaled by it over the estimated noise (without noise_adaptive there is no estimate
        and the gain stays as set).
        """
        cfg = self.config
        d = cfg.offset_m
        (lx, ly), (bx, by), (px, py) = lead[0].tolist(), base.tolist(), point.tolist()
        tx, ty = (lx - bx) / d, (ly - by) / d                 # the path's unit tangent
        cross = (-ty * (px - d * math.cos(self._phi) - bx)
                 + tx * (py - d * math.sin(self._phi) - by))
        a = min(1.0, h / cfg.cross_track_filter_s) if cfg.cross_track_filter_s > 0.0 else 1.0
        self._cross_track += a * (cross - self._cross_track)
        gain = cfg.cross_track_gain
        band = self.estimator.bandwidth
        if band is not None and band.noise_sigma > band.noise_free_sigma:
            gain *= band.noise_free_sigma / band.noise_sigma
        shift = gain * self._cross_track
        lead[:, 0] += shift * ty                 # -shift along the normal (-ty, tx), in place
        lead[:, 1] -= shift * tx
        return lead

    def g_regressor(self, z: np.ndarray) -> np.ndarray:
        """Regressor of g at normalised inputs z (..., 4): type-2 xi_2(z); type-3 [xi_2(z),
        xi_3(z)] (the contained type-2 system, then the offsets')."""
        if self.g_type2 is None:
            return self.fls.regressor(z)
        fire = self.fls.firing(z)
        if self._t2_level is None:
            xi_2 = self.g_type2.regressor(z)
        else:   # the type-2 level is one of the type-3 levels: its firing is a slice
            level = fire[..., self._t2_level:self._t2_level + 1, :].copy()
            xi_2 = self.g_type2.regressor_from_firing(level)
        return np.concatenate([xi_2, self.fls.regressor_from_firing(fire)], axis=-1)

    def _command(self, u: np.ndarray, h: float) -> np.ndarray:
        """Map channel velocities u (2,) [m/s] to [v, w] with M(phi)^-1 and limit."""
        if self._phi is None:
            raw = np.zeros(2)
        else:
            c, s = math.cos(self._phi), math.sin(self._phi)
            d = self.config.offset_m
            v = c * u[0] + s * u[1]
            if not self.config.reverse:
                v = max(v, 0.0)       # (rounding; the world-axis box can leave a bit)
            raw = np.array([v, (-s * u[0] + c * u[1]) / d])
        cmd = limit_command(raw, self._prev_cmd, self.limits, h)
        self._prev_cmd = cmd
        return cmd


def saturate_in_heading_frame(nu: np.ndarray, heading: float, across: float = 1.0,
                              reverse: bool = True, side: float = 0.0) -> np.ndarray:
    """Clip the channel control nu (2, ...) (u / U, world x and y; columns are candidates)
    to |along the heading| <= 1 (0 <= along <= 1 without ``reverse``) and |across it| <=
    ``across``, each part on its own.

    The along part of P's velocity is v itself (section 6: v = cos(phi) u_x + sin(phi)
    u_y) and the across part d_p w, so this box is the limits' own shape (``across`` = d_p
    w_max / U), and clipping each part is the nearest point of it: v and w are separate
    actuators. A box on the world axes, METHOD's "saturate u at U" per channel, cut v by the
    cosine of the angle between the heading and P's velocity, which a turning robot has (P
    moves d_p w sideways): with a weak wheel the robot turns against its bias all the time
    and never reached v_max. Scaling the demand as a whole onto the box (direction kept, the
    previous rule) cut the turn whenever v saturated: a robot lagging behind on a curve, or
    one whose weak wheel needs a hard turn, drifted to the outside while it sped up. Without
    ``reverse`` the robot never backs up: at a corner sharper than 90 degrees the lead of P
    swings round against the heading, and with v < 0 the robot reversed out of the corner
    and lagged behind it (the held-out check, docs/evaluation.md). Without ``reverse`` a
    demand with a backward part is first turned across the heading to ``side``, as
    :func:`drop_backward` does (here in the heading frame, one rotation for both).
    """
    c, s = math.cos(heading), math.sin(heading)
    rot = np.array([[c, s], [-s, c]])
    frame = rot @ nu                                # along, across
    high, low = _box(float(across), bool(reverse), np.ndim(nu))
    target = frame
    if not reverse and frame[0].min() < 0.0:
        target = np.stack(_turn_backward(frame[0], frame[1], side))
    clipped = np.minimum(target, high)
    np.maximum(clipped, low, out=clipped)
    clipped -= frame            # what the clip removed: exactly 0 inside the box, so nu
    out = rot.T @ clipped       # is returned unchanged there
    out += nu
    return out


@functools.lru_cache(maxsize=16)
def _box(across: float, reverse: bool, ndim: int) -> tuple[np.ndarray, np.ndarray]:
    """The upper and lower corners of :func:`saturate_in_heading_frame`'s box, shaped to
    broadcast over the columns (cached, read-only)."""
    shape = (2,) + (1,) * (ndim - 1)
    high = np.array([1.0, across]).reshape(shape)
    low = np.array([-1.0 if reverse else 0.0, -across]).reshape(shape)
    for corner in (high, low):
        corner.setflags(write=False)
    return high, low


def drop_backward(nu: np.ndarray, heading: float, side: float = 0.0) -> np.ndarray:
    """The channel control nu (2, ...) turned so that it has no part against the heading.

    P's velocity along the heading is v and across it d_p w (section 6). A demand with a
    backward part (v < 0) is turned across the heading, keeping its size: to ``side`` (+1
    left, -1 right), or with ``side`` 0 to the side it lies on (left when straight behind).
    The robot then turns towards it on the spot instead of reversing. A unicycle steered by
    a point ahead of its axle is stable driving forwards; driving backwards the point
    trails and the robot settles facing the wrong way, a second equilibrium that a
    reference doubling back on itself leads into.
    """
    c, s = math.cos(heading), math.sin(heading)
    along = c * nu[0] + s * nu[1]
    if along.min() >= 0.0:          # nothing behind (one reduction: the usual case)
        return nu
    along, across = _turn_backward(along, -s * nu[0] + c * nu[1], side)
    return np.stack([c * along - s * across, s * along + c * across])


def _turn_backward(along, across, side: float):
    """Heading-frame parts (along, across) with every backward demand turned across the
    heading, its size kept, to ``side`` (0: its own side, left when straight behind)."""
    back = along < 0.0
    sign = side if side else np.where(across >= 0.0, 1.0, -1.0)
    return (np.where(back, 0.0, along),
            np.where(back, sign * np.hypot(along, across), across))


def backward_side(nu: np.ndarray, heading: float, side: float) -> float:
    """The side (+1 left, -1 right; 0 none) a demand nu (2,) behind the robot is turned to:
    ``side`` while the demand stays behind, else its own side (left when straight behind);
    0 once it is not behind."""
    c, s = math.cos(heading), math.sin(heading)
    if c * nu[0] + s * nu[1] >= 0.0:
        return 0.0
    if side:
        return side
    return 1.0 if -s * nu[0] + c * nu[1] >= 0.0 else -1.0


def shift_preview(preview: np.ndarray, shift_rows: float, n_rows: int) -> np.ndarray:
    """The first ``n_rows`` rows of the preview read ``shift_rows`` (fractional) rows later.

    Linear interpolation between rows; rows past the end hold the last row.
    """
    if shift_rows == 0.0:
        return preview[:n_rows]
    lo, hi, a, b = _shift_weights(float(shift_rows), int(n_rows), len(preview))
    out = preview[lo]
    out *= b
    high = preview[hi]
    high *= a
    out += high
    return out


@functools.lru_cache(maxsize=64)
def _shift_weights(shift_rows: float, n_rows: int, length: int) -> tuple:
    """Rows and weights of :func:`shift_preview` (cached: the shift changes seldom)."""
    pos = np.minimum(np.arange(n_rows) + shift_rows, length - 1)
    lo = np.floor(pos).astype(int)
    hi = np.minimum(lo + 1, length - 1)
    a = (pos - lo)[:, None]
    weights = lo, hi, a, 1.0 - a
    for w in weights:
        w.setflags(write=False)
    return weights


def output_spread(fls, t2_alpha: float, mf_half_width: float) -> float:
    """Factor of the BBO's consequent spreads that gives g outputs the type-2 spread.

    (Used for the mutation step of the type-3 offsets.)

    Independent consequents of spread sigma give outputs g = theta . xi of spread sigma |xi|.
    The type-3 regressor spreads over more levels than the type-2 one (mean |xi|^2 0.034
    against 0.128 with the default levels), so with equal consequent spreads the type-3
    population would try g values half as far apart and explore less. The factor is
    sqrt(mean |xi_t2|^2 / mean |xi|^2) over a grid of the input cube (1 for the type-2
    system itself), so both populations try the same range of outputs.
    """
    grid = np.stack(np.meshgrid(*[np.linspace(-1.0, 1.0, 5)] * N_INPUTS), -1).reshape(-1, 4)
    own = np.mean(np.sum(fls.regressor(grid) ** 2, axis=-1))
    type2 = np.mean(np.sum(make_fls('t2', (), t2_alpha, mf_half_width).regressor(grid) ** 2,
                           axis=-1))
    return float(np.sqrt(type2 / own))


def position_inputs(config: FPCConfig, area=None) -> tuple[np.ndarray, float]:
    """Centre (2,) and half-span of the position inputs [m], from the config or the area.

    An unset centre is the centre of the area, an unset half-span half its larger side plus
    1 m (a robot slightly outside the area still sits inside the inputs' range).
    """
    x0, y0, x1, y1 = (float(v) for v in (area if area is not None else DEFAULT_AREA_M))
    if not (x1 > x0 and y1 > y0):
        raise ConfigError(f'patrol_area_m: expected [x_min, y_min, x_max, y_max] with '
                          f'x_max > x_min and y_max > y_min, got {[x0, y0, x1, y1]}')
    centre = (np.asarray(config.position_center_m, dtype=float)
              if config.position_center_m else np.array([(x0 + x1) / 2, (y0 + y1) / 2]))
    halfspan = (config.position_halfspan_m if config.position_halfspan_m > 0.0
                else max(x1 - x0, y1 - y0) / 2 + 1.0)
    return centre, float(halfspan)


def lead_reference_centred(path: np.ndarray, past_rows: int, n_rows: int, offset_m: float,
                           heading: float, min_chord_m: float = 1e-4,
                           last_row: int | None = None) -> np.ndarray:
    """Reference of the point ``offset_m`` ahead of the axle, led along a centred chord.

    Row k of the result is ``path[past_rows + k] + offset_m u_k``, u_k the unit chord from
    ``path[past_rows + k - past_rows]`` to ``path[past_rows + k + past_rows]``; where that
    passes ``last_row`` (the end of the given preview; default the last row) both ends move
    in by the same number of rows. On a line and on a circle at constant speed the chord is
    the tangent; at a corner it turns over the window. Where the chord is shorter than
    ``min_chord_m`` (the path stands still) the direction of the row before is kept, and
    before any the robot's ``heading``. ``past_rows = 0`` is the forward difference.

    Parameters
    ----------
    path : ndarray, shape (past_rows + n, 2)
        The recent path (``past_rows`` rows) then the preview, finite [m].
    n_rows : int
        Rows of the result (the present and the horizon).

    Returns
    -------
    ndarray, shape (n_rows, 2)
    """
    m = past_rows
    last = len(path) - 1 if last_row is None else min(int(last_row), len(path) - 1)
    back, ahead = _chord_rows(m, n_rows, last)
    chord = path[ahead]
    chord -= path[back]
    length = np.hypot(chord[:, 0], chord[:, 1])
    good = length > min_chord_m
    if good.all():
        direction = chord / length[:, None]
    else:
        direction = np.empty_like(chord)
        direction[good] = chord[good] / length[good, None]
        prev = np.array([math.cos(heading), math.sin(heading)]) if heading is not None \
            else np.array([1.0, 0.0])
        for j in range(n_rows):
            if good[j]:
                prev = direction[j]
            else:
                direction[j] = prev
    direction *= offset_m
    direction += path[m:m + n_rows]
    return direction


@functools.lru_cache(maxsize=64)
def _chord_rows(past_rows: int, n_rows: int, last: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows of the chord ends of :func:`lead_reference_centred` (cached, read-only)."""
    m = past_rows
    k = m + np.arange(n_rows)
    if m:
        # near the end of the preview the chord shrinks symmetrically (still the tangent
        # of a circle) rather than lean back
        half = np.clip(np.minimum(m, last - k), 0, None)
        back, ahead = k - half, k + half
    else:
        back, ahead = k, np.minimum(k + 1, last)
    for rows in (back, ahead):
        rows.setflags(write=False)
    return back, ahead


__all__ = ['DEFAULT_AREA_M', 'FPCConfig', 'FuzzyPredictiveController',
           'backward_side', 'drop_backward', 'lead_reference_centred', 'position_inputs',
           'saturate_in_heading_frame',
           'shift_preview']
