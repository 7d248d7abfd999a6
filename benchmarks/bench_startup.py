"""Start-up cost of the compiled horizon prediction: building a t3fpc controller in a fresh
process, with numba's cache cold and warm, and on the numpy path (numba blocked).

Prints figures, asserts nothing. Each case runs ``--repeat`` fresh Python processes; a
process times the import of the controller module and the construction of one
``FuzzyPredictiveController`` (which loads or compiles the kernels and runs them once), and
reports its resident memory then (Linux).
The cold case points ``NUMBA_CACHE_DIR`` at an empty directory for each process (numba then
compiles); the warm case reuses one directory filled by a first process.

Usage::

    scripts/dev.sh python benchmarks/bench_startup.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CHILD = r'''
import json, sys, time
if sys.argv[1] == 'numpy':
    sys.modules['numba'] = None                     # import numba fails: the numpy path
t0 = time.perf_counter()
from chaos_patrol.control.fpc import FuzzyPredictiveController
t1 = time.perf_counter()
ctrl = FuzzyPredictiveController()
t2 = time.perf_counter()
import os
with open('/proc/self/statm') as fh:
    rss = int(fh.read().split()[1]) * os.sysconf('SC_PAGE_SIZE') / 2 ** 20
print(json.dumps({'import_s': t1 - t0, 'build_s': t2 - t1, 'rss_mib': rss,
                  'backend': ctrl.horizon.backend}))
'''


def run_child(mode: str, cache_dir: str | None) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS='1')
    if cache_dir is not None:
        env['NUMBA_CACHE_DIR'] = cache_dir
    out = subprocess.run([sys.executable, '-c', CHILD, mode], env=env, check=True,
                         capture_output=True, text=True, cwd=ROOT)
    return json.loads(out.stdout.strip().splitlines()[-1])


def report(name: str, runs: list) -> None:
    build = [r['build_s'] for r in runs]
    total = [r['build_s'] + r['import_s'] for r in runs]
    rss = [r['rss_mib'] for r in runs]
    print(f'[startup] {name} ({runs[0]["backend"]}): build the controller median '
          f'{statistics.median(build):.3f} s (min {min(build):.3f}), import + build median '
          f'{statistics.median(total):.3f} s, RSS then {statistics.median(rss):.0f} MiB, '
          f'{len(runs)} processes')


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeat', type=int, default=5)
    args = parser.parse_args(argv)
    print(f'[env] python {sys.version.split()[0]}, cpus {os.cpu_count()}, load average '
          f'{os.getloadavg()[0]:.2f}')
    report('numpy path, numba blocked', [run_child('numpy', None) for _ in range(args.repeat)])
    with tempfile.TemporaryDirectory() as tmp:
        cold = []
        for i in range(args.repeat):
            cold.append(run_child('numba', os.path.join(tmp, f'cold{i}')))
        report('numba, cold cache (compiles)', cold)
        warm_dir = os.path.join(tmp, 'warm')
        run_child('numba', warm_dir)                       # fills the cache
        report('numba, warm cache', [run_child('numba', warm_dir)
                                     for _ in range(args.repeat)])
    print(f'[env] load average at the end {os.getloadavg()[0]:.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
