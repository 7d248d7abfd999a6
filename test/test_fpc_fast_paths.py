"""The step-time restructurings against the code they replaced (kept here as the oracle).

Each function below is the previous implementation, verbatim apart from its name; the
tests check that the faster code gives the same numbers (1e-12) on random inputs and over
a few hundred closed-loop controller steps with the oracles patched in.
"""

import math

import numpy as np
import pytest

from chaos_patrol.control import fpc
from chaos_patrol.control.base import Limits, limit_command
from chaos_patrol.control.bbo import BBO, _gather_rows, _row_index, sort_population
from chaos_patrol.control.estimator import regressor_from_memberships
from chaos_patrol.control.fpc import FPCConfig, FuzzyPredictiveController
from chaos_patrol.control.fuzzy import IntervalType2FLS, IntervalType3FLS
from chaos_patrol.control.horizon import _finite, tune_population

DT = 0.02


# ------------------------------------------------------------------ the previous code
def old_candidates(bbo, pop, draws):
    """BBO.candidates before the step-time work."""
    migrate = draws.migrate < bbo.immigration
    partner = (bbo.cdf < draws.partner[..., None]).sum(axis=-1)
    np.minimum(partner, bbo.n - 1, out=partner)
    source = _gather_rows(pop, partner)
    source -= pop
    source *= (bbo.eta * migrate)[..., None]
    cand = source
    cand += pop
    mutate = draws.mutate < bbo.mutation_rate
    if draws.noise.shape[0]:
        moved = cand[mutate] + bbo.mutation_sigma * draws.noise
        cand[mutate] = np.minimum(np.maximum(moved, bbo.low), bbo.high)
    return cand, migrate | mutate


def old_select(pop, cost, cand, cand_cost):
    """BBO.select before the step-time work."""
    better = cand_cost < cost
    pop = np.where(better[..., None], cand, pop)
    cost = np.where(better, cand_cost, cost)
    return sort_population(pop, cost)


def old_tune_population(bbo, population, xi_g, cost, generations):
    """horizon.tune_population before the step-time work."""
    xi = xi_g[:, :, None]
    values = (population @ xi)[..., 0]
    if generations == 0:
        return sort_population(population, _finite(cost(values)))
    C, N = values.shape
    channel = _row_index(C)
    quantum = -(-N // 8)
    pop, pcost = population, None
    for _ in range(generations):
        cand, changed = old_candidates(bbo, pop, bbo.draws(pop.shape))
        unchanged = ~changed
        k = min(N, -(-int(N - unchanged.sum(axis=1).min()) // quantum) * quantum)
        rows = np.argsort(unchanged, axis=1, kind='stable')[:, :k]
        cand_values = (cand @ xi)[channel, rows, 0]
        if pcost is None:
            c = _finite(cost(np.concatenate([values, cand_values], axis=1)))
            pcost, scored = c[:, :N], c[:, N:]
        else:
            scored = _finite(cost(cand_values)) if k else cand_values
        cand_cost = pcost.copy()
        cand_cost[channel, rows] = scored
        np.copyto(cand_cost, pcost, where=unchanged)
        pop, pcost = old_select(pop, pcost, cand, cand_cost)
    return pop, pcost


def old_lead_reference_centred(path, past_rows, n_rows, offset_m, heading,
                               min_chord_m=1e-4, last_row=None):
    """fpc.lead_reference_centred before the step-time work."""
    m = past_rows
    last = len(path) - 1 if last_row is None else min(int(last_row), len(path) - 1)
    k = m + np.arange(n_rows)
    if m:
        half = np.clip(np.minimum(m, last - k), 0, None)
        back, ahead = k - half, k + half
    else:
        back, ahead = k, np.minimum(k + 1, last)
    chord = path[ahead] - path[back]
    length = np.hypot(chord[:, 0], chord[:, 1])
    good = length > min_chord_m
    direction = np.empty_like(chord)
    direction[good] = chord[good] / length[good, None]
    if not good.all():
        prev = np.array([math.cos(heading), math.sin(heading)]) if heading is not None \
            else np.array([1.0, 0.0])
        for j in range(n_rows):
            if good[j]:
                prev = direction[j]
            else:
                direction[j] = prev
    return path[k] + offset_m * direction


def old_shift_preview(preview, shift_rows, n_rows):
    """fpc.shift_preview before the step-time work."""
    if shift_rows == 0.0:
        return preview[:n_rows]
    pos = np.minimum(np.arange(n_rows) + shift_rows, len(preview) - 1)
    lo = np.floor(pos).astype(int)
    hi = np.minimum(lo + 1, len(preview) - 1)
    a = (pos - lo)[:, None]
    return preview[lo] * (1.0 - a) + preview[hi] * a


def old_regressor(fls, x):
    """LevelFLS.regressor before the step-time work (one 7-D broadcast product)."""
    m = fls.memberships(x)
    lead = m.shape[:-4]
    m0, m1, m2, m3 = (m[..., i, :, :, :] for i in range(4))
    fire = (m0[..., :, None, None, None, :, :] * m1[..., None, :, None, None, :, :]
            * m2[..., None, None, :, None, :, :] * m3[..., None, None, None, :, :, :])
    fire = fire.reshape(lead + (16, fls.n_levels, 2))
    total = fire.sum(axis=(-3, -1))
    scale = fls.weights / total
    return (fire * scale[..., None, :, None]).reshape(lead + (fls.n_params,))


def old_regressor_from_memberships(fls, memb):
    """estimator.regressor_from_memberships before the step-time work."""
    C, _, _, K = memb.shape
    m0, m1, m2, m3 = memb[:, 0], memb[:, 1], memb[:, 2], memb[:, 3]
    fire = (m0[:, :, None, None, None, :] * m1[:, None, :, None, None, :]
            * m2[:, None, None, :, None, :] * m3[:, None, None, None, :, :])
    fire = fire.reshape(C, 16, fls.n_levels, 2)
    scale = fls.weights / fire.sum(axis=(1, 3))
    return (fire * scale[:, None, :, None]).reshape(C, fls.n_params)


# ------------------------------------------------------------------ the tests
@pytest.mark.parametrize('fls', [IntervalType3FLS(), IntervalType2FLS(0.7),
                                 IntervalType3FLS(((0.1, 0.3), (0.4, 0.6), (0.7, 1.0)), 3.0)])
def test_the_regressors_equal_the_previous_implementation(fls):
    rng = np.random.default_rng(fls.n_params)
    for shape in ((4,), (2, 4), (625, 4), (3, 5, 4)):
        x = rng.uniform(-1.5, 1.5, shape)
        np.testing.assert_allclose(fls.regressor(x), old_regressor(fls, x),
                                   rtol=1e-12, atol=1e-15)
    memb = fls.memberships(rng.uniform(-1.5, 1.5, (2, 4))).reshape(2, 4, 2, -1)
    np.testing.assert_allclose(regressor_from_memberships(fls, memb),
                               old_regressor_from_memberships(fls, memb),
                               rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize('C,N,P,generations,mutation_rate', [
    (2, 20, 128, 2, 0.2), (2, 10, 32, 3, 0.0), (1, 7, 5, 4, 1.0), (3, 16, 8, 1, 0.5),
    (2, 4, 6, 0, 0.2)])
def test_tune_population_equals_the_previous_implementation(C, N, P, generations,
                                                            mutation_rate):
    rng = np.random.default_rng(C * 100 + N)
    for trial in range(20):
        pop, _ = sort_population(rng.uniform(-1, 1, (C, N, P)), rng.random((C, N)))
        xi_g = rng.dirichlet(np.ones(P), size=C)
        target = rng.uniform(-0.5, 0.5, C)

        def cost(g):
            c = (np.clip(g, -0.3, 0.3) - target[:, None]) ** 2      # ties where clipped
            if trial % 5 == 4:
                c[:, ::3] = np.nan                                  # non-finite costs
            return c

        bbo_new = BBO(N, -1.0, 1.0, 0.5, mutation_rate, 0.3, seed=trial)
        bbo_old = BBO(N, -1.0, 1.0, 0.5, mutation_rate, 0.3, seed=trial)
        new_pop, new_cost = tune_population(bbo_new, pop, xi_g, cost, generations)
        old_pop, old_cost = old_tune_population(bbo_old, pop, xi_g, cost, generations)
        np.testing.assert_allclose(new_pop, old_pop, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(new_cost, old_cost, rtol=1e-12, atol=1e-15)
        assert bbo_new.rng.random() == bbo_old.rng.random()        # the same draws


def test_lead_reference_centred_equals_the_previous_implementation():
    rng = np.random.default_rng(8)
    for trial in range(200):
        m = int(rng.integers(0, 6))
        n = int(rng.integers(1, 12))
        path = np.cumsum(rng.normal(0.0, 0.01, (m + n + int(rng.integers(0, 8)), 2)), axis=0)
        if trial % 3 == 0:                        # the path stands still in places
            path[rng.random(len(path)) < 0.4] = path[0]
        last = None if trial % 2 else int(rng.integers(0, len(path) + 3))
        heading = None if trial % 7 == 0 else float(rng.uniform(-3, 3))
        args = (path, m, n, 0.2, heading)
        np.testing.assert_allclose(fpc.lead_reference_centred(*args, last_row=last),
                                   old_lead_reference_centred(*args, last_row=last),
                                   rtol=1e-12, atol=1e-15)


def test_shift_preview_equals_the_previous_implementation():
    rng = np.random.default_rng(6)
    for trial in range(100):
        preview = rng.normal(size=(int(rng.integers(1, 40)), 2))
        shift = [0.0, 2.5, 2.5000000000000004, float(rng.uniform(0, 50))][trial % 4]
        n = int(rng.integers(1, 40))
        for _ in range(2):                     # the second call reads the cached weights
            got = fpc.shift_preview(preview, shift, n)
            np.testing.assert_allclose(got, old_shift_preview(preview, shift, n),
                                       rtol=1e-12, atol=1e-15)
        if shift:                              # a new array, not the cached weights
            got *= 2.0
            np.testing.assert_allclose(fpc.shift_preview(preview, shift, n),
                                       old_shift_preview(preview, shift, n), rtol=1e-12)


@pytest.mark.parametrize('fuzzy_type', ['t3', 't2'])
def test_the_controller_steps_as_with_the_previous_implementation(monkeypatch, fuzzy_type):
    """A few hundred closed-loop steps with missing poses: the commands and populations of
    the controller equal those of a twin running the previous code."""
    cfg = FPCConfig(population=12, generations=2, horizon_steps=8)
    new = FuzzyPredictiveController(cfg, Limits(), fuzzy_type)
    old = FuzzyPredictiveController(cfg, Limits(), fuzzy_type)

    def path(t):
        return np.stack([5.0 + 3.0 * np.sin(0.031 * t + 0.4), 5.0 + 3.0 * np.sin(0.023 * t)],
                        axis=-1)

    rng = np.random.default_rng(4)
    pose = np.array([8.2, 5.0, math.pi / 2])
    prev = np.zeros(2)
    offsets = DT * np.arange(31)
    for n in range(300):
        preview = path(n * DT + offsets)
        meas = pose + rng.normal(0.0, [0.005, 0.005, 0.002])
        if n % 61 == 30:
            meas[:] = np.nan
        cmd = new.step(meas, preview, DT)
        with monkeypatch.context() as patch:
            # (the controller's cost may skip the padding columns: the oracle scores all)
            patch.setattr(fpc, 'tune_population',
                          lambda *args, partial_cost=False: old_tune_population(*args))
            patch.setattr(fpc, 'lead_reference_centred', old_lead_reference_centred)
            patch.setattr(fpc, 'shift_preview', old_shift_preview)
            expected = old.step(meas, preview, DT)
        np.testing.assert_allclose(cmd, expected, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(new.population, old.population, rtol=1e-12, atol=1e-14)
        cmd = limit_command(cmd, prev, new.limits, DT)
        prev = cmd
        pose = pose + DT * np.array([cmd[0] * math.cos(pose[2]), cmd[0] * math.sin(pose[2]),
                                     cmd[1]])
    assert np.hypot(*(pose[:2] - path(300 * DT))) < 0.5          # it did track


@pytest.mark.parametrize('t2_alpha', [0.5, 0.9, 0.7])
def test_the_type3_g_regressor_equals_its_two_regressors(t2_alpha):
    """The type-2 part of the type-3 g regressor is sliced from the type-3 firing when its
    level is one of the type-3 levels (0.5, 0.9 here; 0.7 is not): the same numbers as
    the two regressors evaluated apart, as the controller did before."""
    ctrl = FuzzyPredictiveController(FPCConfig(t2_alpha=t2_alpha), Limits(), 't3')
    assert (ctrl._t2_level is None) == (t2_alpha == 0.7)
    z = np.random.default_rng(2).uniform(-1.5, 1.5, (2, 4))
    old = np.concatenate([old_regressor(ctrl.g_type2, z), old_regressor(ctrl.fls, z)],
                         axis=-1)
    np.testing.assert_allclose(ctrl.g_regressor(z), old, rtol=1e-12, atol=1e-15)
