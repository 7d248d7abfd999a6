"""Nonlinear MPC peer: exact gradient, model, bounds, closed loop, non-finite inputs."""

import math

import numpy as np
import pytest
from scipy.optimize import approx_fprime

from chaos_patrol.config import ConfigError, build
from chaos_patrol.control.base import Limits, limit_command
from chaos_patrol.control.npc import NonlinearMPC, NPCConfig, rollout

DT = 0.02


def circle(t):
    t = np.asarray(t, dtype=float)
    return np.stack([5.0 + 1.5 * np.cos(0.06 * t), 5.0 + 1.5 * np.sin(0.06 * t)], axis=-1)


def simulate(ctrl, path, pose, steps, limits=Limits(), corrupt=None):
    H = ctrl.config.horizon_steps
    prev = np.zeros(2)
    errors, cmds = [], []
    for n in range(steps):
        preview = path(n * DT + DT * np.arange(H + 1))
        meas = pose.copy()
        if corrupt is not None:
            meas, preview = corrupt(n, meas, preview)
        cmd = ctrl.step(meas, preview, DT)
        assert np.all(np.isfinite(cmd))
        cmd = limit_command(cmd, prev, limits, DT)
        prev = cmd
        cmds.append(cmd)
        pose = pose + DT * np.array([cmd[0] * math.cos(pose[2]), cmd[0] * math.sin(pose[2]),
                                     cmd[1]])
        point = pose[:2]  # the axle: P steers, the reference is the robot's path
        errors.append(np.hypot(*(point - path((n + 1) * DT))))
    return np.array(errors), np.array(cmds)


def test_rollout_is_the_euler_unicycle():
    rng = np.random.default_rng(1)
    v, w = rng.uniform(-0.3, 0.3, 8), rng.uniform(-2, 2, 8)
    x, y, phi = rollout(np.array([1.0, 2.0, 0.5]), v, w, 0.1)
    s = np.array([1.0, 2.0, 0.5])
    for k in range(8):
        s = s + 0.1 * np.array([v[k] * math.cos(s[2]), v[k] * math.sin(s[2]), w[k]])
        np.testing.assert_allclose([x[k + 1], y[k + 1], phi[k + 1]], s, rtol=1e-13)


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_adjoint_gradient_matches_finite_differences(seed):
    rng = np.random.default_rng(seed)
    ctrl = NonlinearMPC(NPCConfig(effort_weight_v=0.3, bound_weight=50.0))
    ctrl._prev_cmd = np.array([0.28, rng.uniform(-1.9, 1.9)])
    u = np.concatenate([rng.uniform(-0.012, 0.012, 10), rng.uniform(-0.08, 0.08, 10)])
    state = np.array([1.0, 2.0, rng.uniform(-3, 3)])
    ref = state[:2] + rng.normal(scale=0.05, size=(10, 2))
    J, grad = ctrl._cost(u, state, ref, DT)
    numeric = approx_fprime(u, lambda z: ctrl._cost(z, state, ref, DT)[0], 1e-7)
    np.testing.assert_allclose(grad, numeric, rtol=1e-4, atol=1e-4 * np.abs(grad).max())


def _vectorised_cost(ctrl, z, state0, ref, dt):
    """The cost and adjoint gradient as first written with numpy arrays (the oracle of the
    scalar loops of NonlinearMPC._cost)."""
    cfg = ctrl.config
    H = cfg.horizon_steps
    prev = ctrl._prev_cmd
    v = prev[0] + np.cumsum(z[:H])
    w = prev[1] + np.cumsum(z[H:])
    x, y, phi = rollout(state0, v, w, dt)
    d = cfg.offset_m
    c, s = np.cos(phi), np.sin(phi)
    ex = x[1:] + d * c[1:] - ref[:, 0]
    ey = y[1:] + d * s[1:] - ref[:, 1]
    wp = ctrl._pos_weights
    J = float(np.sum(wp * (ex * ex + ey * ey)))
    gx, gy = 2.0 * wp * ex, 2.0 * wp * ey
    lam_x, lam_y = np.cumsum(gx[::-1])[::-1], np.cumsum(gy[::-1])[::-1]
    c0, s0 = c[:-1], s[:-1]
    grad_v = dt * (c0 * lam_x + s0 * lam_y)
    terms = d * (-s[1:] * gx + c[1:] * gy)
    terms[:-1] += dt * v[1:] * (-s0[1:] * lam_x[1:] + c0[1:] * lam_y[1:])
    grad_w = dt * np.cumsum(terms[::-1])[::-1]
    dv, dw = z[:H], z[H:]
    J += cfg.rate_weight_v * float(dv @ dv) + cfg.rate_weight_w * float(dw @ dw)
    J += cfg.effort_weight_v * float(v @ v) + cfg.effort_weight_w * float(w @ w)
    grad_v += 2.0 * cfg.effort_weight_v * v
    grad_w += 2.0 * cfg.effort_weight_w * w
    over_v = np.maximum(np.abs(v) - ctrl.v_bound, 0.0)
    over_w = np.maximum(np.abs(w) - ctrl.w_bound, 0.0)
    J += cfg.bound_weight * float(over_v @ over_v + over_w @ over_w)
    grad_v += 2.0 * cfg.bound_weight * over_v * np.sign(v)
    grad_w += 2.0 * cfg.bound_weight * over_w * np.sign(w)
    grad = np.concatenate([np.cumsum(grad_v[::-1])[::-1] + 2.0 * cfg.rate_weight_v * dv,
                           np.cumsum(grad_w[::-1])[::-1] + 2.0 * cfg.rate_weight_w * dw])
    return J, grad


@pytest.mark.parametrize('seed', range(6))
def test_scalar_cost_equals_the_vectorised_adjoint(seed):
    """Random plans, some beyond the velocity bounds, horizons 1 to 12."""
    rng = np.random.default_rng(seed)
    H = [1, 2, 5, 10, 10, 12][seed]
    ctrl = NonlinearMPC(NPCConfig(horizon_steps=H, effort_weight_v=0.3 * (seed % 2),
                                  bound_weight=[0.0, 50.0, 1e6][seed % 3]))
    ctrl._prev_cmd = np.array([rng.uniform(-0.35, 0.35), rng.uniform(-2.5, 2.5)])
    for _ in range(20):
        z = np.concatenate([rng.uniform(-0.03, 0.03, H), rng.uniform(-0.3, 0.3, H)])
        state = np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-4, 4)])
        ref = state[:2] + rng.normal(scale=0.1, size=(H, 2))
        J, grad = ctrl._cost(z, state, ref, DT)
        J_ref, grad_ref = _vectorised_cost(ctrl, z, state, ref, DT)
        assert J == pytest.approx(J_ref, rel=1e-12, abs=1e-12)
        np.testing.assert_allclose(grad, grad_ref, rtol=1e-10,
                                   atol=1e-12 * max(1.0, np.abs(grad_ref).max()))


def test_config_is_validated_by_name():
    with pytest.raises(ConfigError, match='unknown'):
        build(NPCConfig, {'horizon': 5})
    with pytest.raises(ConfigError, match='solver'):
        build(NPCConfig, {'solver': 'nelder-mead'})
    with pytest.raises(ConfigError, match='position_weight'):
        NPCConfig(position_weight=0.0)
    assert build(NPCConfig, {'horizon_steps': 15}).horizon_steps == 15


def test_closed_loop_follows_a_circle_within_the_bounds():
    limits = Limits()
    ctrl = NonlinearMPC(NPCConfig(), limits)
    assert ctrl.name == 'npc'
    errors, cmds = simulate(ctrl, circle, np.array([6.3, 4.8, math.pi / 2]), 250, limits)
    assert errors[0] > 0.1
    assert np.sqrt(np.mean(errors[-50:] ** 2)) < 0.002
    assert np.all(np.abs(cmds[:, 0]) <= limits.v_max_mps + 1e-12)
    assert np.all(np.abs(cmds[:, 1]) <= limits.w_max_rps + 1e-12)


def test_plans_respect_the_acceleration_limits():
    limits = Limits()
    ctrl = NonlinearMPC(NPCConfig(max_iterations=300, gradient_tolerance=1e-9), limits)
    preview = np.tile([3.0, 0.5], (11, 1))          # far ahead: wants full speed
    cmd = ctrl.step(np.zeros(3), preview, DT)
    assert cmd[0] == pytest.approx(limits.a_max_mps2 * DT)
    plan_v, plan_w = ctrl._u[:10], ctrl._u[10:]
    assert np.all(np.abs(np.diff(plan_v, prepend=0.0)) <= limits.a_max_mps2 * DT + 1e-12)
    assert np.all(np.abs(np.diff(plan_w, prepend=0.0)) <= limits.alpha_max_rps2 * DT + 1e-12)
    assert plan_v[-1] == pytest.approx(10 * limits.a_max_mps2 * DT, rel=1e-3)


def test_non_finite_inputs_never_reach_the_command_or_the_state():
    ctrl = NonlinearMPC()
    assert np.array_equal(ctrl.step([np.nan] * 3, circle(np.zeros(11)), DT), [0.0, 0.0])

    def corrupt(n, meas, preview):
        if 40 <= n < 100:
            if n % 3 == 0:
                meas = np.full(3, np.nan)
            elif n % 3 == 1:
                preview = preview.copy()
                preview[::2] = np.inf
            else:
                preview = np.full_like(preview, np.nan)
        return meas, preview

    errors, _ = simulate(ctrl, circle, np.array([6.3, 4.8, math.pi / 2]), 220,
                         corrupt=corrupt)
    assert np.all(np.isfinite(ctrl._u)) and np.all(np.isfinite(ctrl._pose))
    assert errors[-40:].max() < 0.01


@pytest.mark.parametrize('seed', [3, 4])
def test_both_solvers_reach_the_same_optimum(seed):
    rng = np.random.default_rng(seed)
    pose = np.array([1.0, 1.0, rng.uniform(-3, 3)])
    preview = pose[:2] + rng.normal(scale=0.05, size=(11, 2)) + [0.02, 0.0]
    costs = []
    for solver in ('TNC', 'L-BFGS-B'):
        ctrl = NonlinearMPC(NPCConfig(solver=solver, max_iterations=500,
                                      gradient_tolerance=1e-9))
        ctrl._prev_cmd = np.array([0.1, 0.5])
        ctrl.step(pose, preview, DT)
        costs.append(ctrl.last_cost)
    assert costs[0] == pytest.approx(costs[1], rel=1e-5)
