"""The compiled horizon prediction (numba, optional) against the numpy path it replaces.

The numpy implementation of :class:`HorizonPredictor` stays the oracle: the kernel must give
the same predictions (to rounding: it sums the ABM terms in another order) on random
inputs, for every group of varying inputs, with clipping on and off, and the controller
built on it must command what the numpy-path controller commands.
"""

import math
import sys
import types

import numpy as np
import pytest

import chaos_patrol.control
from chaos_patrol.control import horizon
from chaos_patrol.control.base import Limits, limit_command
from chaos_patrol.control.bbo import BBO
from chaos_patrol.control.estimator import regressor_from_memberships
from chaos_patrol.control.fpc import FPCConfig, FuzzyPredictiveController
from chaos_patrol.control.fuzzy import IntervalType2FLS, IntervalType3FLS
from chaos_patrol.control.horizon import HorizonPredictor, tune_population

pytest.importorskip('numba', reason='the kernel is optional: numba is not installed')

DT = 0.02


def twins(fls, q, n, delay, h, centre, scale):
    """A kernel predictor and a numpy predictor with the same settings."""
    pair = []
    for compiled in (True, False):
        model = HorizonPredictor(fls, q, n, delay, compiled=compiled)
        model.set_step(h)
        model.set_inputs(centre, scale)
        pair.append(model)
    assert [m.backend for m in pair] == ['numba', 'numpy']
    return pair


def record_clipping(model, seen):
    """Wrap the model's kernel to note the clipping flag of each call."""
    kernels = model._kernel

    def recording(*args):
        seen.add(args[7])
        return kernels.predict_rows(*args)

    model._kernel = types.SimpleNamespace(predict_rows=recording,
                                          contract_history=kernels.contract_history)


@pytest.mark.parametrize('kind,n,delay,half_width', [
    ('t3', 10, 5, 2.0),      # the default: 1 and 2 varying inputs
    ('t3', 10, 2, 2.0),      # 1, 2, 3 and 4 varying inputs
    ('t3', 7, 1, 1.5),       # every input varies soon; MFs narrower than a partition
    ('t2', 9, 3, 2.0),
    ('t2', 1, 4, 2.0),       # a one-step horizon
])
def test_the_kernel_predicts_what_the_numpy_path_predicts(kind, n, delay, half_width):
    rng = np.random.default_rng(7 + n + delay)
    fls = (IntervalType3FLS(((0.2, 0.5), (0.5, 0.9)), half_width) if kind == 't3'
           else IntervalType2FLS(0.4, half_width))
    fast, oracle = twins(fls, 0.85, n, delay, 0.05, np.array([0.4, -1.0]), 1.5)
    assert fast.n_vary.max() == min(4, 1 + (n - 1) // delay)
    seen = set()
    record_clipping(fast, seen)
    worst = 0.0
    for trial in range(12):
        theta = rng.uniform(-1.0, 1.0, (2, fls.n_params))
        spread = 1.6 if trial % 3 else 0.2         # far out (clipped) or near the centre
        hist = np.array([0.4, -1.0])[:, None] + spread * rng.uniform(-1.5, 1.5,
                                                                     (2, 3 * delay + 1))
        memb = oracle.memberships(hist)
        for model in (fast, oracle):
            model.prepare(theta, memb)
        xi_f = regressor_from_memberships(fls, memb[:, np.arange(4) * delay])
        f0 = np.einsum('cp,cp->c', theta, xi_f)
        M = (1, 3, 17, 40)[trial % 4]
        nu = rng.uniform(-1.0, 1.0, (2, M)) * (0.05 if trial % 3 == 0 else 1.0)
        for f_bound in (math.inf, 0.05):
            got = fast.predict(hist[:, 0], f0, nu, f_bound)
            want = oracle.predict(hist[:, 0], f0, nu, f_bound)
            assert got.shape == want.shape == (n + 1, 2, M)
            np.testing.assert_array_equal(got[0], want[0])
            worst = max(worst, float(np.max(np.abs(got - want) / (1.0 + np.abs(want)))))
    assert worst < 1e-12
    if half_width >= 2.0:
        assert seen == {True, False}     # both the clipped and the unclipped loop ran
    else:
        assert seen == {True}            # MFs narrower than 2 always clip


@pytest.mark.parametrize('kind', ['t3', 't2'])
def test_the_kernel_cost_is_the_numpy_cost_and_skips_only_the_unused_rows(kind):
    """tracking_cost: the kernel's costs against the numpy path's (the same expression on
    the numpy prediction), and with ``used`` the rows it keeps are the full batch's to the
    bit while the rest cost 0 (the prediction's rows beyond it hold y0)."""
    rng = np.random.default_rng(19)
    fls = IntervalType3FLS() if kind == 't3' else IntervalType2FLS()
    fast, oracle = twins(fls, 0.95, 10, 5, DT, np.array([0.2, -0.3]), 1.2)
    worst = 0.0
    for trial in range(8):
        theta = rng.uniform(-1.0, 1.0, (2, fls.n_params))
        hist = np.array([0.2, -0.3])[:, None] + rng.uniform(-1.5, 1.5, (2, 16))
        memb = oracle.memberships(hist)
        for model in (fast, oracle):
            model.prepare(theta, memb)
        M = (1, 5, 23, 40)[trial % 4]
        demand = rng.uniform(-1.5, 1.5, (2, M))
        nu = np.clip(demand, -1.0, 1.0)
        target = rng.uniform(-1.0, 1.0, (10, 2))
        f0 = rng.uniform(-0.5, 0.5, 2)
        for f_bound in (math.inf, 0.05):
            args = (hist[:, 0], f0, nu, target, f_bound, demand, 1e-3)
            got = fast.tracking_cost(*args)
            want = oracle.tracking_cost(*args)
            Y = oracle.predict(hist[:, 0], f0, nu, f_bound)
            by_hand = ((Y[1:] - target[:, :, None]) ** 2).sum(axis=0) + 1e-3 * (demand - nu) ** 2
            np.testing.assert_allclose(want, by_hand, rtol=1e-13)
            worst = max(worst, float(np.max(np.abs(got - want) / (1.0 + np.abs(want)))))
            used = np.array([M, rng.integers(0, M + 1)])
            part = fast.tracking_cost(*args, used)
            for c in range(2):
                np.testing.assert_array_equal(part[c, :used[c]], got[c, :used[c]])
                np.testing.assert_array_equal(part[c, used[c]:], 0.0)
            Yp = fast.predict(hist[:, 0], f0, nu, f_bound, used)
            Yf = fast.predict(hist[:, 0], f0, nu, f_bound)
            np.testing.assert_array_equal(Yp[:, 1, :used[1]], Yf[:, 1, :used[1]])
            np.testing.assert_array_equal(Yp[:, 1, used[1]:], hist[1, 0])
            np.testing.assert_array_equal(Yp[:, 0], Yf[:, 0])
    assert worst < 1e-12


def test_a_partial_cost_is_never_read_beyond_the_used_columns():
    """tune_population(partial_cost=True): a cost that is cheapest in the padding columns
    it was told are unused gives the tuning of the full cost, exactly."""
    rng = np.random.default_rng(23)
    C, N, P = 2, 20, 64
    population = rng.uniform(-0.5, 0.5, (C, N, P))
    xi_g = rng.dirichlet(np.ones(P), size=C)
    target = rng.uniform(-0.2, 0.2, (C, 1))
    calls = []

    def cost(g, used=None):
        out = (g - target) ** 2
        if used is not None:
            calls.append(used.copy())
            for c in range(C):
                out[c, used[c]:] = -1.0                 # would win if it were read
        return out

    def run(partial):
        bbo = BBO(N, -1.0, 1.0, 0.5, 0.2, 0.3, np.random.default_rng(5))
        return tune_population(bbo, population, xi_g, cost, 3, partial_cost=partial)

    want = run(False)
    got = run(True)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])
    assert len(calls) == 3 and np.all(calls[0] > N)
    assert any(np.any(used < max(used)) for used in calls)     # some padding was skipped


def test_a_non_finite_control_spoils_only_its_own_channel_and_row():
    """The numpy path's block-diagonal products also spread a NaN of one channel's control
    to the other channel's prediction of that row (0 times NaN); the kernel keeps the
    channels apart. Elsewhere the two agree."""
    fls = IntervalType3FLS()
    fast, oracle = twins(fls, 0.9, 10, 3, DT, np.zeros(2), 2.0)
    rng = np.random.default_rng(3)
    hist = 0.3 * rng.normal(size=(2, 10))
    theta = rng.uniform(-1, 1, (2, fls.n_params))
    for model in (fast, oracle):
        model.prepare(theta, model.memberships(hist))
    nu = rng.uniform(-1, 1, (2, 6))
    nu[0, 1], nu[1, 4] = np.nan, np.inf
    got = fast.predict(hist[:, 0], np.array([0.1, 0.2]), nu, 1.0)
    with np.errstate(invalid='ignore'):
        want = oracle.predict(hist[:, 0], np.array([0.1, 0.2]), nu, 1.0)
    bad = ~np.isfinite(nu)
    assert np.all(np.isfinite(got[0]))
    np.testing.assert_array_equal(~np.isfinite(got[1:]), np.broadcast_to(bad, got[1:].shape))
    both = np.isfinite(want)
    assert np.all(both <= np.isfinite(got))
    np.testing.assert_allclose(got[both], want[both], rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize('fuzzy_type', ['t3', 't2'])
def test_the_controller_commands_what_the_numpy_path_commands(monkeypatch, fuzzy_type):
    """300 closed-loop steps, the plant driven by the kernel controller: the numpy-path twin
    sees the same inputs and runs numpy only (prediction and tuning). The predictions and
    the g values differ by rounding only (~1e-16), and the BBO
    keeps a candidate only if strictly better, so a near tie could pick another row: the
    commands are compared to 1e-9 (far below what a robot resolves, far above rounding)."""
    cfg = FPCConfig(population=20, generations=2, horizon_steps=10)
    fast = FuzzyPredictiveController(cfg, Limits(), fuzzy_type)
    with monkeypatch.context() as patch:
        patch.setattr(horizon, '_KERNEL', (None, 'numpy path asked for'))
        oracle = FuzzyPredictiveController(cfg, Limits(), fuzzy_type)
    assert (fast.horizon.backend, oracle.horizon.backend) == ('numba', 'numpy')

    def path(t):
        return np.stack([5.0 + 3.0 * np.sin(0.031 * t + 0.4), 5.0 + 3.0 * np.sin(0.023 * t)],
                        axis=-1)

    rng = np.random.default_rng(11)
    pose = np.array([8.2, 5.0, math.pi / 2])
    prev = np.zeros(2)
    offsets = DT * np.arange(31)
    worst = 0.0
    for n in range(300):
        preview = path(n * DT + offsets)
        meas = pose + rng.normal(0.0, [0.005, 0.005, 0.002])
        cmd = fast.step(meas, preview, DT)
        with monkeypatch.context() as patch:          # the twin's tuning on numpy too
            patch.setattr(horizon, '_KERNEL', (None, 'numpy path asked for'))
            want = oracle.step(meas, preview, DT)
        worst = max(worst, float(np.max(np.abs(cmd - want))))
        cmd = limit_command(cmd, prev, fast.limits, DT)
        prev = cmd
        pose = pose + DT * np.array([cmd[0] * math.cos(pose[2]), cmd[0] * math.sin(pose[2]),
                                     cmd[1]])
    assert worst < 1e-9
    assert np.hypot(*(pose[:2] - path(300 * DT))) < 0.5          # it did track


@pytest.mark.parametrize('C,N,P,generations,mutation_rate,primary', [
    (2, 20, 64, 2, 0.2, None),       # the controller's t2 shape
    (2, 20, 192, 3, 0.2, 64),        # t3: the type-2 block and offsets from two generators
    (1, 7, 5, 4, 0.9, None),         # N not a multiple of 8, most rows mutated
    (3, 12, 9, 2, 0.0, None),        # migration only
])
def test_the_compiled_tuning_equals_the_numpy_tuning(monkeypatch, C, N, P, generations,
                                                     mutation_rate, primary):
    """tune_population with the compiled candidates and selection against its numpy path,
    on a cost with ties and non-finite values."""
    rng = np.random.default_rng(N + P)
    population = rng.uniform(-0.5, 0.5, (C, N, P))
    xi_g = rng.dirichlet(np.ones(P), size=C)
    target = rng.uniform(-0.2, 0.2, (C, 1))

    def cost(g):
        out = np.round((g - target) ** 2, 3)          # ties: the stable order decides
        out[g > 0.45] = np.nan                        # non-finite: +inf
        return out

    def run():
        bbo = BBO(N, -1.0, 1.0, 0.5, mutation_rate, 0.3, np.random.default_rng(5),
                  primary_dims=primary, extra_seed=np.random.default_rng(6))
        return tune_population(bbo, population, xi_g, cost, generations)

    got = run()
    with monkeypatch.context() as patch:
        patch.setattr(horizon, '_KERNEL', (None, 'numpy path asked for'))
        want = run()
    np.testing.assert_allclose(got[0], want[0], rtol=1e-13, atol=1e-15)
    np.testing.assert_array_equal(got[1], want[1])


def test_without_numba_the_numpy_path_runs(monkeypatch):
    monkeypatch.setattr(horizon, '_KERNEL', None)
    monkeypatch.setitem(sys.modules, 'numba', None)              # import numba fails
    monkeypatch.delitem(sys.modules, 'chaos_patrol.control.horizon_kernel', raising=False)
    monkeypatch.delattr(chaos_patrol.control, 'horizon_kernel', raising=False)
    fls = IntervalType2FLS()
    model = HorizonPredictor(fls, 0.9, 5, 2)
    assert model.backend == 'numpy'
    assert 'numba' in model.backend_reason
    with pytest.raises(RuntimeError, match='compiled'):
        HorizonPredictor(fls, 0.9, 5, 2, compiled=True)
    ctrl = FuzzyPredictiveController(FPCConfig(population=6, horizon_steps=5), Limits(), 't2')
    assert ctrl.horizon.backend == 'numpy'
    assert np.all(np.isfinite(ctrl.step(np.array([5.0, 5.0, 0.0]),
                                        np.full((31, 2), 5.2), DT)))


def test_the_compiled_rule_firing_is_the_numpy_products_to_the_bit(monkeypatch):
    """fuzzy.rule_firing with the kernel against its numpy products, for the shapes the
    controller and the estimator use (and a batch of several leading axes)."""
    from chaos_patrol.control import fuzzy
    rng = np.random.default_rng(29)
    assert fuzzy._kernels() is not None
    for shape in [(2, 4, 2, 8), (2, 4, 2, 2), (3, 5, 4, 2, 6), (4, 2, 1)]:
        memb = rng.uniform(0.0, 1.0, shape)
        got = fuzzy.rule_firing(memb)
        with monkeypatch.context() as patch:
            patch.setattr(horizon, '_KERNEL', (None, 'numpy path asked for'))
            want = fuzzy.rule_firing(memb)
        assert got.shape == want.shape == shape[:-3] + (16, shape[-1])
        np.testing.assert_array_equal(got, want)
