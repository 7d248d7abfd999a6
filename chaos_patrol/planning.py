"""Paths through free space: clearance field, lattice planner, shortcuts and round corners.

:class:`PlanningGrid` prepares a :class:`~chaos_patrol.maps.OccupancyMap` once:

* the *clearance* of every cell, the distance from its centre to the nearest occupied cell's
  edge [m] (a Euclidean distance transform, scipy.ndimage);
* a lattice of nodes every ``lattice_m`` (a sub-grid of the cells), 8-connected; a node or
  edge is usable when every cell it touches has a clearance of at least the inflation
  radius (robot radius plus clearance margin), so the robot's disc never touches an
  obstacle. An edge costs its length times ``1 + cost_weight * exp(-(c - inflation) /
  cost_decay_m)`` with ``c`` the clearance at its ends, so paths keep to the middle of
  corridors and doors where there is room (Nav2's inflation-layer idea);
* the connected component of the lattice reachable from the start.

:meth:`PlanningGrid.plan` finds the cheapest lattice path between two points (Dijkstra,
scipy.sparse.csgraph, bounded by a search radius first), :func:`shortcut` pulls it tight
where the straight line keeps the clearance the lattice path had (Theta*-like any-angle
legs), and :func:`fillet` replaces a corner by a circular arc of bounded curvature that
stays in free space. :class:`ObstacleLayer` holds cells blocked for a while (obstacles the IR
sensors saw that the map lacks, places where the robot got stuck), which the plans avoid;
a beam that sees through an IR obstacle clears it.
Pure numpy/scipy; no ROS.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

from chaos_patrol.config import ConfigError
from chaos_patrol.maps import OccupancyMap

_DIRECTIONS = ((0, 1), (1, 0), (1, 1), (1, -1))  # (d_row, d_col) of the 8-neighbourhood


class PlanningGrid:
    """A map prepared for planning.

    Parameters
    ----------
    grid
        The occupancy map (keep-out and zones already applied).
    inflation_m
        Least clearance of the robot's centre from any occupied cell [m].
    lattice_m
        Node spacing of the planning lattice [m] (rounded to whole cells).
    cost_weight, cost_decay_m
        Extra cost near obstacles (see the module docstring).
    """

    def __init__(self, grid: OccupancyMap, inflation_m: float, lattice_m: float = 0.1,
                 cost_weight: float = 2.0, cost_decay_m: float = 0.3):
        self.grid = grid
        self.inflation_m = float(inflation_m)
        res = grid.resolution
        # centre to the nearest occupied cell's near edge (exact when that cell is in line)
        self.clearance = ((ndimage.distance_transform_edt(~grid.occupied) - 0.5) * res
                          ).astype(np.float32)
        self.cost_weight = float(cost_weight)
        f = max(1, int(round(lattice_m / res)))
        self.step = f
        self.lattice_m = f * res
        rows, cols = grid.shape
        nr, nc = max(1, rows // f), max(1, cols // f)
        self.node_rows = np.arange(nr) * f + f // 2
        self.node_cols = np.arange(nc) * f + f // 2
        self.node_shape = (nr, nc)
        node_clear = self.clearance[np.ix_(self.node_rows, self.node_cols)]
        self.node_clearance = node_clear.reshape(-1)
        node_free = node_clear >= self.inflation_m
        self.node_free = node_free.reshape(-1)
        self.node_xy = grid.grid_to_world(np.stack(np.meshgrid(
            self.node_cols + 0.5, self.node_rows + 0.5), axis=-1)).reshape(-1, 2)
        penalty = 1.0 + cost_weight * np.exp(
            -np.maximum(node_clear - self.inflation_m, 0.0) / max(cost_decay_m, 1e-6))
        ids = np.arange(nr * nc).reshape(nr, nc)
        src, dst, w = [], [], []
        for dr, dc in _DIRECTIONS:
            r0, r1 = 0, nr - dr
            c0, c1 = max(0, -dc), nc - max(0, dc)
            if r1 <= r0 or c1 <= c0:
                continue
            a = (slice(r0, r1), slice(c0, c1))
            b = (slice(r0 + dr, r1 + dr), slice(c0 + dc, c1 + dc))
            ok = node_free[a] & node_free[b]
            # every cell the edge passes, sampled at each cell along it
            rr = self.node_rows[r0:r1][:, None]
            cc = self.node_cols[c0:c1][None, :]
            for k in range(1, f):
                ok &= self.clearance[rr + k * dr, cc + k * dc] >= self.inflation_m
                if dr and dc:  # diagonal: the two cells beside each step as well
                    ok &= self.clearance[rr + k * dr, cc + (k - 1) * dc] >= self.inflation_m
            length = self.lattice_m * math.hypot(dr, dc)
            cost = length * 0.5 * (penalty[a] + penalty[b])
            src.append(ids[a][ok])
            dst.append(ids[b][ok])
            w.append(cost[ok])
        src, dst, w = (np.concatenate(v) if v else np.empty(0) for v in (src, dst, w))
        n = nr * nc
        self.graph = csr_matrix((np.concatenate([w, w]),
                                 (np.concatenate([src, dst]).astype(np.int64),
                                  np.concatenate([dst, src]).astype(np.int64))),
                                shape=(n, n))
        self._n_edges = len(w)
        _, self.component = connected_components(self.graph, directed=False)
        self.component[~self.node_free] = -1

    def __repr__(self) -> str:
        nr, nc = self.node_shape
        return (f'PlanningGrid({self.grid.name!r}, lattice {nc} x {nr} at {self.lattice_m} m, '
                f'{int(self.node_free.sum())} free nodes, {self._n_edges} edges, inflation '
                f'{self.inflation_m} m)')

    # ------------------------------------------------------------------ queries
    def clearance_at(self, xy) -> np.ndarray:
        """Clearance [m] at map-frame points (..., 2); 0 outside the map."""
        r, c, inside = self.grid.cell_of(xy)
        return np.where(inside, self.clearance[r, c], 0.0)

    def is_free(self, xy) -> np.ndarray:
        """True where points (..., 2) keep the inflation clearance."""
        return self.clearance_at(xy) >= self.inflation_m

    def nearest_node(self, xy, component: int | None = None, max_m: float = 1.0) -> int:
        """Index of the usable node nearest to ``xy`` (in ``component`` if given), or -1.

        Only nodes within ``max_m`` are considered.
        """
        uv = self.grid.world_to_grid(np.asarray(xy, dtype=float))
        f = self.step
        reach = int(math.ceil(max_m / self.lattice_m)) + 1
        nr, nc = self.node_shape
        i0 = int(round((uv[1] - f // 2 - 0.5) / f))
        j0 = int(round((uv[0] - f // 2 - 0.5) / f))
        ii = np.arange(max(0, i0 - reach), min(nr, i0 + reach + 1))
        jj = np.arange(max(0, j0 - reach), min(nc, j0 + reach + 1))
        if not len(ii) or not len(jj):
            return -1
        ids = (ii[:, None] * nc + jj[None, :]).reshape(-1)
        ok = self.node_free[ids]
        if component is not None:
            ok &= self.component[ids] == component
        if not ok.any():
            return -1
        ids = ids[ok]
        d = np.hypot(*(self.node_xy[ids] - np.asarray(xy, dtype=float)).T)
        k = int(np.argmin(d))
        return int(ids[k]) if d[k] <= max_m else -1

    def segment_clearance(self, a, b) -> float:
        """Least clearance [m] along the straight segment from ``a`` to ``b``."""
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        return float(self.clearance_at(_samples(a, b, 0.5 * self.grid.resolution)).min())

    def plan(self, start, goal, blocked_nodes: np.ndarray | None = None,
             max_snap_m: float = 1.0) -> np.ndarray | None:
        """Cheapest lattice path from ``start`` to ``goal`` (map-frame points).

        Both ends snap to the nearest usable node within ``max_snap_m``; the returned (n, 2)
        points are ``start``, the lattice nodes, ``goal`` (the last node instead, when the
        straight line from it to ``goal`` does not keep the inflation). ``blocked_nodes``
        (bool per node) are avoided. Returns None when no path exists.
        """
        s = self.nearest_node(start, max_m=max_snap_m)
        if s < 0:
            return None
        comp = int(self.component[s])
        g = self.nearest_node(goal, comp, max_m=max_snap_m)
        if g < 0:
            return None
        graph = self.graph
        if blocked_nodes is not None and blocked_nodes.any():
            keep = ~blocked_nodes
            keep[s] = keep[g] = True
            graph = _drop_nodes(graph, keep)
        straight = float(np.hypot(*(self.node_xy[g] - self.node_xy[s])))
        # search a disc first (cost >= length) when it is much smaller than the map; the
        # whole graph if that fails
        x0, y0, x1, y1 = self.grid.bounds()
        disc = 3.0 * (1.0 + self.cost_weight) * straight + 4.0
        limits = (disc, np.inf) if disc < 0.5 * math.hypot(x1 - x0, y1 - y0) else (np.inf,)
        for limit in limits:
            dist, pred = dijkstra(graph, directed=True, indices=s, return_predecessors=True,
                                  limit=limit)
            if math.isfinite(dist[g]):
                break
        else:
            return None
        nodes = [g]
        while nodes[-1] != s:
            nodes.append(int(pred[nodes[-1]]))
        nodes.reverse()
        pts = self.node_xy[nodes]
        end = np.asarray(goal, dtype=float)
        if self.segment_clearance(pts[-1], end) < self.inflation_m - 1e-9:
            # the goal snapped across a wall (its own part of the map is cut off from the
            # start's): the path ends at the node it snapped to
            end = pts[-1]
        return np.vstack([np.asarray(start, dtype=float), pts, end])

    def nodes_near(self, xy, radius_m: float) -> np.ndarray:
        """Bool mask of the nodes within ``radius_m`` of ``xy``."""
        d = np.hypot(*(self.node_xy - np.asarray(xy, dtype=float)).T)
        return d <= radius_m


def _drop_nodes(graph: csr_matrix, keep: np.ndarray) -> csr_matrix:
    """The graph without edges into or out of nodes where ``keep`` is False."""
    coo = graph.tocoo()
    ok = keep[coo.row] & keep[coo.col]
    return csr_matrix((coo.data[ok], (coo.row[ok], coo.col[ok])), shape=graph.shape)


def shortcut(grid: PlanningGrid, path: np.ndarray, comfort_m: float = 0.3,
             avoid=None) -> np.ndarray:
    """Pull a path tight: drop vertices where a straight line keeps enough clearance.

    A straight line from vertex i to j replaces the vertices between them when its least
    clearance is at least ``min(inflation + comfort_m, least clearance of the path from i
    to j)``: the shortcut never runs closer to obstacles than the planned path did there,
    nor below the inflation radius. ``avoid(points) -> bool array`` marks further points a
    shortcut must not touch (e.g. blocked areas the lattice path went around).
    """
    if len(path) <= 2:
        return path
    goal = grid.inflation_m + comfort_m
    clear = grid.clearance_at(path)
    # the snapped end points may sit anywhere; judge them by their neighbours
    clear[0], clear[-1] = clear[1], clear[-2]
    # collinear runs of the lattice path collapse to their ends; each kept vertex carries
    # the least clearance of the run that leads to it
    d = np.diff(path, axis=0)
    turns = np.flatnonzero(np.abs(d[1:, 0] * d[:-1, 1] - d[1:, 1] * d[:-1, 0]) > 1e-9) + 1
    keep = np.concatenate([[0], turns, [len(path) - 1]])
    run_min = np.minimum.reduceat(clear, keep)
    vertex_clear = np.minimum(np.concatenate([[run_min[0]], run_min[:-1]]), clear[keep])
    pts = path[keep]
    out = [pts[0]]
    i, n = 0, len(pts)
    while i < n - 1:
        j = i + 1
        low = vertex_clear[j]
        while j + 1 < n:
            low_next = min(low, vertex_clear[j + 1])
            need = max(min(goal, low_next), grid.inflation_m)
            if grid.segment_clearance(pts[i], pts[j + 1]) < need - 1e-6:
                break
            if avoid is not None and avoid(_samples(pts[i], pts[j + 1],
                                                    grid.grid.resolution)).any():
                break
            j, low = j + 1, low_next
        out.append(pts[j])
        i = j
    return _drop_duplicates(np.array(out))


def _samples(a, b, spacing: float) -> np.ndarray:
    n = max(2, int(math.ceil(float(np.hypot(*(b - a))) / spacing)) + 1)
    return a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)


def _drop_duplicates(path: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    keep = np.ones(len(path), dtype=bool)
    keep[1:] = np.hypot(*np.diff(path, axis=0).T) > tol
    return path[keep]


def fillet(a, v, b, radius_m: float, room_in_m: float, room_out_m: float):
    """Round the corner at ``v`` between the segments a->v and v->b with an arc.

    Returns ``(p_in, p_out, centre, turn)``: the arc leaves a->v at ``p_in`` and joins v->b
    at ``p_out`` (both tangent), with signed turning angle ``turn`` [rad]; or None if the
    tangent length ``radius tan(|turn| / 2)`` exceeds ``room_in_m`` or ``room_out_m``.
    A straight continuation (|turn| < 1e-9) returns ``(v, v, None, 0.0)``.
    """
    a, v, b = (np.asarray(p, dtype=float) for p in (a, v, b))
    u1, u2 = v - a, b - v
    n1, n2 = float(np.hypot(*u1)), float(np.hypot(*u2))
    if n1 < 1e-12 or n2 < 1e-12:
        return None
    u1, u2 = u1 / n1, u2 / n2
    turn = math.atan2(u1[0] * u2[1] - u1[1] * u2[0], float(u1 @ u2))
    if abs(turn) < 1e-9:
        return v, v, None, 0.0
    tangent = radius_m * math.tan(abs(turn) / 2.0)
    if tangent > room_in_m + 1e-12 or tangent > room_out_m + 1e-12:
        return None
    p_in, p_out = v - tangent * u1, v + tangent * u2
    normal = np.array([-u1[1], u1[0]]) * math.copysign(1.0, turn)
    return p_in, p_out, p_in + radius_m * normal, turn


def arc_points(p_in, centre, turn: float, radius_m: float, spacing_m: float) -> np.ndarray:
    """Points along an arc from ``p_in`` around ``centre`` by ``turn`` [rad], end included."""
    p_in, centre = np.asarray(p_in, dtype=float), np.asarray(centre, dtype=float)
    a0 = math.atan2(p_in[1] - centre[1], p_in[0] - centre[0])
    n = max(2, int(math.ceil(abs(turn) * radius_m / spacing_m)) + 1)
    ang = a0 + np.linspace(0.0, turn, n)
    return centre + radius_m * np.column_stack([np.cos(ang), np.sin(ang)])


def line_points(a, b, spacing_m: float) -> np.ndarray:
    """Points from ``a`` to ``b`` (``a`` excluded, ``b`` included) every ``spacing_m`` or less."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    n = max(1, int(math.ceil(float(np.hypot(*(b - a))) / spacing_m)))
    s = np.arange(1, n + 1)[:, None] / n
    return a + s * (b - a)


class ObstacleLayer:
    """Short-memory blocked cells over a map: disc stamps, each with an expiry time.

    A stamp is a disc (centre, ``radius``) that blocks every cell whose centre lies within
    it until its expiry; a cell stays blocked until the latest expiry of the stamps on it.
    The planner leaves out the lattice nodes on blocked cells (:meth:`blocked_nodes`) and
    checks curves against :meth:`blocked_at`. The map's own occupied cells are never in it.

    A stamp may carry a *clearing radius* (the obstacle's own size, without the inflation
    its blocking radius adds): :meth:`clear_beams` removes it when a sensor beam passes
    within that radius of its centre and ends beyond the disc's far side (Nav2's
    obstacle-layer ray clearing, on the obstacle rather than on the cells). A stamp without
    one (a place where the robot got stuck) only expires.

    Attributes
    ----------
    until : (rows, cols) float32
        Expiry time of each cell [s]; ``-inf`` = never blocked.
    version : int
        Grows each time a stamp blocks a cell that was not blocked and each time stamps are
        cleared: a path checked at one version is still clear while the version has not
        changed, and a cache of blocked nodes is fresh while it has not.
    """

    #: stamps whose centres and radii agree to this share of a cell are one (refreshed)
    MERGE_CELLS = 0.5

    def __init__(self, grid: OccupancyMap):
        self.grid = grid
        self.until = np.full(grid.shape, -np.inf, dtype=np.float32)
        self.version = 0
        self.centre = np.zeros((0, 2))      # stamps: centre (n, 2) [m]
        self.radius = np.zeros(0)           # blocking radius (n,) [m]
        self.clear_radius = np.zeros(0)     # clearing radius (n,) [m]; 0 = never cleared
        self.expiry = np.zeros(0)           # (n,) [s]
        self.cleared = 0                    # stamps removed by beams so far

    def __len__(self) -> int:
        return len(self.expiry)

    #: a joint paint covers at most this many (stamp, cell) pairs; more go one by one
    PAINT_BATCH = 200_000

    def _paint(self, centres, radii, untils, t: float, window=None) -> bool:
        """Block the cells within ``radii`` (k,) of ``centres`` (k, 2) until ``untils`` (k,)
        (inside ``window`` (r0, r1, c0, c1) only, if given); True if a cell free at ``t`` got
        blocked. The discs are painted together on the box round them all (one array pass,
        not one per disc), or one by one when that box is large."""
        centres = np.asarray(centres, dtype=float).reshape(-1, 2)
        rad = np.asarray(radii, dtype=float).reshape(-1) / self.grid.resolution
        untils = np.broadcast_to(np.asarray(untils, dtype=float), rad.shape)
        rows, cols = self.grid.shape
        uv = self.grid.world_to_grid(centres)
        use = rad > 0.0
        if not use.any():
            return False
        uv, rad, untils = uv[use], rad[use], untils[use]
        c0 = max(0, int(math.floor((uv[:, 0] - rad).min())))
        c1 = min(cols - 1, int(math.floor((uv[:, 0] + rad).max())))
        r0 = max(0, int(math.floor((uv[:, 1] - rad).min())))
        r1 = min(rows - 1, int(math.floor((uv[:, 1] + rad).max())))
        if window is not None:
            r0, r1 = max(r0, window[0]), min(r1, window[1])
            c0, c1 = max(c0, window[2]), min(c1, window[3])
        if c1 < c0 or r1 < r0:
            return False
        if len(rad) > 1 and len(rad) * (r1 - r0 + 1) * (c1 - c0 + 1) > self.PAINT_BATCH:
            fresh = False
            for i in range(len(rad)):
                fresh |= self._paint(centres[use][i:i + 1], rad[i:i + 1] * self.grid.resolution,
                                     untils[i:i + 1], t, window)
            return fresh
        cc = np.arange(c0, c1 + 1)[None, None, :] + 0.5 - uv[:, 0, None, None]
        rr = np.arange(r0, r1 + 1)[None, :, None] + 0.5 - uv[:, 1, None, None]
        inside = rr ** 2 + cc ** 2 <= (rad * rad)[:, None, None]      # (k, rows, cols)
        stamp = np.where(inside, untils[:, None, None], -np.inf).max(axis=0)
        block = self.until[r0:r1 + 1, c0:c1 + 1]
        fresh = bool(np.any((stamp > -np.inf) & (block <= t)))
        np.maximum(block, stamp.astype(np.float32), out=block)
        return fresh

    def _prune(self, t: float) -> None:
        live = self.expiry > t
        if not live.all():
            self.centre, self.radius = self.centre[live], self.radius[live]
            self.clear_radius, self.expiry = self.clear_radius[live], self.expiry[live]

    def mark(self, centres, radii_m, until_s: float, t: float, clear_radii_m=0.0) -> None:
        """Stamp discs of ``radii_m`` (scalar or (n,)) at ``centres`` (n, 2) until
        ``until_s``; ``t`` is now (to tell newly blocked cells). ``clear_radii_m`` (scalar
        or (n,)) is each obstacle's own radius, within which a beam seeing through clears
        the stamp (0: only time clears it). A stamp equal to a live one (centre and radii
        within half a cell) refreshes it."""
        centres = np.asarray(centres, dtype=float).reshape(-1, 2)
        n = len(centres)
        radii = np.broadcast_to(np.asarray(radii_m, dtype=float), (n,))
        clear = np.maximum(np.broadcast_to(np.asarray(clear_radii_m, dtype=float), (n,)), 0.0)
        self._prune(t)
        use = radii > 0.0
        centres, radii, clear = centres[use], radii[use], clear[use]
        if not len(centres):
            return
        if self._paint(centres, radii, until_s, t):
            self.version += 1
        same = np.full(len(centres), -1)
        if len(self.expiry):
            tol = self.MERGE_CELLS * self.grid.resolution
            close = (np.abs(centres[:, None, :] - self.centre[None, :, :]).max(axis=2) <= tol) \
                & (np.abs(radii[:, None] - self.radius[None, :]) <= tol) \
                & (np.abs(clear[:, None] - self.clear_radius[None, :]) <= tol)
            same = np.where(close.any(axis=1), close.argmax(axis=1), -1)
        old = same[same >= 0]
        self.expiry[old] = np.maximum(self.expiry[old], until_s)
        new = same < 0
        if new.any():
            self.centre = np.vstack([self.centre, centres[new]])
            self.radius = np.append(self.radius, radii[new])
            self.clear_radius = np.append(self.clear_radius, clear[new])
            self.expiry = np.append(self.expiry, np.full(int(new.sum()), float(until_s)))

    def seen_through(self, starts, ends, margin_m: float) -> np.ndarray:
        """Bool per stamp: some beam (segment ``starts`` -> ``ends``, (m, 2) each) passes
        within the stamp's clearing radius of its centre and ends at least ``margin_m``
        beyond the point where it leaves that disc."""
        starts = np.asarray(starts, dtype=float).reshape(-1, 2)
        ends = np.asarray(ends, dtype=float).reshape(-1, 2)
        n = len(self.expiry)
        if not n or not len(starts):
            return np.zeros(n, dtype=bool)
        d = ends - starts
        length = np.hypot(d[:, 0], d[:, 1])
        u = d / np.maximum(length, 1e-12)[:, None]
        rel = self.centre[None, :, :] - starts[:, None, :]            # (m, n, 2)
        along = rel[..., 0] * u[:, None, 0] + rel[..., 1] * u[:, None, 1]
        off2 = np.maximum(rel[..., 0] ** 2 + rel[..., 1] ** 2 - along ** 2, 0.0)
        rho2 = self.clear_radius[None, :] ** 2
        on_line = off2 <= rho2
        exit_at = along + np.sqrt(np.maximum(rho2 - off2, 0.0))
        # the segment reaches the disc (it ends past the entry point) and leaves it by margin
        hit = on_line & (exit_at >= 0.0) & (exit_at + margin_m <= length[:, None])
        return hit.any(axis=0) & (self.clear_radius > 0.0)

    def clear_beams(self, starts, ends, margin_m: float, t: float, hits=None) -> int:
        """Remove the stamps the beams see through (:meth:`seen_through`) and rebuild the
        cells they covered from the stamps left; the number removed. A stamp that one of
        ``hits`` (k, 2), points the same scan hit, lies within its clearing radius plus
        ``margin_m`` of stays: the obstacle is seen there now, whatever other beams see."""
        self._prune(t)
        gone = self.seen_through(starts, ends, margin_m)
        if not gone.any():
            return 0
        hits = np.zeros((0, 2)) if hits is None else np.asarray(hits, dtype=float).reshape(-1, 2)
        if len(hits):
            i = np.flatnonzero(gone)
            gap = np.hypot(self.centre[i, None, 0] - hits[None, :, 0],
                           self.centre[i, None, 1] - hits[None, :, 1])
            gone[i[(gap <= self.clear_radius[i, None] + margin_m).any(axis=1)]] = False
            if not gone.any():
                return 0
        rows, cols = self.grid.shape
        uv = self.grid.world_to_grid(self.centre)
        rad = (self.radius / self.grid.resolution)[:, None]
        lo, hi = np.floor(uv - rad), np.floor(uv + rad)     # (col, row) boxes of the discs
        # one window round everything cleared: reset it, then repaint the stamps left in it
        w = (max(0, int(lo[gone, 1].min())), min(rows - 1, int(hi[gone, 1].max())),
             max(0, int(lo[gone, 0].min())), min(cols - 1, int(hi[gone, 0].max())))
        left = ~gone
        near = left & (hi[:, 1] >= w[0]) & (lo[:, 1] <= w[1]) & (hi[:, 0] >= w[2]) & \
            (lo[:, 0] <= w[3])
        if w[1] >= w[0] and w[3] >= w[2]:
            self.until[w[0]:w[1] + 1, w[2]:w[3] + 1] = -np.inf
        if near.any():
            self._paint(self.centre[near], self.radius[near], self.expiry[near], t, w)
        self.centre, self.radius = self.centre[left], self.radius[left]
        self.clear_radius, self.expiry = self.clear_radius[left], self.expiry[left]
        removed = int(gone.sum())
        self.cleared += removed
        self.version += 1
        return removed

    def blocked_at(self, xy, t: float) -> np.ndarray:
        """True where points (..., 2) lie on a cell blocked at time ``t``."""
        r, c, inside = self.grid.cell_of(xy)
        return inside & (self.until[r, c] > t)

    def blocked_nodes(self, planner: PlanningGrid, t: float) -> np.ndarray:
        """Bool per lattice node of ``planner`` (same map): on a cell blocked at ``t``."""
        return (self.until[np.ix_(planner.node_rows, planner.node_cols)] > t).reshape(-1)

    def count(self, t: float) -> int:
        """How many cells are blocked at ``t``."""
        return int((self.until > t).sum())

    def carry_over(self, old: 'ObstacleLayer', t: float) -> None:
        """Keep the stamps of ``old`` (the layer of the map this one replaces) that are still
        on at ``t``, painted on this map's cells (a map update must not forget the obstacles
        the IR and the guard found)."""
        live = old.expiry > t
        if not live.any():
            return
        self.centre = np.vstack([self.centre, old.centre[live]])
        self.radius = np.append(self.radius, old.radius[live])
        self.clear_radius = np.append(self.clear_radius, old.clear_radius[live])
        self.expiry = np.append(self.expiry, old.expiry[live])
        self._paint(old.centre[live], old.radius[live], old.expiry[live], t)
        self.version += 1

    def clear(self) -> None:
        """Forget every block."""
        self.until[:] = -np.inf
        self.centre, self.radius = np.zeros((0, 2)), np.zeros(0)
        self.clear_radius, self.expiry = np.zeros(0), np.zeros(0)
        self.version += 1


def prepare(grid: OccupancyMap, inflation_m: float, lattice_m: float) -> PlanningGrid:
    """Check the inflation against the map and prepare it (raises ConfigError if no room)."""
    pg = PlanningGrid(grid, inflation_m, lattice_m)
    if not pg.node_free.any():
        raise ConfigError(f'map {grid.name!r}: no free space keeps {inflation_m} m from '
                          'every obstacle (robot radius + clearance too large?)')
    return pg
