"""Biogeography-based optimisation (BBO), vectorised over the population (METHOD.md section 5).

Rows of a population are sorted best first. Row j (1-based) immigrates with probability
lambda_j = (j-1)/N and emigrates with weight gamma_j = 1 - (j-1)/N. An immigrating row takes
a partner j' != j drawn with probability proportional to gamma_j' and moves towards it,
``P'_j = P_j + eta (P_j' - P_j)``, 0 < eta <= 1. Optionally a row is also mutated (Gaussian
step, clipped to the box), so that a warm-started population keeps its diversity. Every
candidate is evaluated once and kept only if it is strictly better (the best row never gets
worse). Leading batch axes (e.g. one population per control channel) are supported.

The mutation step may differ per decision variable, and the noise of the variables past the
first ``primary_dims`` may come from a second generator: then the first ``primary_dims``
variables see exactly the draws of an optimiser of that dimension with the same seed (the
type-3 controller's consequents that form the type-2 system it contains, see
:mod:`chaos_patrol.control.fpc`).

All random numbers of one generation are drawn up front, in a fixed order, so that the loop
oracle in :mod:`chaos_patrol.control.reference_impl` reproduces a generation exactly.
Pure numpy.
"""

from __future__ import annotations

import functools
from typing import Callable, NamedTuple

import numpy as np


def bbo_rates(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Immigration lambda_j = (j-1)/N and emigration gamma_j = 1 - (j-1)/N, shape (N,)."""
    rank = np.arange(n) / n
    return rank, 1.0 - rank


def partner_cdf(n: int) -> np.ndarray:
    """Cumulative partner probabilities: row j of the (N, N) result is the CDF over j'.

    Proportional to the emigration rates gamma_j', with j' = j excluded.
    """
    _, emig = bbo_rates(n)
    w = np.tile(emig, (n, 1))
    np.fill_diagonal(w, 0.0)
    cdf = np.cumsum(w, axis=1)
    cdf /= cdf[:, -1:]
    cdf[:, -1] = 1.0
    return cdf


class Draws(NamedTuple):
    """Random numbers of one generation: uniforms (..., N) and mutation noise (n_mut, D)."""

    migrate: np.ndarray
    partner: np.ndarray
    mutate: np.ndarray
    noise: np.ndarray


class BBO:
    """Biogeography-based optimiser on a box.

    Parameters
    ----------
    n_population : int
        N >= 2.
    low, high : float
        Box of every decision variable.
    eta : float
        Migration step, 0 < eta <= 1.
    mutation_rate : float
        Probability that a row is mutated in a generation (0 disables mutation).
    mutation_scale : float or array_like of shape (D,)
        Standard deviation of the mutation step, as a fraction of (high - low) / 2 (one per
        decision variable, or one for all).
    seed : int or numpy Generator
        Seeds the generator (``np.random.default_rng(seed)``).
    primary_dims : int, optional
        Only the mutation noise of the first ``primary_dims`` variables comes from ``seed``'s
        generator; that of the others from ``extra_seed``'s (default: all from ``seed``).
    extra_seed : int or numpy Generator
        Seeds the second generator.
    """

    def __init__(self, n_population: int, low: float, high: float, eta: float = 0.5,
                 mutation_rate: float = 0.0, mutation_scale=0.1,
                 seed: int | np.random.Generator = 0, primary_dims: int | None = None,
                 extra_seed: int | np.random.Generator = 1):
        if n_population < 2:
            raise ValueError(f'n_population must be >= 2, got {n_population}')
        if not (0.0 < eta <= 1.0):
            raise ValueError(f'eta must lie in (0, 1], got {eta!r}')
        if not high > low:
            raise ValueError(f'need high > low, got [{low}, {high}]')
        if not (0.0 <= mutation_rate <= 1.0):
            raise ValueError(f'mutation_rate must lie in [0, 1], got {mutation_rate!r}')
        self.n = int(n_population)
        self.low = float(low)
        self.high = float(high)
        self.eta = float(eta)
        self.mutation_rate = float(mutation_rate)
        scale = np.asarray(mutation_scale, dtype=float)
        if not (np.all(np.isfinite(scale)) and np.all(scale >= 0.0)):
            raise ValueError(f'mutation_scale must be finite and >= 0, got {mutation_scale!r}')
        if primary_dims is not None and primary_dims < 1:
            raise ValueError(f'primary_dims must be >= 1, got {primary_dims!r}')
        sigma = scale * (self.high - self.low) / 2.0
        self.mutation_sigma = float(sigma) if sigma.ndim == 0 else sigma
        self.primary_dims = primary_dims
        self.immigration, self.emigration = bbo_rates(self.n)
        self.cdf = partner_cdf(self.n)
        self._own_row = np.arange(self.n)
        self.rng = _generator(seed)
        self.extra_rng = _generator(extra_seed) if primary_dims is not None else None

    def draws(self, shape: tuple) -> Draws:
        """Draw the random numbers of one generation for a population of ``shape`` (..., N, D).

        Order: one uniform array of shape (3, ..., N) (migration, partner, mutation), then
        one standard-normal row of length D per mutated row, in C order of the rows (with
        ``primary_dims``: rows of that length, the rest of each row from the second
        generator).
        """
        lead = shape[:-1]
        migrate, partner, mutate = self.rng.random((3,) + tuple(lead))
        n_mut = int(np.count_nonzero(mutate < self.mutation_rate))
        D = shape[-1]
        if self.primary_dims is None or self.primary_dims >= D:
            return Draws(migrate, partner, mutate, self.rng.standard_normal((n_mut, D)))
        noise = np.empty((n_mut, D))
        noise[:, :self.primary_dims] = self.rng.standard_normal((n_mut, self.primary_dims))
        noise[:, self.primary_dims:] = self.extra_rng.standard_normal(
            (n_mut, D - self.primary_dims))
        return Draws(migrate, partner, mutate, noise)

    def draws_split(self, shape: tuple) -> tuple:
        """The numbers of :meth:`draws`, drawn in the same order, with the mutation noise in
        two blocks instead of one array: (migrate, partner, mutate, primary (n_mut, P),
        extra (n_mut, D - P)), P = ``primary_dims`` (or D, and ``extra`` empty). Saves the
        assembly of the noise rows for the compiled tuning, which reads both blocks."""
        lead = shape[:-1]
        migrate, partner, mutate = self.rng.random((3,) + tuple(lead))
        n_mut = int(np.count_nonzero(mutate < self.mutation_rate))
        D = shape[-1]
        if self.primary_dims is None or self.primary_dims >= D:
            return (migrate, partner, mutate, self.rng.standard_normal((n_mut, D)),
                    np.empty((n_mut, 0)))
        return (migrate, partner, mutate,
                self.rng.standard_normal((n_mut, self.primary_dims)),
                self.extra_rng.standard_normal((n_mut, D - self.primary_dims)))

    def candidates(self, pop: np.ndarray, draws: Draws) -> tuple[np.ndarray, np.ndarray]:
        """Migrated/mutated candidates of a sorted population.

        Parameters
        ----------
        pop : ndarray, shape (..., N, D)
            Sorted best first.

        Returns
        -------
        cand : ndarray, shape (..., N, D)
        changed : ndarray of bool, shape (..., N)
        """
        migrate = draws.migrate < self.immigration
        partner = (self.cdf < draws.partner[..., None]).sum(axis=-1)
        np.minimum(partner, self.n - 1, out=partner)
        # a row that does not migrate is its own partner: P_j + eta (P_j - P_j) = P_j
        np.copyto(partner, self._own_row, where=~migrate)
        cand = _gather_rows(pop, partner)
        cand -= pop
        cand *= self.eta
        cand += pop
        mutate = draws.mutate < self.mutation_rate
        if draws.noise.shape[0]:
            # the mutated rows in C order, by flat row index (cand is a fresh array)
            rows = cand.reshape(-1, cand.shape[-1])
            index = mutate.ravel().nonzero()[0]
            moved = self.mutation_sigma * draws.noise
            moved += rows[index]
            np.maximum(moved, self.low, out=moved)
            np.minimum(moved, self.high, out=moved)
            rows[index] = moved
        return cand, migrate | mutate

    def select(self, pop, cost, cand, cand_cost) -> tuple[np.ndarray, np.ndarray]:
        """Keep each candidate only if strictly better, then sort best first."""
        better = cand_cost < cost
        pop = np.where(better[..., None], cand, pop)
        cost = np.where(better, cand_cost, cost)
        return sort_population(pop, cost)

    def generation(self, pop: np.ndarray, cost: np.ndarray,
                   objective: Callable[[np.ndarray], np.ndarray], draws: Draws | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
        """One BBO generation of a sorted population with known costs.

        Parameters
        ----------
        pop : ndarray, shape (..., N, D)
        cost : ndarray, shape (..., N)
        objective : callable, (..., N, D) -> (..., N)
            Vectorised objective (minimised); non-finite costs count as +inf.
        draws : Draws, optional
            The random numbers to use (default: fresh ones from :meth:`draws`).

        Returns
        -------
        pop, cost : the new sorted population and its costs.
        """
        cand, _ = self.candidates(pop, self.draws(pop.shape) if draws is None else draws)
        cand_cost = _finite_cost(objective(cand))
        return self.select(pop, cost, cand, cand_cost)

    def minimize(self, objective: Callable[[np.ndarray], np.ndarray], pop: np.ndarray,
                 generations: int) -> tuple[np.ndarray, np.ndarray]:
        """Evaluate ``pop``, sort it and run ``generations`` generations."""
        pop, cost = sort_population(np.asarray(pop, dtype=float),
                                    _finite_cost(objective(pop)))
        for _ in range(generations):
            pop, cost = self.generation(pop, cost, objective)
        return pop, cost


def sort_population(pop: np.ndarray, cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sort rows best (lowest cost) first along axis -2 (stable)."""
    order = np.argsort(cost, axis=-1, kind='stable')
    return _gather_rows(pop, order), _gather_rows(cost[..., None], order)[..., 0]


def _gather_rows(pop: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``pop[..., index[..., j], :]`` row by row (fancy indexing for 2-D and 3-D)."""
    if pop.ndim == 2:
        return pop[index]
    if pop.ndim == 3:
        return pop[_row_index(pop.shape[0]), index]
    return np.take_along_axis(pop, index[..., None], axis=-2)


@functools.lru_cache(maxsize=16)
def _row_index(n: int) -> np.ndarray:
    """Column vector 0..n-1 for fancy indexing along the leading axis (cached, read-only)."""
    index = np.arange(n)[:, None]
    index.setflags(write=False)
    return index


def _generator(seed) -> np.random.Generator:
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


def _finite_cost(cost) -> np.ndarray:
    cost = np.asarray(cost, dtype=float)
    return np.where(np.isfinite(cost), cost, np.inf)
