"""The reachable free space of a map, for the obstacle-aware baselines and the coverage grid.

:class:`MapSpace` wraps a :class:`~chaos_patrol.planning.PlanningGrid` (the map inflated by
the robot's radius plus a margin) as a :class:`~chaos_patrol.evaluation.baselines.Space`:

* the *reachable* free space is the connected component of the planning lattice that holds
  the start (or, with no start, the largest one);
* points are drawn uniformly from it (a random reachable lattice node, jittered within its
  lattice cell and kept if free);
* a route is the straight segment when it keeps the inflation clearance, else the planner's
  lattice path pulled tight (:func:`~chaos_patrol.planning.shortcut`);
* :meth:`MapSpace.coverage_grid` counts only the footprint cells at least half of whose
  lattice nodes are reachable (a cell with a thin reachable strip along a wall is seen by a
  robot passing beside it, but its centre need never enter it).

Pure numpy/scipy; no ROS.
"""

from __future__ import annotations

import numpy as np

from chaos_patrol import planning
from chaos_patrol.evaluation import coverage as cov
from chaos_patrol.maps import OccupancyMap


class MapSpace:
    """The reachable free space of ``grid`` for a robot centre kept ``inflation_m`` from walls.

    Parameters
    ----------
    grid
        The occupancy map.
    inflation_m
        Least distance of the robot's centre from any occupied cell [m].
    start : (2,), optional
        A point of the reachable component; default the largest component.
    lattice_m
        Planning lattice spacing [m].
    """

    def __init__(self, grid: OccupancyMap, inflation_m: float, start=None,
                 lattice_m: float = 0.1):
        self.grid = grid
        self.planner = planning.prepare(grid, inflation_m, lattice_m)
        pg = self.planner
        if start is not None:
            node = pg.nearest_node(np.asarray(start, dtype=float), max_m=2.0)
            if node < 0:
                raise ValueError(f'map {grid.name!r}: no free space within 2 m of the start '
                                 f'{tuple(start)}')
            self.component = int(pg.component[node])
        else:
            labels = pg.component[pg.component >= 0]
            self.component = int(np.bincount(labels).argmax())
        self.nodes = np.flatnonzero(pg.component == self.component)
        pts = pg.node_xy[self.nodes]
        self.low, self.high = pts.min(axis=0), pts.max(axis=0)
        self._reach = pg.component == self.component

    def _node_of(self, xy: np.ndarray) -> np.ndarray:
        """Index of the lattice node whose cell holds each point (..., 2), -1 off the lattice."""
        pg = self.planner
        uv = self.grid.world_to_grid(xy)
        f = pg.step
        nr, nc = pg.node_shape
        i = np.floor(uv[..., 1] / f).astype(np.int64)
        j = np.floor(uv[..., 0] / f).astype(np.int64)
        ok = (i >= 0) & (i < nr) & (j >= 0) & (j < nc)
        return np.where(ok, np.clip(i, 0, nr - 1) * nc + np.clip(j, 0, nc - 1), -1)

    def is_free(self, xy: np.ndarray) -> np.ndarray:
        """True where points (..., 2) keep the clearance and lie in the reachable component."""
        xy = np.asarray(xy, dtype=float)
        node = self._node_of(xy)
        return self.planner.is_free(xy) & (node >= 0) & self._reach[np.maximum(node, 0)]

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` points uniform over the reachable free space, (n, 2)."""
        half = 0.5 * self.planner.lattice_m
        out = np.empty((0, 2))
        while len(out) < n:
            pick = self.planner.node_xy[rng.choice(self.nodes, 2 * n)]
            pts = pick + rng.uniform(-half, half, pick.shape)
            out = np.vstack([out, pts[self.is_free(pts)]])
        return out[:n]

    def route(self, a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
        """A free polyline from ``a`` to ``b`` (None if the planner finds none)."""
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        pg = self.planner
        if pg.segment_clearance(a, b) >= pg.inflation_m:
            return np.array([a, b])
        path = pg.plan(a, b)
        if path is None:
            return None
        return planning.shortcut(pg, path)

    def start_point(self, xy) -> np.ndarray:
        """The reachable free point nearest to ``xy`` (a lattice node if ``xy`` is not free)."""
        xy = np.asarray(xy, dtype=float)
        if self.is_free(xy[None])[0]:
            return xy
        d = np.hypot(*(self.planner.node_xy[self.nodes] - xy).T)
        return self.planner.node_xy[self.nodes[int(np.argmin(d))]].copy()

    def coverage_grid(self, cell_m: float) -> cov.Grid:
        """Footprint cells over the map's extent; those at least half reachable count."""
        x0, y0, x1, y1 = self.grid.bounds()
        grid = cov.Grid(x1 - x0, y1 - y0, cell_m, x0, y0)
        nx, ny = grid.shape

        def count(xy):
            ij = np.clip(np.floor((xy - [x0, y0]) / cell_m).astype(int), 0, [nx - 1, ny - 1])
            return np.bincount(ij[:, 0] * ny + ij[:, 1], minlength=nx * ny)
        reach = count(self.planner.node_xy[self.nodes])
        every = count(self.planner.node_xy)
        mask = (reach > 0) & (2 * reach >= every)
        return cov.Grid(x1 - x0, y1 - y0, cell_m, x0, y0, reachable=mask.reshape(nx, ny))
