"""Security of the patrol on the shipped maps: weakest-target capture probability, coverage.

The adversarial-patrolling view (Agmon, Kaminka and Kraus, JAIR 2011; the intruders of
:mod:`chaos_patrol.evaluation.intruders`): on each map of config/maps/ (room, office,
warehouse) the chaotic patrol and the obstacle-aware baselines (random
waypoints, random walk, lawnmower through the same planner, same speed 0.2 m/s, same start)
are watched at 2 Hz with 0.1 m noise by intruders who go for the map's targets (detection
radius 1.5 m, attacks of 60, 120 and 300 s), with the physical bounds no patrol of one robot
can beat (:mod:`chaos_patrol.evaluation.reach`). The chaotic patrol is the design the
simulation ships for the map, read from the parameter files as reference_node reads them:
config/sim.yaml's reference section with the map's overlay (config/sim_office.yaml,
config/sim_warehouse.yaml) layered on it, started from sim_base_node's dock
(:func:`chaos_patrol.evaluation.security.design_files`). 10 keys (baselines: 10 seeds;
``--keys``), tracks at 10 Hz; the intruders learn on the first half of a 1 h (room) or 2 h
(office, warehouse) track and attack in the second. Targets:

* weakest-target capture probability against the best intruder above random waypoints' (95 %
  Welch interval of the difference above 0), for every attack duration, on every map;
* coverage of the reachable free space >= 90 % in 30 min on the room (a figure elsewhere);
* one flipped key bit separates the paths within 60 s; two starts of one key are no closer
  than two keys (issue 11).

``--rectangle`` runs the issue-5 scenario instead (10 x 10 m without obstacles, 20 keys, 50 Hz,
3 x 3 grid of targets) with the observer-skill tables, the secondary view.

Prints the tables and the target checks, never fails on them::

    nice -n 19 scripts/dev.sh python benchmarks/bench_security.py             # the maps
    nice -n 19 scripts/dev.sh python benchmarks/bench_security.py --map room
    nice -n 19 scripts/dev.sh python benchmarks/bench_security.py --map office \
        --paths chaotic,random_waypoints
    nice -n 19 scripts/dev.sh python benchmarks/bench_security.py --rectangle
    scripts/dev.sh python benchmarks/bench_security.py --bounds           # the bounds only
    scripts/dev.sh python benchmarks/bench_security.py --quick --map room      # indicative

The same evaluation for other maps, speeds or generator settings is the command
``chaos_patrol_security_eval`` (``chaos_patrol.evaluation.security_cli``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from chaos_patrol.evaluation import security as sec  # noqa: E402
from chaos_patrol.evaluation.security_cli import QUICK  # noqa: E402

#: The issue-5 rectangle scenario (the defaults of SecurityConfig, spelled out).
SCENARIO = {'area_width_m': 10.0, 'area_height_m': 10.0, 'speed_mps': 0.2,
            'footprint_m': 0.5, 'duration_s': 1800.0, 'sample_period_s': 0.02,
            'n_keys': 20, 'seed': 1}

#: The shipped maps and how long the intruders watch each [s].
MAPS = {'room': 3600.0, 'office': 7200.0, 'warehouse': 7200.0}

#: What every map run shares.
MAP_SCENARIO = {'speed_mps': 0.2, 'footprint_m': 0.5, 'duration_s': 1800.0,
                'sample_period_s': 0.1, 'n_keys': 10, 'n_model_keys': 4, 'seed': 1,
                'observer_skill': False,
                'paths': ['chaotic', 'random_waypoints', 'correlated_random_walk', 'lawnmower']}


def map_scenario(name: str, quick: bool) -> dict:
    """The evaluation settings of shipped map ``name``."""
    out = {**MAP_SCENARIO, 'map_file': str(ROOT / 'config' / 'maps' / f'{name}.yaml'),
           'intrusion': {'duration_s': MAPS[name]},
           'coverage_target': 0.9 if name == 'room' else 0.0}
    if quick:
        out.update({'n_keys': 3, 'n_model_keys': 2, 'restart_window_s': 120.0})
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the table; returns 0."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help=f'short run: {QUICK}')
    parser.add_argument('--out', help='also write <name>/security.json and .md here')
    parser.add_argument('--map', choices=[*MAPS, 'all'], default='all',
                        help='shipped map to evaluate (default: all)')
    parser.add_argument('--paths', help='comma-separated paths to evaluate (default: '
                        f'{",".join(MAP_SCENARIO["paths"])}); the baselines do not depend on '
                        'the chaotic design, so a design change needs only '
                        'chaotic,random_waypoints')
    parser.add_argument('--keys', type=int, help='evaluation keys (baselines: seeds) per '
                        f'map (default {MAP_SCENARIO["n_keys"]}); more narrow the intervals')
    parser.add_argument('--bounds', action='store_true',
                        help='print only the physical bounds of the maps (seconds)')
    parser.add_argument('--rectangle', action='store_true',
                        help='the issue-5 rectangle scenario with observer skill instead')
    ns = parser.parse_args(argv)
    if ns.rectangle:
        runs = {'rectangle': {**SCENARIO, **(QUICK if ns.quick else {})}}
    else:
        names = list(MAPS) if ns.map == 'all' else [ns.map]
        runs = {n: map_scenario(n, ns.quick) for n in names}
        for settings in runs.values():
            if ns.paths:
                settings['paths'] = ns.paths.split(',')
            if ns.keys:
                settings['n_keys'] = ns.keys
    for name, settings in runs.items():
        cfg = sec.load_config(settings)
        if ns.bounds:
            print(f'## {name}\n')
            print('\n'.join(sec.bounds_markdown({'bounds': sec.physical_bounds(cfg)})))
            continue
        t0 = time.monotonic()
        result = sec.run(cfg, sec.stderr_progress())
        sys.stderr.write('\n')
        table = sec.markdown(result)
        print(f'## {name}\n')
        print(table)
        print(f'all targets met: {result["targets"]["all_met"]} ({time.monotonic() - t0:.0f} s'
              f'{", --quick: indicative only" if ns.quick else ""})\n')
        if ns.out:
            out = Path(ns.out) / name
            out.mkdir(parents=True, exist_ok=True)
            (out / 'security.json').write_text(json.dumps(result, indent=1) + '\n')
            (out / 'security.md').write_text(table)
    return 0


if __name__ == '__main__':
    sys.exit(main())
