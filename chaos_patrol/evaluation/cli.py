"""chaos_patrol_eval: run a scenario headless and write metrics, tables and plots.

Usage::

    chaos_patrol_eval config/scenarios/example3.yaml --out eval/example3 --jobs 2
    python -m chaos_patrol.evaluation.cli config/scenarios/smoke.yaml --out /tmp/smoke

Writes into the output folder ``runs.jsonl`` (one line per run as it finishes),
``metrics.json`` (the scenario, every run's metrics, the aggregate per reference, sigma and
controller, the speed of the loop), ``noise_table.md``,
and the PNGs ``noise_table``, ``trajectories_<ref>``, ``controls_<ref>``,
``estimation_<ref>``. A progress bar goes to stderr.
"""

from __future__ import annotations

import os

# One BLAS thread per process, set before numpy loads BLAS. The per-step problems (a
# 20-variable L-BFGS-B in the NPC, 2 x 20 fuzzy rows) are far too small for threads: on this
# 2-core machine threaded OpenBLAS made an NPC step 4-8x slower, and with --jobs the
# threads of the workers would oversubscribe the cores. An explicit setting wins.
for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import multiprocessing  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any, Iterator, Sequence, TextIO  # noqa: E402

import numpy as np  # noqa: E402

from chaos_patrol.config import ConfigError  # noqa: E402
from chaos_patrol.evaluation.closed_loop import (RunRecord, record_reference,  # noqa: E402
                                                 run_closed_loop)
from chaos_patrol.evaluation.metrics import (aggregate, controller_table,  # noqa: E402
                                             matrix_table, noise_table, ratio_to_best,
                                             run_metrics)
from chaos_patrol.evaluation.scenario import (Scenario, load_scenario,  # noqa: E402
                                              noise_draws, scenario_to_dict)

Task = tuple[int, int, int, str]


class ProgressBar:
    """A plain-text progress bar with elapsed time and ETA.

    On a terminal it redraws one line; otherwise (a log file, CI) it prints a line at every
    tenth of the work so the log stays short.
    """

    def __init__(self, total: int, stream: TextIO | None = None, width: int = 30,
                 label: str = 'runs'):
        self.total = max(1, total)
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.label = label
        self.done = 0
        self.t0 = time.monotonic()
        self._tty = bool(getattr(self.stream, 'isatty', lambda: False)())
        self._last_tenth = -1

    @staticmethod
    def _clock(seconds: float) -> str:
        if not math.isfinite(seconds):
            return '--:--'
        m, s = divmod(int(round(seconds)), 60)
        return f'{m // 60}:{m % 60:02d}:{s:02d}' if m >= 60 else f'{m}:{s:02d}'

    def line(self) -> str:
        """The current bar as text."""
        frac = self.done / self.total
        filled = int(round(frac * self.width))
        elapsed = time.monotonic() - self.t0
        eta = elapsed * (self.total - self.done) / self.done if self.done else math.inf
        return (f'[{"#" * filled}{"." * (self.width - filled)}] {frac * 100:5.1f}% '
                f'{self.done}/{self.total} {self.label}  elapsed {self._clock(elapsed)}  '
                f'eta {self._clock(eta)}')

    def update(self, n: int = 1) -> None:
        """Count ``n`` more units of work done and redraw."""
        self.done = min(self.total, self.done + n)
        if self._tty:
            self.stream.write('\r' + self.line())
            if self.done == self.total:
                self.stream.write('\n')
        else:
            tenth = int(10 * self.done / self.total)
            if tenth != self._last_tenth:
                self._last_tenth = tenth
                self.stream.write(self.line() + '\n')
        self.stream.flush()


def trace_of(record: RunRecord) -> dict[str, Any]:
    """The arrays of a run that the plots need (picklable, compact)."""
    return {'controller': record.controller, 'reference': record.reference,
            'condition': record.condition,
            'seed': record.seed, 'sigma_m': record.sigma_m, 't': record.t, 'ref': record.ref,
            'mode': record.mode, 'pose': record.pose, 'measured': record.measured,
            'command': record.command, 'estimate': record.estimate,
            'point_offset_m': record.point_offset_m}


_SCENARIO: Scenario | None = None


def _init_worker(scenario: Scenario) -> None:
    global _SCENARIO
    _SCENARIO = scenario


def run_task(scenario: Scenario, task: Task) -> tuple[list[dict], list[dict]]:
    """Run one controller on one (condition, reference, seed) at every noise level.

    Returns the runs' metrics and the traces to plot (the first seed at the plot sigma, or
    the condition's median sigma when the plot sigma is not one of its levels).
    """
    cond_index, ref_index, seed, name = task
    scenario = scenario.at(scenario.condition_list[cond_index])
    reference = scenario.references[ref_index]
    recorded = record_reference(scenario, reference, seed)
    noise = noise_draws(scenario, seed)
    sigmas = list(scenario.noise.position_sigmas_m)
    plot_sigma = scenario.plot_sigma if scenario.plot_sigma in sigmas else \
        sorted(sigmas)[(len(sigmas) - 1) // 2]
    metrics, traces = [], []
    for sigma in sigmas:
        record = run_closed_loop(scenario, reference, seed, sigma, name, recorded=recorded,
                                 noise=noise)
        metrics.append(run_metrics(record, scenario.settle_s, scenario.divergence_error_m,
                                   scenario.jump_recovery_s))
        if seed == scenario.first_seed and sigma == plot_sigma:
            traces.append(trace_of(record))
    return metrics, traces


def _worker(task: Task) -> tuple[list[dict], list[dict]]:
    if _SCENARIO is None:
        raise RuntimeError('evaluation worker used before _init_worker')
    return run_task(_SCENARIO, task)


def tasks_of(scenario: Scenario) -> list[Task]:
    """All (condition index, reference index, seed, controller) tasks, seed-major.

    Seed-major order spreads slow and fast controllers over the whole run, so parallel
    workers finish together, and an interrupted run has every cell at fewer seeds.
    """
    return [(c, i, seed, name) for seed in scenario.seed_list
            for c in range(len(scenario.condition_list))
            for i in range(len(scenario.references)) for name in scenario.controllers]


def run_scenario(scenario: Scenario, jobs: int = 1, progress: ProgressBar | None = None,
                 sink: TextIO | None = None) -> tuple[list[dict], list[dict]]:
    """Run every task of the scenario; return all run metrics and the traces to plot.

    With ``sink``, every run's metrics are also written to it as one JSON line as soon as
    its task finishes, so an interrupted evaluation keeps what it has done.
    """
    tasks = tasks_of(scenario)
    metrics: list[dict] = []
    traces: list[dict] = []

    def collect(results: Iterator[tuple[list[dict], list[dict]]]) -> None:
        for m, tr in results:
            metrics.extend(m)
            n_done = len(m)
            traces.extend(tr)
            if sink is not None:
                sink.writelines(json.dumps(json_ready(r), allow_nan=False) + '\n' for r in m)
                sink.flush()
            if progress is not None:
                progress.update(n_done)

    if jobs <= 1:
        collect(run_task(scenario, t) for t in tasks)
    else:
        ctx = multiprocessing.get_context('fork' if sys.platform.startswith('linux')
                                          else 'spawn')
        with ctx.Pool(jobs, initializer=_init_worker, initargs=(scenario,)) as pool:
            collect(pool.imap_unordered(_worker, tasks, chunksize=1))
    key = {name: i for i, name in enumerate(scenario.controllers)}
    metrics.sort(key=lambda r: (r['condition'], r['reference'], r['seed'], r['sigma_m'],
                                key[r['controller']]))
    traces.sort(key=lambda r: (r['condition'], r['reference'], key[r['controller']]))
    return metrics, traces


def speed_summary(metrics: Sequence[dict]) -> dict[str, dict[str, float]]:
    """Median real-time factor and step times per controller over all runs."""
    out = {}
    for name in sorted({m['controller'] for m in metrics}):
        sel = [m for m in metrics if m['controller'] == name]
        out[name] = {
            'realtime_factor_median': float(np.nanmedian([m['realtime_factor'] for m in sel])),
            'step_ms_median': float(np.nanmedian([m['step_ms_median'] for m in sel])),
            'step_ms_p99_max': float(np.nanmax([m['step_ms_p99'] for m in sel])),
        }
    return out


def json_ready(value: Any) -> Any:
    """Replace NaN/inf by None and numpy scalars by Python ones, recursively (strict JSON)."""
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_outputs(out: Path, scenario: Scenario, metrics: list[dict], traces: list[dict],
                  argv: Sequence[str], wall_s: float, plots: bool = True) -> dict[str, Any]:
    """Write metrics.json, noise_table.md and the PNGs; return the JSON document."""
    out.mkdir(parents=True, exist_ok=True)
    rows = aggregate(metrics)
    names = list(scenario.controllers)
    conditions = [c.name for c in scenario.condition_list]
    if scenario.conditions:
        tables = {ref: matrix_table(rows, ref, names, conditions)
                  for ref in [r.name for r in scenario.references] + ['all']}
    else:
        tables = {ref: noise_table(rows, ref, names)
                  for ref in [r.name for r in scenario.references] + ['all']}
    peers = [n for n in names if scenario.variant(n) is None]
    doc = {
        'scenario': scenario_to_dict(scenario),
        'command': ' '.join(['chaos_patrol_eval', *argv]),
        'wall_time_s': wall_s,
        'speed': speed_summary(metrics),
        'summary': rows,
        'ratio_to_best': {n: ratio_to_best(rows, n, peers) for n in ('t3fpc', 't2fpc')
                          if n in names},
        'runs': metrics,
    }
    (out / 'metrics.json').write_text(json.dumps(json_ready(doc), indent=1, allow_nan=False))
    md = [f'# {scenario.name}: steady-state RMSE [mm], mean ± 95 % CI over '
          f'{scenario.seeds} paired seeds\n',
          f'`{doc["command"]}`\n']
    for ref, table in tables.items():
        md.append(f'## {ref}\n\n{table}')
    if 't3fpc' in names and len(peers) > 1:
        if scenario.conditions:
            md.append('## t3fpc per path and condition (the README\'s table)\n\n'
                      + controller_table(rows, 't3fpc', peers,
                                         [r.name for r in scenario.references] + ['all'],
                                         conditions))
        ratios = doc['ratio_to_best']['t3fpc']
        missed = [r for r in ratios if r['ratio'] > 1.05]
        md.append(f'## t3fpc against the best of {", ".join(peers)}\n\n'
                  f'{len(ratios) - len(missed)} of {len(ratios)} cells best or within 5 %. '
                  'Cells missed:\n\n| condition | reference | σ [mm] | best | best [mm] | '
                  't3fpc [mm] | ratio |\n|---|---|---|---|---|---|---|\n'
                  + ''.join(f'| {r["condition"]} | {r["reference"]} | {r["sigma_m"] * 1e3:g} '
                            f'| {r["best"]} | {r["best_rmse_m"] * 1e3:.1f} | '
                            f'{r["rmse_m"] * 1e3:.1f} | {r["ratio"]:.2f} |\n'
                            for r in missed))
    (out / 'noise_table.md').write_text('\n'.join(md))
    if plots:
        from chaos_patrol.evaluation import plots as plt_mod

        if not scenario.conditions:
            plt_mod.plot_noise_table(rows, out / 'noise_table.png', names,
                                     f'{scenario.name}: steady RMSE vs noise')
        for cond in conditions:
            sel = [t for t in traces if t['condition'] == cond]
            if sel:
                plt_mod.plot_error_over_time(
                    sel, out / f'error_{cond}.png',
                    f'{scenario.name}, condition {cond}: error over time, seed '
                    f'{scenario.first_seed}')
        plot_condition = conditions[-1]
        for ref in scenario.references:
            sel = [t for t in traces if t['reference'] == ref.name
                   and t['condition'] == plot_condition]
            if not sel:
                continue
            what = f'{ref.name}, seed {sel[0]["seed"]}, sigma {sel[0]["sigma_m"] * 1e3:g} mm'
            plt_mod.plot_trajectories(sel, out / f'trajectories_{ref.name}.png', what)
            plt_mod.plot_controls(sel, out / f'controls_{ref.name}.png', what)
            plt_mod.plot_estimation(sel, out / f'estimation_{ref.name}.png', what)
    return doc


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """Command-line arguments."""
    p = argparse.ArgumentParser(prog='chaos_patrol_eval', description=__doc__.split('\n')[0])
    p.add_argument('scenario', help='scenario YAML file (see docs/evaluation.md)')
    p.add_argument('--out', '-o', default=None,
                   help='output folder (default: report/eval/<scenario name>)')
    p.add_argument('--jobs', '-j', type=int, default=1, help='worker processes (default 1)')
    p.add_argument('--seeds', type=int, default=None, help='override the number of seeds')
    p.add_argument('--duration', type=float, default=None, help='override duration_s [s]')
    p.add_argument('--settle', type=float, default=None, help='override settle_s [s]')
    p.add_argument('--controllers', default=None,
                   help='comma-separated subset of the controllers')
    p.add_argument('--no-plots', action='store_true', help='write the JSON and table only')
    p.add_argument('--quiet', '-q', action='store_true', help='no progress bar')
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``chaos_patrol_eval``; returns the process exit status."""
    args = parse_args(argv)
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        scenario = load_scenario(args.scenario)
        changes: dict[str, Any] = {}
        if args.seeds is not None:
            changes['seeds'] = args.seeds
        if args.duration is not None:
            changes['duration_s'] = args.duration
        if args.settle is not None:
            changes['settle_s'] = args.settle
        if args.controllers is not None:
            changes['controllers'] = [c.strip() for c in args.controllers.split(',') if c]
        if changes:
            scenario = scenario.replace(**changes)
        if args.jobs < 1:
            raise ConfigError(f'--jobs: expected >= 1, got {args.jobs}')
    except ConfigError as exc:
        print(f'chaos_patrol_eval: {exc}', file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path('report') / 'eval' / scenario.name
    n_levels = sum(len(c.noise.position_sigmas_m) for c in scenario.condition_list)
    n_runs = len(scenario.references) * scenario.seeds * len(scenario.controllers) * n_levels
    if not args.quiet:
        print(f'{scenario.name}: {n_runs} runs of {scenario.duration_s:g} s '
              f'({len(scenario.references)} references x {scenario.seeds} seeds x '
              f'{n_levels} (condition, noise level) pairs x '
              f'{len(scenario.controllers)} controllers), {args.jobs} job(s)', file=sys.stderr)
    progress = None if args.quiet else ProgressBar(n_runs)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    with open(out / 'runs.jsonl', 'w') as sink:
        metrics, traces = run_scenario(scenario, args.jobs, progress, sink)
    wall = time.monotonic() - t0
    write_outputs(out, scenario, metrics, traces, argv, wall, plots=not args.no_plots)
    if not args.quiet:
        print((out / 'noise_table.md').read_text(), file=sys.stderr)
        diverged = sum(1 for m in metrics if m['diverged'])
        print(f'{len(metrics)} runs in {wall:.1f} s, {diverged} diverged; wrote {out}',
              file=sys.stderr)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
