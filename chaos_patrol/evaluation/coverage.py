"""Coverage, idleness and occupancy entropy of a patrol track on a grid of footprint cells.

The patrol rectangle ``[x0, x0 + width] x [y0, y0 + height]`` is divided into square cells
of the robot's footprint; a cell is *visited* at every sample whose position lies in it. On a
map only the cells the robot can reach count (``reachable``, e.g. from
:func:`.patrol_space.MapSpace.coverage_grid`): coverage and idleness are those of the
reachable free space. Pure numpy; no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Grid:
    """A grid of square cells over ``[x0_m, x0_m + width_m] x [y0_m, y0_m + height_m]``.

    ``reachable``, if given, is a bool array of :attr:`shape` (x index first): only those
    cells count, numbered 0 .. n_cells - 1 in row-major order.
    """

    width_m: float
    height_m: float
    cell_m: float
    x0_m: float = 0.0
    y0_m: float = 0.0
    reachable: np.ndarray | None = field(default=None, compare=False, repr=False)

    def __post_init__(self):
        for name in ('width_m', 'height_m', 'cell_m'):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f'{name}: expected a finite value > 0, got {value!r}')
        nx, ny = self.shape
        if self.reachable is None:
            number = np.arange(nx * ny)
        else:
            mask = np.asarray(self.reachable, dtype=bool)
            if mask.shape != (nx, ny):
                raise ValueError(f'reachable: expected shape {(nx, ny)}, got {mask.shape}')
            if not mask.any():
                raise ValueError('reachable: no cell is reachable')
            flat = mask.reshape(-1)
            number = np.where(flat, np.cumsum(flat) - 1, -1)
        object.__setattr__(self, '_number', number)

    @property
    def shape(self) -> tuple[int, int]:
        """Number of cells along x and y (a partial last cell counts as a cell)."""
        return (int(np.ceil(self.width_m / self.cell_m - 1e-9)),
                int(np.ceil(self.height_m / self.cell_m - 1e-9)))

    @property
    def n_cells(self) -> int:
        """Number of cells that count (all, or the reachable ones)."""
        return int(self._number.max()) + 1

    def cell_index(self, xy: np.ndarray) -> np.ndarray:
        """Cell number of each position, shape (n,); -1 outside the area or unreachable."""
        nx, ny = self.shape
        rel = np.asarray(xy, dtype=float) - np.array([self.x0_m, self.y0_m])
        ij = np.floor(rel / self.cell_m).astype(np.int64)
        inside = (ij[:, 0] >= 0) & (ij[:, 0] < nx) & (ij[:, 1] >= 0) & (ij[:, 1] < ny)
        flat = np.where(inside, ij[:, 0] * ny + ij[:, 1], 0)
        return np.where(inside, self._number[flat], -1)


def coverage_curve(t: np.ndarray, xy: np.ndarray, grid: Grid,
                   times: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Fraction of cells visited at least once up to each time.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Sample times [s], increasing.
    xy : ndarray, shape (n, 2)
        Positions [m].
    grid
        The cell grid.
    times : ndarray, optional
        Where to evaluate; default ``t``.

    Returns
    -------
    times : ndarray, shape (m,)
    fraction : ndarray, shape (m,)
        Covered fraction in [0, 1].
    """
    cells = grid.cell_index(xy)
    first = np.full(grid.n_cells, np.inf)
    ok = cells >= 0
    np.minimum.at(first, cells[ok], t[ok])
    times = t if times is None else np.asarray(times, dtype=float)
    first_sorted = np.sort(first[np.isfinite(first)])
    counts = np.searchsorted(first_sorted, times, side='right')
    return times, counts / grid.n_cells


def coverage(xy: np.ndarray, grid: Grid) -> float:
    """Fraction of cells visited at least once by the whole track."""
    cells = grid.cell_index(xy)
    return float(np.unique(cells[cells >= 0]).size) / grid.n_cells


def idleness(t: np.ndarray, xy: np.ndarray, grid: Grid, t_start: float | None = None
             ) -> tuple[float, float]:
    """Time-averaged mean and worst idleness over all cells [s].

    The idleness of a cell at time ``s`` is the time since its last visit, counted from
    ``t_start`` (default ``t[0]``) for a cell not yet visited. The track is taken as sampled:
    a cell is visited at the sample instants whose position lies in it.

    Returns
    -------
    mean : float
        Average over cells and over ``[t_start, t[-1]]`` of the idleness.
    worst : float
        Largest idleness reached by any cell in that interval.
    """
    t = np.asarray(t, dtype=float)
    t0 = float(t[0] if t_start is None else t_start)
    t1 = float(t[-1])
    span = t1 - t0
    if span <= 0:
        return 0.0, 0.0
    cells = grid.cell_index(xy)
    ok = cells >= 0
    c, s = cells[ok], t[ok]
    order = np.lexsort((s, c))
    c, s = c[order], s[order]
    # Gaps between consecutive visits of the same cell, plus the first and last gaps.
    new_cell = np.concatenate([[True], c[1:] != c[:-1]])
    last_of_cell = np.concatenate([c[1:] != c[:-1], [True]])
    prev = np.where(new_cell, t0, np.concatenate([[t0], s[:-1]]))
    gaps = s - prev
    tail = t1 - s[last_of_cell]
    n_unvisited = grid.n_cells - np.unique(c).size
    # The integral of idleness over a gap of length g is g^2 / 2.
    area = 0.5 * (np.sum(gaps ** 2) + np.sum(tail ** 2) + n_unvisited * span ** 2)
    worst = max(float(gaps.max(initial=0.0)), float(tail.max(initial=0.0)),
                span if n_unvisited else 0.0)
    return float(area / (grid.n_cells * span)), worst


def occupancy_entropy(xy: np.ndarray, grid: Grid, normalised: bool = True) -> float:
    """Shannon entropy of the fraction of samples spent in each cell.

    With ``normalised`` the entropy is divided by ``log(n_cells)``, so 1 means the track spent
    equal time in every cell and 0 that it never left one cell. In nats otherwise.
    """
    cells = grid.cell_index(xy)
    counts = np.bincount(cells[cells >= 0], minlength=grid.n_cells).astype(float)
    total = counts.sum()
    if total == 0:
        return 0.0
    p = counts[counts > 0] / total
    h = float(-np.sum(p * np.log(p)))
    if normalised:
        return h / np.log(grid.n_cells) if grid.n_cells > 1 else 0.0
    return h
