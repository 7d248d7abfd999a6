"""Observers that try to predict a patrol robot's position ``h`` seconds ahead.

An intruder watches the robot and records a noisy track. Each observer is trained on the
first half of that track, picks its hyper-parameters by blocked validation inside the first
half, and is scored on the second half:

``skill = 1 - MSE(observer) / MSE(guessing the mean of the training positions)``

so 0 means "no better than guessing the centre of where the robot usually is" and 1 means
perfect prediction. Four observers (issue 5, section 2):

* :class:`StayPut` -- the robot will be where it is now (smoothed over a window);
* :class:`ConstantVelocity` -- extrapolate a line fitted over a window, with an optional gain
  and shrinkage towards the mean (pure constant velocity is gain 1, shrink 1);
* :class:`AnalogForecaster` -- nearest-neighbour analog forecasting on delay vectors of the
  observed track;
* :class:`ModelAware` -- the same forecaster, but its library of analogs also holds tracks
  simulated with the *true generator*, its equations and parameters, under keys the observer
  draws itself. It knows everything except the key.

Pure numpy/scipy; no ROS, no plotting.
"""

from __future__ import annotations

import abc
import itertools
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from scipy.spatial import cKDTree

from chaos_patrol.config import ConfigError, param


@dataclass(frozen=True)
class ObserverConfig:
    """How the intruder observes and is scored."""

    horizons_s: tuple = param([5.0, 10.0, 20.0, 30.0, 40.0], 'prediction horizons [s]',
                              low=0.1, high=3600.0)
    observation_period_s: float = param(0.5, 'time between two observations of the robot [s]',
                                        low=0.01, high=60.0)
    noise_m: float = param(0.1, 'standard deviation of the observation noise, per axis [m]',
                           low=0.0, high=10.0)
    n_blocks: int = param(3, 'blocks of the training half used for blocked validation',
                          low=2, high=20)
    query_period_s: float = param(1.0, 'spacing of the prediction instants scored [s]',
                                  low=0.01, high=600.0)

    def __post_init__(self):
        if self.query_period_s < self.observation_period_s:
            raise ConfigError(f'query_period_s: {self.query_period_s} must be >= '
                              f'observation_period_s ({self.observation_period_s})')


def observe(t: np.ndarray, xy: np.ndarray, period_s: float, noise_m: float,
            rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample a track every ``period_s`` and add Gaussian noise.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Sample times [s], increasing.
    xy : ndarray, shape (n, 2)
        True positions [m].
    period_s
        Observation period [s].
    noise_m
        Noise standard deviation per axis [m].
    rng
        Source of the noise.

    Returns
    -------
    t_obs : ndarray, shape (m,)
        Observation times.
    truth : ndarray, shape (m, 2)
        True positions at those times (linear interpolation).
    observed : ndarray, shape (m, 2)
        ``truth`` plus noise.
    """
    t_obs = np.arange(t[0], t[-1] + 1e-9, period_s)
    truth = np.column_stack([np.interp(t_obs, t, xy[:, 0]), np.interp(t_obs, t, xy[:, 1])])
    return t_obs, truth, truth + rng.normal(0.0, noise_m, truth.shape)


class Observer(abc.ABC):
    """Base class: a hyper-parameter grid, a fit on training segments and a prediction.

    Subclasses implement :meth:`candidates`, :meth:`fit` and :meth:`predict`. A model is fitted
    on a list of contiguous *segments* of the observed track (blocked validation leaves one
    block out, so the rest may be two pieces); prediction sees the whole observed track up to
    each query index (the observer's past) and nothing later.
    """

    name = 'observer'

    def candidates(self) -> list[dict[str, Any]]:
        """Return the hyper-parameter grid, in order of preference for ties."""
        return [{}]

    def prepare(self, z: np.ndarray) -> None:
        """Start work on the observed track ``z``: reset caches of per-track features."""

    def fit(self, segments: Sequence[np.ndarray], h: int, params: dict[str, Any]) -> Any:
        """Fit on ``segments`` (each (n_i, 2)) for horizon ``h`` samples; return a model."""
        return None

    @abc.abstractmethod
    def predict(self, model: Any, z: np.ndarray, idx: np.ndarray, h: int,
                params: dict[str, Any]) -> np.ndarray:
        """Predict ``z[idx + h]`` from ``z[:idx + 1]``; return shape (len(idx), 2)."""


class StayPut(Observer):
    """The robot stays where it was last seen (averaged over the last ``window`` samples)."""

    name = 'stay_put'

    def candidates(self) -> list[dict[str, Any]]:
        """Return the hyper-parameter grid (see the class docstring)."""
        return [{'window': w} for w in (1, 2, 4, 8)]

    def predict(self, model, z, idx, h, params):
        """Predict ``z[idx + h]`` from the track up to each ``idx``; shape (len(idx), 2)."""
        return _window_mean(z, idx, params['window'])


class ConstantVelocity(Observer):
    """Extrapolate the velocity of a line fitted over the last ``window`` samples.

    ``prediction = mean + shrink * (p - mean) + gain * v * h``, where ``p`` and ``v`` are the
    fitted current position and velocity and ``mean`` the training mean. Pure constant
    velocity is ``gain = shrink = 1``; smaller values let validation damp the extrapolation
    at long horizons. Optionally clipped to the bounding box of the training positions.
    """

    name = 'constant_velocity'

    def candidates(self) -> list[dict[str, Any]]:
        """Return the hyper-parameter grid (see the class docstring)."""
        grid = itertools.product((2, 4, 8, 16), (1.0, 0.75, 0.5, 0.25, 0.0),
                                 (1.0, 0.75, 0.5), (False, True))
        return [{'window': w, 'gain': g, 'shrink': s, 'clip': c} for w, g, s, c in grid]

    def __init__(self):
        self._fits: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._track: np.ndarray | None = None

    def prepare(self, z):
        """Reset the per-track caches for the observed track ``z``."""
        self._fits, self._track = {}, z

    def fit(self, segments, h, params):
        """Return the model fitted on ``segments`` for horizon ``h`` samples."""
        data = np.concatenate(segments)
        return data.mean(axis=0), data.min(axis=0), data.max(axis=0)

    def predict(self, model, z, idx, h, params):
        """Predict ``z[idx + h]`` from the track up to each ``idx``; shape (len(idx), 2)."""
        mean, low, high = model
        w = params['window']
        if z is not self._track:
            self.prepare(z)
        if w not in self._fits:
            self._fits[w] = _line_fit(z, np.arange(len(z)), w)
        pos, vel = self._fits[w][0][idx], self._fits[w][1][idx]
        pred = mean + params['shrink'] * (pos - mean) + params['gain'] * vel * h
        if params['clip']:
            pred = np.clip(pred, low, high)
        return pred


class AnalogForecaster(Observer):
    """Nearest-neighbour analog forecasting on delay vectors of the observed track.

    The delay vector at index ``i`` is ``(z[i], z[i - lag], ..., z[i - (dim - 1) lag])``;
    the forecast is the mean future (``z[j + h]``, or ``z[i] + z[j + h] - z[j]`` in the
    ``relative`` variant) of the ``k`` library vectors nearest to the query.
    """

    name = 'analog'

    def __init__(self, dims: Sequence[int] = (1, 2, 4), lags: Sequence[int] = (2, 8),
                 neighbours: Sequence[int] = (5, 20, 60)):
        self.dims, self.lags, self.neighbours = tuple(dims), tuple(lags), tuple(neighbours)
        self.prepare(None)

    def prepare(self, z):
        """Reset the per-track caches for the observed track ``z``."""
        # The grid varies k and 'relative' over one tree and one query per (dim, lag, h,
        # training segments): build and query once, with the largest k.
        self._trees: dict[tuple, Any] = {}
        self._queries: dict[tuple, np.ndarray] = {}
        self._track = z

    def candidates(self) -> list[dict[str, Any]]:
        """Return the hyper-parameter grid (see the class docstring)."""
        grid = itertools.product(self.dims, self.lags, self.neighbours, (False, True))
        out = []
        for d, lag, k, rel in grid:
            if d == 1 and lag != self.lags[0]:
                continue  # the lag does not matter for a single point
            out.append({'dim': d, 'lag': lag, 'k': k, 'relative': rel})
        return out

    def library(self, segments: Sequence[np.ndarray]) -> list[np.ndarray]:
        """Return the segments the analogs are taken from."""
        return list(segments)

    def fit(self, segments, h, params):
        """Return the model fitted on ``segments`` for horizon ``h`` samples."""
        ident = (params['dim'], params['lag'], h,
                 tuple((s.__array_interface__['data'][0], len(s)) for s in segments))
        if ident not in self._trees:
            self._trees[ident] = self._build(segments, h, params)
        return self._trees[ident]

    def _build(self, segments, h, params):
        feats, futures, nows = [], [], []
        for seg in self.library(segments):
            j = np.arange((params['dim'] - 1) * params['lag'], len(seg) - h)
            if len(j) == 0:
                continue
            feats.append(_delay(seg, j, params['dim'], params['lag']))
            futures.append(seg[j + h])
            nows.append(seg[j])
        if not feats:
            return None
        return cKDTree(np.concatenate(feats)), np.concatenate(futures), np.concatenate(nows)

    def predict(self, model, z, idx, h, params):
        """Predict ``z[idx + h]`` from the track up to each ``idx``; shape (len(idx), 2)."""
        if model is None:
            return _window_mean(z, idx, 1)
        tree, futures, nows = model
        if z is not self._track:
            self.prepare(z)
        k_max = min(max(self.neighbours), len(futures))
        ident = (id(tree), int(idx[0]), int(idx[-1]), len(idx))
        if ident not in self._queries:
            first = (params['dim'] - 1) * params['lag']
            q = _delay(z, np.maximum(idx, first), params['dim'], params['lag'])
            self._queries[ident] = tree.query(q, k=k_max)[1].reshape(len(idx), k_max)
        k = min(params['k'], k_max)
        nn = self._queries[ident][:, :k]
        if params['relative']:
            return z[idx] + (futures[nn] - nows[nn]).mean(axis=1)
        return futures[nn].mean(axis=1)


class ModelAware(AnalogForecaster):
    """Analog forecasting with a library simulated from the true generator (not the key).

    Parameters
    ----------
    simulated
        Observed tracks (each (n_i, 2), same observation period and noise as the target
        track) that the observer produced by running the generator, with its public
        equations, parameters and configuration, under keys of its own.
    """

    name = 'model_aware'

    def __init__(self, simulated: Sequence[np.ndarray], **kwargs):
        super().__init__(**kwargs)
        self.simulated = [np.asarray(s, dtype=float) for s in simulated]

    def library(self, segments):
        """Return the training segments plus the simulated tracks."""
        return list(segments) + self.simulated


def default_observers(simulated: Sequence[np.ndarray] = ()) -> list[Observer]:
    """Return the four observers of issue 5 (model-aware only if ``simulated`` is given)."""
    out: list[Observer] = [StayPut(), ConstantVelocity(), AnalogForecaster()]
    if len(simulated):
        out.append(ModelAware(simulated))
    return out


@dataclass(frozen=True)
class SkillResult:
    """Test skill of one observer at one horizon, with the hyper-parameters chosen."""

    observer: str
    horizon_s: float
    skill: float
    mse: float
    mse_mean: float
    params: dict


def evaluate_observer(observer: Observer, truth: np.ndarray, observed: np.ndarray,
                      period_s: float, horizon_s: float, n_blocks: int = 3,
                      query_every: int = 1) -> SkillResult:
    """Train on the first half, select by blocked validation, score on the second half.

    Parameters
    ----------
    observer
        The observer.
    truth, observed : ndarray, shape (n, 2)
        True and observed positions on a uniform grid of ``period_s``.
    period_s
        Observation period [s].
    horizon_s
        Prediction horizon [s].
    n_blocks
        Number of validation blocks in the training half.
    query_every
        Score every ``query_every``-th observation index.

    Returns
    -------
    SkillResult
        Test skill against the truth, MSE [m^2] and the MSE of the training mean.
    """
    h = max(1, int(round(horizon_s / period_s)))
    observer.prepare(observed)
    n = len(observed)
    half = n // 2
    train = observed[:half]
    edges = np.linspace(0, half, n_blocks + 1).astype(int)
    best, best_params = np.inf, None
    for params in observer.candidates():
        err, count = 0.0, 0
        for b in range(n_blocks):
            lo, hi = edges[b], edges[b + 1]
            # Leave a gap of h samples on both sides so no analog sees the block's future.
            segments = [s for s in (train[:max(lo - h, 0)], train[hi + h:]) if len(s) > h]
            if not segments:
                continue
            model = observer.fit(segments, h, params)
            idx = np.arange(lo, hi - h, query_every)
            if len(idx) == 0:
                continue
            pred = observer.predict(model, observed, idx, h, params)
            err += float(np.sum((pred - truth[idx + h]) ** 2))
            count += len(idx)
        score = err / count if count else np.inf
        if score < best - 1e-12:
            best, best_params = score, params
    if best_params is None:
        raise ValueError(f'track too short for horizon {horizon_s} s with {n_blocks} blocks')
    model = observer.fit([train], h, best_params)
    idx = np.arange(half, n - h, query_every)
    if len(idx) == 0:
        raise ValueError(f'track too short to test horizon {horizon_s} s')
    pred = observer.predict(model, observed, idx, h, best_params)
    mse = float(np.mean(np.sum((pred - truth[idx + h]) ** 2, axis=1)))
    mse_mean = float(np.mean(np.sum((train.mean(axis=0) - truth[idx + h]) ** 2, axis=1)))
    skill = 1.0 - mse / mse_mean if mse_mean > 0 else float('nan')
    return SkillResult(observer.name, float(horizon_s), skill, mse, mse_mean, dict(best_params))


def skill_table(observers: Sequence[Observer], truth: np.ndarray, observed: np.ndarray,
                config: ObserverConfig) -> list[SkillResult]:
    """Evaluate every observer at every horizon of ``config``."""
    every = max(1, int(round(config.query_period_s / config.observation_period_s)))
    return [evaluate_observer(o, truth, observed, config.observation_period_s, h,
                              config.n_blocks, every)
            for o in observers for h in config.horizons_s]


# ---------------------------------------------------------------------- helpers
def _window_mean(z: np.ndarray, idx: np.ndarray, window: int) -> np.ndarray:
    """Mean of ``z[i - window + 1 .. i]`` for each ``i`` in ``idx`` (shorter at the start)."""
    csum = np.concatenate([np.zeros((1, z.shape[1])), np.cumsum(z, axis=0)])
    start = np.maximum(idx + 1 - window, 0)
    return (csum[idx + 1] - csum[start]) / (idx + 1 - start)[:, None]


def _line_fit(z: np.ndarray, idx: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares line over the last ``window`` samples: value at ``i`` and slope.

    Returns positions (len(idx), 2) and velocities per sample (len(idx), 2). Queries with
    fewer than two samples of history get zero velocity.
    """
    w = window
    offsets = np.arange(-(w - 1), 1)                       # sample offsets, last is 0
    rows = np.clip(idx[:, None] + offsets[None, :], 0, len(z) - 1)
    pts = z[rows]                                          # (q, w, 2)
    s = offsets - offsets.mean()
    slope = np.einsum('j,qjk->qk', s, pts) / np.sum(s * s)
    value = pts.mean(axis=1) + slope * (0 - offsets.mean())
    short = idx < w - 1
    if np.any(short):
        value[short] = z[idx[short]]
        slope[short] = 0.0
    return value, slope


def _delay(z: np.ndarray, idx: np.ndarray, dim: int, lag: int) -> np.ndarray:
    """Delay vectors ``(z[i], z[i - lag], ...)`` of ``dim`` points, shape (len(idx), 2 dim)."""
    return np.concatenate([z[idx - m * lag] for m in range(dim)], axis=1)
