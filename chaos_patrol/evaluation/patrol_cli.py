"""chaos_patrol_patrol: whole patrols headless on a map, with the closed loop and the guard.

Usage::

    chaos_patrol_patrol --map office --duration 1800 --keys 3 --out report/patrol
    chaos_patrol_patrol --params config/sim.yaml --map warehouse --controller pure_pursuit
    chaos_patrol_patrol --map room --obstacle 3.0,5.0,0.3    # an obstacle the map lacks
    chaos_patrol_patrol --map room --walker 0.2,0,5,5,20,5,5,25,9,5   # a person: stands, leaves
    chaos_patrol_patrol --map office --crossings-every 30   # people crossing in front of it

Runs :func:`chaos_patrol.evaluation.patrol.run_patrol` once per evaluation key (public,
reproducible keys; never a deployment key) and writes ``patrol.json`` (per run: collisions,
stuck events, longest standstill, guard stops, re-plans, tracking error, speed) and, unless
``--no-plots``, ``patrol_<map>_<key>.png`` (the map, the robot's path, the targets) into
``--out``. The exit status is 1 when any run collided or got stuck.
"""

from __future__ import annotations

import os

for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Sequence  # noqa: E402

import numpy as np  # noqa: E402
import yaml  # noqa: E402

from chaos_patrol.config import ConfigError  # noqa: E402
from chaos_patrol.evaluation.patrol import Walker, load_setup, run_patrol  # noqa: E402
from chaos_patrol.evaluation.security import evaluation_key  # noqa: E402
from chaos_patrol.maps import load_map  # noqa: E402
from chaos_patrol.planning import PlanningGrid  # noqa: E402
from chaos_patrol.reference import load_patrol_map  # noqa: E402

DEFAULT_PARAMS = Path(__file__).resolve().parents[2] / 'config' / 'sim.yaml'


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """Command-line options."""
    ap = argparse.ArgumentParser(prog='chaos_patrol_patrol', description=__doc__.split('\n')[0])
    ap.add_argument('--params', action='append', default=[],
                    help='ROS parameter file(s), later ones win (default: config/sim.yaml)')
    ap.add_argument('--map', help='map for the reference and the simulated world, e.g. '
                                  'office or a map_server YAML (default: the parameter files\')')
    ap.add_argument('--start', help='start pose x,y,yaw [m, m, rad] (default: the sim base\'s)')
    ap.add_argument('--duration', type=float, default=600.0, help='seconds per patrol')
    ap.add_argument('--keys', type=int, default=1, help='number of evaluation keys')
    ap.add_argument('--first-key', type=int, default=0, help='index of the first key')
    ap.add_argument('--controller', default='', help='controller (default: the files\')')
    ap.add_argument('--obstacle', action='append', default=[], metavar='X,Y,R',
                    help='a round obstacle in the simulated world only (repeatable)')
    ap.add_argument('--walker', action='append', default=[], metavar='R,T,X,Y,T,X,Y',
                    help='a round obstacle of radius R moving through (t, x, y) keypoints, '
                         'there from the first time to the last only (repeatable)')
    ap.add_argument('--crossings-every', type=float, default=0.0, metavar='S',
                    help='every S seconds a person steps out 1.2 m ahead of the robot and '
                         'walks across its way at 1 m/s (0: never)')
    ap.add_argument('--set', action='append', default=[], metavar='SECTION.KEY=VALUE',
                    help='override, e.g. reference.mapped.hold_s=3.0 (repeatable)')
    ap.add_argument('--out', default='report/patrol', help='output folder')
    ap.add_argument('--no-plots', action='store_true', help='skip the PNGs')
    return ap.parse_args(argv)


def _changes(args) -> dict:
    changes: dict = {}

    def put(dotted: str, value) -> None:
        node = changes
        parts = dotted.split('.')
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value

    if args.map:
        put('reference.map.yaml_file', args.map)
        put('ranging.map_yaml', args.map)
    circles = []
    for text in args.obstacle:
        try:
            x, y, r = (float(v) for v in text.split(','))
        except ValueError:
            raise ConfigError(f'--obstacle {text!r}: expected X,Y,R') from None
        circles += [x, y, r]
    if circles:
        put('ranging.circle_obstacles', circles)
    for text in args.set:
        if '=' not in text:
            raise ConfigError(f'--set {text!r}: expected SECTION.KEY=VALUE')
        name, value = text.split('=', 1)
        put(name.strip(), yaml.safe_load(value))
    return changes


def plot(path: Path, grid, result, title: str) -> None:
    """Draw the map, the robot's path, its collisions and the targets."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    x0, y0, x1, y1 = grid.bounds()
    fig, ax = plt.subplots(figsize=(10, 10 * (y1 - y0) / max(x1 - x0, 1e-9) + 0.8))
    ax.imshow(grid.occupied, origin='lower', extent=(x0, x1, y0, y1), cmap='Greys',
              interpolation='nearest', alpha=0.8)
    ax.plot(result.pose[:, 0], result.pose[:, 1], '-', color='tab:blue', lw=0.6,
            label='robot')
    for t in grid.targets:
        ax.plot(t.x, t.y, '*' if t.kind == 'asset' else 's', color='tab:red', ms=10)
        ax.annotate(t.name, (t.x, t.y), fontsize=7, xytext=(3, 3), textcoords='offset points')
    ax.set_title(title)
    ax.set_xlabel('x [m] (map frame)')
    ax.set_ylabel('y [m]')
    ax.set_aspect('equal')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``chaos_patrol_patrol``."""
    args = parse_args(argv)
    try:
        setup = load_setup(args.params or [DEFAULT_PARAMS], _changes(args))
        if args.start:
            start = tuple(float(v) for v in args.start.split(','))
            if len(start) != 3:
                raise ConfigError(f'--start {args.start!r}: expected X,Y,YAW')
            setup = type(setup)(**{**setup.__dict__, 'start': start})
        walkers = tuple(Walker.parse(text) for text in args.walker)
        if args.crossings_every < 0.0:
            raise ConfigError(f'--crossings-every: must be >= 0, got {args.crossings_every}')
        every = args.crossings_every
        crossings = tuple(np.arange(every, args.duration, every)) if every > 0.0 else ()
        if args.keys < 1 or args.duration <= 0.0:
            raise ConfigError('--keys must be >= 1 and --duration > 0')
        grid = load_patrol_map(setup.reference)
        world = load_map(setup.ranging.map_yaml) if setup.ranging.map_yaml else grid
        prepared = PlanningGrid(grid, setup.reference.map.inflation_m,
                                setup.reference.mapped.lattice_m)
    except ConfigError as exc:
        print(f'chaos_patrol_patrol: {exc}', file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs = []
    bad = False
    for index in range(args.first_key, args.first_key + args.keys):
        try:
            result = run_patrol(setup, evaluation_key(0, index, 'patrol'), args.duration,
                                args.controller, seed=index, grid=grid, prepared=prepared,
                                walkers=walkers, crossings=crossings)
        except ConfigError as exc:
            print(f'chaos_patrol_patrol: {exc}', file=sys.stderr)
            return 2
        summary = {'map': grid.name, 'key': index,
                   'controller': args.controller or setup.control.controller,
                   **result.summary()}
        runs.append(summary)
        bad |= summary['collisions'] > 0 or summary['stuck_events'] > 0
        print(json.dumps(summary), flush=True)
        if not args.no_plots:
            plot(out / f'patrol_{grid.name}_{index}.png', world, result,
                 f'{grid.name}, key {index}: {args.duration:g} s, '
                 f'{summary["collisions"]} collisions, {summary["stuck_events"]} stuck')
    (out / 'patrol.json').write_text(json.dumps({'runs': runs}, indent=2))
    return 1 if bad else 0


if __name__ == '__main__':
    raise SystemExit(main())
