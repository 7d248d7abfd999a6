"""Floors drawn at random for the map tests, so no node or planner can have them from a file."""

import numpy as np

from chaos_patrol.maps import OccupancyMap

INFLATION = 0.25
RES = 0.05


def random_rooms(rng: np.random.Generator, width_m=12.0, height_m=8.0):
    """A walled floor: a dividing wall with a 1 m door at a random place, and random boxes;
    the corner (1, 1) from the origin stays free (the dock). Returns the map and the dock."""
    rows, cols = int(round(height_m / RES)), int(round(width_m / RES))
    occ = np.zeros((rows, cols), dtype=bool)
    occ[:2, :] = occ[-2:, :] = occ[:, :2] = occ[:, -2:] = True
    wall = int(rng.uniform(4.0, 8.0) / RES)
    door = rng.uniform(1.5, height_m - 1.5)
    occ[:, wall:wall + 2] = True
    occ[int((door - 0.5) / RES):int((door + 0.5) / RES), wall:wall + 2] = False
    placed = 0
    while placed < 5:
        w, h = rng.uniform(0.3, 0.9, size=2)
        x, y = rng.uniform(0.5, width_m - 1.5), rng.uniform(0.5, height_m - 1.5)
        if np.hypot(x - 1.0, y - 1.0) < 2.0 or np.hypot(x - wall * RES, y - door) < 2.0:
            continue
        occ[int(y / RES):int((y + h) / RES), int(x / RES):int((x + w) / RES)] = True
        placed += 1
    origin = (float(rng.uniform(-5.0, 5.0)), float(rng.uniform(-5.0, 5.0)), 0.0)
    grid = OccupancyMap(occ, RES, origin, name='random rooms')
    return grid, np.array(origin[:2]) + 1.0


def along(route: np.ndarray, s_m: float) -> np.ndarray:
    """The point ``s_m`` along a polyline (its end if shorter)."""
    seg = np.hypot(*np.diff(route, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s_m = min(s_m, cum[-1])
    k = min(int(np.searchsorted(cum, s_m, side='right')), len(route) - 1)
    f = (s_m - cum[k - 1]) / max(seg[k - 1], 1e-12)
    return route[k - 1] + f * (route[k] - route[k - 1])
