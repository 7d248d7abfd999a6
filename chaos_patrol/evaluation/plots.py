"""Figures of the headless evaluation (matplotlib, Agg backend; the only plotting module).

* :func:`plot_trajectories` -- reference and robot paths, and the tracking error over time
  (the paper's Fig. 7);
* :func:`plot_controls` -- the commanded v and w of every controller (Fig. 8);
* :func:`plot_estimation` -- estimator output against the true position (Fig. 9);
* :func:`plot_noise_table` -- steady RMSE against the noise level, with the table;
* :func:`plot_error_over_time` -- the tracking error of every controller over time, one
  panel per reference path.

Every function takes plain arrays/dicts (the ``trace`` mappings of
:func:`chaos_patrol.evaluation.cli.trace_of`) and writes one PNG.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402

Trace = Mapping[str, Any]


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _error(trace: Trace) -> np.ndarray:
    pose, ref = np.asarray(trace['pose']), np.asarray(trace['ref'])
    return np.hypot(ref[:, 0] - pose[:, 0], ref[:, 1] - pose[:, 1])


def plot_trajectories(traces: Sequence[Trace], path: str | Path, title: str = '') -> Path:
    """Paths in the plane and tracking error against time, one line per controller."""
    fig, (ax_xy, ax_e) = plt.subplots(1, 2, figsize=(12, 5))
    ref = np.asarray(traces[0]['ref'])
    ax_xy.plot(ref[:, 0], ref[:, 1], 'k-', lw=2.0, alpha=0.35, label='reference')
    ax_xy.plot(ref[0, 0], ref[0, 1], 'ko', label='start')
    for tr in traces:
        pose = np.asarray(tr['pose'])
        ax_xy.plot(pose[:, 0], pose[:, 1], lw=1.0, label=tr['controller'])
        ax_e.plot(tr['t'], _error(tr) * 1e3, lw=0.8, label=tr['controller'])
    ax_xy.set_xlabel('x [m]')
    ax_xy.set_ylabel('y [m]')
    ax_xy.set_aspect('equal', adjustable='datalim')
    ax_xy.legend(fontsize=8)
    ax_e.set_xlabel('t [s]')
    ax_e.set_ylabel('tracking error [mm]')
    _mode_shading(ax_e, traces[0])
    ax_e.legend(fontsize=8)
    fig.suptitle(title or 'tracking')
    fig.tight_layout()
    return _save(fig, path)


def _mode_shading(ax, trace: Trace) -> None:
    """Shade alternating switching modes in the background of a time axis."""
    t, mode = np.asarray(trace['t']), np.asarray(trace['mode'])
    if len(t) < 2:
        return
    edges = np.flatnonzero(np.diff(mode)) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [len(t) - 1]])
    for a, b in zip(starts, ends):
        if mode[a] % 2:
            ax.axvspan(t[a], t[b], color='0.9', zorder=0)


def plot_controls(traces: Sequence[Trace], path: str | Path, title: str = '') -> Path:
    """Commanded linear and angular velocity of every controller against time."""
    fig, (ax_v, ax_w) = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
    for tr in traces:
        cmd = np.asarray(tr['command'])
        ax_v.plot(tr['t'], cmd[:, 0], lw=0.8, label=tr['controller'])
        ax_w.plot(tr['t'], cmd[:, 1], lw=0.8, label=tr['controller'])
    ax_v.set_ylabel('v [m/s]')
    ax_w.set_ylabel('w [rad/s]')
    ax_w.set_xlabel('t [s]')
    ax_v.legend(fontsize=8, ncol=len(traces))
    fig.suptitle(title or 'control signals')
    fig.tight_layout()
    return _save(fig, path)


def plot_estimation(traces: Sequence[Trace], path: str | Path, title: str = '') -> Path:
    """Estimator output against the true and measured position, x and y channels."""
    with_est = [tr for tr in traces if np.isfinite(np.asarray(tr['estimate'])).any()]
    # the estimators track the point point_offset_m ahead of the axle
    truth = {id(tr): _point(tr) for tr in with_est}
    fig, axes = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    if not with_est:
        for ax in axes:
            ax.text(0.5, 0.5, 'no controller of this run exposes an estimate',
                    ha='center', va='center', transform=ax.transAxes)
    else:
        first = with_est[0]
        pose, meas = truth[id(first)], _point(first, 'measured')
        for i, (ax, axis) in enumerate(zip(axes[:2], 'xy')):
            ax.plot(first['t'], meas[:, i], '.', ms=1.0, color='0.6', label='measured')
            d = float(first.get('point_offset_m', 0.0))
            ax.plot(first['t'], pose[:, i], 'k-', lw=1.2,
                    label=f'true (point {d:g} m ahead of the axle)' if d else 'true')
            for tr in with_est:
                ax.plot(tr['t'], np.asarray(tr['estimate'])[:, i], lw=0.9,
                        label=f'{tr["controller"]} estimate')
            ax.set_ylabel(f'{axis} [m]')
            ax.legend(fontsize=8, ncol=4)
        for tr in with_est:
            est, pose = np.asarray(tr['estimate']), truth[id(tr)]
            err = np.hypot(est[:, 0] - pose[:, 0], est[:, 1] - pose[:, 1])
            axes[2].plot(tr['t'], err * 1e3, lw=0.8, label=tr['controller'])
        axes[2].set_ylabel('estimation error [mm]')
        axes[2].legend(fontsize=8)
    axes[2].set_xlabel('t [s]')
    fig.suptitle(title or 'estimation')
    fig.tight_layout()
    return _save(fig, path)


def _point(trace: Trace, key: str = 'pose') -> np.ndarray:
    """Position of the estimated point (``point_offset_m`` ahead of the axle), (n, 2)."""
    pose = np.asarray(trace[key], dtype=float)
    d = float(trace.get('point_offset_m', 0.0))
    return pose[:, :2] + d * np.column_stack([np.cos(pose[:, 2]), np.sin(pose[:, 2])])


def plot_noise_table(rows: Sequence[Mapping[str, Any]], path: str | Path,
                     controllers: Sequence[str], title: str = '') -> Path:
    """Steady RMSE (mean and 95 % CI over seeds) against sigma, one panel per reference.

    The last panel prints the pooled table (reference ``all``) as text.
    """
    refs = sorted({r['reference'] for r in rows}, key=lambda s: (s == 'all', s))
    fig, axes = plt.subplots(1, len(refs) + 1, figsize=(5.0 * (len(refs) + 1), 4.5))
    for ax, ref in zip(axes, refs):
        for c in controllers:
            sel = sorted((r for r in rows if r['reference'] == ref and r['controller'] == c),
                         key=lambda r: r['sigma_m'])
            if not sel:
                continue
            s = np.array([r['sigma_m'] for r in sel]) * 1e3
            m = np.array([r['rmse_mean_m'] for r in sel]) * 1e3
            ci = np.array([r['rmse_ci95_m'] for r in sel]) * 1e3
            ax.errorbar(s, m, yerr=ci, marker='o', capsize=3, lw=1.0, label=c)
        ax.set_title(ref)
        ax.set_xlabel('position noise sigma [mm]')
        ax.set_ylabel('steady RMSE [mm]')
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    table_ax = axes[-1]
    table_ax.axis('off')
    pooled = [r for r in rows if r['reference'] == 'all']
    sigmas = sorted({r['sigma_m'] for r in pooled})
    cell = {(r['controller'], r['sigma_m']): r for r in pooled}
    text = [[f'{cell[(c, s)]["rmse_mean_m"] * 1e3:.1f}' if (c, s) in cell else '-'
             for s in sigmas] for c in controllers]
    if text:
        tab = table_ax.table(cellText=text, rowLabels=list(controllers),
                             colLabels=[f'{s * 1e3:g} mm' for s in sigmas], loc='center')
        tab.scale(1.0, 1.4)
        table_ax.set_title('steady RMSE [mm], all references')
    fig.suptitle(title or 'noise table')
    fig.tight_layout()
    return _save(fig, path)


def plot_error_over_time(traces: Sequence[Trace], path: str | Path, title: str = '') -> Path:
    """Tracking error over time per controller, one panel per reference (log scale)."""
    refs = list(dict.fromkeys(t['reference'] for t in traces))
    fig, axes = plt.subplots(len(refs), 1, figsize=(11, 2.4 * len(refs) + 0.6), sharex=True,
                             squeeze=False)
    for ax, ref in zip(axes[:, 0], refs):
        for tr in (t for t in traces if t['reference'] == ref):
            ax.semilogy(tr['t'], np.maximum(_error(tr) * 1e3, 0.1), lw=0.8,
                        label=tr['controller'])
        ax.set_ylabel(f'{ref}\nerror [mm]')
        ax.grid(True, which='both', alpha=0.3)
    axes[0, 0].legend(fontsize=7, ncol=min(5, len(axes[0, 0].lines)), loc='upper right')
    axes[-1, 0].set_xlabel('t [s]')
    fig.suptitle(title or 'tracking error')
    fig.tight_layout()
    return _save(fig, path)
