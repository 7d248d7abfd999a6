"""Planning through free space: clearance, lattice paths, shortcuts, rounded corners."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from chaos_patrol.maps import OccupancyMap
from chaos_patrol.planning import PlanningGrid, arc_points, fillet, shortcut

RES = 0.05


def walled(width, height, walls=(), res=RES):
    """A rectangle with walls given as boxes (x0, y0, x1, y1) [m]."""
    m = OccupancyMap.rectangle(width, height, res)
    centres = m.cell_centres()
    occ = m.occupied.copy()
    for x0, y0, x1, y1 in walls:
        occ |= ((centres[..., 0] >= x0) & (centres[..., 0] <= x1) &
                (centres[..., 1] >= y0) & (centres[..., 1] <= y1))
    return OccupancyMap(occ, res, m.origin)


def dense(path, step=0.01):
    """Points every ``step`` along a polyline."""
    out = [path[0]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, int(math.ceil(np.hypot(*(b - a)) / step)))
        out.append(a + np.arange(1, n + 1)[:, None] / n * (b - a))
    return np.vstack([np.atleast_2d(p) for p in out])


def test_clearance_is_the_distance_to_the_nearest_occupied_cell_edge():
    rng = np.random.default_rng(2)
    occ = rng.random((25, 30)) < 0.04
    occ[0, :] = True
    m = OccupancyMap(occ, 0.1, (0.0, 0.0, 0.0))
    pg = PlanningGrid(m, 0.2, 0.1)
    centres = m.cell_centres()
    occupied = centres[occ]
    for r, c in zip(rng.integers(0, 25, 60), rng.integers(0, 30, 60)):
        if occ[r, c]:
            continue
        d = np.hypot(*(occupied - centres[r, c]).T).min() - 0.05
        assert pg.clearance[r, c] == pytest.approx(d, abs=1e-5)


# a 6 x 4 m room split by a wall at x = 3 with a 0.8 m door at y in [2.6, 3.4]
DOOR = walled(6.0, 4.0, [(2.95, 0.0, 3.05, 2.6), (2.95, 3.4, 3.05, 4.0)])


def test_the_path_goes_through_the_door_and_keeps_the_inflation():
    pg = PlanningGrid(DOOR, 0.25, 0.1)
    path = pg.plan((1.0, 1.0), (5.0, 1.0))
    assert path is not None
    pts = dense(path)
    assert pg.clearance_at(pts[3:-3]).min() >= 0.25 - 1e-6
    at_wall = pts[np.abs(pts[:, 0] - 3.0) < 0.02]
    assert np.all((at_wall[:, 1] > 2.6 + 0.25 - 1e-6) & (at_wall[:, 1] < 3.4 - 0.25 + 1e-6))
    # the cost keeps it mid-door: within 5 cm of the door's centre line
    assert np.abs(at_wall[:, 1] - 3.0).max() < 0.05
    legs = shortcut(pg, path)
    assert len(legs) <= 5
    assert pg.clearance_at(dense(legs)[3:-3]).min() >= 0.25 - 1e-6
    # independent answer: via the door the length is at least two straight lines to its
    # centre, and the tightened legs are within 10 % of that
    lower = np.hypot(2.0, 2.0) * 2.0
    length = np.hypot(*np.diff(legs, axis=0).T).sum()
    assert lower - 1e-6 <= length <= 1.1 * lower


def test_a_closed_door_or_a_too_fat_robot_has_no_path():
    closed = walled(6.0, 4.0, [(2.95, 0.0, 3.05, 4.0)])
    assert PlanningGrid(closed, 0.25, 0.1).plan((1.0, 1.0), (5.0, 1.0)) is None
    assert PlanningGrid(DOOR, 0.45, 0.1).plan((1.0, 1.0), (5.0, 1.0)) is None


def test_blocked_nodes_force_a_detour():
    room = walled(6.0, 4.0)
    pg = PlanningGrid(room, 0.2, 0.1)
    direct = pg.plan((1.0, 2.0), (5.0, 2.0))
    blocked = pg.nodes_near((3.0, 2.0), 0.8)
    around = pg.plan((1.0, 2.0), (5.0, 2.0), blocked)
    assert np.abs(dense(direct)[:, 1] - 2.0).max() < 0.06
    assert np.hypot(*(dense(around) - (3.0, 2.0)).T).min() >= 0.8 - 0.1
    assert around is not None


@pytest.mark.parametrize('turn_deg', [20.0, 90.0, 135.0, -60.0])
def test_fillet_is_tangent_to_both_legs_with_the_radius(turn_deg):
    a, v = np.array([0.0, 0.0]), np.array([2.0, 0.0])
    th = math.radians(turn_deg)
    b = v + 2.0 * np.array([math.cos(th), math.sin(th)])
    p_in, p_out, centre, turn = fillet(a, v, b, 0.4, 2.0, 2.0)
    assert turn == pytest.approx(th)
    # tangent points lie on the legs at radius tan(turn/2) from the corner
    t = 0.4 * math.tan(abs(th) / 2)
    np.testing.assert_allclose(p_in, v - (t, 0.0), atol=1e-12)
    np.testing.assert_allclose(p_out, v + t * np.array([math.cos(th), math.sin(th)]),
                               atol=1e-12)
    # both are at the radius from the centre, which is perpendicular to each leg
    assert np.hypot(*(p_in - centre)) == pytest.approx(0.4)
    assert np.hypot(*(p_out - centre)) == pytest.approx(0.4)
    assert float((p_in - centre) @ (v - a)) == pytest.approx(0.0, abs=1e-12)
    assert float((p_out - centre) @ (b - v)) == pytest.approx(0.0, abs=1e-12)
    arc = arc_points(p_in, centre, turn, 0.4, 0.01)
    np.testing.assert_allclose(arc[-1], p_out, atol=1e-12)
    np.testing.assert_allclose(np.hypot(*(arc - centre).T), 0.4, atol=1e-12)
    # no room: None
    assert fillet(a, v, b, 0.4, t * 0.9, 2.0) is None


def test_the_obstacle_layer_blocks_the_cells_within_each_disc_until_it_expires():
    from chaos_patrol.planning import ObstacleLayer
    m = OccupancyMap.rectangle(6.0, 4.0, RES)
    m = OccupancyMap(m.occupied, RES, (1.0, -2.0, 0.3))     # rotated and shifted grid
    layer = ObstacleLayer(m)
    rng = np.random.default_rng(5)
    centres = np.column_stack([rng.uniform(1.5, 5.0, 6), rng.uniform(-1.0, 1.5, 6)])
    radii = rng.uniform(0.05, 0.4, 6)
    layer.mark(centres[:3], radii[:3], 10.0, 0.0)
    layer.mark(centres[3:], radii[3:], 20.0, 0.0)
    # brute force over every cell centre
    c = m.cell_centres()
    d = np.hypot(c[..., 0, None] - centres[:, 0], c[..., 1, None] - centres[:, 1])
    within = d <= radii
    expect_5 = within.any(axis=-1)
    expect_15 = within[..., 3:].any(axis=-1)
    assert np.array_equal(layer.blocked_at(c, 5.0), expect_5)
    assert np.array_equal(layer.blocked_at(c, 15.0), expect_15)
    assert layer.count(25.0) == 0
    # the version grows only when a stamp blocks a cell that was free
    v = layer.version
    layer.mark(centres[3:4], radii[3:4] * 0.5, 30.0, 5.0)
    assert layer.version == v
    layer.mark(centres[3:4], radii[3:4], 40.0, 25.0)
    assert layer.version == v + 1
    # the lattice nodes on blocked cells
    pg = PlanningGrid(m, 0.1, 0.1)
    nodes = layer.blocked_nodes(pg, 30.0)
    r, cc, _ = m.cell_of(pg.node_xy)
    assert np.array_equal(nodes, layer.until[r, cc] > 30.0) and nodes.any()
    layer.clear()
    assert layer.count(0.0) == 0


def _seen_through_brute(start, end, centre, rho, margin):
    """Beam vs disc by sampling: the segment reaches the disc, and the line leaves it at
    least ``margin`` before the segment ends; with the distances to the two borders."""
    start, end, centre = (np.asarray(v, dtype=float) for v in (start, end, centre))
    length = float(np.hypot(*(end - start)))
    u = (end - start) / length
    t = np.linspace(-3.0, length + 3.0, 200_001)
    pts = start + t[:, None] * u
    d = np.hypot(*(pts - centre).T)
    inside = d <= rho
    on_segment = (t >= 0.0) & (t <= length)
    reach_gap = float(d[on_segment].min()) - rho
    if not inside.any():
        return False, reach_gap, math.inf
    exit_gap = float(t[inside].max()) + margin - length
    return bool(inside[on_segment].any()) and exit_gap <= 0.0, reach_gap, exit_gap


_coord = st.floats(-1.5, 1.5, allow_nan=False)


@given(start=st.tuples(_coord, _coord), end=st.tuples(_coord, _coord),
       centre=st.tuples(_coord, _coord), rho=st.floats(0.02, 0.6),
       margin=st.floats(0.0, 0.2))
@settings(max_examples=150, deadline=None)
def test_a_beam_sees_through_a_stamp_as_a_sampled_segment_against_the_disc_says(
        start, end, centre, rho, margin):
    from chaos_patrol.planning import ObstacleLayer
    assume(math.dist(start, end) > 0.05)
    want, reach_gap, exit_gap = _seen_through_brute(start, end, centre, rho, margin)
    # the sampling resolves the borders to about 1e-4 m: keep off them
    assume(abs(reach_gap) > 1e-3 and abs(exit_gap) > 1e-3)
    layer = ObstacleLayer(OccupancyMap.rectangle(4.0, 4.0, RES))
    layer.mark([centre], rho + 0.25, 10.0, 0.0, clear_radii_m=rho)
    assert layer.seen_through([start], [end], margin).tolist() == [want]
    # a stamp without a clearing radius is never seen through
    bare = ObstacleLayer(layer.grid)
    bare.mark([centre], rho + 0.25, 10.0, 0.0)
    assert not bare.seen_through([start], [end], margin).any()


def test_clearing_rebuilds_the_cells_from_the_stamps_left_and_bumps_the_version():
    from chaos_patrol.planning import ObstacleLayer
    m = OccupancyMap(OccupancyMap.rectangle(6.0, 4.0, RES).occupied, RES, (1.0, -2.0, 0.3))
    rng = np.random.default_rng(11)
    n = 300   # distinct places 0.1 m apart (stamps closer than half a cell would merge)
    gx, gy = np.meshgrid(np.arange(2.0, 4.5, 0.1), np.arange(-0.5, 1.5, 0.1))
    centres = np.column_stack([gx.ravel(), gy.ravel()])[rng.permutation(gx.size)[:n]]
    rho = rng.uniform(0.05, 0.2, n)
    until = rng.uniform(5.0, 60.0, n)
    clearable = rng.random(n) < 0.8
    layer = ObstacleLayer(m)
    for i in range(n):
        layer.mark(centres[i:i + 1], rho[i] + 0.25, until[i], 0.0,
                   rho[i] if clearable[i] else 0.0)
    assert len(layer) == n
    starts = np.column_stack([np.full(8, 2.0), rng.uniform(-0.5, 1.5, 8)])
    ends = starts + np.column_stack([np.full(8, 1.5), rng.uniform(-0.3, 0.3, 8)])
    gone = layer.seen_through(starts, ends, 0.1)
    assert gone.any() and not gone[~clearable].any()
    version = layer.version
    assert layer.clear_beams(starts, ends, 0.1, 1.0) == gone.sum()
    assert layer.version > version and len(layer) == n - gone.sum()
    # the cells are exactly those of a layer that only ever had the stamps left
    fresh = ObstacleLayer(m)
    for i in np.flatnonzero(~gone):
        fresh.mark(centres[i:i + 1], rho[i] + 0.25, until[i], 0.0)
    np.testing.assert_array_equal(layer.until, fresh.until)
    # painted all at once (carried over to the same grid: the discs one by one, their box
    # being large) or in a small joint box, the cells are the same
    moved = ObstacleLayer(m)
    moved.carry_over(layer, 1.0)
    np.testing.assert_array_equal(moved.until, layer.until)
    pair = ObstacleLayer(m)
    pair.mark(centres[:2], rho[:2] + 0.25, 9.0, 0.0)
    single = ObstacleLayer(m)
    for i in range(2):
        single.mark(centres[i:i + 1], rho[i] + 0.25, 9.0, 0.0)
    np.testing.assert_array_equal(pair.until, single.until)
    # nothing left to see through: no change, no new version
    version = layer.version
    assert layer.clear_beams(starts, ends, 0.1, 1.0) == 0 and layer.version == version


def test_a_beam_beside_an_obstacle_through_its_inflation_only_clears_nothing():
    from chaos_patrol.planning import ObstacleLayer
    layer = ObstacleLayer(OccupancyMap.rectangle(4.0, 4.0, RES))
    layer.mark([[2.0, 2.0]], 0.4, 60.0, 0.0, clear_radii_m=0.15)
    before = layer.until.copy()
    # beams 0.2 and 0.35 m off the centre (in the inflation), long past it
    for off in (0.2, 0.35):
        assert layer.clear_beams([[1.0, 2.0 + off]], [[3.5, 2.0 + off]], 0.1, 1.0) == 0
    # a beam through the obstacle that ends inside it or short of the margin
    assert layer.clear_beams([[1.0, 2.0]], [[2.1, 2.0]], 0.1, 1.0) == 0
    assert layer.clear_beams([[1.0, 2.0]], [[2.2, 2.0]], 0.1, 1.0) == 0
    np.testing.assert_array_equal(layer.until, before)
    # the same line just past the margin clears it
    assert layer.clear_beams([[1.0, 2.0]], [[2.26, 2.0]], 0.1, 1.0) == 1
    assert layer.count(1.0) == 0 and layer.cleared == 1


def test_a_repeated_stamp_refreshes_the_one_there():
    from chaos_patrol.planning import ObstacleLayer
    layer = ObstacleLayer(OccupancyMap.rectangle(4.0, 4.0, RES))
    layer.mark([[2.0, 2.0]], 0.4, 10.0, 0.0, 0.15)
    layer.mark([[2.01, 2.0]], 0.4, 20.0, 5.0, 0.15)     # within half a cell
    layer.mark([[2.5, 2.0]], 0.4, 20.0, 5.0, 0.15)      # another one
    assert len(layer) == 2 and layer.expiry.tolist() == [20.0, 20.0]
    layer.mark([[3.0, 3.0]], 0.4, 30.0, 25.0)           # the first two have expired
    assert len(layer) == 1


def test_a_goal_across_a_wall_ends_the_path_at_the_node_it_snapped_to():
    # two rooms and no door: the goal, 0.3 m beyond the wall, snaps to a node on the start's
    # side; the path must not run through the wall to reach the goal itself
    res = 0.05
    occ = np.zeros((120, 160), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[:, 80:82] = True                               # the wall at x = 4.0-4.1 m
    pg = PlanningGrid(OccupancyMap(occ, res, (0.0, 0.0, 0.0)), 0.25, 0.1)
    start, goal = np.array([1.5, 3.0]), np.array([4.4, 3.0])
    path = pg.plan(start, goal)
    assert path is not None
    assert path[-1][0] < 4.0 - 0.25 + 1e-9            # on the start's side of the wall
    for a, b in zip(path[:-1], path[1:]):
        assert pg.segment_clearance(a, b) >= 0.25 - 1e-9
    # a goal it can reach directly is still the path's end
    np.testing.assert_array_equal(pg.plan(start, np.array([3.0, 2.0]))[-1], [3.0, 2.0])
