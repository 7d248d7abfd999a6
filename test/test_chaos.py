"""Chaotic systems: RK4 against solve_ivp, Lyapunov exponents, bounded attractors."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from chaos_patrol.chaos import RK4, SYSTEMS, dynamics, get_system, integrate, largest_lyapunov


@pytest.mark.parametrize('name', sorted(SYSTEMS))
def test_rk4_matches_solve_ivp_over_a_short_horizon(name):
    system = get_system(name)
    dt, n = 0.001, 1000  # one time unit: short against 1/lambda_max, so errors stay tiny
    ours = integrate(name, system.x0, dt, n)
    ref = solve_ivp(lambda t, x: dynamics(name, t, x), (0.0, dt * n), system.x0,
                    method='DOP853', rtol=1e-11, atol=1e-11, t_eval=dt * np.arange(n + 1))
    scale = np.abs(ref.y.T).max()
    np.testing.assert_allclose(ours, ref.y.T, atol=1e-7 * scale, rtol=0)


@pytest.mark.parametrize('name', sorted(SYSTEMS))
def test_largest_lyapunov_exponent_is_positive_and_near_the_literature(name):
    system = get_system(name)
    le = largest_lyapunov(name, dt=0.005, n_steps=60_000, transient_steps=4_000)
    assert le > 0.05
    assert le == pytest.approx(system.lyapunov_max, rel=0.35)


@pytest.mark.parametrize('name', sorted(SYSTEMS))
def test_attractor_stays_bounded(name):
    system = get_system(name)
    run = integrate(name, system.x0, 0.005, 40_000)
    assert np.all(np.isfinite(run))
    assert np.abs(run).max() < 500.0
    # and it keeps moving: not collapsed onto a fixed point
    assert run[-5000:].std(axis=0).min() > 0.1


def test_dynamics_checks_its_arguments():
    with pytest.raises(ValueError, match='unknown chaotic system'):
        dynamics('nope', 0.0, [0, 0, 0])
    with pytest.raises(ValueError, match=r'shape \(4,\)'):
        dynamics('hyper_lorenz', 0.0, [0, 0, 0])
    with pytest.raises(ValueError, match="unknown parameter 'q'"):
        dynamics('lorenz63', 0.0, [1, 1, 1], params={'q': 1.0})
    with pytest.raises(ValueError, match='dt must be > 0'):
        RK4(get_system('lorenz63').rhs, [1, 1, 1], 0.0, {})


def test_hyper_lorenz_equations_as_written_in_method():
    x = np.array([1.0, 2.0, 3.0, 4.0])
    a, b, c, r = 10.0, 8.0 / 3.0, 28.0, -1.0
    expected = [a * (2 - 1) + 4, c * 1 - 2 - 1 * 3, 1 * 2 - b * 3, -2 * 3 + r * 4]
    np.testing.assert_allclose(dynamics('hyper_lorenz', 0.0, x), expected)
