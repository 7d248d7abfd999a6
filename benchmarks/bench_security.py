"""Security of the patrol: weakest-target capture probability, coverage, observer skill.

Scenario: 10 x 10 m area, 0.2 m/s, 0.5 m footprint, 20 evaluation keys (baselines: 20 seeds),
tracks sampled at 50 Hz. Coverage and the observers see the first 30 min; the intruders
(:mod:`chaos_patrol.evaluation.intruders`) watch 60 min at 2 Hz with 0.1 m noise, learn on
the first half and attack in the second, against a 3 x 3 grid of targets, detection radius
1.5 m, attacks of 60, 120 and 300 s. Targets:

* weakest-target capture probability against the best intruder above random waypoints' (95 %
  Welch interval of the difference above 0), for every attack duration;
* coverage >= 90 % (mean over keys);
* one flipped key bit puts the paths more than 2.5 m apart within 60 s, for every key;
* (secondary view, not a target any more) the issue-5 observer skill.

Prints the tables and the target check, never fails on them::

    nice -n 19 scripts/dev.sh python benchmarks/bench_security.py            # full
    scripts/dev.sh python benchmarks/bench_security.py --quick               # ~1 min
    scripts/dev.sh python benchmarks/bench_security.py --out report/security

The same evaluation for other areas, speeds or generator settings is the command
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

#: The rectangle scenario (the defaults of SecurityConfig, spelled out).
SCENARIO = {'area_width_m': 10.0, 'area_height_m': 10.0, 'speed_mps': 0.2,
            'footprint_m': 0.5, 'duration_s': 1800.0, 'sample_period_s': 0.02,
            'n_keys': 20, 'seed': 1}


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the table; returns 0."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help=f'short run: {QUICK}')
    parser.add_argument('--out', help='also write security.json and security.md here')
    ns = parser.parse_args(argv)
    cfg = sec.load_config({**SCENARIO, **(QUICK if ns.quick else {})})
    t0 = time.monotonic()
    result = sec.run(cfg, sec.stderr_progress())
    sys.stderr.write('\n')
    table = sec.markdown(result)
    print(table)
    print(f'all targets met: {result["targets"]["all_met"]} '
          f'({time.monotonic() - t0:.0f} s{", --quick: indicative only" if ns.quick else ""})')
    if ns.out:
        out = Path(ns.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / 'security.json').write_text(json.dumps(result, indent=1) + '\n')
        (out / 'security.md').write_text(table)
    return 0


if __name__ == '__main__':
    sys.exit(main())
