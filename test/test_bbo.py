"""Biogeography-based optimisation: rates, improvement on test functions, loop oracle."""

import numpy as np
import pytest

from chaos_patrol.control import reference_impl as ref
from chaos_patrol.control.bbo import BBO, bbo_rates, partner_cdf, sort_population


def sphere(p):
    return np.sum(p * p, axis=-1)


def rastrigin(p):
    return 10.0 * p.shape[-1] + np.sum(p * p - 10.0 * np.cos(2 * np.pi * p), axis=-1)


def test_rates_and_partner_distribution():
    lam, mu = bbo_rates(4)
    np.testing.assert_allclose(lam, [0, 0.25, 0.5, 0.75])
    np.testing.assert_allclose(mu, [1, 0.75, 0.5, 0.25])
    cdf = partner_cdf(4)
    pdf = np.diff(np.concatenate([np.zeros((4, 1)), cdf], axis=1), axis=1)
    np.testing.assert_allclose(np.diag(pdf), 0.0)
    np.testing.assert_allclose(pdf[0], np.array([0, 0.75, 0.5, 0.25]) / 1.5)


@pytest.mark.parametrize('mutation_rate', [0.0, 0.2])
@pytest.mark.parametrize('name,objective,dim,factor', [('sphere', sphere, 10, 0.05),
                                                       ('rastrigin', rastrigin, 5, 0.5)])
def test_bbo_improves_seeded_objective(name, objective, dim, factor, mutation_rate):
    rng = np.random.default_rng(11)
    pop = rng.uniform(-5.12, 5.12, (30, dim))
    bbo = BBO(30, -5.12, 5.12, eta=0.5, mutation_rate=mutation_rate, mutation_scale=0.1,
              seed=12)
    pop, cost = sort_population(pop, objective(pop))
    start = cost[0]
    best = [start]
    for _ in range(150):
        pop, cost = bbo.generation(pop, cost, objective)
        best.append(cost[0])
        np.testing.assert_allclose(cost, objective(pop))
    assert np.all(np.diff(best) <= 0.0)                 # elitist: the best never worsens
    assert best[-1] < factor * start
    assert np.all(np.diff(cost) >= 0.0)                 # sorted best first
    assert np.all((pop >= -5.12) & (pop <= 5.12))


def test_bbo_is_reproducible_with_a_seed():
    def run():
        bbo = BBO(10, -1, 1, mutation_rate=0.3, seed=5)
        p0 = np.random.default_rng(1).uniform(-1, 1, (10, 3))
        return bbo.minimize(sphere, p0, 20)
    a, b = run(), run()
    np.testing.assert_array_equal(a[0], b[0])


def test_vectorised_generation_matches_loop_oracle():
    rng = np.random.default_rng(21)
    C, N, D = 2, 12, 6
    pop = rng.uniform(-2, 2, (C, N, D))
    shift = np.array([0.5, -0.7])

    def objective(p):
        return np.sum((p - shift[:, None, None]) ** 2, axis=-1)

    pop, cost = sort_population(pop, objective(pop))
    bbo = BBO(N, -2.0, 2.0, eta=0.6, mutation_rate=0.3, mutation_scale=0.2, seed=3)
    for _ in range(5):
        draws = bbo.draws(pop.shape)
        fast_pop, fast_cost = bbo.generation(pop, cost, objective, draws)
        slow_pop, slow_cost = ref.bbo_generation(
            pop, cost, lambda c, row: float(np.sum((row - shift[c]) ** 2)), draws, bbo.eta,
            bbo.mutation_rate, bbo.mutation_sigma, bbo.low, bbo.high)
        np.testing.assert_allclose(fast_pop, slow_pop, rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(fast_cost, slow_cost, rtol=1e-13, atol=1e-14)
        pop, cost = fast_pop, fast_cost


def test_the_primary_variables_see_the_draws_of_an_optimiser_of_their_dimension():
    """With ``primary_dims`` the first variables evolve exactly as in a BBO of that size with
    the same seed (their noise comes first, the rest from a second generator), and variables
    that start at 0 with a zero mutation step stay at 0 (migration is a convex step)."""
    rng = np.random.default_rng(4)
    C, N, D, extra = 2, 10, 5, 7
    small = rng.uniform(-1, 1, (C, N, D))
    big = np.concatenate([small, np.zeros((C, N, extra))], axis=-1)

    def objective(p):
        return np.sum((p[..., :D] - 0.3) ** 2, axis=-1)

    ref_bbo = BBO(N, -1.0, 1.0, 0.5, 0.4, 0.2, seed=9)
    scale = np.concatenate([np.full(D, 0.2), np.zeros(extra)])
    bbo = BBO(N, -1.0, 1.0, 0.5, 0.4, scale, seed=9, primary_dims=D, extra_seed=2)
    a = sort_population(small, objective(small))
    b = sort_population(big, objective(big))
    for _ in range(20):
        a = ref_bbo.generation(*a, objective)
        b = bbo.generation(*b, objective)
    np.testing.assert_array_equal(b[0][..., :D], a[0])
    np.testing.assert_array_equal(b[1], a[1])
    assert np.all(b[0][..., D:] == 0.0)
    # with a step for the extra variables they move, from their own generator
    bbo = BBO(N, -1.0, 1.0, 0.5, 0.4, np.full(D + extra, 0.2), seed=9, primary_dims=D)
    draws = bbo.draws(big.shape)
    twin = BBO(N, -1.0, 1.0, 0.5, 0.4, 0.2, seed=9).draws(small.shape)
    np.testing.assert_array_equal(draws.noise[:, :D], twin.noise)
    assert draws.noise.shape[0] == 0 or np.all(draws.noise[:, D:] != 0.0)


def test_bad_arguments_are_rejected():
    with pytest.raises(ValueError, match='eta'):
        BBO(10, -1, 1, eta=0.0)
    with pytest.raises(ValueError, match='n_population'):
        BBO(1, -1, 1)
    with pytest.raises(ValueError, match='high > low'):
        BBO(5, 1, 1)
    with pytest.raises(ValueError, match='mutation_scale'):
        BBO(5, -1, 1, mutation_scale=[0.1, -0.1])
    with pytest.raises(ValueError, match='primary_dims'):
        BBO(5, -1, 1, primary_dims=0)


@pytest.mark.parametrize('primary', [None, 3, 9])
def test_draws_split_are_the_draws_in_two_blocks(primary):
    """BBO.draws_split (the compiled tuning's) against BBO.draws of a twin: the same numbers
    in the same order, generation after generation; the two noise blocks side by side are
    the noise rows."""
    twins = [BBO(12, -1.0, 1.0, 0.5, 0.4, 0.2, np.random.default_rng(8), primary_dims=primary,
                 extra_seed=np.random.default_rng(9)) for _ in range(2)]
    for _ in range(5):
        want = twins[0].draws((2, 12, 9))
        migrate, partner, mutate, noise, extra = twins[1].draws_split((2, 12, 9))
        for a, b in ((migrate, want.migrate), (partner, want.partner), (mutate, want.mutate)):
            np.testing.assert_array_equal(a, b)
        assert noise.shape[1] + extra.shape[1] == 9
        np.testing.assert_array_equal(np.concatenate([noise, extra], axis=1), want.noise)
