"""The patrol report: a CSV of the run, PNG plots and the tracking RMSE.

Input is a dict of equally sampled columns (see :func:`resample`). matplotlib is imported only
here, with the Agg backend, so nothing else in the package needs a display.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Mapping

import numpy as np

COLUMNS = ('t', 'ref_x', 'ref_y', 'x', 'y', 'yaw', 'odom_x', 'odom_y', 'v_cmd', 'w_cmd',
           'mode', 'switching_value', 'error')


def resample(series: Mapping[str, tuple[np.ndarray, np.ndarray]], t0: float, t1: float,
             dt: float) -> dict[str, np.ndarray]:
    """Put time series on one grid ``t0..t1`` step ``dt``.

    Parameters
    ----------
    series
        name -> (times (n,), values (n, k)); ``mode`` and ``cmd`` are held (zero-order),
        everything else is interpolated linearly.
    """
    t = np.arange(t0, t1, dt)
    out = {'t': t - t0}

    def lin(name, col):
        ts, vs = series[name]
        return np.interp(t, ts, vs[:, col]) if len(ts) else np.full_like(t, np.nan)

    def hold(name, col):
        ts, vs = series[name]
        if not len(ts):
            return np.full_like(t, np.nan)
        i = np.clip(np.searchsorted(ts, t, side='right') - 1, 0, len(ts) - 1)
        v = vs[i, col].astype(float)
        v[t < ts[0]] = np.nan
        return v

    out['ref_x'], out['ref_y'] = lin('reference', 0), lin('reference', 1)
    out['x'], out['y'], out['yaw'] = lin('truth', 0), lin('truth', 1), lin('truth', 2)
    out['odom_x'], out['odom_y'] = lin('odom', 0), lin('odom', 1)
    out['v_cmd'], out['w_cmd'] = hold('cmd', 0), hold('cmd', 1)
    out['mode'] = hold('mode', 0)
    out['switching_value'] = hold('switching', 0) if 'switching' in series else \
        np.full_like(t, np.nan)
    out['error'] = np.hypot(out['x'] - out['ref_x'], out['y'] - out['ref_y'])
    return out


def rmse(error: np.ndarray) -> float:
    """Root-mean-square of the finite entries."""
    e = error[np.isfinite(error)]
    return float(np.sqrt(np.mean(e ** 2))) if len(e) else float('nan')


def write_csv(path: Path, data: Mapping[str, np.ndarray]) -> None:
    """Write the columns of :data:`COLUMNS` as CSV."""
    with open(path, 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for row in zip(*(data[c] for c in COLUMNS)):
            w.writerow([f'{v:.6g}' for v in row])


def write_plots(out_dir: Path, data: Mapping[str, np.ndarray], area: tuple[float, float],
                settle_s: float, title: str = '', grid=None) -> list[Path]:
    """Write the four report figures; return their paths.

    With ``grid`` (a :class:`~chaos_patrol.maps.OccupancyMap`) the path figure draws the map
    and its targets instead of the area rectangle.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    t = data['t']
    paths = []

    if grid is None:
        fig, ax = plt.subplots(figsize=(6, 6))
        ax.add_patch(plt.Rectangle((0, 0), area[0], area[1], fill=False, ec='0.5'))
        lim = dict(xlim=(-0.2, area[0] + 0.2), ylim=(-0.2, area[1] + 0.2))
    else:
        x0, y0, x1, y1 = grid.bounds()
        fig, ax = plt.subplots(figsize=(9, max(3.0, 9 * (y1 - y0) / max(x1 - x0, 1e-9))))
        ax.imshow(grid.occupied, origin='lower', extent=(x0, x1, y0, y1), cmap='Greys',
                  interpolation='nearest', alpha=0.8)
        for target in grid.targets:
            ax.plot(target.x, target.y, '*' if target.kind == 'asset' else 's',
                    color='C3', ms=9)
            ax.annotate(target.name, (target.x, target.y), fontsize=7, xytext=(3, 3),
                        textcoords='offset points')
        lim = dict(xlim=(x0, x1), ylim=(y0, y1))
    ax.plot(data['ref_x'], data['ref_y'], 'k--', lw=1, label='reference')
    ax.plot(data['x'], data['y'], 'C0', lw=1.2, label='robot (ground truth)')
    ax.plot(data['x'][:1], data['y'][:1], 'go', label='start')
    ax.set(xlabel='x [m]', ylabel='y [m]', title=f'path vs reference {title}'.strip(),
           aspect='equal', **lim)
    if grid is None:
        ax.legend(loc='upper right', fontsize=8)
    else:  # above the map, off the targets
        ax.legend(loc='lower right', bbox_to_anchor=(1.0, 1.0), ncol=3, fontsize=8)
    paths.append(_save(fig, out_dir / 'path.png'))

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    if np.any(np.isfinite(data['switching_value'])):
        a1.step(t, data['switching_value'], where='post', color='C1')
        a1.set_ylabel('switching signal')
    else:
        a1.text(0.5, 0.5, 'switching signal withheld (secret key)', ha='center',
                va='center', transform=a1.transAxes)
    a2.step(t, data['mode'], where='post', color='C2')
    a2.set(xlabel='t [s]', ylabel='active mode')
    paths.append(_save(fig, out_dir / 'switching.png'))

    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(t, data['error'], 'C3', lw=1)
    ax.axvline(settle_s, color='0.6', ls=':', label=f'steady state from {settle_s:g} s')
    ax.set(xlabel='t [s]', ylabel='|position error| [m]',
           title=f'tracking error, steady RMSE {rmse(data["error"][t >= settle_s]):.3f} m')
    ax.legend(fontsize=8)
    paths.append(_save(fig, out_dir / 'tracking_error.png'))

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    a1.plot(t, data['v_cmd'], 'C0', lw=1)
    a1.set_ylabel('v [m/s]')
    a2.plot(t, data['w_cmd'], 'C4', lw=1)
    a2.set(xlabel='t [s]', ylabel='w [rad/s]')
    fig.suptitle('velocity commands')
    paths.append(_save(fig, out_dir / 'commands.png'))
    return paths


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt
    plt.close(fig)
    return path
