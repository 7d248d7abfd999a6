"""The progress governor: the reference slows down along its own path when the robot lags.

A reference path is a function of *path time* s. Without a governor s is the patrol clock t.
When the robot cannot keep up (a weak wheel, a slope, a blocked corridor), chasing ``path(t)``
leaves it further and further behind a point it cannot reach, and the tracking error then
measures a speed limit, not tracking. The governor instead advances s at a rate
``r = ds/dt`` in [0, 1] set by the robot's progress along the path:

* progress: the path time ``s_robot`` of the path point nearest to the robot among the
  recent path ``[s - search_back_s, s]`` (the latest one on a tie, so a standing reference has
  no lag); the lag is ``s - s_robot`` [s];
* target rate: 1 while the lag is at most ``lag_free_s``, then falling linearly by
  ``lag_gain_per_s`` per second of extra lag, to 0. A robot that can drive only a fraction
  rho of the path speed settles at the lag ``lag_free_s + (1 - rho) / lag_gain_per_s``;
* the rate moves towards its target by at most ``rate_slew_per_s`` per second, so the
  reference never brakes or accelerates harder than ``rate_slew_per_s`` times its own speed;
* :meth:`ProgressGovernor.hold` asks for rate 0 (the reference stops on its path, within the
  slew limit) until :meth:`ProgressGovernor.release`; a missing measurement does the same for
  that step (the controller then stops the robot).

The preview handed to a controller is the path at ``s + r k dt`` (:meth:`preview_times`):
its velocity is the governed one, so velocity feed-forward stays consistent.

Use (one control period dt)::

    governor.observe(robot_xy, path(governor.search_times()))   # robot_xy None: no pose
    ref = path(governor.preview_times(n, dt))
    ...
    governor.advance(dt)

The headless closed loop and reference_node run it the same way; :func:`buffer_path` samples
a :class:`~chaos_patrol.reference.ReferenceBuffer` at the governor's times. Pure numpy; no
ROS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from chaos_patrol.config import ConfigError, param


@dataclass(frozen=True)
class GovernorConfig:
    """Tunables of :class:`ProgressGovernor`."""

    enabled: bool = param(True, 'time-scale the reference by the robot\'s progress along it '
                          '(false: path time = patrol time)')
    lag_free_s: float = param(0.3, 'lag of the robot behind the reference, in path time, up '
                              'to which the reference runs at full speed [s]',
                              low=0.0, high=60.0)
    lag_gain_per_s: float = param(2.0, 'drop of the path-time rate per second of lag beyond '
                                  'lag_free_s [1/s]', low=0.01, high=100.0)
    rate_slew_per_s: float = param(1.0, 'largest change of the path-time rate per second '
                                   '[1/s]', low=0.01, high=100.0)
    search_back_s: float = param(3.0, 'how far back along the path the robot\'s progress is '
                                 'searched [s]', low=0.05, high=60.0)
    search_step_s: float = param(0.02, 'spacing of the path points of that search [s]',
                                 low=0.001, high=1.0)

    def __post_init__(self):
        if self.search_step_s > self.search_back_s:
            raise ConfigError(f'search_step_s: {self.search_step_s} exceeds search_back_s '
                              f'{self.search_back_s}')


class ProgressGovernor:
    """Path time s and its rate, driven by the robot's progress (see the module notes).

    Parameters
    ----------
    config : GovernorConfig
    path_time_s : float
        Path time at the start [s].

    Attributes
    ----------
    path_time_s : float
        The current path time s [s].
    rate : float
        The current rate ds/dt in [0, 1].
    lag_s : float
        The last observed lag s - s_robot [s] (0 before any observation).
    target_rate : float
        The rate the last observation asked for.
    """

    def __init__(self, config: GovernorConfig | None = None, path_time_s: float = 0.0):
        self.config = config if config is not None else GovernorConfig()
        c = self.config
        self._n_search = int(math.floor(c.search_back_s / c.search_step_s + 1e-9)) + 1
        self._offsets = -c.search_step_s * np.arange(self._n_search - 1, -1, -1)
        self.reset(path_time_s)

    def reset(self, path_time_s: float = 0.0) -> None:
        """Restart at ``path_time_s`` with full rate, no lag and no hold."""
        if not math.isfinite(path_time_s):
            raise ValueError(f'path_time_s must be finite, got {path_time_s!r}')
        self.path_time_s = float(path_time_s)
        self.rate = 1.0
        self.target_rate = 1.0
        self.lag_s = 0.0
        self.held = False

    def hold(self) -> None:
        """Stop the reference on its path (within the slew limit) until :meth:`release`."""
        self.held = True

    def release(self) -> None:
        """Let the reference run again after :meth:`hold`."""
        self.held = False

    def search_times(self) -> np.ndarray:
        """Path times at which :meth:`observe` needs the path, oldest first, shape (m,) [s].

        The last one is the current path time. Times before the path's start are kept (a
        path sampler holds its first point there), so the spacing stays even.
        """
        return self.path_time_s + self._offsets

    def preview_times(self, n: int, dt: float) -> np.ndarray:
        """Path times of an ``n``-row preview spaced ``dt`` of patrol time, shape (n,) [s]."""
        if not self.config.enabled:
            return self.path_time_s + dt * np.arange(n)
        return self.path_time_s + self.rate * dt * np.arange(n)

    def observe(self, robot_xy, search_points) -> float:
        """Measure the robot's lag and set the target rate; returns the target rate.

        Parameters
        ----------
        robot_xy : array_like, shape (2,), or None
            The measured robot position [m]; None or non-finite = no measurement (target 0).
        search_points : array_like, shape (m, 2)
            The path at :meth:`search_times` [m].
        """
        c = self.config
        if not c.enabled:
            self.target_rate = 1.0
            return 1.0
        xy = None if robot_xy is None else np.asarray(robot_xy, dtype=float).reshape(-1)[:2]
        pts = np.asarray(search_points, dtype=float)
        if pts.shape != (self._n_search, 2):
            raise ValueError(f'search_points must have shape ({self._n_search}, 2), got '
                             f'{pts.shape}')
        if xy is None or xy.size != 2 or not np.isfinite(xy).all() \
                or not np.isfinite(pts).all():
            target = 0.0
        else:
            self.lag_s = progress_lag(self.search_times(), pts, xy)
            target = 1.0 - c.lag_gain_per_s * max(0.0, self.lag_s - c.lag_free_s)
            target = min(1.0, max(0.0, target))
        if self.held:
            target = 0.0
        self.target_rate = target
        return target

    def advance(self, dt: float) -> float:
        """Move the rate towards its target and advance the path time by ``dt``; returns s."""
        if not (math.isfinite(dt) and dt > 0.0):
            return self.path_time_s
        if not self.config.enabled:
            self.rate = 1.0
            self.path_time_s += dt
            return self.path_time_s
        step = self.config.rate_slew_per_s * dt
        old = self.rate
        self.rate = min(max(self.target_rate, old - step), old + step)
        # trapezoid over the period: the path time is continuous in the rate
        self.path_time_s += 0.5 * (old + self.rate) * dt
        return self.path_time_s


def progress_lag(times: np.ndarray, points: np.ndarray, robot_xy: np.ndarray,
                 tie_m: float = 1e-3) -> float:
    """Path-time lag of the robot behind the last of ``times``.

    The robot's progress is the time of the path point nearest to it; of points within
    ``tie_m`` of the nearest distance the latest counts, so a path that stands still gives no
    lag.

    Parameters
    ----------
    times : ndarray, shape (m,)
        Increasing path times [s].
    points : ndarray, shape (m, 2)
        The path at those times [m].
    robot_xy : ndarray, shape (2,)
        The robot position [m].

    Returns
    -------
    ``times[-1] - t_nearest`` >= 0 [s].
    """
    d = np.hypot(points[:, 0] - robot_xy[0], points[:, 1] - robot_xy[1])
    near = np.nonzero(d <= d.min() + tie_m)[0][-1]
    return float(times[-1] - times[near])


def buffer_path(buffer, times: np.ndarray) -> np.ndarray:
    """The path of a :class:`~chaos_patrol.reference.ReferenceBuffer` at ``times``, (n, 2).

    ``times`` must be evenly spaced and non-decreasing (as :meth:`ProgressGovernor.
    search_times` and :meth:`ProgressGovernor.preview_times` give them, or a single time).
    The buffer's ``keep_s`` must cover ``search_back_s`` plus one preview, so that the
    search window is still held (``keep_s = search_back_s + 1`` is enough for the preview of
    the package's nodes).
    """
    times = np.asarray(times, dtype=float)
    n = times.size
    step = float(times[1] - times[0]) if n > 1 else 0.0
    if n == 1 or step <= 0.0:
        _, pts = buffer.window(float(times[0]), 0.0, 1.0)
        return np.repeat(pts[:1], n, axis=0)
    _, pts = buffer.window(float(times[0]), step * (n - 1), step)
    if len(pts) < n:
        pts = np.concatenate([pts, np.repeat(pts[-1:], n - len(pts), axis=0)])
    return pts[:n]


__all__ = ['GovernorConfig', 'ProgressGovernor', 'buffer_path', 'progress_lag']
