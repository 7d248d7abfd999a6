"""Coverage, idleness, entropy, observers and baselines on tracks with known answers."""

import math

import numpy as np
import pytest

from chaos_patrol.evaluation import baselines as bl
from chaos_patrol.evaluation import coverage as cov
from chaos_patrol.evaluation import observers as obs

AREA = bl.Area(width_m=10.0, height_m=10.0, margin_m=0.25, speed_mps=0.2, dt_s=0.1)
GRID = cov.Grid(10.0, 10.0, 0.5)
# One lawnmower sweep: 20 lanes of 9.5 m and 19 steps of 0.5 m between them.
SWEEP_S = (20 * 9.5 + 19 * 0.5) / 0.2


def test_lawnmower_covers_every_cell_in_one_sweep_and_a_lane_per_lane():
    t, xy = bl.lawnmower(AREA, SWEEP_S, lane_spacing_m=0.5)
    assert cov.coverage(xy, GRID) == 1.0
    # after k complete lanes (and the step to the next one) exactly k rows of 20 cells
    lane_s = 9.5 / 0.2
    step_s = 0.5 / 0.2
    times = np.array([k * (lane_s + step_s) - step_s - 0.05 for k in (1, 5, 10)])
    _, frac = cov.coverage_curve(t, xy, GRID, times)
    np.testing.assert_allclose(frac, [20 / 400, 100 / 400, 200 / 400])
    # 1 m lanes reach every other cell row (10 x 20 cells), plus the one cell of the skipped
    # row that each of the 9 turns from lane to lane crosses
    _, sparse = bl.lawnmower(AREA, SWEEP_S, lane_spacing_m=1.0)
    assert cov.coverage(sparse, GRID) == pytest.approx((200 + 9) / 400)


def test_coverage_curve_is_monotone_and_ends_at_the_coverage():
    rng = np.random.default_rng(3)
    t, xy = bl.random_waypoints(AREA, 600.0, rng)
    times, frac = cov.coverage_curve(t, xy, GRID)
    assert np.all(np.diff(frac) >= 0)
    assert frac[-1] == pytest.approx(cov.coverage(xy, GRID))


def test_idleness_on_a_four_cell_grid_by_hand():
    grid = cov.Grid(1.0, 1.0, 0.5)          # cells (0,0) (0,1) (1,0) (1,1)
    t = np.array([0.0, 1.0, 2.0, 3.0])
    xy = np.array([[0.1, 0.1], [0.2, 0.2], [0.7, 0.2], [0.8, 0.3]])   # A, A, B, B
    assert cov.coverage(xy, grid) == 0.5
    mean, worst = cov.idleness(t, xy, grid)
    # A: gaps 0, 1 then 2 to the end -> integral (0 + 1 + 4) / 2 = 2.5
    # B: gap 2 from the start, 1, then 0 -> (4 + 1 + 0) / 2 = 2.5
    # two unvisited cells idle the whole 3 s -> 9 / 2 each
    assert mean == pytest.approx((2.5 + 2.5 + 4.5 + 4.5) / (4 * 3.0))
    assert worst == pytest.approx(3.0)


def test_idleness_agrees_with_a_brute_force_count():
    grid = cov.Grid(2.0, 1.0, 0.5)
    rng = np.random.default_rng(7)
    t = np.arange(0.0, 50.0, 0.5)
    xy = rng.uniform([0, 0], [2, 1], size=(len(t), 2))
    mean, worst = cov.idleness(t, xy, grid)
    # brute force: step through fine time, idleness of each cell since its last sample visit
    fine = np.linspace(0.0, t[-1], 200001)
    cells = grid.cell_index(xy)
    total, peak = 0.0, 0.0
    for c in range(grid.n_cells):
        visits = t[cells == c]
        last = np.concatenate([[0.0], visits])[np.searchsorted(visits, fine, side='right')]
        idle = fine - last
        total += np.trapezoid(idle, fine)
        peak = max(peak, idle.max())
    assert mean == pytest.approx(total / (grid.n_cells * t[-1]), rel=1e-3)
    assert worst == pytest.approx(peak, abs=1e-3)


def test_occupancy_entropy_by_hand():
    grid = cov.Grid(1.0, 1.0, 0.5)
    xy = np.array([[0.1, 0.1], [0.2, 0.1], [0.7, 0.1], [0.1, 0.7]])   # p = 1/2, 1/4, 1/4, 0
    h = 1.5 * math.log(2.0)
    assert cov.occupancy_entropy(xy, grid, normalised=False) == pytest.approx(h)
    assert cov.occupancy_entropy(xy, grid) == pytest.approx(h / math.log(4.0))
    assert cov.occupancy_entropy(xy[:1], grid) == 0.0


def test_positions_outside_the_area_are_not_cells():
    grid = cov.Grid(1.0, 1.0, 0.5)
    assert list(grid.cell_index(np.array([[-0.1, 0.2], [0.2, 1.0], [0.99, 0.99]]))) == [-1, -1, 3]


def _track(xy, period=0.5):
    t = np.arange(len(xy)) * period
    return t, xy


def test_constant_velocity_observer_predicts_a_constant_velocity_track_perfectly():
    k = np.arange(2000)
    xy = np.column_stack([0.5 + 0.004 * k, 2.0 + 0.003 * k])        # 1 cm/s, 0.5 s samples
    for h in (5.0, 20.0, 40.0):
        r = obs.evaluate_observer(obs.ConstantVelocity(), xy, xy, 0.5, h)
        assert r.skill == pytest.approx(1.0, abs=1e-12)
        assert r.mse < 1e-20
        assert r.params['gain'] == 1.0 and r.params['shrink'] == 1.0
        # staying put misses by the distance travelled in h
        stay = obs.evaluate_observer(obs.StayPut(), xy, xy, 0.5, h)
        assert stay.mse == pytest.approx((0.01 * h) ** 2, rel=0.05)


def test_no_observer_predicts_independent_noise():
    rng = np.random.default_rng(11)
    xy = rng.uniform(0.0, 10.0, size=(3000, 2))
    for o in obs.default_observers([rng.uniform(0.0, 10.0, size=(3000, 2))]):
        r = obs.evaluate_observer(o, xy, xy, 0.5, 20.0)
        assert r.skill < 0.05, (o.name, r.skill)


def test_analog_forecaster_predicts_a_periodic_track():
    k = np.arange(4000) * 0.5
    phase = 2 * np.pi * k / 97.0
    xy = np.column_stack([5 + 3 * np.cos(phase), 5 + 2 * np.sin(phase)])
    noisy = xy + np.random.default_rng(2).normal(0.0, 0.05, xy.shape)
    r = obs.evaluate_observer(obs.AnalogForecaster(), xy, noisy, 0.5, 30.0)
    assert r.skill > 0.95
    # constant velocity cannot follow the turn at 30 s (a quarter period)
    cv = obs.evaluate_observer(obs.ConstantVelocity(), xy, noisy, 0.5, 30.0)
    assert cv.skill < r.skill - 0.1


def test_observe_subsamples_and_adds_noise_of_the_given_size():
    t = np.arange(0.0, 1000.0, 0.02)
    xy = np.column_stack([t * 0.01, np.zeros_like(t)])
    t_obs, truth, observed = obs.observe(t, xy, 0.5, 0.1, np.random.default_rng(0))
    assert t_obs[1] - t_obs[0] == pytest.approx(0.5)
    np.testing.assert_allclose(truth[:, 0], t_obs * 0.01, atol=1e-12)
    assert np.std(observed - truth) == pytest.approx(0.1, rel=0.05)


@pytest.mark.parametrize('name', bl.BASELINES)
def test_baselines_stay_in_the_box_at_the_patrol_speed(name):
    rng = np.random.default_rng(5)
    if name == 'lawnmower':
        t, xy = bl.lawnmower(AREA, 900.0)
    elif name == 'random_waypoints':
        t, xy = bl.random_waypoints(AREA, 900.0, rng)
    elif name == 'correlated_random_walk':
        t, xy = bl.correlated_random_walk(AREA, 900.0, rng)
    else:
        t, xy = bl.lorenz_path(AREA, 900.0, rng)
    assert len(t) == len(xy) == 9001
    assert np.all(xy >= 0.25 - 1e-9) and np.all(xy <= 9.75 + 1e-9)
    speed = np.hypot(*np.diff(xy, axis=0).T) / 0.1
    assert np.all(speed <= 0.2 + 1e-9)
    assert np.median(speed) == pytest.approx(0.2, rel=1e-6)


def test_fold_mirrors_at_both_walls():
    lo, hi = np.array([0.0]), np.array([1.0])
    free = np.array([[0.25], [1.25], [2.25], [-0.25]])
    np.testing.assert_allclose(bl._fold(free, lo, hi)[:, 0], [0.25, 0.75, 0.25, 0.25])
