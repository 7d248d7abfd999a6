"""Cost of one IR update of mapped guidance, with ray clearing (figures, not pass/fail).

    scripts/dev.sh python benchmarks/bench_clearing.py

On the office map (the largest shipped; 600 x 400 cells), the obstacle layer is filled with
N stamps of IR obstacles (0.15 m, blocking 0.4 m) around the robot's corridor, then
``MappedGuidance.sense`` is timed for one set of 8 readings at a time, from poses along the
corridor, in three cases:

* ``quiet``: all readings +inf through free space the stamps are not in (the clearing test
  runs over every stamp, nothing is cleared or marked);
* ``mark``: 2 of the 8 readings hit something new (two stamps added or refreshed);
* ``clear``: the readings see through stamps (each call clears some, and the cells are
  rebuilt from the stamps left); the cleared stamps are put back between calls.

Then the same inside a headless patrol: 300 s on the office with its three obstacles the map
lacks and five people crossing the corridor, every ``sense`` call timed, with ``ir_clearing``
off and on in the same run (the ratio is the cost of clearing).

Each call is timed twice: wall time (perf_counter) and the thread's CPU time
(thread_time), which leaves out the time the process waits for a core. On this shared
machine the wall time's tail is the scheduler's, not the code's.

reference_node calls ``sense`` at the sensor rate (20 Hz). Target: well under 1 ms a call.
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import numpy as np  # noqa: E402

from chaos_patrol.guidance import MappedConfig, MappedGuidance, WaypointConfig  # noqa: E402
from chaos_patrol.maps import load_map  # noqa: E402

INFLATION = 0.25
MAX_RANGE = 0.8


def guidance(grid) -> MappedGuidance:
    return MappedGuidance(MappedConfig(), WaypointConfig(), grid, INFLATION, (1.0, 10.0), 0.0,
                          0.2, 0.02, 4.0)


def fill(g: MappedGuidance, n: int, rng) -> None:
    """n clearable IR stamps in the corridor's south half and the offices south of it."""
    c = g.config
    centres = np.column_stack([rng.uniform(2.0, 28.0, n), rng.uniform(6.0, 9.4, n)])
    g.layer.mark(centres, c.ir_obstacle_radius_m + INFLATION, 1e6, 0.0, c.ir_obstacle_radius_m)


def timed(g: MappedGuidance, cases, repeat: int) -> tuple[list[float], list[float]]:
    wall, cpu = [], []
    for _ in range(repeat):
        for pose, ranges, before in cases:
            if before is not None:
                before()
            t0, c0 = time.perf_counter(), time.thread_time()
            g.sense(1.0, pose, ranges, MAX_RANGE)
            cpu.append(time.thread_time() - c0)
            wall.append(time.perf_counter() - t0)
    return wall, cpu


def figures(seconds: list[float]) -> str:
    ms = sorted(1e3 * v for v in seconds)
    return f'{statistics.median(ms):.3f} / {ms[int(0.99 * len(ms))]:.3f} / {ms[-1]:.3f}'


def main() -> None:
    grid = load_map('office.yaml')
    rng = np.random.default_rng(3)
    print(f'office {grid.shape[1]} x {grid.shape[0]} cells; sense() per call [ms], '
          'median / p99 / max, wall | CPU')
    for n in (100, 300, 600):
        g = guidance(grid)
        fill(g, n, rng)
        # quiet: heading east along y = 10.6 (north of every stamp); +inf everywhere
        poses = [np.array([x, 10.6, 0.0]) for x in np.linspace(3.0, 27.0, 50)]
        quiet = [(p, np.full(8, np.inf), None) for p in poses]
        hits = np.full(8, np.inf)
        hits[[0, 1]] = 0.5             # the two forward beams see something 0.5 m ahead
        mark = [(p, hits, None) for p in poses]
        # clear: facing south at y = 9.6, the forward beams run through the stamps
        snapshot = (g.layer.centre.copy(), g.layer.radius.copy(),
                    g.layer.clear_radius.copy(), g.layer.expiry.copy())

        def restore():
            layer = g.layer
            if len(layer) < n:
                layer.clear()
                layer.mark(snapshot[0], snapshot[1], 1e6, 0.0, snapshot[2])

        south = [(np.array([x, 9.6, -np.pi / 2]), np.full(8, np.inf), restore)
                 for x in np.linspace(3.0, 27.0, 50)]
        for name, cases in (('quiet', quiet), ('mark', mark), ('clear', south)):
            if name == 'mark':
                g = guidance(grid)
                fill(g, n, np.random.default_rng(3))
            if name == 'clear':
                g.layer.clear()
                g.layer.mark(snapshot[0], snapshot[1], 1e6, 0.0, snapshot[2])
            before = g.layer.cleared
            wall, cpu = timed(g, cases, 10)
            extra = f', {(g.layer.cleared - before) / len(wall):.1f} stamps cleared a call' \
                if name == 'clear' else ''
            print(f'  {n:4d} stamps, {name:5s}: {figures(wall)} | {figures(cpu)}{extra}')


def in_a_patrol() -> None:
    from chaos_patrol.evaluation.patrol import Walker, load_setup, run_patrol
    from chaos_patrol.evaluation.security import evaluation_key
    root = Path(__file__).resolve().parents[1] / 'config'
    people = tuple(Walker(0.2, ((t0, x, 9.3), (t0 + 4.0, x, 10.7)))
                   for t0, x in zip(range(20, 300, 55), (2.5, 5.2, 7.9, 10.6, 13.3)))
    real = MappedGuidance.sense
    calls: list[tuple[float, float, bool]] = []

    def timed_sense(self, *args, **kwargs):
        cleared = self.layer.cleared
        t0, c0 = time.perf_counter(), time.thread_time()
        real(self, *args, **kwargs)
        calls.append((time.perf_counter() - t0, time.thread_time() - c0,
                      self.layer.cleared > cleared))

    MappedGuidance.sense = timed_sense
    try:
        print('in a 300 s office patrol (3 obstacles, 5 people), sense() per call [ms], '
              'median / p99 / max, wall | CPU')
        for clearing in (False, True):
            calls.clear()
            setup = load_setup([root / 'sim.yaml', root / 'sim_office.yaml'], {
                'reference': {'mapped': {'ir_clearing': clearing}},
                'ranging': {'circle_obstacles': [12.0, 10.0, 0.3, 15.2, 8.4, 0.35,
                                                 21.0, 10.3, 0.25]}})
            result = run_patrol(setup, evaluation_key(0, 0, 'patrol'), 300.0, 'pure_pursuit',
                                walkers=people)
            wall, cpu, cleared = zip(*calls)
            print(f'  ir_clearing {str(clearing):5s}: {figures(wall)} | {figures(cpu)} over '
                  f'{len(wall)} calls (stamps cleared: {result.ir_cleared}, mean blocked '
                  f'cells {result.blocked_cells.mean():.0f})')
            if any(cleared):
                print('    the calls that cleared: ' + figures(
                    [w for w, c in zip(wall, cleared) if c]) + ' | ' + figures(
                    [u for u, c in zip(cpu, cleared) if c]))
    finally:
        MappedGuidance.sense = real


if __name__ == '__main__':
    main()
    in_a_patrol()
