"""The identifier of METHOD.md section 4: a fractional-order fuzzy model of each channel.

``D^q xi_hat = f[X_f, theta_f] + u/U + k_o e_hat`` with X_f = [xi_hat(t), xi_hat(t-tau),
xi_hat(t-2tau), xi_hat(t-3tau)], discretised by Grünwald–Letnikov on a short memory;
adaptation ``D^q theta_f = mu e_hat xi_f / |xi_f|^2`` projected onto a box.

* observer gain: the output injection k_o e_hat (``observer_gain``; 0 gives the model of
  METHOD.md verbatim) adds -k_o e_hat^2 to the derivative of V = e_hat^2/2 + ...: without it
  the error dynamics of the identifier are only marginally damped;
* noise-adaptive bandwidth (a deviation from METHOD.md's fixed gains, on by default,
  ``noise_adaptive: false`` is the old behaviour): with measurement noise the estimate
  followed the noise through the ~4 rad/s filter that k_o and mu make (it passes about
  sqrt(h k_o / 2) = 0.2 of sigma), and the robot with it; lower fixed gains filter it but
  lose the unknown dynamics. :class:`InnovationBandwidth` tells the two apart online (the
  noise level from the measurement's second differences, the model error from the colour
  of the innovation) and scales k_o by lambda and mu by lambda^2, lambda in
  [``bandwidth_min``, 1]. Both stay positive, so the Lyapunov argument holds at every
  lambda; without noise lambda is 1 and nothing changes;
* adaptation gain: METHOD.md asks for 0 < mu <= 1 without fixing the units of e_hat; any
  mu > 0 keeps the Lyapunov argument, which needs only mu > 0. Here mu is the rate of f per
  unit of e_hat (below), 2.5 1/s^q by default: a constant model error is learnt in seconds;
* normalised gradient: f = theta . xi_f, so the plain law moves f by mu e_hat |xi_f|^2, and
  |xi_f|^2 depends on the system: the type-3 regressor spreads over 4 levels of weights
  alpha / sum(alpha) and has a mean |xi_f|^2 of 0.034 against 0.128 for the type-2 one, so
  with one mu the type-3 estimator adapted about four times slower than the type-2 one it
  contains. The law applied is ``D^q theta_f = mu e_hat xi_f / |xi_f|^2`` (the normalised
  LMS form): f moves by mu e_hat whatever the system and wherever the inputs are, so a
  type-3 estimator adapts as fast as its type-2 counterpart (exactly so when its slices
  collapse onto one level). ``adaptation_rate`` is that mu: the rate of f, in 1/s^q per unit
  of e_hat. The gain mu / |xi_f|^2 is positive and bounded (|xi_f|^2 >= 1 / n_params since
  the regressor sums to 1), which the Lyapunov argument needs.

Pure numpy; no ROS.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from chaos_patrol.control.fractional import GLOperator
from chaos_patrol.control.fuzzy import N_INPUTS, LevelFLS, rule_firing


class FractionalEstimator:
    """The identifier of METHOD.md section 4 for C channels (a stepper owning its state).

    ``D^q xi_hat = f[X_f, theta_f] + nu + k_o e_hat`` and ``D^q theta_f = mu e_hat xi_f /
    |xi_f|^2``
    (projected onto |theta_f| <= bound), both by :class:`GLOperator` on a short memory;
    X_f = [xi_hat(t), xi_hat(t - tau), xi_hat(t - 2 tau), xi_hat(t - 3 tau)]. All values in
    channel units.

    Use: :meth:`correct` with the measurement at t (adapts theta_f, gives f at t), then
    :meth:`advance` with the control applied over [t, t + h) (gives xi_hat(t + h)). With a
    ``bandwidth`` (:class:`InnovationBandwidth`) the gains are k_o lambda and mu lambda^2,
    lambda (``scale``) set at each :meth:`correct`; without one lambda = 1.

    Parameters
    ----------
    fls : LevelFLS
    memberships : callable
        Memberships of channel values (C, M) -> (C, M, 2, K) under the position inputs'
        normalisation (the prediction's :meth:`~chaos_patrol.control.horizon.HorizonPredictor.
        memberships`, so that the estimator and the prediction share it).
    n_channels : int
        C.
    order, window, delay, adaptation_rate, observer_gain, theta_bound
        q, GL window [samples], tau [samples], mu, k_o, projection bound.
    bandwidth : InnovationBandwidth, optional
        Scales k_o and mu online from the noise and the innovation (None: fixed gains).
    """

    def __init__(self, fls: LevelFLS, memberships: Callable[[np.ndarray], np.ndarray],
                 n_channels: int, order: float, window: int, delay: int,
                 adaptation_rate: float, observer_gain: float, theta_bound: float,
                 bandwidth: 'InnovationBandwidth | None' = None):
        self.fls = fls
        self.memberships = memberships
        self.C = int(n_channels)
        self.order = float(order)
        self.window = int(window)
        self.delay = int(delay)
        self.adaptation_rate = float(adaptation_rate)
        self.observer_gain = float(observer_gain)
        self.theta_bound = float(theta_bound)
        self.bandwidth = bandwidth
        self.scale = 1.0
        self.n_hist = 3 * self.delay + 1
        self._delays = np.arange(N_INPUTS) * self.delay
        self.reset()

    def reset(self) -> None:
        """Forget the history; theta_f = 0."""
        C, P = self.C, self.fls.n_params
        self._theta_op = GLOperator(self.order, self.window, (C, P))
        self._theta_op.push(np.zeros((C, P)))
        self._model_op = GLOperator(self.order, self.window, (C,))
        self.hist = np.zeros((C, self.n_hist))
        self.hist_memb = np.zeros((C, self.n_hist, 2, 2 * self.fls.n_levels))
        self.theta = np.zeros((C, P))
        self.xi_hat = np.full(C, np.nan)
        self.f0 = np.zeros(C)
        self.started = False
        self.scale = 1.0
        if self.bandwidth is not None:
            self.bandwidth.reset()

    def start(self, xi: np.ndarray) -> None:
        """Start at the measurement xi (C,) with a constant past."""
        xi = np.asarray(xi, dtype=float)
        self._model_op.reset()
        self._model_op.push(xi)
        self.hist[:] = xi[:, None]
        self.hist_memb[:] = self.memberships(xi[:, None])
        self.xi_hat = xi.copy()
        self.started = True

    def correct(self, xi: np.ndarray | None, h: float,
                measured: np.ndarray | None = None) -> np.ndarray:
        """Take the measurement xi (C,) at t (None: missing) and adapt; returns e_hat (C,).

        ``measured`` (default xi) is what the noise level is estimated from (the raw
        measurement, where xi is a prediction from it). Updates ``theta`` (C, P), ``xi_f``
        (C, P), ``f0`` = f[X_f(t), theta_f(t)] (C,) and the bandwidth ``scale``.
        """
        e_hat = np.zeros(self.C) if xi is None else xi - self.xi_hat
        if self.bandwidth is not None:
            self.scale = self.bandwidth.update(
                None if xi is None else (xi if measured is None else measured), e_hat, h)
        memb = self.hist_memb[:, self._delays]                     # (C, 4, 2, K)
        self.xi_f = regressor_from_memberships(self.fls, memb)
        # normalised gradient: f moves by adaptation_rate e_hat whatever the regressor
        gain = (self.adaptation_rate * self.scale * self.scale
                / np.einsum('cp,cp->c', self.xi_f, self.xi_f))
        theta = self._theta_op.solve((gain * e_hat)[:, None] * self.xi_f, h)
        np.minimum(theta, self.theta_bound, out=theta)
        np.maximum(theta, -self.theta_bound, out=theta)
        self._theta_op.set_last(theta)
        self.theta = theta
        self.f0 = np.einsum('cp,cp->c', theta, self.xi_f)
        return e_hat

    def advance(self, nu: np.ndarray, e_hat: np.ndarray, h: float) -> np.ndarray:
        """One model step with the applied control nu = u/U (C,); returns xi_hat(t + h)."""
        rhs = self.f0 + nu + (self.observer_gain * self.scale) * e_hat
        nxt = self._model_op.solve(rhs, h)
        if not np.isfinite(nxt).all():
            nxt = self.xi_hat.copy()
            self._model_op.set_last(nxt)
        self.hist[:, 1:] = self.hist[:, :-1]
        self.hist[:, 0] = nxt
        self.hist_memb[:, 1:] = self.hist_memb[:, :-1]
        self.hist_memb[:, 0] = self.memberships(nxt[:, None])[:, 0]
        self.xi_hat = nxt
        return nxt


def regressor_from_memberships(fls: LevelFLS, memb: np.ndarray) -> np.ndarray:
    """Regressor xi (C, n_params) from flattened memberships (C, 4, 2, K) of the four inputs."""
    C = memb.shape[0]
    fire = rule_firing(memb).reshape(C, 16, fls.n_levels, 2)
    scale = fls.weights / fire.sum(axis=(1, 3))
    return (fire * scale[:, None, :, None]).reshape(C, fls.n_params)


class InnovationBandwidth:
    """The estimator's bandwidth scale lambda in [lambda_min, 1], from the measurement noise
    and the colour of the innovation.

    The measurement noise and the model error both reach the innovation e_hat = xi - xi_hat,
    with different colours: white noise gives an e_hat that is white (less the part that
    xi_hat follows), a model error the estimator has not learnt an e_hat that is slow and of
    one sign. Two statistics tell them apart:

    * the noise level sigma_hat^2 = mean of (second difference of the measurement)^2 / 6
      per channel, over ``noise_window_s`` (exact for white noise; a path's own second
      difference a h^2 is ~0.04 mm at 0.5 m/s^2 and 50 Hz); it does not depend on the
      estimator;
    * the colour: the innovation averaged over ``colour_window_s`` (an exponential mean
      e_bar), whose power a white innovation of sigma_hat keeps at the floor sigma_hat^2 a /
      (2 - a), a = h / colour_window_s. The ratio s = mean(e_bar^2) / floor (the mean over
      ``noise_window_s``) is about 1 when the innovation is white, below 1 when the estimate
      follows the noise (the innovation lacks the noise's low frequencies, which xi_hat took
      up) and above 1 with model error left in it.

    lambda = max(lambda_noise, lambda_colour):

    * lambda_noise = sqrt(sigma_0 / sigma_hat) (at most 1): the steady Kalman gain of a PI
      observer against a fixed model-error drift scales its bandwidth as R^(-1/4), that is
      sigma^(-1/2); sigma_0 (``noise_free_sigma``) is the noise the configured gains are
      for. Without noise lambda is 1 and the gains are as configured;
    * lambda_colour starts at lambda_min and moves in log by log(s / ``colour_ratio``) h /
      ``rate_s``, by at most one e-fold per rate_s down and ``RISE`` up: it rises while the
      innovation is coloured (model error the estimate misses) and falls while the estimate
      follows the noise. With ``colour_ratio`` 1 it holds where the innovation is white,
      the property of an optimal (Kalman) gain; below 1 keeps the gains higher. It starts
      low because gains that start high let the adaptation take up the first second's
      noise into theta_f, and the lowered adaptation then keeps it for seconds (three
      held-out paths at 30 mm, 3 seeds: 0.85 of the fixed gains' error with lambda_colour
      from 1, 0.72 from lambda_min; with every condition at once 1.002 and 1.015).

    The estimator scales the output injection k_o by lambda and the adaptation rate mu by
    lambda^2 (:class:`FractionalEstimator`): the PI-type error dynamics s^2 + lambda k_o s +
    lambda^2 mu keep their damping, their roots scale by lambda.
    """

    #: The largest rise of log lambda_colour per ``rate_s``, against 1 for its fall.
    RISE = 4.0

    def __init__(self, noise_window_s: float, colour_window_s: float, colour_ratio: float,
                 lambda_min: float, rate_s: float, noise_free_sigma: float):
        self.noise_window_s = float(noise_window_s)
        self.colour_window_s = float(colour_window_s)
        self.colour_ratio = float(colour_ratio)
        self.lambda_min = float(lambda_min)
        self.rate_s = float(rate_s)
        self.noise_free_sigma = float(noise_free_sigma)
        self.reset()

    def reset(self) -> None:
        """No statistics; lambda = 1, lambda_colour = lambda_min."""
        self.scale = 1.0
        self.colour_scale = self.lambda_min
        self.noise_var = 0.0          # sigma_hat^2, channel units
        self.colour_power = 0.0       # mean(e_bar^2)
        self._e_bar = [0.0, 0.0]
        self._m1 = None               # the last two measurements
        self._m2 = None
        self._n = 0                   # second differences seen

    @property
    def noise_sigma(self) -> float:
        """sigma_hat, the measurement noise per channel [channel units]."""
        return math.sqrt(self.noise_var)

    @property
    def colour(self) -> float:
        """s, the power of the mean innovation over that of white noise of sigma_hat."""
        a = min(self._a_colour, 1.0)
        floor = self.noise_var * a / (2.0 - a)
        return self.colour_power / floor if floor > 0.0 else math.inf

    def update(self, xi, e_hat, h: float) -> float:
        """Take the measurement xi (2,) (None: missing) and the innovation e_hat (2,) at a
        step of h; returns lambda."""
        if xi is None:
            self._m1 = self._m2 = None
            return self.scale
        x, y = xi.tolist()
        slow = min(h / self.noise_window_s, 1.0)
        if self._m2 is not None:
            d2x = x - 2.0 * self._m1[0] + self._m2[0]
            d2y = y - 2.0 * self._m1[1] + self._m2[1]
            self._n += 1
            a = max(slow, 1.0 / self._n)                   # a plain mean at first
            self.noise_var += a * ((d2x * d2x + d2y * d2y) / 12.0 - self.noise_var)
        self._m2, self._m1 = self._m1, (x, y)
        a = self._a_colour = min(h / self.colour_window_s, 1.0)
        e_bar = self._e_bar
        ex, ey = e_hat.tolist()
        e_bar[0] += a * (ex - e_bar[0])
        e_bar[1] += a * (ey - e_bar[1])
        power = 0.5 * (e_bar[0] * e_bar[0] + e_bar[1] * e_bar[1])
        self.colour_power += slow * (power - self.colour_power)
        if self._n == 0:
            return self.scale
        floor = self.noise_var * a / (2.0 - a)
        if self.noise_var <= self.noise_free_sigma ** 2 or not floor > 0.0:
            self.scale = 1.0          # no more noise than the gains are for
            return self.scale
        ratio = self.colour_power / (self.colour_ratio * floor)
        step = max(-1.0, min(self.RISE, math.log(max(ratio, 1e-300)))) * h / self.rate_s
        self.colour_scale = min(1.0, max(self.lambda_min, self.colour_scale * math.exp(step)))
        noise_scale = math.sqrt(self.noise_free_sigma / math.sqrt(self.noise_var))
        self.scale = max(self.lambda_min, noise_scale, self.colour_scale)
        return self.scale


__all__ = ['FractionalEstimator', 'InnovationBandwidth', 'regressor_from_memberships']
