"""Paired before/after timing against an earlier commit of the package, in one process.

On a shared machine the load changes from one minute to the next, so two benchmark runs at
different times do not compare. :func:`load_baseline` extracts ``chaos_patrol`` of a git
revision into a temporary folder as the package ``chaos_patrol_baseline`` (imports
rewritten), so both versions live in one process; :func:`paired_times` then times them
alternately on the same inputs, and the median of the per-step ratios is the figure (both
sides of a pair see the same load).

Used by ``bench_controller.py --baseline REV`` and ``bench_closed_loop.py --baseline REV``.
"""

from __future__ import annotations

import atexit
import io
import re
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
NAME = 'chaos_patrol_baseline'


def load_baseline(rev: str) -> str:
    """Make ``chaos_patrol`` at git revision ``rev`` importable as ``chaos_patrol_baseline``.

    Returns the package name; the folder is removed when the process exits. Raises
    SystemExit with git's message if ``rev`` is unknown.
    """
    try:
        tar = subprocess.run(['git', '-C', str(ROOT), 'archive', rev, 'chaos_patrol'],
                             capture_output=True, check=True).stdout
    except subprocess.CalledProcessError as exc:
        raise SystemExit(f'--baseline: git archive {rev} failed: '
                         f'{exc.stderr.decode().strip()}') from None
    folder = Path(tempfile.mkdtemp(prefix='chaos_patrol_baseline_'))
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    with tarfile.open(fileobj=io.BytesIO(tar)) as archive:
        archive.extractall(folder, filter='data')
    (folder / 'chaos_patrol').rename(folder / NAME)
    pattern = re.compile(r'\bchaos_patrol(?=[. ])')
    for path in (folder / NAME).rglob('*.py'):
        path.write_text(pattern.sub(NAME, path.read_text()))
    sys.path.insert(0, str(folder))
    return NAME


def paired_times(steppers: Sequence[Callable[[int], object]], steps: int, warm: int = 200,
                 after: Callable[[int, list], None] | None = None) -> np.ndarray:
    """Time each stepper ``f(n)`` at n = 0..warm+steps-1, alternating which goes first;
    ``after(n, results)`` runs untimed once both have stepped (e.g. to advance a plant).

    Returns the wall times [ms], shape (len(steppers), steps), after the warm-up.
    """
    times = np.empty((len(steppers), steps))
    order = list(range(len(steppers)))
    results = [None] * len(steppers)
    for n in range(warm + steps):
        for i in (order if n % 2 else order[::-1]):
            t0 = time.perf_counter()
            results[i] = steppers[i](n)
            elapsed = time.perf_counter() - t0
            if n >= warm:
                times[i, n - warm] = elapsed * 1e3
        if after is not None:
            after(n, results)
    return times


def report(name: str, rev: str, times: np.ndarray) -> str:
    """One line: percentiles of both sides and the median of the paired ratios."""
    before, after = times

    def pct(t):
        return f'p10 {np.percentile(t, 10):.3f} p50 {np.median(t):.3f} p99 ' \
               f'{np.percentile(t, 99):.3f} ms'

    ratio = after / before
    q25, q75 = np.percentile(ratio, [25, 75])
    return (f'[paired] {name}: {rev}: {pct(before)} | this tree: {pct(after)} | median of '
            f'paired ratios this/{rev} {np.median(ratio):.3f} (quartiles {q25:.3f}-{q75:.3f}, '
            f'{times.shape[1]} pairs)')
