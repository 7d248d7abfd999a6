"""Interval type-3 / type-2 fuzzy systems: regressor form, reduction to type-2, loop oracle."""

import numpy as np
import pytest

from chaos_patrol.control import reference_impl as ref
from chaos_patrol.control.fuzzy import IntervalType2FLS, IntervalType3FLS, make_fls


def _systems():
    return [IntervalType3FLS(((0.2, 0.5), (0.5, 0.9))),
            IntervalType3FLS(((0.1, 0.4), (0.3, 0.6), (0.7, 1.0)), mf_half_width=1.6),
            IntervalType2FLS(0.5), IntervalType2FLS(0.3, mf_half_width=2.5)]


@pytest.fixture(params=range(4), ids=['t3', 't3-3slices', 't2', 't2-wide'])
def fls(request):
    return _systems()[request.param]


def test_parameter_counts():
    assert IntervalType3FLS().n_params == 128          # 16 rules x 4 numbers x 2 slices
    assert IntervalType3FLS(((0.2, 0.5),)).n_params == 64
    assert IntervalType2FLS().n_params == 32
    assert make_fls('t2', ((0.2, 0.5),), 0.4, 2.0).alpha == 0.4
    with pytest.raises(ValueError):
        make_fls('t1', ((0.2, 0.5),), 0.4, 2.0)


def test_upper_membership_dominates_lower(fls):
    x = np.random.default_rng(1).uniform(-1.5, 1.5, (200, 4))
    m = fls.memberships(x)
    assert np.all(m[..., 0] >= m[..., 1] - 1e-15)
    assert np.all((m >= 0.0) & (m <= 1.0))
    # the level closer to 1 has the narrower footprint
    if fls.n_levels > 1:
        order = np.argsort(fls.levels)
        gap = m[..., 0] - m[..., 1]
        assert np.all(np.diff(gap[..., order], axis=-1) <= 1e-12)


def test_regressor_sums_to_one_and_output_is_regressor_form(fls):
    rng = np.random.default_rng(2)
    x = rng.uniform(-1.3, 1.3, (500, 4))
    xi = fls.regressor(x)
    assert xi.shape == (500, fls.n_params)
    assert np.all(xi >= 0.0)
    np.testing.assert_allclose(xi.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    theta = rng.normal(size=fls.n_params)
    f = fls.evaluate(theta, x)
    np.testing.assert_allclose(f, xi @ theta, rtol=1e-12, atol=1e-12)
    assert np.all(np.abs(f) <= np.abs(theta).max() + 1e-12)


def test_inputs_outside_the_range_are_clipped(fls):
    theta = np.random.default_rng(3).normal(size=fls.n_params)
    x = np.array([[3.0, -7.0, 0.2, 1.0]])
    np.testing.assert_allclose(fls.evaluate(theta, x), fls.evaluate(theta, [[1, -1, 0.2, 1]]))


@pytest.mark.parametrize('alpha', [0.3, 0.5, 0.8])
def test_collapsed_slices_reduce_type3_to_type2(alpha):
    t3 = IntervalType3FLS(((alpha, alpha), (alpha, alpha)))
    t2 = IntervalType2FLS(alpha)
    rng = np.random.default_rng(4)
    x = rng.uniform(-1, 1, (300, 4))
    theta3 = rng.normal(size=t3.n_params)
    # linear in the consequents: the type-2 consequents are the level-weighted mean
    theta2 = np.einsum('rmb,m->rb', theta3.reshape(16, 4, 2), t3.weights).ravel()
    np.testing.assert_allclose(t3.evaluate(theta3, x), t2.evaluate(theta2, x), atol=1e-12)
    tiled = np.repeat(theta2.reshape(16, 1, 2), 4, axis=1).ravel()
    np.testing.assert_allclose(t3.evaluate(tiled, x), t2.evaluate(theta2, x), atol=1e-12)


def test_distinct_slices_differ_from_type2():
    t3 = IntervalType3FLS(((0.2, 0.5), (0.5, 0.9)))
    t2 = IntervalType2FLS(0.5)
    rng = np.random.default_rng(5)
    x = rng.uniform(-1, 1, (50, 4))
    theta2 = rng.normal(size=32)
    tiled = np.repeat(theta2.reshape(16, 1, 2), 4, axis=1).ravel()
    assert np.max(np.abs(t3.evaluate(tiled, x) - t2.evaluate(theta2, x))) > 1e-3


def test_vectorised_output_and_regressor_match_loop_oracle(fls):
    rng = np.random.default_rng(6)
    x = rng.uniform(-1.2, 1.2, (6, 4))
    theta = rng.normal(size=fls.n_params)
    args = (fls.levels, fls.weights, fls.mf_half_width)
    expected = [ref.fls_output(*args, theta, row) for row in x]
    np.testing.assert_allclose(fls.evaluate(theta, x), expected, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(fls.regressor(x[0]), ref.fls_regressor(*args, x[0]),
                               rtol=1e-11, atol=1e-14)


def test_population_evaluation_matches_loop_oracle(fls):
    rng = np.random.default_rng(7)
    pop = rng.uniform(-1, 1, (20, fls.n_params))
    x = rng.uniform(-1, 1, 4)
    out = fls.evaluate_population(pop, x)
    assert out.shape == (20,)
    expected = ref.population_outputs(fls.levels, fls.weights, fls.mf_half_width, pop, x)
    np.testing.assert_allclose(out, expected, rtol=1e-12, atol=1e-13)


def test_bad_levels_are_rejected():
    with pytest.raises(ValueError, match='alpha'):
        IntervalType2FLS(0.0)
    with pytest.raises(ValueError, match='alpha_lo <= alpha_hi'):
        IntervalType3FLS(((0.6, 0.5),))
    with pytest.raises(ValueError, match='mf_half_width'):
        IntervalType2FLS(0.5, mf_half_width=1.0)
