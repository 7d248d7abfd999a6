"""The identifier of METHOD.md section 4: a fractional-order fuzzy model of each channel.

``D^q xi_hat = f[X_f, theta_f] + u/U + k_o e_hat`` with X_f = [xi_hat(t), xi_hat(t-tau),
xi_hat(t-2tau), xi_hat(t-3tau)], discretised by Grünwald–Letnikov on a short memory;
adaptation ``D^q theta_f = mu e_hat xi_f / |xi_f|^2`` projected onto a box.

* observer gain: the output injection k_o e_hat (``observer_gain``; 0 gives the model of
  METHOD.md verbatim) adds -k_o e_hat^2 to the derivative of V = e_hat^2/2 + ...: without it
  the error dynamics of the identifier are only marginally damped;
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
    :meth:`advance` with the control applied over [t, t + h) (gives xi_hat(t + h)).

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
    """

    def __init__(self, fls: LevelFLS, memberships: Callable[[np.ndarray], np.ndarray],
                 n_channels: int, order: float, window: int, delay: int,
                 adaptation_rate: float, observer_gain: float, theta_bound: float):
        self.fls = fls
        self.memberships = memberships
        self.C = int(n_channels)
        self.order = float(order)
        self.window = int(window)
        self.delay = int(delay)
        self.adaptation_rate = float(adaptation_rate)
        self.observer_gain = float(observer_gain)
        self.theta_bound = float(theta_bound)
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

    def start(self, xi: np.ndarray) -> None:
        """Start at the measurement xi (C,) with a constant past."""
        xi = np.asarray(xi, dtype=float)
        self._model_op.reset()
        self._model_op.push(xi)
        self.hist[:] = xi[:, None]
        self.hist_memb[:] = self.memberships(xi[:, None])
        self.xi_hat = xi.copy()
        self.started = True

    def correct(self, xi: np.ndarray | None, h: float) -> np.ndarray:
        """Take the measurement xi (C,) at t (None: missing) and adapt; returns e_hat (C,).

        Updates ``theta`` (C, P), ``xi_f`` (C, P) and ``f0`` = f[X_f(t), theta_f(t)] (C,).
        """
        e_hat = np.zeros(self.C) if xi is None else xi - self.xi_hat
        memb = self.hist_memb[:, self._delays]                     # (C, 4, 2, K)
        self.xi_f = regressor_from_memberships(self.fls, memb)
        # normalised gradient: f moves by adaptation_rate e_hat whatever the regressor
        gain = self.adaptation_rate / np.einsum('cp,cp->c', self.xi_f, self.xi_f)
        theta = self._theta_op.solve((gain * e_hat)[:, None] * self.xi_f, h)
        np.minimum(theta, self.theta_bound, out=theta)
        np.maximum(theta, -self.theta_bound, out=theta)
        self._theta_op.set_last(theta)
        self.theta = theta
        self.f0 = np.einsum('cp,cp->c', theta, self.xi_f)
        return e_hat

    def advance(self, nu: np.ndarray, e_hat: np.ndarray, h: float) -> np.ndarray:
        """One model step with the applied control nu = u/U (C,); returns xi_hat(t + h)."""
        rhs = self.f0 + nu + self.observer_gain * e_hat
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


__all__ = ['FractionalEstimator', 'regressor_from_memberships']
