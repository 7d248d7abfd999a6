"""Metrics of closed-loop runs and their aggregation over paired seeds.

The tracking error of a step is the distance between the true robot position (axle centre)
and the reference point of that instant (under a progress governor, the governed one);
steady state is ``t >= settle_s``, minus the recovery after each jump of the reference
(:func:`recovery_mask`): a jump no robot can follow measures the speed limit, not the
tracking. Every controller is scored on the same point and the same window. Pure
numpy/stdlib; no ROS, no plotting.
"""

from __future__ import annotations

import math
from collections import defaultdict
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from chaos_patrol.evaluation.closed_loop import RunRecord


def rmse(values: np.ndarray) -> float:
    """Root mean square of ``values`` (NaN for an empty array)."""
    values = np.asarray(values, dtype=float)
    return float(np.sqrt(np.mean(values ** 2))) if values.size else math.nan


def tracking_error(pose: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Euclidean position error ``|ref - pose[:, :2]|``, shape (n,) [m]."""
    pose = np.asarray(pose, dtype=float)
    ref = np.asarray(ref, dtype=float)
    return np.hypot(ref[:, 0] - pose[:, 0], ref[:, 1] - pose[:, 1])


def estimated_point(pose: np.ndarray, offset_m: float) -> np.ndarray:
    """Pose of the point ``offset_m`` ahead of the axle, shape (n, 3) (phi kept)."""
    pose = np.array(pose, dtype=float)
    pose[:, 0] += offset_m * np.cos(pose[:, 2])
    pose[:, 1] += offset_m * np.sin(pose[:, 2])
    return pose


def per_mode_rmse(error: np.ndarray, mode: np.ndarray) -> dict[str, float]:
    """RMSE of ``error`` over the steps of each switching mode, keyed by the mode (str)."""
    error, mode = np.asarray(error, dtype=float), np.asarray(mode)
    return {str(int(m)): rmse(error[mode == m]) for m in np.unique(mode)}


def chatter(command: np.ndarray) -> np.ndarray:
    """Mean absolute step-to-step change of each command component, shape (m,)."""
    command = np.asarray(command, dtype=float)
    if len(command) < 2:
        return np.zeros(command.shape[1])
    return np.mean(np.abs(np.diff(command, axis=0)), axis=0)


def effort(command: np.ndarray) -> np.ndarray:
    """Root mean square of each command component, shape (m,)."""
    command = np.asarray(command, dtype=float)
    return np.sqrt(np.mean(command ** 2, axis=0))


def quantiles_ms(step_time_s: np.ndarray) -> tuple[float, float]:
    """Median and 99th percentile of the finite step times, in milliseconds."""
    st = np.asarray(step_time_s, dtype=float)
    st = st[np.isfinite(st)]
    if not st.size:
        return math.nan, math.nan
    return float(np.median(st) * 1e3), float(np.quantile(st, 0.99) * 1e3)


def recovery_mask(ref: np.ndarray, dt: float, v_max_mps: float, recovery_s: float
                  ) -> tuple[np.ndarray, int]:
    """Steps in the recovery after a jump of the reference, and the number of jumps.

    A jump is a run of consecutive reference steps each longer than 2 v_max dt (twice what
    the robot can drive in a period; a jump sampled between two path samples spans two
    steps); its length D is the distance from the point before to the point after it. The
    recovery covers the points inside the jump and D / v_max + ``recovery_s`` after it.
    """
    ref = np.asarray(ref, dtype=float)
    n = len(ref)
    mask = np.zeros(n, dtype=bool)
    if n < 2:
        return mask, 0
    step = np.hypot(*np.diff(ref, axis=0).T)
    fast = step > 2.0 * v_max_mps * dt
    starts = np.nonzero(fast & ~np.concatenate([[False], fast[:-1]]))[0]
    for k in starts:
        end = k
        while end + 1 < len(fast) and fast[end + 1]:
            end += 1
        jump = float(np.hypot(*(ref[end + 1] - ref[k])))
        length = int(math.ceil((jump / v_max_mps + recovery_s) / dt))
        mask[k + 1:end + 1 + length] = True
    return mask, int(len(starts))


def run_metrics(record: RunRecord, settle_s: float, divergence_error_m: float,
                recovery_s: float = 1.0) -> dict[str, Any]:
    """Scalar metrics of one run (JSON-ready; NaN stands for "not applicable").

    Keys: ``rmse_m`` and ``max_error_m`` (steady state outside jump recoveries),
    ``rmse_recovery_m`` (steady state inside them), ``jumps``, ``progress`` (path time
    reached / patrol time; 1 without a governor), ``rmse_all_m`` (whole run),
    ``rmse_per_mode_m`` (steady state, per mode), ``effort_v_mps`` / ``effort_w_rps`` (RMS
    command), ``chatter_v_mps`` / ``chatter_w_rps`` (mean |delta u| per step),
    ``estimator_rmse_m`` (estimate vs the true position of the estimated point, steady
    state), ``step_ms_median`` /
    ``step_ms_p99``, ``stopped_steps``, ``diverged``, ``realtime_factor``.
    """
    error = tracking_error(record.pose, record.ref)
    finite = np.isfinite(error)
    recovering, jumps = recovery_mask(record.ref, record.dt, record.v_max_mps, recovery_s)
    steady_all = (record.t >= settle_s) & finite
    steady = steady_all & ~recovering
    rec_err = error[steady_all & recovering]
    e_ss = error[steady]
    cmd_ss = record.command[steady]
    point = estimated_point(record.pose, record.point_offset_m)
    est_err = math.nan
    if record.has_estimate:
        ok = steady & np.all(np.isfinite(record.estimate), axis=1)
        est_err = rmse(tracking_error(point[ok], record.estimate[ok]))
    med, p99 = quantiles_ms(record.step_time_s)
    max_err = float(e_ss.max()) if e_ss.size else math.nan
    diverged = (not record.state_finite or not bool(finite.all())
                or not (max_err <= divergence_error_m))
    eff, cha = effort(cmd_ss), chatter(cmd_ss)
    simulated = len(record.t) * record.dt
    progress = 1.0
    if record.path_time is not None and np.isfinite(record.path_time).any():
        last = int(np.nonzero(np.isfinite(record.path_time))[0][-1])
        progress = float(record.path_time[last] / max(record.t[last], record.dt))
    return {
        'controller': record.controller,
        'condition': record.condition,
        'stress': record.stress,
        'jumps': jumps,
        'rmse_recovery_m': rmse(rec_err),
        'progress': progress,
        'reference': record.reference,
        'seed': record.seed,
        'sigma_m': record.sigma_m,
        'rmse_m': rmse(e_ss),
        'max_error_m': max_err,
        'rmse_all_m': rmse(error[finite]),
        'rmse_per_mode_m': per_mode_rmse(e_ss, record.mode[steady]),
        'effort_v_mps': float(eff[0]),
        'effort_w_rps': float(eff[1]),
        'chatter_v_mps': float(cha[0]),
        'chatter_w_rps': float(cha[1]),
        'estimator_rmse_m': est_err,
        'step_ms_median': med,
        'step_ms_p99': p99,
        'stopped_steps': int(record.stopped.sum()),
        'diverged': bool(diverged),
        'realtime_factor': simulated / record.wall_time_s if record.wall_time_s > 0 else math.nan,
    }


def _mean_ci(values: Sequence[float]) -> tuple[float, float, float]:
    """Mean, sample standard deviation and the half-width of a normal 95 % interval."""
    v = np.asarray([x for x in values if math.isfinite(x)], dtype=float)
    if not v.size:
        return math.nan, math.nan, math.nan
    sd = float(v.std(ddof=1)) if v.size > 1 else 0.0
    return float(v.mean()), sd, 1.96 * sd / math.sqrt(v.size)


def aggregate(runs: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Aggregate run metrics per (reference, sigma, controller) over the seeds.

    Each row also counts ``wins``: the seeds on which this controller had the lowest steady
    RMSE of all controllers at the same reference, seed and sigma (paired comparison). A
    pooled row with reference ``all`` aggregates over the references.
    """
    runs = list(runs)
    best: dict[tuple, float] = {}
    for r in runs:
        key = (r.get('condition', 'base'), r['reference'], r['seed'], r['sigma_m'])
        if math.isfinite(r['rmse_m']):
            best[key] = min(best.get(key, math.inf), r['rmse_m'])
    groups: dict[tuple, list] = defaultdict(list)
    for r in runs:
        cond = r.get('condition', 'base')
        groups[(cond, r['reference'], r['sigma_m'], r['controller'])].append(r)
        if not r.get('stress', False):
            groups[(cond, 'all', r['sigma_m'], r['controller'])].append(r)
    rows = []
    for (cond, ref, sigma, ctl), members in groups.items():
        mean, sd, ci = _mean_ci([m['rmse_m'] for m in members])
        wins = sum(1 for m in members
                   if m['rmse_m'] == best.get((cond, m['reference'], m['seed'], m['sigma_m'])))
        rows.append({
            'condition': cond,
            'reference': ref, 'sigma_m': sigma, 'controller': ctl, 'n': len(members),
            'progress': _nanmean([m.get('progress', 1.0) for m in members]),
            'rmse_recovery_m': _nanmean([m.get('rmse_recovery_m', math.nan)
                                         for m in members]),
            'rmse_mean_m': mean, 'rmse_sd_m': sd, 'rmse_ci95_m': ci,
            'max_error_m': float(np.nanmax([m['max_error_m'] for m in members])),
            'chatter_w_rps': float(np.nanmean([m['chatter_w_rps'] for m in members])),
            'effort_v_mps': float(np.nanmean([m['effort_v_mps'] for m in members])),
            'estimator_rmse_m': _nanmean([m['estimator_rmse_m'] for m in members]),
            'step_ms_median': _nanmean([m['step_ms_median'] for m in members]),
            'step_ms_p99': _nanmax([m['step_ms_p99'] for m in members]),
            'diverged': sum(1 for m in members if m['diverged']),
            'wins': wins,
        })
    rows.sort(key=lambda r: (r['condition'], r['reference'] == 'all', r['reference'],
                             r['sigma_m'], r['controller']))
    return rows


def _nanmean(values: Sequence[float]) -> float:
    v = np.asarray(values, dtype=float)
    return float(np.nanmean(v)) if np.isfinite(v).any() else math.nan


def _nanmax(values: Sequence[float]) -> float:
    v = np.asarray(values, dtype=float)
    return float(np.nanmax(v)) if np.isfinite(v).any() else math.nan


def noise_table(rows: Sequence[Mapping[str, Any]], reference: str = 'all',
                controllers: Sequence[str] | None = None, condition: str = 'base') -> str:
    """Markdown table of steady RMSE (mean +- 95 % CI, in mm) per controller and sigma.

    The best mean of each column is bold; a controller that diverged on any seed is marked
    with the count of divergent runs.
    """
    sel = [r for r in rows if r['reference'] == reference
           and r.get('condition', 'base') == condition]
    sigmas = sorted({r['sigma_m'] for r in sel})
    names = list(controllers) if controllers else sorted({r['controller'] for r in sel})
    cell = {(r['controller'], r['sigma_m']): r for r in sel}
    best = {s: min((cell[(c, s)]['rmse_mean_m'] for c in names if (c, s) in cell),
                   default=math.nan) for s in sigmas}
    head = '| controller | ' + ' | '.join(f'sigma = {s * 1e3:g} mm' for s in sigmas) + \
        ' | wins | diverged |'
    lines = [head, '|' + '---|' * (len(sigmas) + 3)]
    for c in names:
        cells, wins, div, n = [], 0, 0, 0
        for s in sigmas:
            r = cell.get((c, s))
            if r is None:
                cells.append('-')
                continue
            text = f'{r["rmse_mean_m"] * 1e3:.1f} ± {r["rmse_ci95_m"] * 1e3:.1f}'
            if r['rmse_mean_m'] == best[s]:
                text = f'**{text}**'
            cells.append(text)
            wins += r['wins']
            div += r['diverged']
            n += r['n']
        lines.append(f'| {c} | ' + ' | '.join(cells) + f' | {wins}/{n} | {div} |')
    return '\n'.join(lines) + '\n'


def matrix_table(rows: Sequence[Mapping[str, Any]], reference: str,
                 controllers: Sequence[str], conditions: Sequence[str]) -> str:
    """Markdown table of one reference: a row per controller, a column per (condition, sigma).

    Cells are the steady RMSE in mm, mean +- 95 % CI; the best mean of a column is bold, and
    a mean within 5 % of it is marked with an asterisk.
    """
    sel = [r for r in rows if r['reference'] == reference]
    columns = [(c, s) for c in conditions
               for s in sorted({r['sigma_m'] for r in sel if r['condition'] == c})]
    cell = {(r['condition'], r['sigma_m'], r['controller']): r for r in sel}
    head = '| controller | ' + ' | '.join(f'{c} σ={s * 1e3:g}' for c, s in columns) + ' |'
    lines = [head, '|' + '---|' * (len(columns) + 1)]
    best = {col: min((cell[col + (n,)]['rmse_mean_m'] for n in controllers
                      if col + (n,) in cell), default=math.nan) for col in columns}
    for name in controllers:
        cells = []
        for col in columns:
            r = cell.get(col + (name,))
            if r is None:
                cells.append('-')
                continue
            text = f'{r["rmse_mean_m"] * 1e3:.1f} ± {r["rmse_ci95_m"] * 1e3:.1f}'
            if r['rmse_mean_m'] == best[col]:
                text = f'**{text}**'
            elif r['rmse_mean_m'] <= 1.05 * best[col]:
                text += '*'
            cells.append(text)
        lines.append(f'| {name} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines) + '\n'


def controller_table(rows: Sequence[Mapping[str, Any]], controller: str,
                     peers: Sequence[str], references: Sequence[str],
                     conditions: Sequence[str]) -> str:
    """Markdown table of one controller: a row per reference, a column per (condition,
    sigma), the README's form.

    A cell is ``controller``'s steady RMSE in mm, mean +- 95 % CI, bold where it is the best
    of itself and ``peers``; elsewhere the best peer and its mean follow in brackets, with an
    asterisk when ``controller`` is within 5 % of it.
    """
    cell = {(r['reference'], r['condition'], r['sigma_m'], r['controller']): r for r in rows}
    columns = [(c, s) for c in conditions
               for s in sorted({r['sigma_m'] for r in rows if r['condition'] == c})]
    head = '| path | ' + ' | '.join(f'{c} σ={s * 1e3:g}' for c, s in columns) + ' |'
    lines = [head, '|' + '---|' * (len(columns) + 1)]
    for ref in references:
        cells = []
        for cond, sigma in columns:
            own = cell.get((ref, cond, sigma, controller))
            if own is None:
                cells.append('-')
                continue
            text = f'{own["rmse_mean_m"] * 1e3:.1f} ± {own["rmse_ci95_m"] * 1e3:.1f}'
            others = [(cell[k]['rmse_mean_m'], name) for name in peers
                      if name != controller and (k := (ref, cond, sigma, name)) in cell]
            best, name = min(others, default=(math.inf, ''))
            if own['rmse_mean_m'] <= best:
                text = f'**{text}**'
            else:
                text += f' ({name} {best * 1e3:.1f})'
                if own['rmse_mean_m'] <= 1.05 * best:
                    text += '*'
            cells.append(text)
        lines.append(f'| {ref} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines) + '\n'


def ratio_to_best(rows: Sequence[Mapping[str, Any]], controller: str,
                  peers: Sequence[str]) -> list[dict[str, Any]]:
    """Per cell (condition, reference, sigma): ``controller``'s mean over the best peer's.

    A ratio <= 1.05 meets "best or within 5 % of the best". Peers are the compared
    controllers (not the ablations).
    """
    cell: dict[tuple, dict] = defaultdict(dict)
    for r in rows:
        if r['controller'] == controller or r['controller'] in peers:
            cell[(r['condition'], r['reference'], r['sigma_m'])][r['controller']] = r
    out = []
    for (cond, ref, sigma), members in sorted(cell.items()):
        if controller not in members:
            continue
        best_name = min(members, key=lambda n: members[n]['rmse_mean_m'])
        best = members[best_name]['rmse_mean_m']
        own = members[controller]['rmse_mean_m']
        out.append({'condition': cond, 'reference': ref, 'sigma_m': sigma,
                    'best': best_name, 'best_rmse_m': best, 'rmse_m': own,
                    'ratio': own / best if best > 0 else math.inf})
    return out
