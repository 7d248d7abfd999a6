"""Step-time benchmark of the fuzzy fractional predictive controller (issue 3, section 4).

Prints figures, asserts nothing:

1. one controller step (both channels, N = 20, 2 generations, horizon 10, n_alpha = 2) in a
   closed loop with the nominal unicycle: median and p99 over ``--steps`` steps;
2. the speed ratio of the vectorised predictive tuning (horizon prediction + BBO of one
   step) against the loop oracle of :mod:`chaos_patrol.control.reference_impl`, both on
   the same inputs in this run (and a check that they agree);
3. flatness over a simulated hour at 50 Hz: median step time of the first and the last
   minute, and the resident memory (RSS) and traced Python allocations at both ends;
4. with ``--baseline REV``: the step of this tree against the same controller at git
   revision REV, in one process, alternating step by step on the same inputs (the figure
   is the median of the paired ratios, which the machine's load changes little), and at
   how many steps the two computed the same commands and populations to the bit.

Usage::

    scripts/dev.sh python benchmarks/bench_controller.py [--steps 20000] [--quick]
        [--fuzzy-type t3|t2] [--blas-threads 1] [--baseline REV [--skip-hour]]

``--quick`` shortens the hour to 5 simulated minutes. With numba installed the horizon
prediction and the BBO bookkeeping run compiled (the benchmark says which);
``benchmarks/bench_startup.py`` times what that costs when a controller is built. The
process limits OpenBLAS to ``--blas-threads`` threads (default 1, set before numpy is
imported): a real-time loop with small matrices should not wake BLAS threads, and on a
loaded 2-core machine they cost more than they compute. The load average is printed because
the machine is shared.
"""

from __future__ import annotations

import argparse
import os
import sys

if __name__ == '__main__':
    _pre = argparse.ArgumentParser(add_help=False)
    _pre.add_argument('--blas-threads', type=int, default=1)
    _known, _ = _pre.parse_known_args()
    for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
        os.environ[_var] = str(_known.blas_threads)

import gc  # noqa: E402
import importlib  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import baseline  # noqa: E402
from chaos_patrol.control import reference_impl as ref  # noqa: E402
from chaos_patrol.control.base import Limits, limit_command  # noqa: E402
from chaos_patrol.control.bbo import BBO  # noqa: E402
from chaos_patrol.control.fpc import FPCConfig, FuzzyPredictiveController  # noqa: E402
from chaos_patrol.control.horizon import tune_population  # noqa: E402

RATE_HZ = 50.0
DT = 1.0 / RATE_HZ


def lissajous(t: np.ndarray) -> np.ndarray:
    """A smooth patrol-like path in a 10 m x 10 m area, speed below 0.15 m/s."""
    t = np.asarray(t, dtype=float)
    return np.stack([5.0 + 3.0 * np.sin(0.031 * t + 0.4), 5.0 + 3.0 * np.sin(0.023 * t)],
                    axis=-1)


class Loop:
    """Closed loop of a controller with the nominal unicycle kinematics."""

    def __init__(self, controller, limits: Limits, seed: int = 0):
        self.ctrl = controller
        self.limits = limits
        self.pose = np.array([8.2, 5.0, math.pi / 2])
        self.prev = np.zeros(2)
        self.n = 0
        self.rng = np.random.default_rng(seed)
        self.horizon = controller.config.horizon_steps
        # the preview controller_node hands over: preview_s = 0.6 s
        self._offsets = DT * np.arange(31)
        self.cpu = []

    def step(self) -> float:
        """Advance one period; returns the controller step time [s] (wall clock).

        The thread CPU time of the step is appended to ``self.cpu``.
        """
        t = self.n * DT
        preview = lissajous(t + self._offsets)
        meas = self.pose + self.rng.normal(0.0, [0.005, 0.005, 0.002])
        c0 = time.thread_time()
        t0 = time.perf_counter()
        cmd = self.ctrl.step(meas, preview, DT)
        elapsed = time.perf_counter() - t0
        self.cpu.append(time.thread_time() - c0)
        cmd = limit_command(cmd, self.prev, self.limits, DT)
        self.prev = cmd
        p = self.pose
        self.pose = p + DT * np.array([cmd[0] * math.cos(p[2]), cmd[0] * math.sin(p[2]),
                                       cmd[1]])
        self.n += 1
        return elapsed

    def error(self) -> float:
        """Distance of the axle from the path (P leads the axle by offset_m along it)."""
        return float(np.hypot(*(self.pose[:2] - lissajous(self.n * DT))))


def rss_mib() -> float:
    """Resident set size of this process [MiB] (Linux /proc)."""
    try:
        with open('/proc/self/statm') as fh:
            pages = int(fh.read().split()[1])
        return pages * os.sysconf('SC_PAGE_SIZE') / 2 ** 20
    except (OSError, ValueError):
        return math.nan


def make_controller(fuzzy_type: str) -> FuzzyPredictiveController:
    cfg = FPCConfig(population=20, generations=2, horizon_steps=10,
                    alpha_levels=(0.2, 0.5, 0.5, 0.9))
    return FuzzyPredictiveController(cfg, Limits(), fuzzy_type)


def bench_steps(fuzzy_type: str, steps: int) -> None:
    ctrl = make_controller(fuzzy_type)
    loop = Loop(ctrl, ctrl.limits)
    for _ in range(200):                                   # warm-up, transient
        loop.step()
    loop.cpu.clear()
    times = np.array([loop.step() for _ in range(steps)])
    cpu = np.array(loop.cpu)
    med, p99 = np.median(times) * 1e3, np.percentile(times, 99) * 1e3
    print(f'[step] horizon prediction and tuning: {ctrl.horizon.backend_reason}')
    print(f'[step] {ctrl.name}: {steps} steps, wall clock: median {med:.3f} ms, p99 '
          f'{p99:.3f} ms, max {times.max() * 1e3:.2f} ms (targets: median <= 1 ms, '
          f'p99 <= 3 ms)')
    print(f'[step] thread CPU time (less sensitive to other load): median '
          f'{np.median(cpu) * 1e3:.3f} ms, p99 {np.percentile(cpu, 99) * 1e3:.3f} ms')
    print(f'[step] tracking error at the end: {loop.error() * 1e3:.2f} mm')


def predictive_inputs(ctrl: FuzzyPredictiveController, loop: Loop):
    """Run the loop a little and capture the inputs of the predictive part of a step."""
    for _ in range(300):
        loop.step()
    cfg = ctrl.config
    est = ctrl.estimator
    ell = ctrl.length_unit
    t = loop.n * DT
    preview = lissajous(t + loop._offsets[:cfg.horizon_steps + 1]) / ell
    xi_hat = est.xi_hat
    e = preview[0] - xi_hat
    rng = np.random.default_rng(3)
    xi_g = rng.dirichlet(np.ones(ctrl.population.shape[-1]), size=2)   # a valid regressor
    ae = np.abs(e) + ctrl._eps
    nu_c = ctrl._comp_gain * e / ae
    return dict(theta=est.theta.copy(), hist=est.hist.copy(), memb=est.hist_memb.copy(),
                f0=est.f0.copy(), xi_hat=xi_hat.copy(), target=preview[1:], nu_c=nu_c,
                xi_g=xi_g, pop=ctrl.population.copy(), cfg=cfg)


def bench_ratio(fuzzy_type: str, ref_steps: int, fast_steps: int) -> None:
    ctrl = make_controller(fuzzy_type)
    loop = Loop(ctrl, ctrl.limits)
    inp = predictive_inputs(ctrl, loop)
    cfg = inp['cfg']
    ell = ctrl.length_unit
    centre = ctrl.position_center_m / ell
    scale = ctrl.position_halfspan_m / ell
    horizon = ctrl.horizon
    nu_c, target, xi_hat, f0 = inp['nu_c'], inp['target'], inp['xi_hat'], inp['f0']

    def make_bbo(seed):
        # the controller's optimiser (per-variable mutation steps for type-3) on a new seed
        bound = cfg.theta_g_bound
        return BBO(cfg.population, -bound, bound, cfg.migration_eta, cfg.mutation_rate,
                   np.asarray(ctrl.bbo.mutation_sigma) / bound, seed,
                   primary_dims=ctrl.bbo.primary_dims, extra_seed=seed + 1)

    def fast_once(seed):
        bbo = make_bbo(seed)
        t0 = time.perf_counter()
        horizon.prepare(inp['theta'], inp['memb'])

        def cost(g):
            nu = np.clip(g + nu_c[:, None], -1.0, 1.0)
            Y = horizon.predict(xi_hat, f0, nu, cfg.theta_f_bound)
            err = Y[1:] - target[:, :, None]
            return (err * err).sum(axis=0)

        pop, _ = tune_population(bbo, inp['pop'], inp['xi_g'], cost, cfg.generations)
        return time.perf_counter() - t0, pop

    def slow_once(seed):
        twin = make_bbo(seed)
        draws = [twin.draws(inp['pop'].shape) for _ in range(cfg.generations)]
        fls = ctrl.fls
        t0 = time.perf_counter()

        def cost_of_value(c, g):
            nu = min(max(g + nu_c[c], -1.0), 1.0)
            Y = ref.predict_horizon(fls.levels, fls.weights, fls.mf_half_width,
                                    inp['theta'][c:c + 1], inp['hist'][c:c + 1],
                                    centre[c:c + 1], scale, [[nu]], cfg.fractional_order,
                                    DT, cfg.horizon_steps, cfg.delay_samples)
            return float(np.sum((Y[1:, 0, 0] - target[:, c]) ** 2))

        pop, _ = ref.bbo_step(inp['pop'], inp['xi_g'], cost_of_value, draws,
                              cfg.migration_eta, cfg.mutation_rate, twin.mutation_sigma,
                              -cfg.theta_g_bound, cfg.theta_g_bound)
        return time.perf_counter() - t0, pop

    fast = [fast_once(s) for s in range(fast_steps)]
    slow = [slow_once(s) for s in range(ref_steps)]
    agree = all(np.allclose(fast[s][1], slow[s][1], rtol=1e-10, atol=1e-12)
                for s in range(ref_steps))
    t_fast = np.median([f[0] for f in fast])
    t_slow = np.median([s[0] for s in slow])
    print(f'[ratio] predictive tuning of one step ({ctrl.name}, N={cfg.population}, '
          f'{cfg.generations} generations, horizon {cfg.horizon_steps}): vectorised '
          f'{t_fast * 1e3:.3f} ms (median of {fast_steps}), loop oracle {t_slow * 1e3:.1f} ms '
          f'(median of {ref_steps}); speed ratio {t_slow / t_fast:.0f}x; results agree: '
          f'{agree}')


def bench_hour(fuzzy_type: str, minutes: int) -> None:
    """Step cost and memory over a long run; the shared machine's load varies, so the cost
    of the long-running controller is also compared, interleaved step by step, with a fresh
    one at the end (same load for both)."""
    ctrl = make_controller(fuzzy_type)
    loop = Loop(ctrl, ctrl.limits)
    per_min = int(60 * RATE_HZ)
    medians, p10s, rss = [], [], []
    gc.collect()
    traced0 = 0
    for m in range(minutes):
        if m == 1:
            tracemalloc.start()
        times = np.array([loop.step() for _ in range(per_min)])
        loop.cpu.clear()
        medians.append(np.median(times) * 1e3)
        p10s.append(np.percentile(times, 10) * 1e3)
        rss.append(rss_mib())
        if m == 1:
            traced0 = tracemalloc.get_traced_memory()[0]
            tracemalloc.stop()
    tracemalloc.start()
    for _ in range(per_min):
        loop.step()
    loop.cpu.clear()
    traced1 = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    fresh = Loop(make_controller(fuzzy_type), ctrl.limits)
    for _ in range(300):
        fresh.step()
    old_t, new_t = [], []
    for _ in range(per_min):
        old_t.append(loop.step())
        new_t.append(fresh.step())
    loop.cpu.clear()
    fresh.cpu.clear()
    old_med, new_med = np.median(old_t) * 1e3, np.median(new_t) * 1e3
    print(f'[hour] {ctrl.name}: {minutes} simulated minutes at {RATE_HZ:.0f} Hz '
          f'({loop.n} steps): median step first minute {medians[0]:.3f} ms, last minute '
          f'{medians[-1]:.3f} ms ({100 * (medians[-1] / medians[0] - 1):+.1f} %); 10th '
          f'percentile {p10s[0]:.3f} -> {p10s[-1]:.3f} ms '
          f'({100 * (p10s[-1] / p10s[0] - 1):+.1f} %); target within 10 %')
    print(f'[hour] per-minute medians (machine load varies): min {min(medians):.3f}, '
          f'max {max(medians):.3f} ms')
    print(f'[hour] interleaved at the end, same load: long-running controller median '
          f'{old_med:.3f} ms vs fresh controller {new_med:.3f} ms '
          f'({100 * (old_med / new_med - 1):+.1f} %)')
    print(f'[hour] RSS after minute 1: {rss[0]:.2f} MiB, at the end: {rss[-1]:.2f} MiB '
          f'({rss[-1] - rss[0]:+.2f} MiB); Python heap still held from one minute of '
          f'steps: minute 2 {traced0 / 1024:.1f} KiB, last minute {traced1 / 1024:.1f} KiB')
    print(f'[hour] tracking error at the end: {loop.error() * 1e3:.2f} mm')


def bench_paired(fuzzy_type: str, rev: str, steps: int) -> None:
    """Paired step times of this tree and of revision ``rev`` on the same loop inputs."""
    name = baseline.load_baseline(rev)
    old_fpc = importlib.import_module(name + '.control.fpc')
    old_base = importlib.import_module(name + '.control.base')
    new = make_controller(fuzzy_type)
    old = old_fpc.FuzzyPredictiveController(
        old_fpc.FPCConfig(population=20, generations=2, horizon_steps=10,
                          alpha_levels=(0.2, 0.5, 0.5, 0.9)), old_base.Limits(), fuzzy_type)
    loop = Loop(new, new.limits)
    inputs = {}

    def stepper(ctrl):
        def step(n):
            if inputs.get('n') != n:
                t = loop.n * DT
                inputs.update(n=n, preview=lissajous(t + loop._offsets),
                              meas=loop.pose + loop.rng.normal(0.0, [0.005, 0.005, 0.002]))
            return ctrl.step(inputs['meas'], inputs['preview'], DT)
        return step

    same = []

    def advance(n, cmds):                  # the plant follows this tree's command
        same.append(np.array_equal(cmds[0], cmds[1])
                    and np.array_equal(old.population, new.population))
        cmd = limit_command(cmds[1], loop.prev, loop.limits, DT)
        loop.prev = cmd
        p = loop.pose
        loop.pose = p + DT * np.array([cmd[0] * math.cos(p[2]), cmd[0] * math.sin(p[2]),
                                       cmd[1]])
        loop.n += 1

    times = baseline.paired_times([stepper(old), stepper(new)], steps, after=advance)
    print(baseline.report(new.name, rev, times))
    print(f'[paired] commands and populations bit-identical to {rev} at {sum(same)} of '
          f'{len(same)} steps (warm-up included)')


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--steps', type=int, default=20000,
                        help='steps for the median/p99 figures (default 20000)')
    parser.add_argument('--quick', action='store_true',
                        help='5 simulated minutes instead of an hour')
    parser.add_argument('--fuzzy-type', choices=('t3', 't2'), default='t3')
    parser.add_argument('--ref-steps', type=int, default=3,
                        help='steps of the loop oracle for the speed ratio (default 3)')
    parser.add_argument('--blas-threads', type=int, default=1,
                        help='OpenBLAS threads (default 1)')
    parser.add_argument('--skip-hour', action='store_true', help='skip the flatness run')
    parser.add_argument('--baseline', metavar='REV', default=None,
                        help='also time the step against git revision REV, paired')
    args = parser.parse_args(argv)
    print(f'[env] python {sys.version.split()[0]}, numpy {np.__version__}, '
          f'OPENBLAS_NUM_THREADS={os.environ.get("OPENBLAS_NUM_THREADS")}, '
          f'cpus {os.cpu_count()}, load average {os.getloadavg()[0]:.2f}')
    bench_steps(args.fuzzy_type, args.steps)
    bench_ratio(args.fuzzy_type, args.ref_steps, 200)
    if args.baseline:
        bench_paired(args.fuzzy_type, args.baseline, min(args.steps, 5000))
    if not args.skip_hour:
        bench_hour(args.fuzzy_type, 5 if args.quick else 60)
    print(f'[env] load average at the end {os.getloadavg()[0]:.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
