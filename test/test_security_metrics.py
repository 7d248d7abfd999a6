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


def test_coverage_and_idleness_count_only_the_reachable_cells():
    reach = np.array([[True, True], [True, False]])         # cell (1, 1) is a wall
    grid = cov.Grid(1.0, 1.0, 0.5, x0_m=-1.0, y0_m=2.0, reachable=reach)
    assert grid.n_cells == 3
    xy = np.array([[-0.9, 2.1], [-0.9, 2.7], [-0.2, 2.1], [-0.2, 2.7]])   # all four cells
    np.testing.assert_array_equal(grid.cell_index(xy), [0, 1, 2, -1])
    assert cov.coverage(xy, grid) == 1.0
    assert cov.coverage(xy[:2], grid) == pytest.approx(2 / 3)
    # parked in cell 0, seen at 0, 1, 2 s: two gaps of 1 s there (1^2 / 2 each); the two
    # other reachable cells idle all along (2^2 / 2 each); the wall cell does not count
    mean, worst = cov.idleness(np.array([0.0, 1.0, 2.0]), np.tile(xy[0], (3, 1)), grid)
    assert (mean, worst) == pytest.approx(((1.0 + 2.0 + 2.0) / (3 * 2.0), 2.0))
    with pytest.raises(ValueError, match='reachable'):
        cov.Grid(1.0, 1.0, 0.5, reachable=np.ones((3, 2), dtype=bool))


class _Holed(bl.BoxSpace):
    """The 10 x 10 m box with a 4 x 4 m block in the middle, routed around its corners."""

    def is_free(self, xy):
        xy = np.asarray(xy, dtype=float)
        block = np.all((xy > 3.0) & (xy < 7.0), axis=-1)
        return super().is_free(xy) & ~block

    def sample(self, rng, n):
        out = np.empty((0, 2))
        while len(out) < n:
            p = super().sample(rng, 2 * n)
            out = np.vstack([out, p[self.is_free(p)]])
        return out[:n]

    def route(self, a, b):
        corners = [np.array(c) for c in ((2.9, 2.9), (7.1, 2.9), (7.1, 7.1), (2.9, 7.1))]
        options = [[a, b]] + [[a, c, b] for c in corners] + \
            [[a, corners[i], corners[(i + j) % 4], b] for i in range(4) for j in (1, 3)]
        s = np.linspace(0.0, 1.0, 200)[:, None]
        free = [np.array(p) for p in options
                if all(self.is_free(p0 + s * (p1 - p0)).all() for p0, p1 in zip(p, p[1:]))]
        return min(free, key=lambda p: np.sum(np.hypot(*np.diff(p, axis=0).T)))


@pytest.mark.parametrize('name', ['random_waypoints', 'random_walk', 'lawnmower'])
def test_obstacle_aware_baselines_stay_in_free_space_at_the_patrol_speed(name):
    space = _Holed(AREA)
    rng = np.random.default_rng(5)
    start = np.array([1.0, 1.0])
    args = (space, start, 0.2, 0.1, 900.0)
    if name == 'random_waypoints':
        t, xy = bl.space_random_waypoints(*args, rng)
    elif name == 'random_walk':
        t, xy = bl.space_random_walk(*args, rng)
    else:
        t, xy = bl.space_lawnmower(*args, lane_spacing_m=0.5)
    assert t[-1] == pytest.approx(900.0)
    np.testing.assert_allclose(xy[0], start)
    fine = np.vstack([xy[:-1] + f * np.diff(xy, axis=0) for f in np.linspace(0, 1, 5)])
    assert space.is_free(fine).all()
    step = np.hypot(*np.diff(xy, axis=0).T)
    assert step.max() <= 0.2 * 0.1 + 1e-9
    if name != 'random_walk':
        assert np.median(step) == pytest.approx(0.02)


def test_the_obstacle_aware_lawnmower_visits_every_free_cell_of_the_holed_box():
    space = _Holed(AREA)
    t, xy = bl.space_lawnmower(space, np.array([0.25, 0.25]), 0.2, 0.1, 2400.0)
    grid = cov.Grid(10.0, 10.0, 0.5)
    cells = grid.cell_index(xy)
    centres = (np.stack(np.meshgrid(np.arange(20), np.arange(20), indexing='ij'), -1)
               .reshape(-1, 2) + 0.5) * 0.5
    free = space.is_free(centres)
    assert set(np.flatnonzero(free)) <= set(cells.tolist())
