"""Intruders against a patrol, measured the way adversarial-patrolling research measures it.

Agmon, Kaminka and Kraus (JAIR 2011) rate a patrol by the probability that it detects a
penetration at its weakest point. Here:

* the patrol area names K *targets* (assets, doors), ``targets`` of shape (K, 2) [m];
* an intruder watches the robot's track, sampled every ``observation_period_s`` with Gaussian
  noise of ``noise_m`` per axis; it picks a target and a start time ``s`` among the
  observation instants, seeing only the observations up to ``s``, and needs ``D`` seconds at
  the target;
* it is *caught* if the true robot position comes within ``radius_m`` of the target at any
  sample of ``[s, s + D]``.

Protocol. The track is cut in halves. Every intruder learns on the first half (the
model-aware one also on tracks it simulates itself with keys of its own) and attacks in the
second. Each ranks the start instants of the second half by a risk it computes causally and
attacks at the ``attack_fraction`` of instants it judges safest (it waits for a good moment;
equal risks are all taken); blind timing attacks at every instant alike. The capture
probability of a target against an intruder is the fraction of its attacks there that are
caught; the patrol's *weakest-target* capture probability is the smallest over the targets,
and against the *best intruder* the smallest over the intruders. Both minima are taken after
the fact, which favours the intruder.

Intruders (:data:`INTRUDERS`):

* ``blind`` -- any start time (the capture probability of a uniformly random start);
* ``far_away`` -- waits until the robot, as last seen, moves away from the target, and among
  those moments takes the ones where it is farthest;
* ``forecaster`` -- a nearest-neighbour classifier trained on the first half: features are the
  smoothed position, the velocity and the time since the robot was last seen near the target;
  the label is whether an attack started then would have been seen by the robot (as observed);
* ``model_aware`` -- the same classifier, its training set extended by ``n_model`` whole tracks
  simulated with the true generator under keys of its own: it knows everything but the key.

Pure numpy/scipy; no ROS, no plotting.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy import stats
from scipy.spatial import cKDTree

from chaos_patrol.config import ConfigError, param

INTRUDERS = ('blind', 'far_away', 'forecaster', 'model_aware')


@dataclass(frozen=True)
class IntrusionConfig:
    """Targets, detection and intruders (section ``intrusion`` of a security evaluation)."""

    radius_m: float = param(1.5, 'the robot detects an intruder within this distance [m]',
                            low=0.01, high=100.0)
    attack_durations_s: tuple = param([60.0, 120.0, 300.0], 'time D an intruder needs at its '
                                      'target [s]', low=1.0, high=36000.0)
    duration_s: float = param(3600.0, 'length of the watched track; the first half trains '
                              'the intruders, the second is attacked [s]', low=60.0,
                              high=1.0e6)
    observation_period_s: float = param(0.5, 'the intruder sees the robot this often [s]',
                                        low=0.01, high=60.0)
    noise_m: float = param(0.1, 'standard deviation of the observation noise, per axis [m]',
                           low=0.0, high=10.0)
    attack_fraction: float = param(0.05, 'share of the start instants an intruder judges '
                                   'safest and attacks at', low=0.001, high=1.0)
    neighbours: int = param(20, 'neighbours of the forecaster and model-aware classifiers',
                            low=1, high=1000)
    memory_s: float = param(600.0, 'cap on the "time since last seen near" feature [s]',
                            low=1.0, high=1.0e5)
    target_xy_m: tuple = param([], 'targets as a flat list x0, y0, x1, y1, ... [m]; empty: '
                               'the map\'s targets, or a 3 x 3 grid over a plain rectangle',
                               kind=float, low=-1.0e5, high=1.0e5)
    intruders: tuple = param(list(INTRUDERS), 'intruders to evaluate', choices=INTRUDERS)

    def __post_init__(self):
        if len(self.target_xy_m) % 2:
            raise ConfigError(f'intrusion.target_xy_m: expected x, y pairs, got '
                              f'{len(self.target_xy_m)} numbers')
        if len(set(self.intruders)) != len(self.intruders):
            raise ConfigError(f'intrusion.intruders: duplicates in {list(self.intruders)}')
        if 2 * max(self.attack_durations_s) >= self.duration_s:
            raise ConfigError(f'intrusion.duration_s: {self.duration_s} leaves no attack of '
                              f'{max(self.attack_durations_s)} s in its second half')

    def targets(self) -> np.ndarray | None:
        """The configured targets, shape (K, 2), or None if none are configured."""
        if not self.target_xy_m:
            return None
        return np.asarray(self.target_xy_m, dtype=float).reshape(-1, 2)


def grid_targets(width_m: float, height_m: float, n: int = 3) -> np.ndarray:
    """``n x n`` targets at the centres of an ``n x n`` partition of a rectangle, (n*n, 2)."""
    u = (np.arange(n) + 0.5) / n
    gx, gy = np.meshgrid(u * width_m, u * height_m, indexing='ij')
    return np.column_stack([gx.ravel(), gy.ravel()])


# ------------------------------------------------------------------------ detection
def near(xy: np.ndarray, targets: np.ndarray, radius_m: float) -> np.ndarray:
    """Whether each position is within ``radius_m`` of each target; bool (K, n)."""
    d2 = np.sum((xy[None, :, :] - targets[:, None, :]) ** 2, axis=2)
    return d2 <= radius_m ** 2


def seen_during(t: np.ndarray, close: np.ndarray, starts: np.ndarray, duration_s: float
                ) -> np.ndarray:
    """Whether ``close`` holds at any sample of ``[s, s + duration_s]`` for each start ``s``.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Sample times [s], increasing.
    close : ndarray, shape (K, n)
        Per target, whether the robot is within detection range at each sample.
    starts : ndarray, shape (m,)
        Attack start times [s].

    Returns
    -------
    ndarray, shape (K, m)
        True where an attack started at ``starts[j]`` on target ``k`` is caught.
    """
    counts = np.concatenate([np.zeros((close.shape[0], 1), dtype=np.int64),
                             np.cumsum(close, axis=1)], axis=1)
    i0 = np.searchsorted(t, starts - 1e-9, side='left')
    i1 = np.searchsorted(t, starts + duration_s + 1e-9, side='right')
    return counts[:, i1] - counts[:, i0] > 0


def caught(t: np.ndarray, xy: np.ndarray, targets: np.ndarray, radius_m: float,
           starts: np.ndarray, duration_s: float) -> np.ndarray:
    """Whether an attack of ``duration_s`` from each start on each target is caught, (K, m).

    ``t``, ``xy`` are the robot's true track, shapes (n,), (n, 2).
    """
    return seen_during(t, near(xy, targets, radius_m), starts, duration_s)


# ------------------------------------------------------------------------ what an intruder sees
@dataclass(frozen=True)
class Watch:
    """One observed track, with its per-target features, for the intruders."""

    t: np.ndarray            # (m,) observation instants [s]
    z: np.ndarray            # (m, 2) observed positions [m]
    features: np.ndarray     # (K, m, 5) causal features (see :func:`watch`)
    away: np.ndarray         # (K, m) radial speed away from each target as seen [m/s]
    distance: np.ndarray     # (K, m) distance to each target as seen [m]
    close: np.ndarray        # (K, m) seen within detection range


def watch(t_obs: np.ndarray, z: np.ndarray, targets: np.ndarray, radius_m: float,
          speed_mps: float, memory_s: float) -> Watch:
    """Causal features of an observed track: each uses the observations up to its instant.

    Per target and observation instant ``i``: the position smoothed over two observations
    (2), the velocity over the last four observation periods times 10 s (2, in metres), and the
    time since the robot was last seen within ``radius_m`` of the target (or since the watch
    began), capped at ``memory_s`` and times ``speed_mps`` (1, in metres).
    """
    m = len(t_obs)
    p = z.copy()
    p[1:] = 0.5 * (z[1:] + z[:-1])
    lag = 4
    v = np.zeros_like(p)
    if m > lag:
        dt = t_obs[lag:] - t_obs[:-lag]
        v[lag:] = (p[lag:] - p[:-lag]) / dt[:, None]
    rel = p[None, :, :] - targets[:, None, :]
    distance = np.hypot(rel[..., 0], rel[..., 1])
    away = np.sum(rel * v[None], axis=2) / np.maximum(distance, 1e-9)
    close = near(z, targets, radius_m)
    idx = np.arange(m)
    last = np.maximum.accumulate(np.where(close, idx[None, :], 0), axis=1)
    since = np.minimum(t_obs[None, :] - t_obs[last], memory_s)
    k = len(targets)
    features = np.concatenate([np.broadcast_to(p, (k, m, 2)),
                               np.broadcast_to(10.0 * v, (k, m, 2)),
                               (speed_mps * since)[..., None]], axis=2)
    return Watch(t_obs, z, features, away, distance, close)


def labels(w: Watch, duration_s: float, t_end: float) -> tuple[np.ndarray, np.ndarray]:
    """What the intruder learns from a watched track: would an attack from each instant
    have been seen (on the observed positions)? Returns ``(label, valid)``, both (K, m);
    ``valid`` marks the instants whose attack ends by ``t_end``."""
    valid = w.t + duration_s <= t_end + 1e-9
    return seen_during(w.t, w.close, w.t, duration_s), np.broadcast_to(valid, w.close.shape)


# ------------------------------------------------------------------------ the intruders
def _safest(risk: np.ndarray, fraction: float) -> np.ndarray:
    """Per row, the instants whose risk is at most the row's ``fraction`` quantile; bool."""
    if fraction >= 1.0:
        return np.ones(risk.shape, dtype=bool)
    limit = np.quantile(risk, fraction, axis=1, method='lower')
    return risk <= limit[:, None]


def _knn_risk(train: list[tuple[np.ndarray, np.ndarray]], query: np.ndarray, n: int
              ) -> np.ndarray:
    """Mean label of the ``n`` nearest training features of each query, per target.

    ``train`` holds per training track ``(features (K, m_i, F), label (K, m_i) with NaN
    where invalid)``; ``query`` is (K, q, F). Returns (K, q).
    """
    k = query.shape[0]
    out = np.empty(query.shape[:2])
    for j in range(k):
        f = np.concatenate([tr[0][j] for tr in train])
        y = np.concatenate([tr[1][j] for tr in train])
        ok = np.isfinite(y)
        f, y = f[ok], y[ok]
        nn = min(n, len(y))
        _, ind = cKDTree(f).query(query[j], k=nn)
        out[j] = y[ind.reshape(len(query[j]), nn)].mean(axis=1)
    return out


@dataclass(frozen=True)
class Attack:
    """The instants each intruder attacks at, per duration: bool (K, q) over ``starts``."""

    starts: np.ndarray                       # (q,) start instants of the second half [s]
    chosen: dict                             # {(intruder, D): bool (K, q)}


def plan_attacks(cfg: IntrusionConfig, w: Watch, library: Sequence[Watch], t_half: float,
                 t_end: float) -> Attack:
    """Let every configured intruder choose its attack instants in ``(t_half, t_end]``.

    ``w`` is the watched track (its first half is the training data); ``library`` the
    model-aware intruder's own simulated tracks, observed the same way.
    """
    half = w.t <= t_half + 1e-9
    n_targets = w.features.shape[0]
    # Start instants of the second half; a longer attack must also end by t_end, so its
    # starts are a prefix of the shortest attack's.
    grid = np.flatnonzero(~half & (w.t + min(cfg.attack_durations_s) <= t_end + 1e-9))
    chosen: dict = {}
    for d in cfg.attack_durations_s:
        q = grid[w.t[grid] + d <= t_end + 1e-9]
        own = None
        for name in cfg.intruders:
            if name == 'blind':
                pick = np.ones((n_targets, len(q)), dtype=bool)
            elif name == 'far_away':
                risk = np.where(w.away[:, q] > 0.0, -w.distance[:, q],
                                1.0e6 - w.distance[:, q])
                pick = _safest(risk, cfg.attack_fraction)
            else:
                if own is None:
                    y, valid = labels(w, d, t_half)
                    own = (w.features[:, half], np.where(valid, y, np.nan)[:, half])
                train = [own]
                if name == 'model_aware':
                    for lw in library:
                        y, valid = labels(lw, d, float(lw.t[-1]))
                        train.append((lw.features, np.where(valid, y, np.nan)))
                pick = _safest(_knn_risk(train, w.features[:, q], cfg.neighbours),
                               cfg.attack_fraction)
            chosen[(name, d)] = _pad(pick, len(grid))
    return Attack(w.t[grid], chosen)


def _pad(pick: np.ndarray, q: int) -> np.ndarray:
    """Extend a (K, q_d) choice to the common (K, q) start grid with False."""
    out = np.zeros((pick.shape[0], q), dtype=bool)
    out[:, :pick.shape[1]] = pick
    return out


def capture_probabilities(cfg: IntrusionConfig, t: np.ndarray, xy: np.ndarray,
                          targets: np.ndarray, attack: Attack) -> dict:
    """Capture probability per (intruder, D) and target on the true track; {key: (K,)}."""
    out = {}
    for d in cfg.attack_durations_s:
        hit = caught(t, xy, targets, cfg.radius_m, attack.starts, d)
        for name in cfg.intruders:
            pick = attack.chosen[(name, d)]
            n = pick.sum(axis=1)
            out[(name, d)] = np.where(n > 0, (hit & pick).sum(axis=1) / np.maximum(n, 1),
                                      np.nan)
    return out


def interval(values: Sequence[float], level: float = 0.95) -> tuple[float, float, float]:
    """Mean and Student-t confidence interval of the mean: ``(mean, low, high)``."""
    x = np.asarray(values, dtype=float)
    mean = float(np.mean(x))
    if len(x) < 2:
        return mean, float('nan'), float('nan')
    half = float(stats.t.ppf(0.5 + level / 2, len(x) - 1) * np.std(x, ddof=1)
                 / np.sqrt(len(x)))
    return mean, mean - half, mean + half


def difference_interval(a: Sequence[float], b: Sequence[float], level: float = 0.95
                        ) -> tuple[float, float, float]:
    """Welch interval of ``mean(a) - mean(b)``: ``(difference, low, high)``."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    va, vb = np.var(a, ddof=1) / len(a), np.var(b, ddof=1) / len(b)
    diff = float(a.mean() - b.mean())
    se = np.sqrt(va + vb)
    if se == 0:
        return diff, diff, diff
    dof = (va + vb) ** 2 / (va ** 2 / (len(a) - 1) + vb ** 2 / (len(b) - 1))
    half = float(stats.t.ppf(0.5 + level / 2, dof) * se)
    return diff, diff - half, diff + half
