"""Straightforward loop implementations: the correctness oracle of the vectorised controller.

Everything here is written per row and per step with Python loops and scalar maths, directly
from the formulas of METHOD.md sections 3 and 5, sharing no code with the fast path except
the parameters it is given:

* :func:`fls_output` / :func:`fls_regressor` -- one input vector, rules enumerated;
* :func:`population_outputs` -- one row at a time;
* :func:`predict_horizon` -- the ABM predictor-corrector over the horizon, one channel and
  one held control at a time, with X_f rebuilt from the history and the predicted values;
* :func:`bbo_generation` -- one BBO generation (same random draws as
  :class:`chaos_patrol.control.bbo.BBO`), and :func:`bbo_step` -- the warm-started tuning
  of one control step.

Slow on purpose; used by the tests and by ``benchmarks/bench_controller.py`` for the speed
ratio. Pure Python + numpy arrays as containers.
"""

from __future__ import annotations

import itertools
import math
from typing import Callable, Sequence

import numpy as np

RULES = list(itertools.product((0, 1), repeat=4))   # input 1 is the most significant digit


def membership_bounds(z: float, mf: int, alpha: float, half_width: float
                      ) -> tuple[float, float]:
    """(upper, lower) membership of normalised input z in MF ``mf`` (0: N at -1, 1: P at +1)."""
    z = min(max(z, -1.0), 1.0)
    centre = -1.0 if mf == 0 else 1.0
    if z > centre:
        d = (z - centre) / half_width
    else:
        d = (centre - z) / half_width
    if d >= 1.0:
        return 0.0, 0.0
    a = 1.0 - d ** alpha
    b = 1.0 - d ** (1.0 / alpha)
    return max(a, b), min(a, b)


def fls_output(levels: Sequence[float], weights: Sequence[float], half_width: float,
               theta: Sequence[float], x: Sequence[float]) -> float:
    """f(x | theta) of the level-sliced interval FLS (METHOD.md section 3), rule by rule."""
    n_levels = len(levels)
    wsum = sum(weights)
    f = 0.0
    for m, alpha in enumerate(levels):
        num = 0.0
        den = 0.0
        for r, rule in enumerate(RULES):
            up = 1.0
            lo = 1.0
            for i, mf in enumerate(rule):
                u, lw = membership_bounds(float(x[i]), mf, alpha, half_width)
                up *= u
                lo *= lw
            th_up = theta[(r * n_levels + m) * 2]
            th_lo = theta[(r * n_levels + m) * 2 + 1]
            num += up * th_up + lo * th_lo
            den += up + lo
        f += weights[m] / wsum * num / den
    return f


def fls_regressor(levels: Sequence[float], weights: Sequence[float], half_width: float,
                  x: Sequence[float]) -> np.ndarray:
    """Regressor of :func:`fls_output` by evaluating it on unit consequent vectors."""
    n = 16 * len(levels) * 2
    out = np.zeros(n)
    for k in range(n):
        unit = [0.0] * n
        unit[k] = 1.0
        out[k] = fls_output(levels, weights, half_width, unit, x)
    return out


def population_outputs(levels, weights, half_width, population, x) -> np.ndarray:
    """Outputs of every row of ``population`` (N, n_params) at one input, row by row."""
    return np.array([fls_output(levels, weights, half_width, row, x) for row in population])


def abm_coefficients(q: float, x: int) -> tuple[list, list]:
    """Predictor b(x, i) and corrector a(x, i), i = 0..x-1, of METHOD.md section 5."""
    b = [(x - i) ** q - (x - i - 1) ** q for i in range(x)]
    a = [0.0] * x
    a[0] = (x - 1) ** (q + 1) - (x - 1 - q) * x ** q
    for i in range(1, x):
        a[i] = (x - i + 1) ** (q + 1) - 2 * (x - i) ** (q + 1) + (x - i - 1) ** (q + 1)
    return b, a


def predict_horizon(levels, weights, half_width, theta_f, hist, centre, scale, nu, q: float,
                    h: float, n_steps: int, delay: int) -> np.ndarray:
    """ABM prediction of D^q xi_hat = f[X_f] + nu for every channel and held control.

    Parameters
    ----------
    theta_f : array_like, shape (C, n_params)
    hist : array_like, shape (C, 3 delay + 1)
        xi_hat(t - j), j = 0..3 delay; hist[c, 0] is the start value.
    centre : array_like, shape (C,)
    scale : float
        Position normalisation z = (value - centre) / scale.
    nu : array_like, shape (C, M)

    Returns
    -------
    ndarray, shape (n_steps + 1, C, M)
    """
    hist = np.asarray(hist, dtype=float)
    nu = np.asarray(nu, dtype=float)
    C, M = nu.shape
    out = np.empty((n_steps + 1, C, M))
    gp = h ** q / math.gamma(q + 1)
    gc = h ** q / math.gamma(q + 2)
    for c in range(C):
        def f_at(current: float, x: int, ys: list) -> float:
            inputs = [current]
            for k in range(1, 4):
                j = x - k * delay
                value = ys[j] if j >= 1 else hist[c, -j]
                inputs.append(value)
            z = [(v - centre[c]) / scale for v in inputs]
            return fls_output(levels, weights, half_width, theta_f[c], z)

        for r in range(M):
            y0 = hist[c, 0]
            ys = [y0]
            F = [f_at(y0, 0, ys) + nu[c, r]]
            for x in range(1, n_steps + 1):
                b, a = abm_coefficients(q, x)
                yp = y0 + gp * sum(b[i] * F[i] for i in range(x))
                fp = f_at(yp, x, ys) + nu[c, r]
                y = y0 + gc * (fp + sum(a[i] * F[i] for i in range(x)))
                ys.append(y)
                F.append(f_at(y, x, ys) + nu[c, r])
            out[:, c, r] = ys
    return out


def bbo_generation(pop, cost, objective: Callable[[int, np.ndarray], float], draws, eta: float,
                   mutation_rate: float, mutation_sigma: float, low: float, high: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """One BBO generation, row by row, with the draws of :meth:`BBO.draws`.

    Parameters
    ----------
    pop : ndarray, shape (C, N, D)
        Sorted best first per channel c.
    cost : ndarray, shape (C, N)
    objective : callable ``objective(c, row) -> float``
    draws : Draws
        ``migrate, partner, mutate`` (C, N) and ``noise`` (n_mutated, D).
    mutation_sigma : float or sequence of D floats
        The mutation step, one for all variables or one per variable.

    Returns
    -------
    The new population (sorted, stable) and costs.
    """
    pop = np.array(pop, dtype=float)
    cost = np.array(cost, dtype=float)
    C, N, D = pop.shape
    sigma = [float(s) for s in np.broadcast_to(np.asarray(mutation_sigma, dtype=float), (D,))]
    new_pop = pop.copy()
    new_cost = cost.copy()
    k_noise = 0
    for c in range(C):
        for j in range(N):
            lam = j / N
            cand = pop[c, j].copy()
            changed = False
            if draws.migrate[c, j] < lam:
                weights = [0.0 if k == j else 1.0 - k / N for k in range(N)]
                total = sum(weights)
                acc = 0.0
                partner = N - 1
                for k in range(N):
                    acc += weights[k] / total
                    if k == N - 1:
                        acc = 1.0
                    if acc >= draws.partner[c, j]:
                        partner = k
                        break
                cand = [cand[d] + eta * (pop[c, partner, d] - cand[d]) for d in range(D)]
                cand = np.array(cand)
                changed = True
            if draws.mutate[c, j] < mutation_rate:
                noise = draws.noise[k_noise]
                k_noise += 1
                cand = np.array([min(max(cand[d] + sigma[d] * noise[d], low), high)
                                 for d in range(D)])
                changed = True
            value = objective(c, cand) if changed else cost[c, j]
            if not math.isfinite(value):
                value = math.inf
            if value < cost[c, j]:
                new_pop[c, j] = cand
                new_cost[c, j] = value
        order = sorted(range(N), key=lambda k: new_cost[c, k])
        new_pop[c] = new_pop[c, order]
        new_cost[c] = new_cost[c, order]
    return new_pop, new_cost


def bbo_step(pop, xi_g, cost_of_value: Callable[[int, float], float], draw_list, eta,
             mutation_rate, mutation_sigma, low, high) -> tuple[np.ndarray, np.ndarray]:
    """The warm-started BBO of one control step, with precomputed draws per generation.

    Mirrors :func:`chaos_patrol.control.horizon.tune_population` (whose first generation
    scores the rows and their migrants together; here the rows are scored first, which gives
    the same result). ``cost_of_value(c, g)`` scores the g value of a row of channel c.
    """
    pop = np.array(pop, dtype=float)
    C, N, _ = pop.shape

    def objective(c, row):
        return cost_of_value(c, sum(float(row[k]) * float(xi_g[c, k])
                                    for k in range(len(row))))

    cost = np.array([[objective(c, pop[c, j]) for j in range(N)] for c in range(C)])
    for c in range(C):
        cost[c] = [v if math.isfinite(v) else math.inf for v in cost[c]]
    if not draw_list:
        order = np.argsort(cost, axis=1, kind='stable')
        return (np.array([pop[c, order[c]] for c in range(C)]),
                np.array([cost[c, order[c]] for c in range(C)]))
    for draws in draw_list:
        pop, cost = bbo_generation(pop, cost, objective, draws, eta, mutation_rate,
                                   mutation_sigma, low, high)
    return pop, cost
