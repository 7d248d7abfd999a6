"""Grünwald–Letnikov operators and the fractional ABM method against closed forms."""

import math

import numpy as np
import pytest
from scipy.special import binom, gamma

from chaos_patrol.control.fractional import FractionalABM, GLOperator, abm_tables, gl_weights


def mittag_leffler(q: float, z: float, terms: int = 400) -> float:
    """E_q(z) = sum_k z^k / Gamma(q k + 1) by its series (|z| of a few units)."""
    total = 0.0
    for k in range(terms):
        log_mag = k * math.log(abs(z)) - math.lgamma(q * k + 1.0) if z != 0 else (
            0.0 if k == 0 else -math.inf)
        total += (1.0 if z >= 0 or k % 2 == 0 else -1.0) * math.exp(log_mag)
    return total


def test_mittag_leffler_series_special_cases():
    assert mittag_leffler(1.0, -1.5) == pytest.approx(math.exp(-1.5), rel=1e-12)
    # E_{1/2}(-x) = exp(x^2) erfc(x)
    x = 0.8
    assert mittag_leffler(0.5, -x) == pytest.approx(math.exp(x * x) * math.erfc(x), rel=1e-10)


@pytest.mark.parametrize('order', [0.3, 0.7, 1.0, -0.4, -0.9])
def test_gl_weights_are_signed_binomials(order):
    c = gl_weights(order, 30)
    j = np.arange(31)
    np.testing.assert_allclose(c, (-1.0) ** j * binom(order, j), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize('q', [0.3, 0.5, 0.9])
@pytest.mark.parametrize('k', [1, 2])
def test_gl_derivative_of_power_matches_closed_form(q, k):
    h, n = 1e-3, 1000
    op = GLOperator(q, window=n)
    t = np.arange(n + 1) * h
    out = np.array([op.step(ti ** k, h) for ti in t])
    exact = gamma(k + 1) / gamma(k + 1 - q) * t ** (k - q)
    sel = t >= 0.2
    np.testing.assert_allclose(out[sel], exact[sel], rtol=5e-3 * k)


@pytest.mark.parametrize('q', [0.3, 0.6, 0.9])
@pytest.mark.parametrize('k', [1, 2])
def test_gl_integral_of_power_matches_closed_form(q, k):
    h, n = 1e-3, 1000
    op = GLOperator(-q, window=n)
    t = np.arange(n + 1) * h
    out = np.array([op.step(ti ** k, h) for ti in t])
    exact = gamma(k + 1) / gamma(k + 1 + q) * t ** (k + q)
    sel = t >= 0.2
    np.testing.assert_allclose(out[sel], exact[sel], rtol=5e-3 * k)


def test_short_memory_has_fixed_cost_and_sensible_limits():
    op = GLOperator(0.6, window=20, shape=(3,))
    shape = op._buf.shape
    for i in range(500):
        out = op.step(np.full(3, 2.5), 0.01)
    assert op._buf.shape == shape == (21, 3)
    np.testing.assert_allclose(out, 0.0, atol=1e-12)       # constant -> zero derivative
    first = GLOperator(1.0, window=5)
    first.step(1.0, 0.1)
    assert first.step(1.3, 0.1) == pytest.approx(3.0)      # q = 1: backward difference
    leaky = GLOperator(-0.5, window=10)
    vals = [leaky.step(1.0, 0.1) for _ in range(100)]
    bound = 0.1 ** 0.5 * gl_weights(-0.5, 10).sum()
    assert vals[-1] == pytest.approx(bound)                # the window forgets: bounded


@pytest.mark.parametrize('q', [0.5, 0.9])
def test_gl_solve_inverts_the_derivative(q):
    h = 0.01
    solver = GLOperator(q, window=40)
    check = GLOperator(q, window=40)
    check.step(0.3, h)
    rhs = np.sin(np.arange(200) * 0.05)
    solver.push(0.3)
    for r in rhs:
        y = solver.solve(r, h)
        assert check.step(y, h) == pytest.approx(r, abs=1e-9)


def test_abm_tables_reduce_to_trapezoid_for_q_one():
    pred, corr, new = abm_tables(1.0, 5)
    np.testing.assert_allclose(pred[3, :3], 1.0)
    np.testing.assert_allclose(corr[3, :3], [0.5, 1.0, 1.0])
    assert new == pytest.approx(0.5)


@pytest.mark.parametrize('q', [0.5, 0.8, 1.0])
def test_abm_matches_mittag_leffler(q):
    h, n = 0.01, 200
    abm = FractionalABM(q, h, n)
    y0 = np.array([1.0, -2.0, 0.5])                       # a population of initial values
    Y, F = abm.solve(lambda x, y, corrected: -y, y0)
    t = np.arange(n + 1) * h
    exact = np.array([mittag_leffler(q, -ti ** q) for ti in t])
    np.testing.assert_allclose(Y / y0[:, None], np.broadcast_to(exact, Y.shape), atol=2e-3)
    np.testing.assert_allclose(F, -Y)
    assert np.max(np.abs(Y[0, 100:] - exact[100:])) < 5e-4


def test_abm_converges_with_the_step():
    q = 0.7
    errs = []
    for h in (0.04, 0.02, 0.01):
        n = int(round(1.0 / h))
        Y, _ = FractionalABM(q, h, n).solve(lambda x, y, c: -y, np.array(1.0))
        errs.append(abs(Y[-1] - mittag_leffler(q, -1.0)))
    assert errs[2] < errs[1] < errs[0]
    assert errs[0] / errs[2] > 3.0                        # at least first order


def test_bad_operator_arguments_are_rejected():
    with pytest.raises(ValueError, match='order'):
        GLOperator(0.0, 5)
    with pytest.raises(ValueError, match='window'):
        GLOperator(0.5, 0)
    with pytest.raises(ValueError, match='derivative'):
        GLOperator(-0.5, 5).solve(1.0, 0.1)
    with pytest.raises(ValueError, match='order'):
        FractionalABM(1.5, 0.1, 5)
