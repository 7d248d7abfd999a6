"""Physical bounds on what one robot can protect, against brute force and closed forms."""

import itertools

import numpy as np
import pytest
from scipy.sparse.csgraph import floyd_warshall

from chaos_patrol.evaluation import baselines as bl
from chaos_patrol.evaluation import intruders as itr
from chaos_patrol.evaluation import reach
from chaos_patrol.evaluation.patrol_space import MapSpace
from chaos_patrol.maps import OccupancyMap

RES = 0.05


def _u_map():
    """A 4 x 3 m box with a wall from the left edge to x = 3 m at y = 1.5 m: a U corridor."""
    occ = np.zeros((62, 82), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[29:33, :62] = True                      # y in [1.35, 1.55), x < 3.0
    return OccupancyMap(occ, RES, (-RES, -RES, 0.0), name='u')


@pytest.fixture(scope='module')
def u_space():
    return MapSpace(_u_map(), 0.2, (0.5, 0.5), 0.1)


TARGETS = np.array([[0.5, 0.5], [0.5, 2.5], [3.5, 1.5]])


def test_reach_distances_agree_with_all_pairs_shortest_paths(u_space):
    pg, nodes = u_space.planner, u_space.nodes
    got = reach.reach_distances(pg, nodes, TARGETS, 0.6)
    every = floyd_warshall(reach.length_graph(pg)[nodes][:, nodes], directed=False)
    slack = reach.snap_slack(pg)
    xy = pg.node_xy[nodes]
    for k, t in enumerate(TARGETS):
        disc = np.hypot(*(xy - t).T) <= 0.6 + slack
        want = np.maximum(every[:, disc].min(axis=1) / reach.OCTILE_STRETCH - slack, 0.0)
        np.testing.assert_allclose(got[k], want, atol=1e-9)


def test_the_wall_makes_the_reach_geodesic(u_space):
    pg, nodes = u_space.planner, u_space.nodes
    d = reach.reach_distances(pg, nodes, TARGETS[:2], 0.3)
    # the two left targets are 2 m apart in a straight line, but the way round the wall's end
    # at x = 3 m is about 2 * 2.5 + 1 m long
    here = pg.nearest_node((0.5, 0.5))
    j = int(np.flatnonzero(nodes == here)[0])
    assert d[0, j] == 0.0
    assert 5.0 < d[1, j] < 7.0
    # in the open the geodesic never exceeds the straight line, and the lattice correction
    # keeps it within a stretch of it
    open_ = reach.reach_distances(pg, nodes, TARGETS[2:], 0.3)[0]
    straight = np.maximum(np.hypot(*(pg.node_xy[nodes] - TARGETS[2]).T) - 0.3, 0.0)
    right = pg.node_xy[nodes][:, 0] > 3.3
    assert np.all(open_[right] <= straight[right] + 1e-9)
    assert np.all(open_[right] >= straight[right] / reach.OCTILE_STRETCH - 0.2)


def test_the_lp_agrees_with_a_brute_force_over_mixtures():
    rng = np.random.default_rng(3)
    for _ in range(20):
        away = rng.random((3, 4)) < 0.5      # target k out of reach from position j
        f, w = reach.least_unreachable_fraction(away)
        assert w.sum() == pytest.approx(1.0) and np.all(w >= -1e-12)
        assert np.max(away @ w) == pytest.approx(f, abs=1e-9)
        step = 0.02
        grid = [np.array(c) * step for c in itertools.product(range(51), repeat=3)
                if sum(c) * step <= 1.0 + 1e-9]
        brute = min(np.max(away @ np.append(c, 1.0 - c.sum())) for c in grid)
        assert f <= brute + 1e-9
        assert brute <= f + 3 * step


def test_the_lp_closed_forms():
    # two targets never both in reach: half the time each, whatever the patrol
    assert reach.least_unreachable_fraction(np.array([[True, False], [False, True]]))[0] == \
        pytest.approx(0.5)
    # K targets, each position leaves exactly one out: 1 / K
    assert reach.least_unreachable_fraction(np.eye(4, dtype=bool))[0] == pytest.approx(0.25)
    # a position with every target in reach: 0
    assert reach.least_unreachable_fraction(np.array([[True, False], [False, False]]))[0] == 0


def test_most_discs_agrees_with_every_order():
    rng = np.random.default_rng(4)
    for _ in range(30):
        k = int(rng.integers(1, 7))
        pts = rng.uniform(0.0, 10.0, (k, 2))
        d = np.hypot(*(pts[:, None] - pts[None]).transpose(2, 0, 1))
        budget = float(rng.uniform(0.0, 20.0))
        assert reach.most_discs(d, budget) == reach.most_discs_brute_force(d, budget)
    line = np.abs(np.subtract.outer(np.arange(5.0), np.arange(5.0)))   # discs 1 m apart
    assert [reach.most_discs(line, b) for b in (0.5, 1.0, 2.5, 4.0)] == [1, 2, 3, 5]


def test_an_out_of_reach_target_is_never_caught(u_space):
    """Physics: a start from which the disc is farther than v D is never caught, on a track
    of an independent patrol (random waypoints), so the bound is one for any patrol."""
    pg, nodes = u_space.planner, u_space.nodes
    t, xy = bl.space_random_waypoints(u_space, np.array([0.5, 0.5]), 0.2, 0.1, 1200.0,
                                      np.random.default_rng(8))
    d = reach.reach_distances(pg, nodes, TARGETS, 0.5)
    where = np.full(len(pg.node_xy), -1)
    where[nodes] = np.arange(len(nodes))
    col = where[np.array([pg.nearest_node(p, max_m=0.3) for p in xy[::10]])]
    assert np.all(col >= 0)
    starts = t[::10]
    duration = 10.0
    hit = itr.caught(t, xy, TARGETS, 0.5, starts, duration)
    away = d[:, col] > 0.2 * duration
    assert away.any() and hit.any()
    assert not (hit & away).any()


def test_bounds_on_the_u_map(u_space):
    out = reach.bounds(u_space.planner, u_space.nodes, TARGETS[:2], 0.3, 0.2,
                       [5.0, 60.0], 0.05)
    short, long_ = out
    # 1 m in 5 s: from anywhere one of the two targets (5-7 m apart round the wall) is out
    assert not short.all_in_reach and short.least_unreachable == pytest.approx(0.5)
    assert short.reach_bound == 0.0 and short.most_discs == 1 and short.bound == 0.0
    # 12 m in 60 s: both in reach from the wall's end, both met by one path
    assert long_.all_in_reach and long_.least_unreachable == 0.0
    assert long_.most_discs == 2 and long_.bound == 1.0
