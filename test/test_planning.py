"""Planning through free space: clearance, lattice paths, shortcuts, rounded corners."""

import math

import numpy as np
import pytest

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
