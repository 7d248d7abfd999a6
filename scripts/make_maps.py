#!/usr/bin/env python3
"""Draw the shipped patrol maps into config/maps/ (deterministic: same files every run).

    scripts/dev.sh python scripts/make_maps.py [--out config/maps]

Each map is a Nav2 map_server pair (``<name>.yaml`` + ``<name>.pgm``, 0.05 m cells, walls
0.1 m thick) with the targets of the security evaluation in its YAML:

* ``room``: the 10 x 10 m room of config/sim.yaml with its round obstacle at (6, 4);
* ``office``: a 30 x 20 m floor, a 2 m corridor along its middle, ten offices with 0.8 m doors,
  desks, a server room and two entrances;
* ``warehouse``: 40 x 24 m, two blocks of shelf rows with 2 m aisles and a cross aisle,
  loading-dock doors.

test/test_maps.py checks that the shipped files are what this script writes.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from chaos_patrol.maps import OccupancyMap, Target, save_map

RESOLUTION = 0.05
WALL = 0.1


class Canvas:
    """An occupancy grid covering [0, width] x [0, height] plus a wall's width all round."""

    def __init__(self, width: float, height: float, name: str):
        self.width, self.height, self.name = width, height, name
        self.cols = int(round((width + 2 * WALL) / RESOLUTION))
        self.rows = int(round((height + 2 * WALL) / RESOLUTION))
        self.occ = np.zeros((self.rows, self.cols), dtype=bool)
        v, u = np.mgrid[0:self.rows, 0:self.cols]
        self.x = (u + 0.5) * RESOLUTION - WALL
        self.y = (v + 0.5) * RESOLUTION - WALL
        self.box(-WALL, -WALL, width + WALL, height + WALL)
        self.clear(0.0, 0.0, width, height)

    def box(self, x0, y0, x1, y1):
        """Fill the axis-aligned box [x0, x1] x [y0, y1]."""
        self.occ |= (self.x >= x0) & (self.x <= x1) & (self.y >= y0) & (self.y <= y1)

    def clear(self, x0, y0, x1, y1):
        """Empty the box (a door, or the inside of the outer wall)."""
        self.occ &= ~((self.x > x0) & (self.x < x1) & (self.y > y0) & (self.y < y1))

    def circle(self, cx, cy, r):
        """Fill a disc."""
        self.occ |= np.hypot(self.x - cx, self.y - cy) <= r

    def wall_x(self, y, x0, x1):
        """A wall along x at height y."""
        self.box(x0, y - WALL / 2, x1, y + WALL / 2)

    def wall_y(self, x, y0, y1):
        """A wall along y at abscissa x."""
        self.box(x - WALL / 2, y0, x + WALL / 2, y1)

    def done(self, targets) -> OccupancyMap:
        """The finished map, origin at (-WALL, -WALL)."""
        return OccupancyMap(self.occ, RESOLUTION, (-WALL, -WALL, 0.0), tuple(targets),
                            self.name)


def room() -> OccupancyMap:
    """The 10 x 10 m room of config/sim.yaml: one round obstacle r = 0.3 m at (6, 4)."""
    c = Canvas(10.0, 10.0, 'room')
    c.circle(6.0, 4.0, 0.3)
    return c.done([
        Target('door', 5.0, 0.5, 'door'),
        Target('safe', 6.0, 4.8, 'asset'),
        Target('desk', 2.0, 8.0, 'asset'),
        Target('cabinet', 8.6, 8.6, 'asset'),
        Target('window', 9.4, 2.0, 'door'),
    ])


def office() -> OccupancyMap:
    """30 x 20 m: corridor y in [9, 11], five offices north and south, 0.8 m doors."""
    c = Canvas(30.0, 20.0, 'office')
    c.wall_x(9.0, 0.0, 30.0)
    c.wall_x(11.0, 0.0, 30.0)
    door = 0.8
    targets = []
    for i in range(5):
        x0, x1 = 6.0 * i, 6.0 * (i + 1)
        if i:
            c.wall_y(x0, 0.0, 9.0)
            c.wall_y(x0, 11.0, 20.0)
        # doors into the south and north offices, off-centre like real ones
        ds, dn = x0 + 1.0 + 0.9 * i, x1 - 1.8 - 0.5 * i
        c.clear(ds, 9.0 - WALL, ds + door, 9.0 + WALL)
        c.clear(dn, 11.0 - WALL, dn + door, 11.0 + WALL)
        # two desks per office, against the outer wall
        c.box(x0 + 0.8, 0.0, x0 + 2.4, 0.8)
        c.box(x1 - 2.4, 19.2, x1 - 0.8, 20.0)
        c.box(x0 + 3.4, 4.0, x0 + 4.6, 5.0)
        c.box(x0 + 1.4, 14.5, x0 + 2.6, 15.5)
    # entrances at both corridor ends
    c.clear(-WALL - 0.01, 9.6, 0.01, 10.4)
    c.box(-WALL, 9.6, 0.0, 10.4)          # closed glass door: a door, not a passage
    c.clear(30.0 - 0.01, 9.5, 30.0 + WALL + 0.01, 10.5)
    c.box(30.0, 9.5, 30.0 + WALL, 10.5)
    # server room (south-east office): racks
    for k in range(3):
        c.box(25.0 + 1.2 * k, 2.0, 25.5 + 1.2 * k, 6.0)
    targets += [
        Target('west_entrance', 0.6, 10.0, 'door'),
        Target('east_entrance', 29.4, 10.0, 'door'),
        Target('server_room', 26.6, 7.0, 'asset'),
        Target('office_1_desk', 4.0, 5.8, 'asset'),
        Target('office_3_door', 13.8, 8.3, 'door'),
        Target('office_6_desk', 2.0, 16.3, 'asset'),
        Target('office_8_door', 15.6, 11.7, 'door'),
        Target('office_10_safe', 28.5, 14.0, 'asset'),
    ]
    return c.done(targets)


def warehouse() -> OccupancyMap:
    """40 x 24 m: two blocks of eight shelf rows (1 m deep, 2 m aisles), a cross aisle."""
    c = Canvas(40.0, 24.0, 'warehouse')
    for block_x0 in (3.0, 22.0):
        for k in range(5):
            y0 = 3.0 + 3.6 * k
            c.box(block_x0, y0, block_x0 + 15.0, y0 + 1.0)
    # pillars in the cross aisle
    for x in (10.0, 30.0):
        c.circle(x, 21.5, 0.25)
    # loading docks on the south wall are closed roller doors
    for x in (8.0, 20.0, 32.0):
        c.clear(x - 1.5, -WALL - 0.01, x + 1.5, 0.01)
        c.box(x - 1.5, -WALL, x + 1.5, 0.0)
    targets = [
        Target('dock_1', 8.0, 0.7, 'door'),
        Target('dock_2', 20.0, 0.7, 'door'),
        Target('dock_3', 32.0, 0.7, 'door'),
        Target('high_value_cage', 37.5, 12.0, 'asset'),
        Target('shelf_a3', 10.0, 11.4, 'asset'),
        Target('shelf_b5', 29.0, 18.6, 'asset'),
        Target('office_door', 1.0, 22.0, 'door'),
    ]
    return c.done(targets)


MAPS = {'room': room, 'office': office, 'warehouse': warehouse}


def main(argv=None) -> int:
    """Write every map (or the ones named) into ``--out``."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--out', default=str(Path(__file__).resolve().parents[1] / 'config' /
                                         'maps'))
    ap.add_argument('names', nargs='*', help=f'maps to write (default: all of {sorted(MAPS)})')
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name in args.names or sorted(MAPS):
        if name not in MAPS:
            ap.error(f'unknown map {name!r}; have {sorted(MAPS)}')
        grid = MAPS[name]()
        save_map(grid, out / f'{name}.yaml')
        rows, cols = grid.shape
        print(f'{out / name}.yaml: {cols} x {rows} cells, {len(grid.targets)} targets, '
              f'{math.fsum(~grid.occupied.ravel()) * RESOLUTION ** 2:.0f} m^2 free')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
