"""What one robot can protect at all: physical bounds on the weakest-target capture probability.

An attack of ``D`` seconds on target k that starts at time s is caught only if the robot
enters the *detection disc* of k (within ``radius_m``) during [s, s + D]. At speed ``v`` it
travels at most ``L = v D`` in that time. Distances are geodesic: along the planning lattice of
the inflated free space (the robot's centre never leaves it), 8-connected, each edge costing
its length, divided by :data:`OCTILE_STRETCH` (the most an 8-connected path can exceed the
straight line), so that they never exceed the true any-angle distance in open space. Two
bounds hold for *every* patrol of one robot:

**Reach.** Let ``R_k(p)`` be the geodesic distance from p to the nearest free point of the
detection disc of k. An intruder who sees the robot at p with ``R_k(p) > L`` cannot be caught
at k. Let ``f_k`` be the fraction of time the robot spends where target k is out of reach. An
intruder who attacks at a fraction ``alpha`` of the instants (``attack_fraction``), the
out-of-reach ones first, is caught at k with probability at most ``max(0, 1 - f_k / alpha)``.
Whatever the patrol, ``max_k f_k >= f*``, the value of the linear programme

    f* = min over distributions w of positions  max_k  sum_p w_p [R_k(p) > L],

so the weakest-target capture probability against this intruder is at most
``max(0, 1 - f* / alpha)``. If no free point has every target within reach, every position
leaves at least one target out of reach and ``f* >= 1 / K`` (the lead's argument; the LP
is the tight form of it): with ``alpha <= f*`` the weakest target's figure is 0 for every
patrol.

**Visits.** A path of length L meets at most ``m(L)`` detection discs, where ``m(L)`` is the
largest number of discs that can be ordered so that the sum of the geodesic distances between
consecutive discs (point to point, the closest pair) is at most L. Summed over the targets,
the probability that an attack from a random instant is caught is then at most ``m(L)``, so
even blind timing at the weakest target is caught with probability at most ``m(L) / K``, and
so is the typical target (the mean over targets) against any intruder.

The reach intruder is an ideal one: it knows the robot's position exactly and measures
geodesic distances. The intruders of :mod:`.intruders` see the position with noise and use
straight-line distances, so a measured figure can exceed the reach bound; it cannot exceed
the visit bound in expectation.

Pure numpy/scipy; no ROS.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from chaos_patrol.planning import PlanningGrid

#: largest ratio of an 8-connected lattice path to the straight line it follows,
#: sqrt(4 - 2 sqrt(2)) (at 22.5 degrees)
OCTILE_STRETCH = math.sqrt(4.0 - 2.0 * math.sqrt(2.0))


def length_graph(planner: PlanningGrid) -> csr_matrix:
    """The planner's lattice with each edge costing its length (no clearance penalty) [m]."""
    g = planner.graph.tocoo()
    length = np.hypot(*(planner.node_xy[g.row] - planner.node_xy[g.col]).T)
    return csr_matrix((length, (g.row, g.col)), shape=g.shape)


def disc_nodes(planner: PlanningGrid, nodes: np.ndarray, targets: np.ndarray,
               radius_m: float) -> list[np.ndarray]:
    """Per target, the lattice nodes of ``nodes`` within ``radius_m`` of it (may be empty)."""
    xy = planner.node_xy[nodes]
    return [nodes[np.hypot(*(xy - t).T) <= radius_m] for t in np.asarray(targets, float)]


def reach_distances(planner: PlanningGrid, nodes: np.ndarray, targets: np.ndarray,
                    radius_m: float) -> np.ndarray:
    """Geodesic distance from each node of ``nodes`` to each target's detection disc, (K, n).

    Lattice lengths divided by :data:`OCTILE_STRETCH`; a free point lies within half a
    lattice diagonal of a node, so the discs are widened and the distances shortened by that
    much (:func:`snap_slack`). inf where the disc holds no node of ``nodes``.
    """
    graph = length_graph(planner)
    slack = snap_slack(planner)
    out = np.full((len(targets), len(nodes)), np.inf)
    for k, sources in enumerate(disc_nodes(planner, nodes, targets, radius_m + slack)):
        if len(sources):
            d = dijkstra(graph, directed=False, indices=sources, min_only=True)
            out[k] = np.maximum(d[nodes] / OCTILE_STRETCH - slack, 0.0)
    return out


def snap_slack(planner: PlanningGrid) -> float:
    """Half the diagonal of a lattice cell: how far a free point can be from its node [m]."""
    return planner.lattice_m * math.sqrt(0.5)


def disc_to_disc(planner: PlanningGrid, nodes: np.ndarray, targets: np.ndarray,
                 radius_m: float) -> np.ndarray:
    """Geodesic distance between the closest points of each pair of detection discs, (K, K)."""
    reach = reach_distances(planner, nodes, targets, radius_m)
    discs = disc_nodes(planner, nodes, targets, radius_m + snap_slack(planner))
    where = {int(n): i for i, n in enumerate(nodes)}
    k = len(targets)
    out = np.full((k, k), np.inf)
    for j, members in enumerate(discs):
        cols = [where[int(n)] for n in members]
        if cols:
            out[:, j] = reach[:, cols].min(axis=1)
    return np.minimum(out, out.T)


def least_unreachable_fraction(out_of_reach: np.ndarray) -> tuple[float, np.ndarray]:
    """The LP value ``f*`` and an optimal position distribution over the columns.

    ``out_of_reach`` is bool (K, n): target k out of reach from position j. Returns ``f*``,
    the least possible largest fraction of time any target spends out of reach, and the
    weights (n,) that attain it.
    """
    k, n = out_of_reach.shape
    patterns, inverse = np.unique(out_of_reach.T, axis=0, return_inverse=True)
    inverse = np.asarray(inverse).reshape(-1)
    p = len(patterns)
    # variables: weights of the patterns, then z; minimise z
    c = np.zeros(p + 1)
    c[-1] = 1.0
    a_ub = np.hstack([patterns.T.astype(float), -np.ones((k, 1))])
    a_eq = np.append(np.ones(p), 0.0)[None, :]
    res = linprog(c, A_ub=a_ub, b_ub=np.zeros(k), A_eq=a_eq, b_eq=[1.0],
                  bounds=[(0.0, None)] * p + [(None, None)], method='highs')
    if not res.success:  # pragma: no cover - a feasible bounded LP always solves
        raise RuntimeError(f'linprog failed: {res.message}')
    w = np.zeros(n)
    first = np.array([np.flatnonzero(inverse == i)[0] for i in range(p)])
    w[first] = res.x[:p]
    return float(max(res.fun, 0.0)), w


def most_discs(distances: np.ndarray, budget_m: float) -> int:
    """Largest number of discs a path of length ``budget_m`` can meet, ``m(L)``.

    ``distances`` (K, K) are the disc-to-disc distances; a path meeting discs i1, ..., im in
    that order is at least as long as the sum of consecutive distances. Exact over all
    orders (dynamic programme over subsets, K <= 16).
    """
    k = len(distances)
    if k == 0:
        return 0
    if k > 16:
        raise ValueError(f'most_discs: {k} targets; at most 16 supported')
    size = 1 << k
    best = np.full((size, k), np.inf)
    for i in range(k):
        best[1 << i, i] = 0.0
    most = 1
    for subset in range(1, size):
        row = best[subset]
        ends = np.flatnonzero(np.isfinite(row) & (row <= budget_m + 1e-9))
        if not len(ends):
            continue
        most = max(most, bin(subset).count('1'))
        for j in range(k):
            if subset & (1 << j):
                continue
            cost = np.min(row[ends] + distances[ends, j])
            nxt = subset | (1 << j)
            if cost < best[nxt, j]:
                best[nxt, j] = cost
    return most


def most_discs_brute_force(distances: np.ndarray, budget_m: float) -> int:
    """:func:`most_discs` by trying every ordered subset (for tests; K <= 7)."""
    k = len(distances)
    most = 1 if k else 0
    for m in range(2, k + 1):
        for order in itertools.permutations(range(k), m):
            if sum(distances[a, b] for a, b in zip(order, order[1:])) <= budget_m + 1e-9:
                most = m
                break
    return most


@dataclass(frozen=True)
class Bound:
    """The physical bounds of one map and attack duration (see the module docstring)."""

    attack_s: float
    budget_m: float                 # v D [m]
    all_in_reach: bool              # some free point has every target within reach
    least_unreachable: float        # f*
    reach_bound: float              # max(0, 1 - f* / alpha)
    most_discs: int                 # m(v D)
    visit_bound: float              # m / K

    @property
    def bound(self) -> float:
        """The tighter of the two bounds on the weakest-target capture probability."""
        return min(self.reach_bound, self.visit_bound)


def bounds(planner: PlanningGrid, nodes: np.ndarray, targets: np.ndarray, radius_m: float,
           speed_mps: float, attack_durations_s, attack_fraction: float) -> list[Bound]:
    """Both bounds for each attack duration, on the reachable ``nodes`` of ``planner``."""
    reach = reach_distances(planner, nodes, targets, radius_m)
    pair = disc_to_disc(planner, nodes, targets, radius_m)
    k = len(targets)
    out = []
    for d in attack_durations_s:
        budget = speed_mps * float(d)
        away = reach > budget
        f, _ = least_unreachable_fraction(away)
        m = most_discs(pair, budget)
        out.append(Bound(float(d), budget, bool((~away).all(axis=0).any()), f,
                         max(0.0, 1.0 - f / attack_fraction), m, m / k))
    return out
