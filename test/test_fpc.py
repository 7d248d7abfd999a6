"""Fuzzy fractional predictive controller: config, fast paths vs loop oracle, closed loop."""

import dataclasses
import math

import numpy as np
import pytest

from chaos_patrol.config import ConfigError, build
from chaos_patrol.control import reference_impl as ref
from chaos_patrol.control.base import Limits, lead_reference, limit_command
from chaos_patrol.control.bbo import BBO, sort_population
from chaos_patrol.control.estimator import (FractionalEstimator, InnovationBandwidth,
                                            regressor_from_memberships)
from chaos_patrol.control import fpc
from chaos_patrol.control.fpc import (FPCConfig, FuzzyPredictiveController,
                                      backward_side, drop_backward, lead_reference_centred,
                                      saturate_in_heading_frame)
from chaos_patrol.control.horizon import HorizonPredictor, tune_population
from chaos_patrol.control.fractional import GLOperator
from chaos_patrol.control.fuzzy import IntervalType2FLS, IntervalType3FLS

DT = 0.02
try:
    import numba  # noqa: F401
except ImportError:
    numba = None
#: the horizon prediction's numpy path and (with numba) its compiled kernels
BACKENDS = [False, pytest.param(True, marks=pytest.mark.skipif(
    numba is None, reason='the compiled kernels need numba'))]


def circle(t, centre=(5.0, 5.0), radius=1.5, omega=0.06):
    t = np.asarray(t, dtype=float)
    return np.stack([centre[0] + radius * np.cos(omega * t),
                     centre[1] + radius * np.sin(omega * t)], axis=-1)


def simulate(controller, path, pose, steps, limits=Limits(), corrupt=None):
    """Closed loop on the nominal unicycle; returns the axle's error per step."""
    H = getattr(controller.config, 'horizon_steps')
    prev = np.zeros(2)
    errors = []
    for n in range(steps):
        t = n * DT
        preview = path(t + DT * np.arange(H + 1))
        meas = pose.copy()
        if corrupt is not None:
            meas, preview = corrupt(n, meas, preview)
        cmd = controller.step(meas, preview, DT)
        assert np.all(np.isfinite(cmd))
        cmd = limit_command(cmd, prev, limits, DT)
        prev = cmd
        pose = pose + DT * np.array([cmd[0] * math.cos(pose[2]), cmd[0] * math.sin(pose[2]),
                                     cmd[1]])
        point = pose[:2]  # the axle: P steers, the reference is the robot's path
        errors.append(np.hypot(*(point - path(t + DT))))
    return np.array(errors), pose


# --------------------------------------------------------------------------- config
def test_config_defaults_and_strict_loader():
    cfg = build(FPCConfig, {'horizon_steps': 12, 'alpha_levels': [0.1, 0.4, 0.6, 0.8]})
    assert cfg.horizon_steps == 12 and cfg.alpha_slices == ((0.1, 0.4), (0.6, 0.8))
    with pytest.raises(ConfigError, match='unknown'):
        build(FPCConfig, {'horizon': 3})
    with pytest.raises(ConfigError, match='population'):
        build(FPCConfig, {'population': 1})
    with pytest.raises(ConfigError, match='alpha_levels'):
        FPCConfig(alpha_levels=(0.5, 0.4))
    with pytest.raises(ConfigError, match='alpha_levels'):
        FPCConfig(alpha_levels=(0.2, 0.5, 0.6))
    with pytest.raises(ConfigError, match='position_center_m'):
        FPCConfig(position_center_m=(1.0,))
    with pytest.raises(ConfigError, match='eps_m'):
        FPCConfig(eps_m=math.inf)
    with pytest.raises(ConfigError, match='bandwidth_min'):
        build(FPCConfig, {'bandwidth_min': 0.0})
    with pytest.raises(ConfigError, match='colour_window_s'):
        build(FPCConfig, {'colour_window_s': -1.0})
    with pytest.raises(ConfigError, match='fuzzy_type'):
        FuzzyPredictiveController(FPCConfig(), Limits(), 't1')


def test_t2_variant_differs_only_in_the_fuzzy_system():
    t3 = FuzzyPredictiveController(FPCConfig(), Limits(), 't3')
    t2 = FuzzyPredictiveController(FPCConfig(), Limits(), 't2')
    assert (t3.name, t2.name) == ('t3fpc', 't2fpc')
    assert isinstance(t3.fls, IntervalType3FLS) and isinstance(t2.fls, IntervalType2FLS)
    # type-3: the 32 consequents of the type-2 system it contains, then 128 offsets at 0
    assert t3.population.shape == (2, 20, 160) and t2.population.shape == (2, 20, 32)
    np.testing.assert_array_equal(t3.population[..., :32], t2.population)
    assert np.all(t3.population[..., 32:] == 0.0)
    assert t3.config == t2.config


def test_the_type3_g_is_the_type2_g_plus_offsets():
    """g = theta_2 . xi_2 + theta_3 . xi_3: the first block of the regressor is the type-2
    system's (at t2_alpha), the second the type-3 system's, rule by rule (loop oracle)."""
    cfg = FPCConfig()
    t3 = FuzzyPredictiveController(cfg, Limits(), 't3')
    rng = np.random.default_rng(8)
    z = rng.uniform(-1.2, 1.2, (3, 4))
    xi = t3.g_regressor(z)
    theta = rng.uniform(-1, 1, xi.shape[-1])
    t2_fls, t3_fls = IntervalType2FLS(cfg.t2_alpha), IntervalType3FLS(cfg.alpha_slices)
    for row, x in zip(xi, z):
        expected = (ref.fls_output(t2_fls.levels, t2_fls.weights, 2.0, theta[:32], x)
                    + ref.fls_output(t3_fls.levels, t3_fls.weights, 2.0, theta[32:], x))
        assert abs(theta @ row - expected) < 1e-12


def test_type3_with_its_offsets_held_at_zero_is_the_type2_controller():
    """With the estimator's f the same for both (no adaptation: f = 0) and the type-3
    offsets of g held at 0, the type-3 controller runs exactly as the type-2 one, step by
    step (same draws, same g, same commands); with the offsets searched it differs."""
    pose = np.array([6.3, 4.8, math.pi / 2])
    runs = {}
    for kind, offsets in (('t2', 1.0), ('t3', 0.0), ('t3', 1.0)):
        cfg = FPCConfig(adaptation_rate=0.0, type3_offset_scale=offsets)
        ctrl = FuzzyPredictiveController(cfg, Limits(), kind)
        runs[kind, offsets] = simulate(ctrl, circle, pose, 150)[0], ctrl.population
    np.testing.assert_allclose(runs['t3', 0.0][0], runs['t2', 1.0][0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(runs['t3', 0.0][1][..., :32], runs['t2', 1.0][1],
                               rtol=1e-9, atol=1e-12)
    assert np.all(runs['t3', 0.0][1][..., 32:] == 0.0)
    assert np.any(runs['t3', 1.0][1][..., 32:] != 0.0)
    assert not np.allclose(runs['t3', 1.0][0], runs['t2', 1.0][0], rtol=0.0, atol=1e-9)


def test_the_type3_g_never_leaves_the_consequent_bound():
    """Two blocks of consequents in [-1, 1] could give |g| up to 2: u_p is clipped to the
    bound that the compensator's gain assumes."""
    cfg = FPCConfig(generations=0)
    ctrl = FuzzyPredictiveController(cfg, Limits(), 't3')
    ctrl.population[:] = 1.0
    ctrl.step(np.array([6.3, 4.8, 1.5]), circle(DT * np.arange(11)), DT)
    assert np.all(np.abs(ctrl.u_predictive) <= cfg.theta_g_bound * ctrl.u_bound + 1e-12)
    assert np.all(np.abs(ctrl.u_predictive) == cfg.theta_g_bound * ctrl.u_bound)


# --------------------------------------------------------------------------- fast paths
@pytest.mark.parametrize('compiled', BACKENDS)
@pytest.mark.parametrize('kind,delay,near_edge', [('t3', 5, False), ('t3', 3, True),
                                                  ('t2', 3, False), ('t2', 4, True)])
def test_horizon_prediction_matches_loop_oracle(kind, delay, near_edge, compiled):
    rng = np.random.default_rng(31)
    fls = IntervalType3FLS() if kind == 't3' else IntervalType2FLS(0.4)
    q, h, n = 0.8, 0.05, 10
    model = HorizonPredictor(fls, q, n, delay, compiled=compiled)
    model.set_step(h)
    centre, scale = np.array([1.0, -2.0]), 1.5
    model.set_inputs(centre, scale)
    start = centre + (1.45 if near_edge else 0.3) * scale
    hist = start[:, None] + 0.05 * rng.normal(size=(2, 3 * delay + 1))
    theta = rng.uniform(-1, 1, (2, fls.n_params))
    nu = rng.uniform(-1, 1, (2, 7))
    memb = model.memberships(hist)
    model.prepare(theta, memb)
    xi_f = regressor_from_memberships(fls, memb[:, np.arange(4) * delay])
    f0 = np.einsum('cp,cp->c', theta, xi_f)
    fast = model.predict(hist[:, 0], f0, nu, f_bound=1.0)
    slow = ref.predict_horizon(fls.levels, fls.weights, fls.mf_half_width, theta, hist,
                               centre, scale, nu, q, h, n, delay)
    np.testing.assert_allclose(fast, slow, rtol=1e-11, atol=1e-12)


@pytest.mark.parametrize('compiled', BACKENDS)
def test_horizon_prediction_does_not_depend_on_earlier_calls(compiled):
    """The scratch arrays kept per population size carry nothing from one call to the next:
    not a non-finite control, not another population size, not the previous inputs."""
    rng = np.random.default_rng(5)
    fls = IntervalType3FLS()
    delay = 3
    used, fresh = (HorizonPredictor(fls, 0.9, 10, delay, compiled=compiled) for _ in range(2))
    hist = 0.2 * rng.normal(size=(2, 3 * delay + 1))
    theta = rng.uniform(-1, 1, (2, fls.n_params))
    nu = rng.uniform(-1, 1, (2, 5))
    for model in (used, fresh):
        model.set_inputs(np.zeros(2), 2.0)
        model.prepare(theta, model.memberships(hist))
    bad = nu.copy()
    bad[0, 1] = np.nan
    bad[1, 3] = np.inf
    used.predict(hist[:, 0] + 0.1, np.array([0.3, np.nan]), bad, f_bound=1.0)
    used.predict(hist[:, 0], np.zeros(2), rng.uniform(-1, 1, (2, 9)))
    expected = fresh.predict(hist[:, 0], np.array([0.1, -0.2]), nu, f_bound=1.0)
    got = used.predict(hist[:, 0], np.array([0.1, -0.2]), nu, f_bound=1.0)
    np.testing.assert_array_equal(got, expected)
    got[:] = 0.0                               # the result is the caller's own array
    np.testing.assert_array_equal(
        used.predict(hist[:, 0], np.array([0.1, -0.2]), nu, f_bound=1.0), expected)


def test_bbo_step_matches_loop_oracle():
    rng = np.random.default_rng(41)
    C, N, P = 2, 10, 32
    pop = rng.uniform(-1, 1, (C, N, P))
    pop, _ = sort_population(pop, rng.random((C, N)))
    xi_g = rng.dirichlet(np.ones(P), size=C)
    target = np.array([0.3, -0.2])
    nu_c = np.array([0.1, -0.05])

    def cost(g):
        return (np.clip(g + nu_c[:, None], -1, 1) - target[:, None]) ** 2

    fast_bbo = BBO(N, -1.0, 1.0, 0.5, 0.3, 0.3, seed=7)
    twin = BBO(N, -1.0, 1.0, 0.5, 0.3, 0.3, seed=7)
    fast_pop, fast_cost = tune_population(fast_bbo, pop, xi_g, cost, 3)
    draws = [twin.draws(pop.shape) for _ in range(3)]
    slow_pop, slow_cost = ref.bbo_step(
        pop, xi_g, lambda c, g: (min(max(g + nu_c[c], -1), 1) - target[c]) ** 2, draws,
        0.5, 0.3, twin.mutation_sigma, -1.0, 1.0)
    np.testing.assert_allclose(fast_pop, slow_pop, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(fast_cost, slow_cost, rtol=1e-10, atol=1e-15)
    assert np.all(fast_cost[:, 0] <= cost(np.einsum('cnp,cp->cn', pop, xi_g)).min(axis=1))


def test_controller_step_matches_oracle_for_the_predictive_part():
    """A real controller step: the tuned population equals the loop oracle's."""
    cfg = FPCConfig(population=4, generations=1, horizon_steps=6, delay_samples=2,
                    fractional_order=0.9, corner_lookahead_s=0.0, loop_delay_s=0.0)
    ctrl = FuzzyPredictiveController(cfg, Limits(), 't2')
    twin = BBO(cfg.population, -1.0, 1.0, cfg.migration_eta, cfg.mutation_rate,
               cfg.mutation_scale, seed=cfg.seed)
    twin.rng.uniform(-0.2, 0.2, ctrl.population.shape)      # the initial population draw
    ell = ctrl.length_unit
    est = ctrl.estimator
    q = cfg.fractional_order
    d_op, i_op = GLOperator(q, cfg.memory_window, (2,)), GLOperator(-q, cfg.memory_window, (2,))
    preview = circle(DT * np.arange(cfg.horizon_steps + 1))
    lead = lead_reference(preview, cfg.offset_m, 0.0)        # what P tracks (path moves)
    nu_ff = (lead[1] - lead[0]) / DT / ctrl.u_bound          # its velocity, fed forward
    poses = [np.array([6.5, 4.95, 1.6]), np.array([6.501, 4.952, 1.61])]  # near the path
    for k, pose in enumerate(poses):
        xi = (pose[:2] + cfg.offset_m * np.array([np.cos(pose[2]), np.sin(pose[2])])) / ell
        if k == 0:
            xi_hat = xi
        else:
            hist = est.hist.copy()
            xi_hat = hist[:, 0]
            pop0 = ctrl.population.copy()
        e = lead[0] / ell - xi_hat
        de, ie = d_op.step(e, DT), i_op.step(e, DT)
        if k == 0:
            twin.draws(ctrl.population.shape)
        ctrl.step(pose, preview, DT)
    theta = est.theta
    ae = np.abs(e) + ctrl._eps
    e_hat = xi - xi_hat
    nu_c = (ctrl._comp_gain + cfg.approx_error_bound * np.abs(e_hat) / ae) * e / ae
    z = (np.stack([xi, e, de, ie], axis=1) - ctrl._g_center) * ctrl._g_inv_scale
    xi_g = ctrl.fls.regressor(z)
    centre = ctrl.position_center_m / ell
    scale = ctrl.position_halfspan_m / ell
    x_h = DT * np.arange(1, cfg.horizon_steps + 1)
    excess = x_h ** q / math.gamma(q + 1.0) - x_h      # the model's motion under nu_ff
    target = lead[1:] / ell + excess[:, None] * nu_ff

    def cost_of_value(c, g):
        nu = min(max(g + nu_c[c] + nu_ff[c], -1.0), 1.0)
        Y = ref.predict_horizon(ctrl.fls.levels, ctrl.fls.weights, ctrl.fls.mf_half_width,
                                theta[c:c + 1], hist[c:c + 1], centre[c:c + 1], scale,
                                [[nu]], q, DT, cfg.horizon_steps, cfg.delay_samples)
        return float(np.sum((Y[1:, 0, 0] - target[:, c]) ** 2))

    draws = [twin.draws(pop0.shape)]
    slow_pop, _ = ref.bbo_step(pop0, xi_g, cost_of_value, draws, cfg.migration_eta,
                               cfg.mutation_rate, twin.mutation_sigma, -1.0, 1.0)
    np.testing.assert_allclose(ctrl.population, slow_pop, rtol=1e-12, atol=1e-14)
    assert not np.allclose(ctrl.population, pop0)            # the step did tune something
    # the oracle saturates each channel alone (METHOD); the controller clips along and across
    # the heading (saturate_in_heading_frame). They agree because nothing saturates here:
    nu = (ctrl.u_feed_forward + ctrl.u_predictive + ctrl.u_compensator) / ctrl.u_bound
    assert np.all(np.abs(nu) < 1.0), nu
    np.testing.assert_array_equal(saturate_in_heading_frame(nu, poses[-1][2],
                                                            ctrl._across_bound), nu)


def test_the_feed_forward_excess_is_what_the_horizon_model_adds_to_the_kinematics():
    """With f = 0 the horizon model moves a held nu by (x h)^q / Gamma(q + 1) (the ABM
    predictor-corrector is exact on constants); the controller's excess is that minus x h."""
    cfg = FPCConfig()
    ctrl = FuzzyPredictiveController(cfg, Limits(), 't3')
    ctrl.step([5.0, 5.0, 0.0], circle(DT * np.arange(31)), DT)
    model = ctrl.horizon
    model.prepare(np.zeros((2, ctrl.fls.n_params)), ctrl.estimator.hist_memb)
    nu = np.array([[0.6, -0.2], [0.3, 0.9]])
    y0 = np.array([16.0, 17.0])
    Y = model.predict(y0, np.zeros(2), nu)
    x_h = DT * np.arange(1, cfg.horizon_steps + 1)
    np.testing.assert_allclose(Y[1:] - y0[None, :, None],
                               (ctrl._ff_model_excess + x_h)[:, None, None] * nu[None],
                               rtol=1e-9)


# --------------------------------------------------------------------------- estimator
@pytest.mark.parametrize('q', [0.9, 1.0])
def test_estimator_converges_on_a_known_plant(q):
    """Plant D^q xi = b + nu (unknown bias b); xi_hat -> xi and f -> b."""
    fls = IntervalType3FLS()
    model = HorizonPredictor(fls, q, 10, 5)
    model.set_inputs(np.array([16.0, 16.0]), 20.0)
    bias = np.array([0.2, -0.15])

    def run(mu):
        est = FractionalEstimator(fls, model.memberships, 2, q, 50, 5, mu, 4.0, 1.0)
        plant = GLOperator(q, 50, (2,))
        x = np.array([14.0, 17.0])
        plant.push(x)
        est.start(x)
        errs, f = [], None
        for n in range(2500):
            t = n * DT
            nu = 0.5 * np.array([np.sin(0.5 * t), np.cos(0.3 * t)])
            e_hat = est.correct(x, DT)
            errs.append(np.abs(e_hat))
            est.advance(nu, e_hat, DT)
            x = plant.solve(bias + nu, DT)
            f = est.f0
        return np.array(errs), f

    errs, f = run(2.5)
    errs0, _ = run(0.0)
    assert errs[-250:].max() < 0.1 * errs[:100].max()
    assert errs[-250:].max() < 0.1 * errs0[-250:].max()      # the adaptation does the work
    np.testing.assert_allclose(f, bias, atol=0.01)


# --------------------------------------------------------------------------- noise-adaptive
def _bandwidth(**kw):
    cfg = FPCConfig(**kw)
    return InnovationBandwidth(cfg.noise_window_s, cfg.colour_window_s, cfg.colour_ratio,
                               cfg.bandwidth_min, cfg.bandwidth_rate_s, 0.002 / 0.3)


@pytest.mark.parametrize('sigma', [0.01, 0.03, 0.1])
def test_the_noise_level_is_estimated_from_the_second_differences(sigma):
    """White noise of a known sigma on a circle at 0.2 m/s (channel units of 0.3 m)."""
    rng = np.random.default_rng(3)
    band = _bandwidth()
    t = DT * np.arange(1000)
    path = circle(t, radius=1.5, omega=0.2 / 1.5) / 0.3
    meas = path + sigma * rng.standard_normal(path.shape)
    for x in meas:
        band.update(x, np.zeros(2), DT)
    assert band.noise_sigma == pytest.approx(sigma, rel=0.1)
    quiet = _bandwidth()
    for x in path:
        quiet.update(x, np.zeros(2), DT)
    assert quiet.noise_sigma < 0.01 * 0.002 / 0.3 and quiet.scale == 1.0   # the path: 3 um


def test_an_innovation_that_follows_the_noise_lowers_the_bandwidth_a_coloured_one_raises_it():
    """An estimate that follows the noise (a 4 rad/s filter of it, as the fixed gains) leaves
    an innovation with too little low frequency (s < 1): lambda falls to its bound. A slow
    model error in it (s > 1) brings lambda back to 1. A white innovation has s ~ 1: the
    whiteness at which lambda holds (``colour_ratio`` 1) is that of an optimal gain."""
    rng = np.random.default_rng(4)
    sigma = 0.1                                   # 30 mm in channel units of 0.3 m
    white, followed, coloured = _bandwidth(), _bandwidth(), _bandwidth()
    lam_f, lam_c = [], []
    follow = np.zeros(2)
    for n in range(600):
        noise = sigma * rng.standard_normal(2)
        x = np.array([10.0, 10.0]) + noise
        follow += 4.0 * DT * (noise - follow)
        white.update(x, noise, DT)
        lam_f.append(followed.update(x, noise - follow, DT))
        # from 6 s a model error the estimate misses: a slow innovation of 0.3 sigma
        bias = 0.3 * sigma * (n >= 300) * np.array([math.cos(0.2 * n * DT), 1.0])
        lam_c.append(coloured.update(x, noise - follow + bias, DT))
    assert white.colour == pytest.approx(1.0, abs=0.5)
    assert followed.colour < 0.5
    assert max(lam_f[50:]) == followed.lambda_min == 0.3
    # a model error of 0.3 sigma (9 mm) takes 3-4 s to tell from the noise: up by 10.5 s
    assert lam_c[299] == 0.3 and min(lam_c[525:]) == 1.0


def test_without_noise_the_noise_adaptive_gains_are_the_configured_ones():
    """Noise-free, the controller is the fixed-gain one to the bit."""
    path = lambda t: circle(t, radius=1.5, omega=0.12)     # noqa: E731
    pose = np.array([6.5, 5.0, math.pi / 2])
    runs = []
    for adaptive in (True, False):
        ctrl = FuzzyPredictiveController(FPCConfig(noise_adaptive=adaptive), Limits(), 't3')
        runs.append(simulate(ctrl, path, pose.copy(), 300)[0])
        assert ctrl.estimator.scale == 1.0
    np.testing.assert_array_equal(runs[0], runs[1])


def _noisy_plant_run(adaptive, sigma, steps=2000, q=0.95):
    """The estimator on the plant D^q xi = b(t) + nu measured with white noise of sigma,
    the bias b turning round at 20 s; returns the estimation error xi_hat - xi and f."""
    fls = IntervalType3FLS()
    model = HorizonPredictor(fls, q, 10, 5)
    model.set_inputs(np.array([16.0, 16.0]), 20.0)
    est = FractionalEstimator(fls, model.memberships, 2, q, 50, 5, 2.5, 4.0, 1.0,
                              _bandwidth() if adaptive else None)
    plant = GLOperator(q, 50, (2,))
    rng = np.random.default_rng(5)
    x = np.array([14.0, 17.0])
    plant.push(x)
    est.start(x)
    err, f = [], []
    for n in range(steps):
        bias = np.array([0.2, -0.15]) * (1.0 if n * DT < 20.0 else -1.0)
        nu = 0.5 * np.array([np.sin(0.5 * n * DT), np.cos(0.3 * n * DT)])
        e_hat = est.correct(x + sigma * rng.standard_normal(2), DT)
        err.append(est.xi_hat - x)
        f.append(est.f0.copy())
        est.advance(nu, e_hat, DT)
        x = plant.solve(bias + nu, DT)
    return np.array(err), np.array(f)


def test_the_noise_adaptive_estimator_filters_noise_and_still_learns_a_model_error():
    """On a known plant with 30 mm of noise (0.1 channel units of 0.3 m) and a bias of 60 mm/s
    that turns round at 20 s. Fixed gains pass ~0.2 sigma into the estimate; the adaptive
    bandwidth cuts that once the bias is learnt, learns the reversed bias and comes back
    to the fixed gains' error within 3 s of it (in the first 3 s it lags: 0.10 against
    0.057, the price of the lower gain when a model error appears)."""
    err_a, f_a = _noisy_plant_run(True, 0.1)
    err_f, f_f = _noisy_plant_run(False, 0.1)
    rms = lambda e: float(np.sqrt(np.mean(e ** 2)))        # noqa: E731
    quiet, after, late = slice(600, 1000), slice(1150, 1400), slice(1600, 2000)
    assert rms(err_a[quiet]) < 0.7 * rms(err_f[quiet])     # 12-20 s (0.56)
    assert rms(err_a[after]) < 1.1 * rms(err_f[after])     # 23-28 s (1.02)
    np.testing.assert_allclose(f_a[1400:1600].mean(axis=0), [-0.2, 0.15], atol=0.02)
    assert rms(err_a[late]) < 0.9 * rms(err_f[late])       # 32-40 s (0.77)


def test_the_axle_returns_to_the_path_faster_with_the_cross_track_correction():
    """A straight line at 0.15 m/s, the robot started 60 mm beside it and parallel to it.
    P alone brings the axle back at v / d_p (time constant 1.3 s: 33 mm after 1 s, 15 mm
    after 2 s); moving P's reference by -c turns the heading twice as far (2 v / d_p, and
    the feed-forward of the moving reference): 13 mm after 1 s, under 1 mm after 2 s,
    without overshoot."""
    def line(t):
        t = np.asarray(t, dtype=float)
        return np.stack([1.0 + 0.15 * t, np.full_like(t, 5.0)], axis=-1)

    errs = {}
    for gain in (0.0, 1.0):
        ctrl = FuzzyPredictiveController(FPCConfig(cross_track_gain=gain), Limits(), 't3')
        errs[gain] = simulate(ctrl, line, np.array([1.0, 5.06, 0.0]), 400)[0]
    assert errs[0.0][100] > 0.012 and errs[1.0][100] < 0.2 * errs[0.0][100]
    assert errs[1.0][100:].max() < 0.003


# --------------------------------------------------------------------------- robustness
def test_non_finite_inputs_never_reach_the_command_or_the_state():
    ctrl = FuzzyPredictiveController(FPCConfig(), Limits(), 't3')
    assert np.array_equal(ctrl.step([np.nan, 0, 0], circle([0.0] * 11), DT), [0.0, 0.0])
    pose = np.array([6.4, 5.0, math.pi / 2])
    rng = np.random.default_rng(51)

    def corrupt(n, meas, preview):
        if 50 <= n < 150:
            kind = n % 4
            if kind == 0:
                meas = np.array([np.nan, meas[1], meas[2]])
            elif kind == 1:
                preview = preview.copy()
                preview[rng.integers(0, len(preview), 3)] = np.nan
            elif kind == 2:
                preview = np.full_like(preview, np.inf)
            else:
                meas = np.array([np.inf, -np.inf, np.nan])
        return meas, preview

    errors, _ = simulate(ctrl, circle, pose, 600, corrupt=corrupt)
    state = [ctrl.estimate, ctrl.estimator.theta, ctrl.estimator.hist, ctrl.population,
             ctrl.estimator.xi_hat]
    assert all(np.all(np.isfinite(s)) for s in state)
    assert ctrl.step(pose, circle(np.zeros(11)), math.nan).shape == (2,)
    assert errors[-100:].max() < 0.02                      # and it still tracks afterwards


# --------------------------------------------------------------------------- closed loop
@pytest.mark.parametrize('kind', ['t3', 't2'])
def test_closed_loop_follows_a_circle(kind):
    ctrl = FuzzyPredictiveController(FPCConfig(), Limits(), kind)
    errors, _ = simulate(ctrl, circle, np.array([6.3, 4.8, math.pi / 2]), 1000)
    assert errors[0] > 0.1
    assert np.sqrt(np.mean(errors[-300:] ** 2)) < 0.01
    np.testing.assert_allclose(ctrl.estimate, ctrl.measured, atol=0.01)


def test_closed_loop_follows_a_line_from_behind_and_respects_limits():
    limits = Limits()
    ctrl = FuzzyPredictiveController(FPCConfig(), limits)

    def line(t):
        t = np.asarray(t, dtype=float)
        return np.stack([2.0 + 0.1 * t, 3.0 + 0.05 * t], axis=-1)

    errors, pose = simulate(ctrl, line, np.array([1.5, 3.5, 0.0]), 1000, limits)
    assert np.sqrt(np.mean(errors[-200:] ** 2)) < 0.01
    assert ctrl._prev_cmd[0] > 0.0
    cfg2 = dataclasses.replace(FPCConfig(), offset_m=0.2)
    ctrl2 = FuzzyPredictiveController(cfg2, limits)
    errors2, _ = simulate(ctrl2, line, np.array([1.5, 3.5, 0.0]), 1000, limits)
    assert np.sqrt(np.mean(errors2[-200:] ** 2)) < 0.01


# --------------------------------------------------------------------------- type-3 vs type-2
def _bias_run(fls, steps=600, q=0.95):
    """The estimator on the plant D^q xi = b + nu; returns f (steps, 2)."""
    model = HorizonPredictor(fls, q, 10, 5)
    model.set_inputs(np.array([16.0, 16.0]), 20.0)
    est = FractionalEstimator(fls, model.memberships, 2, q, 50, 5, 2.5, 4.0, 1.0)
    plant = GLOperator(q, 50, (2,))
    x = np.array([14.0, 17.0])
    plant.push(x)
    est.start(x)
    f = []
    for n in range(steps):
        nu = 0.5 * np.array([np.sin(0.5 * n * DT), np.cos(0.3 * n * DT)])
        e_hat = est.correct(x, DT)
        f.append(est.f0.copy())
        est.advance(nu, e_hat, DT)
        x = plant.solve(np.array([0.2, -0.15]) + nu, DT)
    return np.array(f)


def test_a_type3_system_collapsed_onto_one_level_adapts_exactly_as_type2():
    f3 = _bias_run(IntervalType3FLS(((0.5, 0.5), (0.5, 0.5))))
    f2 = _bias_run(IntervalType2FLS(0.5))
    np.testing.assert_allclose(f3, f2, rtol=1e-9, atol=1e-12)


def test_the_type3_estimator_learns_a_bias_no_slower_than_its_type2_counterpart():
    cfg = FPCConfig()

    def settle_steps(f):
        off = np.abs(f - np.array([0.2, -0.15])).max(axis=1)
        return int(np.nonzero(off > 0.02)[0][-1]) + 1

    t3 = settle_steps(_bias_run(IntervalType3FLS(cfg.alpha_slices), 1500))
    t2 = settle_steps(_bias_run(IntervalType2FLS(cfg.t2_alpha), 1500))
    assert t3 <= 1.05 * t2, (t3, t2)


# --------------------------------------------------------------------------- lead and area
def test_the_centred_lead_is_the_tangent_on_a_circle_and_continuous_at_a_corner():
    m, n, d = 20, 11, 0.2
    t = DT * np.arange(-m, n + m)
    path = circle(t, radius=1.5, omega=0.1)
    lead = lead_reference_centred(path, m, n, d, 0.0)
    tangent = np.stack([-np.sin(0.1 * t[m:m + n]), np.cos(0.1 * t[m:m + n])], axis=1)
    np.testing.assert_allclose(lead, path[m:m + n] + d * tangent, atol=1e-12)
    # a 90 degree corner at 0.2 m/s: the forward-difference lead jumps by 2 d sin 45 deg
    s = 0.2 * DT * np.arange(-40, 80)
    corner = np.where(s[:, None] < 0, np.stack([s, 0 * s], 1), np.stack([0 * s, s], 1))
    jumps_fwd, jumps_centred = [], []
    for k in range(0, 120 - 2 * m - n):
        window = corner[k:k + m + n + m]
        jumps_fwd.append(lead_reference_centred(window[m:], 0, 2, d, 0.0))
        jumps_centred.append(lead_reference_centred(window, m, 2, d, 0.0))
    step_fwd = max(np.hypot(*(b[0] - a[0])) for a, b in zip(jumps_fwd, jumps_fwd[1:]))
    step_c = max(np.hypot(*(b[0] - a[0])) for a, b in zip(jumps_centred, jumps_centred[1:]))
    assert step_fwd > 2 * d * math.sin(math.pi / 4) - 0.01
    assert step_c < 0.3 * step_fwd


def test_the_position_inputs_span_the_patrol_area():
    small = FuzzyPredictiveController(FPCConfig(), Limits(), 't3', area=(0.0, 0.0, 4.0, 3.0))
    np.testing.assert_allclose(small.position_center_m, [2.0, 1.5])
    assert small.position_halfspan_m == pytest.approx(3.0)
    big = FuzzyPredictiveController(FPCConfig(), Limits(), 't3', area=(-10, 0, 20.0, 20.0))
    np.testing.assert_allclose(big.position_center_m, [5.0, 10.0])
    assert big.position_halfspan_m == pytest.approx(16.0)
    fixed = FuzzyPredictiveController(FPCConfig(position_center_m=(1.0, 2.0),
                                                position_halfspan_m=5.0), Limits(), 't3',
                                      area=(0, 0, 4, 3))
    np.testing.assert_allclose(fixed.position_center_m, [1.0, 2.0])
    with pytest.raises(ConfigError, match='patrol_area_m'):
        FuzzyPredictiveController(FPCConfig(), Limits(), 't3', area=(0, 0, -1, 3))


# --------------------------------------------------------------------------- loop delay
def figure_eight(t, centre=(5.0, 5.0)):
    t = np.asarray(t, dtype=float)
    return np.stack([centre[0] + 1.0 * np.sin(0.15 * t + math.pi / 2),
                     centre[1] + 0.6 * np.sin(0.3 * t)], axis=-1)


def _delayed_rmse(cfg, delay_steps, steps=1500):
    """Steady RMSE of the axle on a unicycle that executes each command delay_steps late."""
    ctrl = FuzzyPredictiveController(cfg, Limits(), 't3')
    limits = Limits()
    H = 30
    pose = np.array([*figure_eight(0.0), math.pi / 2])
    queue = [np.zeros(2)] * delay_steps
    prev = np.zeros(2)
    errors = []
    for n in range(steps):
        t = n * DT
        cmd = limit_command(ctrl.step(pose, figure_eight(t + DT * np.arange(H + 1)), DT),
                            prev, limits, DT)
        prev = cmd
        queue.append(cmd)
        v, w = queue.pop(0)
        pose = pose + DT * np.array([v * math.cos(pose[2]), v * math.sin(pose[2]), w])
        errors.append(np.hypot(*(pose[:2] - figure_eight(t + DT))))
    return float(np.sqrt(np.mean(np.square(errors[500:])))), ctrl


def test_the_delay_prediction_and_its_online_estimate_undo_a_dead_time():
    """With a 0.2 s dead time the prediction at the true delay tracks better than none,
    and the online estimate, started at the 0.05 s default, finds the delay."""
    off = dataclasses.replace(FPCConfig(), loop_delay_s=0.0, loop_delay_estimate=False)
    exact = dataclasses.replace(off, loop_delay_s=0.2)
    rmse_off, _ = _delayed_rmse(off, 10)
    rmse_exact, _ = _delayed_rmse(exact, 10)
    rmse_online, ctrl = _delayed_rmse(FPCConfig(), 10)
    assert rmse_exact < 0.8 * rmse_off
    assert rmse_online < 0.8 * rmse_off
    assert abs(ctrl.delay.delay_s - 0.2) < 0.01


def test_the_centred_lead_shrinks_its_chord_symmetrically_at_the_end_of_the_preview():
    """On a circle the lead stays on the tangent even where the preview ends early."""
    m, n, d = 20, 11, 0.2
    t = DT * np.arange(-m, n + m)
    path = circle(t, radius=1.5, omega=0.1)
    tangent = np.stack([-np.sin(0.1 * t[m:m + n]), np.cos(0.1 * t[m:m + n])], axis=1)
    for last in (m + n + 5, m + n - 1, m + 3):
        lead = lead_reference_centred(path, m, n, d, 0.0, last_row=last)
        good = m + np.arange(n) < last          # rows with a chord of at least one row
        np.testing.assert_allclose(lead[good], (path[m:m + n] + d * tangent)[good], atol=1e-12)


def test_the_saturation_in_the_heading_frame_lets_v_reach_its_bound():
    """Inside the box |along| <= 1, |across| <= b nothing changes; outside, each part is
    clipped on its own (the nearest point of the box: v and w are separate actuators),
    column by column. So v = U for a large forward demand whatever the heading, where the
    world-axis box can cut v, and the turn is kept when v saturates."""
    rng = np.random.default_rng(12)
    phi = rng.uniform(-math.pi, math.pi)
    c, s = math.cos(phi), math.sin(phi)
    along, across = rng.uniform(-3, 3, (2, 500))
    nu = np.stack([c * along - s * across, s * along + c * across])
    out = saturate_in_heading_frame(nu, phi, 1.5)
    a, b = c * out[0] + s * out[1], -s * out[0] + c * out[1]
    size = np.maximum(np.abs(along), np.abs(across) / 1.5)
    inside = size <= 1.0
    np.testing.assert_allclose(out[:, inside], nu[:, inside], atol=1e-12)
    np.testing.assert_allclose(a, np.clip(along, -1, 1), atol=1e-12)
    np.testing.assert_allclose(b, np.clip(across, -1.5, 1.5), atol=1e-12)
    # the nearest point of the box: no point of it on a grid is nearer
    grid_a, grid_b = np.meshgrid(np.linspace(-1, 1, 41), np.linspace(-1.5, 1.5, 61))
    for k in range(0, 500, 50):
        dist = np.hypot(grid_a - along[k], grid_b - across[k]).min()
        assert math.hypot(a[k] - along[k], b[k] - across[k]) <= dist + 1e-12
    np.testing.assert_allclose(saturate_in_heading_frame(nu[:, 7], phi, 1.5), out[:, 7])
    # P's velocity along the world x axis (the path), the heading 25 degrees off it (the
    # robot turns, P moves d_p w sideways): the world box gives v = cos(25 deg) U
    phi = math.radians(-25)
    heading = np.array([math.cos(phi), math.sin(phi)])
    demand = np.array([2.0, 0.0])
    assert heading @ saturate_in_heading_frame(demand, phi, 1.5) == pytest.approx(1.0)
    assert heading @ np.clip(demand, -1, 1) == pytest.approx(math.cos(phi))
    # a robot that lags on a curve: twice the speed along, a turn across that fits; the turn
    # is kept whole (scaling the demand onto the box halved it)
    normal = np.array([-heading[1], heading[0]])
    out = saturate_in_heading_frame(2.0 * heading + 0.8 * normal, phi, 1.5)
    assert normal @ out == pytest.approx(0.8) and heading @ out == pytest.approx(1.0)


def test_without_reverse_the_saturation_never_drives_backwards():
    """reverse=False: a demand with a forward part is clipped as with reverse (exactly); one
    with a backward part is turned across the heading (its size kept, to its own side), then
    clipped: along 0, across the clipped turned size."""
    rng = np.random.default_rng(13)
    phi = rng.uniform(-math.pi, math.pi)
    c, s = math.cos(phi), math.sin(phi)
    along, across = rng.uniform(-3, 3, (2, 500))
    nu = np.stack([c * along - s * across, s * along + c * across])
    both = saturate_in_heading_frame(nu, phi, 1.5)
    out = saturate_in_heading_frame(nu, phi, 1.5, reverse=False)
    a, b = c * out[0] + s * out[1], -s * out[0] + c * out[1]
    turned = np.where(across >= 0, 1.0, -1.0) * np.hypot(along, across)
    np.testing.assert_allclose(a, np.clip(along, 0.0, 1.0), atol=1e-12)
    np.testing.assert_allclose(b, np.clip(np.where(along < 0, turned, across), -1.5, 1.5),
                               atol=1e-12)
    np.testing.assert_array_equal(out[:, along >= 0], both[:, along >= 0])
    np.testing.assert_allclose(saturate_in_heading_frame(nu[:, 3], phi, 1.5, False),
                               out[:, 3])


def test_a_demand_behind_the_robot_becomes_a_turn_towards_it_of_the_same_size():
    rng = np.random.default_rng(5)
    phi = rng.uniform(-math.pi, math.pi, 300)
    nu = rng.uniform(-3, 3, (2, 300))
    nu[:, 0] = [-1.0, 0.0]                             # straight behind (phi[0] set to 0)
    phi[0] = 0.0
    for k in range(300):
        c, s = math.cos(phi[k]), math.sin(phi[k])
        out = drop_backward(nu[:, k], phi[k])
        along, across = c * nu[0, k] + s * nu[1, k], -s * nu[0, k] + c * nu[1, k]
        out_along, out_across = c * out[0] + s * out[1], -s * out[0] + c * out[1]
        if along >= 0.0:
            np.testing.assert_array_equal(out, nu[:, k])
        else:
            assert out_along == pytest.approx(0.0, abs=1e-12)
            assert out_across == pytest.approx(math.copysign(math.hypot(along, across),
                                                             across if across else 1.0))
        sat = saturate_in_heading_frame(drop_backward(nu[:, k:k + 1], phi[k]), phi[k], 1.5)
        assert c * sat[0, 0] + s * sat[1, 0] >= -1e-12
        np.testing.assert_allclose(sat[:, 0], saturate_in_heading_frame(out, phi[k], 1.5),
                                   atol=1e-12)
    # the batch form (the BBO's candidates as columns) agrees column by column
    batch = drop_backward(nu, 0.7)
    for k in (0, 5, 77):
        np.testing.assert_allclose(batch[:, k], drop_backward(nu[:, k], 0.7), atol=1e-15)


def test_the_heading_frame_clip_turns_a_demand_behind_as_drop_backward_does():
    rng = np.random.default_rng(21)
    for trial in range(50):
        phi = float(rng.uniform(-math.pi, math.pi))
        nu = rng.uniform(-3, 3, (2, 40))
        side = [0.0, 1.0, -1.0][trial % 3]
        got = saturate_in_heading_frame(nu, phi, 1.5, False, side)
        want = saturate_in_heading_frame(drop_backward(nu, phi, side), phi, 1.5, False)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(saturate_in_heading_frame(nu[:, 5], phi, 1.5, False, side),
                                   got[:, 5], rtol=1e-12, atol=1e-14)


def test_the_turn_side_holds_while_the_demand_stays_behind():
    """Straight behind, tiny lateral parts of alternating sign (BBO noise) must not flip the
    turn every step: the side chosen first holds until the demand is ahead again."""
    side = 0.0
    sides = []
    for k in range(20):
        nu = np.array([-0.5, 1e-4 * (-1) ** k])     # heading 0: behind, wobbling sideways
        side = backward_side(nu, 0.0, side)
        sides.append(side)
    assert sides == [1.0] * 20                       # left (the first wobble was +)
    assert backward_side(np.array([0.3, -0.2]), 0.0, side) == 0.0     # ahead: released
    assert backward_side(np.array([-0.3, -0.2]), 0.0, 0.0) == -1.0    # its own side
    assert backward_side(np.array([-0.3, 0.0]), 0.0, 0.0) == 1.0      # straight: left


def _cusp(t):
    """East at 0.2 m/s for 6 s, then back west along the same line: a reference that
    doubles back on itself (the track law of Example 1 has such cusps)."""
    t = np.asarray(t, dtype=float)
    s = np.where(t < 6.0, 0.2 * t, 1.2 - 0.1 * (t - 6.0))
    return np.stack([2.0 + s, 3.0 + 0.0 * s], axis=-1)


@pytest.mark.parametrize('mode', ['forward', 'reverse', 'clip_only'])
def test_at_a_cusp_the_robot_turns_in_place_instead_of_settling_backwards(mode, monkeypatch):
    """The point P ahead of the axle cannot follow a reference that turns back: its lead
    swings behind the robot. Forwards only (the default), the robot turns in place and
    follows the path nose first. Allowed to reverse, it backs along the path with P
    trailing, a stable wrong equilibrium 2 d_p off the path (what the robot of
    test_integration_fpc hit). With v merely clipped at 0, a demand straight behind has
    nothing across the heading: the robot stands still."""
    limits = Limits()
    cfg = dataclasses.replace(FPCConfig(), reverse=mode == 'reverse')
    if mode == 'clip_only':            # v clipped at 0, nothing turned
        def clip_only(nu, heading, across=1.0, reverse=True, side=0.0):
            c, s = math.cos(heading), math.sin(heading)
            a = np.clip(c * nu[0] + s * nu[1], 0.0, 1.0)
            b = np.clip(-s * nu[0] + c * nu[1], -across, across)
            return np.stack([c * a - s * b, s * a + c * b])
        monkeypatch.setattr(fpc, 'saturate_in_heading_frame', clip_only)
    ctrl = FuzzyPredictiveController(cfg, limits)
    commands = []
    original = ctrl._command

    def record(u, h):
        cmd = original(u, h)
        commands.append(cmd.copy())
        return cmd

    ctrl._command = record
    errors, pose = simulate(ctrl, _cusp, np.array([2.0, 3.0, 0.0]), 1000, limits)
    late = np.sqrt(np.mean(errors[-250:] ** 2))          # the last 5 s, heading west
    facing_west = math.cos(pose[2]) < -0.9
    if mode == 'forward':
        assert min(c[0] for c in commands) >= 0.0
        assert late < 0.03 and facing_west, (late, pose)
    elif mode == 'reverse':
        assert min(c[0] for c in commands) < -0.05
        assert late > 0.1 and not facing_west, (late, pose)
    else:
        assert min(c[0] for c in commands) >= 0.0
        assert late > 0.5 and not facing_west, (late, pose)
