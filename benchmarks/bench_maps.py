"""Map loading and leg planning speed (figures, not pass/fail).

    scripts/dev.sh python benchmarks/bench_maps.py

1. A SLAM-sized map: the warehouse redrawn at 0.02 m (2010 x 1210 cells) with speckle, grey
   unknown patches and noisy walls, saved as a map_server PNG; timed: load (read + thresholds),
   prepare (clearance field, lattice graph, components) and the mapped guidance's start-up.
   Target: <= 2 s in all.
2. One leg on every shipped map (plan on the lattice + pull tight + round the corners, as
   mapped guidance does it), between random reachable points, with the lattice of the map's
   shipped parameter file (0.1 m; 0.15 m for the warehouse, which has no narrow passage), and
   the warehouse at 0.1 m too. Target: <= 50 ms on the biggest shipped map.
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import numpy as np  # noqa: E402
import yaml  # noqa: E402

from chaos_patrol import planning  # noqa: E402
from chaos_patrol.guidance import MappedConfig, MappedGuidance, WaypointConfig  # noqa: E402
from chaos_patrol.maps import load_map  # noqa: E402

INFLATION = 0.25
START = {'room': (1.0, 1.0), 'office': (1.0, 10.0), 'warehouse': (1.0, 1.5)}


def slam_like(name: str, resolution: float, folder: Path) -> Path:
    """Write a noisy, finer copy of a shipped map as PNG + YAML; return the YAML."""
    from PIL import Image
    m = load_map(f'{name}.yaml')
    rng = np.random.default_rng(5)
    x0, y0, x1, y1 = m.bounds()
    cols, rows = int((x1 - x0) / resolution), int((y1 - y0) / resolution)
    v, u = np.mgrid[0:rows, 0:cols]
    occ = m.occupied_at(np.stack([x0 + (u + 0.5) * resolution, y0 + (v + 0.5) * resolution],
                                 axis=-1))
    grey = np.where(occ, 0, 254).astype(np.uint8)
    grey[(rng.random(grey.shape) < 5e-5) & ~occ] = 0
    grey[(rng.random(grey.shape) < 0.3) & occ] = 40
    for cx, cy in rng.uniform(0, 1, (10, 2)) * (cols, rows):
        grey[int(cy):int(cy) + 60, int(cx):int(cx) + 60] = 205
    Image.fromarray(np.flipud(grey)).save(folder / 'slam.png')
    (folder / 'slam.yaml').write_text(yaml.safe_dump(
        {'image': 'slam.png', 'resolution': resolution, 'origin': [x0, y0, 0.0],
         'negate': 0, 'occupied_thresh': 0.65, 'free_thresh': 0.25}))
    return folder / 'slam.yaml'


def time_leg(guide: MappedGuidance, rng, n: int) -> list[float]:
    """Seconds to plan, pull tight and round one leg between random reachable nodes."""
    pg = guide.planner
    nodes = np.flatnonzero(guide.reachable)
    out = []
    for _ in range(n):
        a, b = pg.node_xy[rng.choice(nodes, 2)]
        t0 = time.perf_counter()
        path = pg.plan(a, b)
        legs = planning.shortcut(pg, path, guide.config.comfort_m)
        guide.route = [legs[0]] + list(legs[1:])
        guide.pts, guide.cum = legs[:1].copy(), np.zeros(1)
        while len(guide.route) >= 3:
            guide._commit(None)
        out.append(time.perf_counter() - t0)
    return out


def main() -> None:
    """Print the figures."""
    with tempfile.TemporaryDirectory() as tmp:
        path = slam_like('warehouse', 0.02, Path(tmp))
        loads, preps, starts = [], [], []
        for _ in range(3):
            t0 = time.perf_counter()
            m = load_map(path)
            t1 = time.perf_counter()
            pg = planning.PlanningGrid(m, INFLATION, 0.1)
            t2 = time.perf_counter()
            MappedGuidance(MappedConfig(), WaypointConfig(), m, INFLATION, START['warehouse'],
                           0.0, 0.2, 0.02, 5.0, pg)
            t3 = time.perf_counter()
            loads.append(t1 - t0)
            preps.append(t2 - t1)
            starts.append(t3 - t2)
        rows, cols = m.shape
        total = min(loads) + min(preps) + min(starts)
        print(f'SLAM-like map {cols} x {rows} cells at {m.resolution} m: load '
              f'{min(loads):.2f} s, prepare {min(preps):.2f} s, guidance start '
              f'{min(starts):.2f} s; total {total:.2f} s (target <= 2 s) [best of 3]')
        big = MappedGuidance(MappedConfig(), WaypointConfig(), m, INFLATION,
                             START['warehouse'], 0.0, 0.2, 0.02, 5.0, pg)
        legs = time_leg(big, np.random.default_rng(1), 30)
        print(f'  one leg there: median {1e3 * statistics.median(legs):.0f} ms, max '
              f'{1e3 * max(legs):.0f} ms (lattice {pg.node_shape[1]} x {pg.node_shape[0]})')
    for name, lattice in (('room', 0.1), ('office', 0.1), ('warehouse', 0.15),
                          ('warehouse', 0.1)):
        m = load_map(f'{name}.yaml')
        guide = MappedGuidance(MappedConfig(lattice_m=lattice), WaypointConfig(), m, INFLATION,
                               START[name], 0.0, 0.2, 0.02, 5.0)
        legs = np.array(time_leg(guide, np.random.default_rng(2), 200))
        print(f'{name:9s} lattice {lattice} m, one leg (plan + tighten + round): median '
              f'{1e3 * np.median(legs):.1f} ms, p95 {1e3 * np.quantile(legs, 0.95):.1f} ms, max '
              f'{1e3 * legs.max():.1f} ms (target <= 50 ms on the biggest)')


if __name__ == '__main__':
    main()
