"""Headless closed-loop speed per controller, and the Example-3 noise table (issue 3, 4).

Prints figures, never fails on them::

    scripts/dev.sh python benchmarks/bench_closed_loop.py              # speed + full table
    scripts/dev.sh python benchmarks/bench_closed_loop.py --quick      # a few minutes
    scripts/dev.sh python benchmarks/bench_closed_loop.py --speed-only
    scripts/dev.sh python benchmarks/bench_closed_loop.py --speed-only --baseline REV

Speed: one 60 s run of Example 1 at 50 Hz (the Example-3 robot, sigma = 20 mm) per controller,
best of ``--repeat``; "x real time" is simulated time over wall time of the whole loop
(reference, controller, limits, simulated base, recording). The ``idle`` row (a controller
that returns zero at once) is the cost of the loop without a controller, split into the
simulated base and the rest.

``--baseline REV`` adds paired timings (one process, alternating step by step, see
``benchmarks/baseline.py``) of the simulated base and of the NPC against git revision REV.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import math
import os
import sys
import time
from pathlib import Path

# as chaos_patrol_eval: one BLAS thread per process (see chaos_patrol/evaluation/cli.py)
for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / 'benchmarks'))

import baseline  # noqa: E402
from chaos_patrol.control.base import Limits, limit_command  # noqa: E402
from chaos_patrol.control.npc import NonlinearMPC  # noqa: E402
from chaos_patrol.evaluation import cli  # noqa: E402
from chaos_patrol.evaluation.closed_loop import record_reference, run_closed_loop  # noqa: E402
from chaos_patrol.evaluation.scenario import (load_scenario, noise_draws,  # noqa: E402
                                              true_robot)
from chaos_patrol.robot import DiffDriveSim, RobotParams  # noqa: E402

SCENARIO = ROOT / 'config' / 'scenarios' / 'example3.yaml'


class Idle:
    """Zero command at once: what the loop costs without a controller."""

    name = 'idle'

    def reset(self) -> None:
        """Nothing to forget."""

    def step(self, pose, ref, dt):
        """Return a zero command."""
        return np.zeros(2)


def bench_speed(repeat: int, duration_s: float, sigma_m: float) -> None:
    """Print x-real-time and step times per controller."""
    sc = load_scenario(SCENARIO).replace(duration_s=duration_s,
                                         settle_s=min(5.0, duration_s / 2))
    ref = sc.references[0]
    recorded = record_reference(sc, ref, 0)
    noise = noise_draws(sc, 0)
    n = sc.n_steps
    print(f'closed loop at {sc.rate_hz:g} Hz, {duration_s:g} s of {ref.name}, '
          f'sigma = {sigma_m * 1e3:g} mm, best of {repeat}')
    print(f'{"controller":>14} {"x real time":>12} {"x (CPU time)":>13} {"loop ms/step":>13} '
          f'{"ctrl median ms":>15} {"ctrl p99 ms":>12}')
    for name in ['idle', *sc.controllers]:
        best, best_cpu = None, np.inf
        for _ in range(repeat):
            ctl = Idle() if name == 'idle' else name
            cpu0 = time.process_time()
            run = run_closed_loop(sc, ref, 0, sigma_m, ctl, recorded=recorded, noise=noise)
            best_cpu = min(best_cpu, time.process_time() - cpu0)
            if best is None or run.wall_time_s < best.wall_time_s:
                best = run
        st = best.step_time_s[np.isfinite(best.step_time_s)] * 1e3
        print(f'{name:>14} {duration_s / best.wall_time_s:12.1f} {duration_s / best_cpu:13.1f} '
              f'{best.wall_time_s / n * 1e3:13.3f} {np.median(st):15.3f} '
              f'{np.quantile(st, 0.99):12.3f}')
    sim = DiffDriveSim(true_robot(sc, 0), np.random.default_rng(0), (1.0, 1.0, 0.0))
    t0 = time.perf_counter()
    for _ in range(n):
        sim.set_wheel_rates(3.0, 2.5)
        sim.step(sc.dt)
    per = (time.perf_counter() - t0) / n * 1e3
    print(f'of the loop: simulated base alone {per:.3f} ms/step '
          f'({sc.robot.substep_s * 1e3:g} ms RK4 substeps)')


def bench_paired(rev: str, steps: int) -> None:
    """Paired step times of the simulated base and of the NPC: this tree against ``rev``."""
    name = baseline.load_baseline(rev)
    old_robot = importlib.import_module(name + '.robot')
    old_npc = importlib.import_module(name + '.control.npc')
    old_base = importlib.import_module(name + '.control.base')
    fields = dataclasses.asdict(RobotParams())
    sims = [old_robot.DiffDriveSim(old_robot.RobotParams(**fields)),
            DiffDriveSim(RobotParams(**fields))]

    def sim_step(sim):
        def step(n):
            sim.set_twist(0.2 + 0.1 * math.sin(n / 50), 0.5 * math.cos(n / 70))
            sim.step(0.02)
        return step

    times = baseline.paired_times([sim_step(s) for s in sims], steps)
    print(baseline.report('DiffDriveSim.step(0.02)', rev, times))
    print(f'[paired] the two simulated bases end in the same state: '
          f'{sims[0].state == sims[1].state}')
    ctrls = [old_npc.NonlinearMPC(limits=old_base.Limits()), NonlinearMPC(limits=Limits())]
    loop = {'pose': np.array([6.5, 5.0, math.pi / 2]), 'prev': np.zeros(2)}
    H = ctrls[1].config.horizon_steps

    def circle(t):
        return np.stack([5.0 + 1.5 * np.cos(0.1 * t), 5.0 + 1.5 * np.sin(0.1 * t)], axis=-1)

    def npc_step(ctrl):
        return lambda n: ctrl.step(loop['pose'], circle(0.02 * (n + np.arange(H + 1))), 0.02)

    def advance(n, cmds):                  # the unicycle follows this tree's command
        cmd = limit_command(cmds[1], loop['prev'], Limits(), 0.02)
        loop['prev'] = cmd
        p = loop['pose']
        loop['pose'] = p + 0.02 * np.array([cmd[0] * math.cos(p[2]), cmd[0] * math.sin(p[2]),
                                            cmd[1]])

    times = baseline.paired_times([npc_step(c) for c in ctrls], steps // 4, after=advance)
    print(baseline.report('npc step', rev, times))


def bench_table(quick: bool, jobs: int, out: Path) -> None:
    """Run the Example-3 scenario (or its quick variant) and print the noise table."""
    sc = load_scenario(SCENARIO)
    argv = [str(SCENARIO.relative_to(ROOT)), '--jobs', str(jobs), '--out', str(out)]
    if quick:
        sc = sc.replace(seeds=4, duration_s=20.0)
        argv += ['--seeds', '4', '--duration', '20']
    n_runs = (len(sc.references) * sc.seeds * len(sc.controllers)
              * len(sc.noise.position_sigmas_m))
    print(f'\n{sc.name}{" (quick)" if quick else ""}: {n_runs} runs, {jobs} job(s)')
    t0 = time.monotonic()
    metrics, traces = cli.run_scenario(sc, jobs, cli.ProgressBar(n_runs))
    wall = time.monotonic() - t0
    cli.write_outputs(out, sc, metrics, traces, argv, wall)
    print((out / 'noise_table.md').read_text())
    print(f'{len(metrics)} runs in {wall / 60:.1f} min; outputs in {out}')


def main(argv=None) -> int:
    """Entry point."""
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--quick', action='store_true', help='4 seeds of 20 s for the table')
    p.add_argument('--speed-only', action='store_true', help='skip the table')
    p.add_argument('--table-only', action='store_true', help='skip the speed figures')
    p.add_argument('--jobs', type=int, default=2, help='worker processes for the table')
    p.add_argument('--repeat', type=int, default=3, help='speed runs per controller')
    p.add_argument('--out', default=None, help='output folder of the table run')
    p.add_argument('--baseline', metavar='REV', default=None,
                   help='paired timings of the simulated base and the NPC against git REV')
    args = p.parse_args(argv)
    if not args.table_only:
        bench_speed(args.repeat, 60.0, 0.02)
    if args.baseline:
        bench_paired(args.baseline, 4000)
    if not args.speed_only:
        out = Path(args.out) if args.out else ROOT / 'report' / 'eval' / (
            'example3-quick' if args.quick else 'example3')
        bench_table(args.quick, args.jobs, out)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
