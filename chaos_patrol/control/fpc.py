"""The fuzzy fractional predictive controller (T3FPC, and T2FPC with ``fuzzy_type='t2'``).

METHOD.md sections 4-6, per output channel (x and y of the point P a distance d_p ahead of
the wheel axle), vectorised over both channels:

* channel units: positions are divided by the length unit ``ell = U * 1 s`` (U the bound of
  |u|, m/s), so that the nominal kinematics of P, dP/dt = u, read D^1 xi = u/U -- the form
  of the fractional model of section 4;
* estimator: ``D^q xi_hat = f[X_f, theta_f] + u/U + k_o e_hat`` with X_f = [xi_hat(t),
  xi_hat(t-tau), xi_hat(t-2tau), xi_hat(t-3tau)], discretised by Grünwald–Letnikov on a
  short memory; adaptation ``D^q theta_f = mu e_hat xi_f`` projected onto a box. The output
  injection k_o e_hat (``observer_gain``; 0 gives the model of METHOD.md verbatim) adds
  -k_o e_hat^2 to the derivative of V = e_hat^2/2 + ...: without it the error dynamics of the
  identifier are only marginally damped;
* adaptation gain: METHOD.md asks for 0 < mu <= 1 without fixing the units of e_hat. In
  channel units the regressor spreads over 16 rules and 2 n_alpha levels (|xi_f|^2 can be as
  small as 1/(64 n_alpha)), so mu <= 1 learns a constant model error only over minutes; the
  default mu = 20 learns it in seconds (measured in ``test/test_fpc.py``). Any mu > 0 keeps
  the Lyapunov argument, which needs only mu > 0;
* compensator: ``u_c = U [xi_bar + f_bar + u_p_bar/U + delta_bar |e_hat|/(|e|+eps)]
  e/(|e|+eps)`` (sign(e) smoothed), with f_bar and u_p_bar the projection bounds of the two
  consequent vectors (|f| <= max|theta| since the regressor sums to 1);
* predictive part: u_p = g[X_g, theta_g], X_g = [xi, e, D^q e, D^-q e]; a population of
  theta_g (warm-started between steps, kept sorted best first) is tuned by BBO: each
  candidate's control u_j = sat(g(X_g | P_j) + u_c) is held over the horizon, xi_hat is
  predicted by the fractional ABM method restarted at t and scored by
  J_j = sum_x (xi_d(t+x) - xi_hat(t+x))^2. In a generation the migrants are drawn from the
  rates of the current ranking, so the rows and their migrants are scored in one batch;
* mapping (section 6): [v, w] = M(phi)^-1 [u_x, u_y], then :func:`limit_command`.

The horizon prediction is the hot path: along the horizon only the inputs of X_f that are
predicted values vary from row to row; the history inputs are contracted with theta_f once
per step, so each evaluation of f for the whole population is a few small array operations
(see :class:`HorizonModel`). :mod:`chaos_patrol.control.reference_impl` holds loop versions.

Pure numpy; no ROS.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from chaos_patrol.config import ConfigError, param
from chaos_patrol.control.base import Limits, PreviewSanitizer, lead_reference, limit_command
from chaos_patrol.control.bbo import BBO, sort_population
from chaos_patrol.control.fractional import GLOperator, abm_tables
from chaos_patrol.control.fuzzy import _TINY, N_INPUTS, LevelFLS, make_fls


@dataclass(frozen=True)
class FPCConfig:
    """Tunables of the fuzzy fractional predictive controller (METHOD.md sections 3-6)."""

    fractional_order: float = param(0.95, 'fractional order q of the model, the adaptation '
                                    'law and the error operators (0 < q <= 1)',
                                    low=0.05, high=1.0)
    delay_samples: int = param(5, 'delay tau between the inputs of X_f [samples]',
                               low=1, high=200)
    horizon_steps: int = param(10, 'prediction horizon pi [control periods]', low=1, high=100)
    population: int = param(20, 'BBO population size N', low=2, high=500)
    generations: int = param(2, 'BBO generations per control step', low=0, high=50)
    migration_eta: float = param(0.5, 'BBO migration step eta, P_j + eta (P_j\' - P_j)',
                                 low=0.01, high=1.0)
    mutation_rate: float = param(0.2, 'probability that a BBO row is mutated per generation',
                                 low=0.0, high=1.0)
    mutation_scale: float = param(0.3, 'BBO mutation step, fraction of the consequent bound',
                                  low=0.0, high=2.0)
    init_spread: float = param(0.2, 'initial population: uniform within this fraction of '
                               'the consequent bound', low=0.0, high=1.0)
    adaptation_rate: float = param(20.0, 'adaptation gain mu of D^q theta_f = mu e_hat xi_f '
                                   '(channel units; see the module notes)',
                                   low=0.0, high=1000.0)
    observer_gain: float = param(4.0, 'output injection k_o of the estimator model '
                                 '[1/s^q]; 0 = METHOD.md model verbatim', low=0.0, high=100.0)
    theta_f_bound: float = param(1.0, 'projection box |theta_f| <= bound of the estimator '
                                 'consequents [channel units / s^q]', low=0.01, high=100.0)
    theta_g_bound: float = param(1.0, 'box |theta_g| <= bound of the predictive consequents '
                                 '(u_p / U)', low=0.01, high=10.0)
    ref_rate_bound: float = param(0.5, 'xi_bar, bound of |D^q xi_d| in channel units',
                                  low=0.0, high=100.0)
    approx_error_bound: float = param(0.1, 'delta_bar, bound of the approximation error',
                                      low=0.0, high=100.0)
    eps_m: float = param(0.2, 'eps of the smoothed sign e/(|e|+eps) [m]', low=1e-4, high=10.0)
    u_bound_mps: float = param(0.0, 'U, bound of each channel velocity |u| [m/s]; '
                               '0 = the linear velocity limit', low=0.0, high=10.0)
    alpha_levels: tuple = param([0.2, 0.5, 0.5, 0.9], 'type-3 slice levels as (lo, hi) pairs, '
                                'n_alpha = len / 2', low=0.01, high=1.0)
    t2_alpha: float = param(0.5, 'level of the footprint of the type-2 counterpart',
                            low=0.01, high=1.0)
    mf_half_width: float = param(2.0, 'half-width of the two MFs on the normalised input',
                                 low=1.05, high=10.0)
    memory_window: int = param(50, 'short-memory window of the Grünwald–Letnikov operators '
                               '[samples]', low=1, high=1000)
    position_center_m: tuple = param([5.0, 5.0], 'centre of the position inputs, x and y '
                                     'channel [m]', low=-1e4, high=1e4)
    position_halfspan_m: float = param(6.0, 'half-span of the position inputs [m]',
                                       low=0.01, high=1e4)
    error_scale_m: float = param(0.2, 'scale of the tracking-error input e [m]',
                                 low=1e-4, high=100.0)
    error_rate_scale: float = param(0.3, 'scale of the D^q e input [m/s^q]',
                                    low=1e-4, high=100.0)
    error_integral_scale: float = param(0.2, 'scale of the D^-q e input [m s^q]',
                                        low=1e-4, high=100.0)
    offset_m: float = param(0.2, 'distance d_p of the controlled point ahead of the axle [m]',
                            low=0.005, high=2.0)
    nominal_period_s: float = param(0.02, 'control period assumed when a step gets no valid '
                                    'dt [s]', low=1e-4, high=1.0)
    seed: int = param(0, 'seed of the BBO random generator', low=0, high=2**31 - 1)

    def __post_init__(self):
        levels = self.alpha_levels
        if len(levels) < 2 or len(levels) % 2:
            raise ConfigError(f'alpha_levels: needs (lo, hi) pairs, got {list(levels)}')
        for k in range(0, len(levels), 2):
            if not 0.0 < levels[k] < levels[k + 1] <= 1.0:
                raise ConfigError(f'alpha_levels: slice {k // 2} needs 0 < lo < hi <= 1, '
                                  f'got ({levels[k]}, {levels[k + 1]})')
        if len(self.position_center_m) != 2:
            raise ConfigError(f'position_center_m: needs 2 values (x, y), got '
                              f'{list(self.position_center_m)}')
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            values = value if isinstance(value, tuple) else (value,)
            for v in values:
                if isinstance(v, float) and not math.isfinite(v):
                    raise ConfigError(f'{f.name}: expected a finite number, got {v!r}')

    @property
    def alpha_slices(self) -> tuple:
        """The (lo, hi) pairs of ``alpha_levels``."""
        lv = self.alpha_levels
        return tuple((lv[k], lv[k + 1]) for k in range(0, len(lv), 2))


class HorizonModel:
    """Fast prediction of the channel model over the horizon, for a population of controls.

    Predicts ``D^q xi_hat = f[X_f(t+i), theta_f(t)] + nu`` (nu held) by the ABM method
    restarted at t. For horizon step i the inputs k of X_f(t+i) with i - k tau <= 0 are
    history values common to all rows: :meth:`prepare` contracts theta_f with their
    memberships once per step into one matrix per step, G_i (C, 2 n_levels, 2^v K), v the
    number of varying inputs. Then the level outputs of f for all rows are ``G_i @ x`` (x the
    product of the varying inputs' memberships) followed by one division. The level outputs
    are kept unsummed because the ABM sums are linear in F: the level weights are folded into
    G_i, the sum over levels into the ABM tables, and the held nu enters the ABM sums through
    the row sums of the tables. Rows (population members) are the last axis everywhere, so
    every operation runs over contiguous rows.

    Parameters
    ----------
    fls : LevelFLS
    order : float
        q.
    n_steps : int
        Horizon pi.
    delay : int
        tau [samples].
    n_channels : int
        C.
    """

    def __init__(self, fls: LevelFLS, order: float, n_steps: int, delay: int,
                 n_channels: int = 2):
        self.fls = fls
        self.order = float(order)
        self.n_steps = int(n_steps)
        self.delay = int(delay)
        self.C = int(n_channels)
        # levels with equal alpha have equal memberships and denominators: the hot path
        # works on the distinct levels (L of them) and merges the numerators of equal ones
        levels, inverse = np.unique(fls.levels, return_inverse=True)
        L = levels.size
        K = 2 * L
        self.L, self.K = L, K
        K_full = 2 * fls.n_levels
        to_unique = (2 * inverse[:, None] + np.arange(2)).ravel()        # (K_full,)
        self._merge = np.zeros((K_full, K))
        self._merge[np.arange(K_full), to_unique] = np.repeat(fls.weights, 2)
        first = np.array([np.nonzero(inverse == u)[0][0] for u in range(L)])
        self._representative = (2 * first[:, None] + np.arange(2)).ravel()  # (K,)
        self._E_t = np.stack([1.0 / levels, levels], axis=1).ravel()[:, None]
        # number of varying inputs at step i (input 0 always varies for i >= 1)
        i = np.arange(1, self.n_steps + 1)
        self.n_vary = 1 + np.minimum(N_INPUTS - 1, (i - 1) // self.delay)
        sel = np.zeros((L, 1, K))
        sel[np.arange(K) // 2, 0, np.arange(K)] = 1.0
        self._sel_t = sel                                  # [level, 1, (level, bound)]
        # per group of steps with v varying inputs: buffer (G, C, 2L, 2^v, K); G_i are views
        self._groups = []
        self._G = [None] * (self.n_steps + 1)
        for v in np.unique(self.n_vary):
            steps = np.nonzero(self.n_vary == v)[0] + 1
            buf = np.zeros((len(steps), self.C, 2 * L, 2 ** v, K))
            # history index of each fixed input k >= v at these steps: j = k tau - i
            hist_index = [k * self.delay - steps for k in range(int(v), N_INPUTS)]
            self._groups.append((int(v), hist_index, buf))
            flat = buf.reshape(len(steps), self.C, 2 * L, 2 ** v * K)
            for g, step in enumerate(steps):
                self._G[step] = flat[g]
        self.set_step(1.0)
        self.set_inputs(np.zeros(self.C), 1.0)

    def set_step(self, h: float) -> None:
        """Set the step h [s] of the ABM tables."""
        pred, corr, new = abm_tables(self.order, self.n_steps)
        s = float(h) ** self.order
        n = self.n_steps
        self.h = float(h)
        corr = corr.copy()
        corr[np.arange(1, n + 1), np.arange(1, n + 1)] = new   # slot x holds F^p_x
        # weights of the level outputs fh[c, i, level, m]: rows (n+1, 1, (n+1) L)
        self._pred_rep = np.repeat(pred * s, self.L, axis=1)
        self._corr_rep = np.repeat(corr * s, self.L, axis=1)
        self._pred_sum = pred.sum(axis=1) * s
        self._corr_sum = corr.sum(axis=1) * s
        self._reach = max(np.abs(pred).sum(axis=1).max(), np.abs(corr).sum(axis=1).max()) * s
        self._build_rows()

    def _build_rows(self) -> None:
        """Per-channel rows giving the MF distances d = gain y + offset (and y) of the ABM
        predictor and corrector in one product with [level outputs; nu; 1]."""
        if not hasattr(self, '_scale'):
            return
        g = self.fls._d_gain / self._scale                            # (2,)
        n, C = self.n_steps, self.C
        S = (n + 1) * self.L
        pred = np.concatenate([self._pred_rep, self._pred_sum[:, None], np.zeros((n + 1, 1))],
                              axis=1)                                # (n+1, S+2)
        corr = np.concatenate([self._corr_rep, self._corr_sum[:, None], np.zeros((n + 1, 1))],
                              axis=1)
        self._Wp = np.empty((C, n + 1, 2, S + 2))
        self._Wp[:] = pred[None, :, None, :] * g[None, None, :, None]
        self._Wc = np.empty((C, n + 1, 3, S + 2))
        self._Wc[:, :, 0] = corr[None]
        self._Wc[:, :, 1:] = corr[None, :, None, :] * g[None, None, :, None]
        self._row_gain = g

    def set_inputs(self, centre: np.ndarray, scale: float) -> None:
        """Normalisation z = (y - centre[c]) / scale of the position inputs of each channel."""
        fls = self.fls
        centre = np.asarray(centre, dtype=float).reshape(self.C)
        self._centre = centre
        self._scale = float(scale)
        self.gain = np.broadcast_to(fls._d_gain / scale, (self.C, 2)).copy()
        self.offset = fls._d_offset - fls._d_gain * centre[:, None] / scale
        self._gain_t = self.gain[:, :, None]
        self._offset_t = self.offset[:, :, None]
        self._ylo = centre - scale
        self._yhi = centre + scale
        if hasattr(self, '_pred_rep'):
            self._build_rows()

    def memberships(self, y: np.ndarray) -> np.ndarray:
        """Memberships of channel values y (C, M) -> (C, M, 2, K) (layout of LevelFLS)."""
        d = y[..., None] * self.gain[:, None, :]
        d += self.offset[:, None, :]
        np.clip(d, _TINY, self.fls._d_max, out=d)   # = clipping z to [-1, 1] and the support
        np.log(d, out=d)
        out = d[..., None] * self.fls.exponents.ravel()
        np.exp(out, out=out)
        np.subtract(1.0, out, out=out)
        return out

    def prepare(self, theta: np.ndarray, hist_memb: np.ndarray) -> None:
        """Contract theta_f with the memberships of the history inputs.

        Parameters
        ----------
        theta : ndarray, shape (C, n_params)
        hist_memb : ndarray, shape (C, 3 tau + 1, 2, K)
            Memberships of xi_hat(t - j), j = 0..3 tau.
        """
        C, L = self.C, self.L
        K_full = hist_memb.shape[-1]
        for v, hist_index, buf in self._groups:
            G = buf.shape[0]
            w = None
            for index in hist_index:
                m = hist_memb[:, index]                              # (C, G, 2, K_full)
                w = m if w is None else (w[:, :, :, None, :] * m[:, :, None, :, :]
                                         ).reshape(C, G, -1, K_full)
            th = theta.reshape(C, 2 ** v, 2 ** (N_INPUTS - v), K_full)
            if w is None:
                tv = np.broadcast_to(th[:, None, :, 0], (C, G, 2 ** v, K_full))
                rest = np.ones((C, G, self.K))
            else:
                tv = np.einsum('cabl,cgbl->cgal', th, w)             # (C, G, 2^v, K_full)
                rest = w.sum(axis=2)[..., self._representative]      # (C, G, K)
            tv = tv @ self._merge                                    # weighted, merged
            np.multiply(tv.transpose(1, 0, 2, 3)[:, :, None], self._sel_t,
                        out=buf[:, :, :L])
            np.multiply(rest.transpose(1, 0, 2)[:, :, None, None, :], self._sel_t,
                        out=buf[:, :, L:])

    def predict(self, y0: np.ndarray, f0: np.ndarray, nu: np.ndarray,
                f_bound: float = math.inf) -> np.ndarray:
        """Predicted xi_hat over the horizon for every held control.

        Parameters
        ----------
        y0, f0 : ndarray, shape (C,)
            xi_hat(t) and f[X_f(t), theta_f(t)].
        nu : ndarray, shape (C, M)
            Held controls u_j / U.
        f_bound : float
            A bound of |f| (e.g. the projection bound of theta_f); lets the prediction skip
            input clipping when no predicted value can leave the input range.

        Returns
        -------
        ndarray, shape (pi + 1, C, M); row 0 = y0.
        """
        C, M = nu.shape
        n, L = self.n_steps, self.L
        S = (n + 1) * L
        # ext = [level outputs fh (C, n+1, L, M) flattened; nu; 1]: the ABM sums, the held
        # nu and the start value y0 all enter through one product per step
        ext = np.zeros((C, S + 2, M))
        fh = ext[:, :S].reshape(C, n + 1, L, M)
        fh[:, 0, 0, :] = f0[:, None]
        ext[:, S] = nu
        ext[:, S + 1] = 1.0
        Wp, Wc = self._Wp, self._Wc
        const = self.offset + self._row_gain * y0[:, None]                 # (C, 2)
        Wp[:, :, :, S + 1] = const[:, None, :]
        Wc[:, :, 0, S + 1] = y0[:, None]
        Wc[:, :, 1:, S + 1] = const[:, None, :]
        R = np.empty((n + 1, C, 3, M))
        R[0, :, 0] = y0[:, None]
        Dp = np.empty((C, 2, M))
        reach = (f_bound + float(np.max(np.abs(nu)))) * self._reach
        clip = not (self.fls.mf_half_width >= 2.0 and np.all(y0 - reach > self._ylo)
                    and np.all(y0 + reach < self._yhi))
        # Hot loop. Memberships are kept negated, expm1(e log d) = -(1 - d^e): a product of
        # v of them carries (-1)^v, which cancels in each level's num / den. All scratch
        # arrays are allocated once per call.
        G, E_t = self._G, self._E_t
        n_vary, delay, K = self.n_vary, self.delay, self.K
        d_max = self.fls._d_max
        cache = np.empty((n + 1, C, 2, K, M))                 # memberships of corrected y
        mp = np.empty((C, 2, K, M))                           # ... of the predictor
        lv = np.empty((C, 2 * L, M))                          # level num and den
        outer = [None] + [np.empty((C, 2 ** v, K, M)) for v in range(2, N_INPUTS + 1)]
        for x in range(1, n + 1):
            v = n_vary[x - 1]
            slot = fh[:, x]
            Gx = G[x]
            for corrected in (False, True):
                if corrected:
                    r = np.matmul(Wc[:, x], ext, out=R[x])    # corrected y and distances
                    if x == n:                        # F at the last corrected value is unused
                        break
                    d = r[:, 1:]
                    m = cache[x]
                else:
                    d = np.matmul(Wp[:, x], ext, out=Dp)     # distances of the predictor
                    m = mp
                if clip:
                    np.clip(d, _TINY, d_max, out=d)
                np.log(d, out=d)
                np.multiply(d[:, :, None, :], E_t, out=m)      # (C, 2, K, M)
                np.expm1(m, out=m)
                xv = m
                for k in range(1, v):
                    buf = outer[k]
                    np.multiply(xv[:, :, None], cache[x - k * delay][:, None],
                                out=buf.reshape(C, 2 ** k, 2, K, M))
                    xv = buf
                np.matmul(Gx, xv.reshape(C, -1, M), out=lv)
                np.divide(lv[:, :L], lv[:, L:], out=slot)
        Y = R[:, :, 0]
        return Y


class FractionalEstimator:
    """The identifier of METHOD.md section 4 for C channels (a stepper owning its state).

    ``D^q xi_hat = f[X_f, theta_f] + nu + k_o e_hat`` and ``D^q theta_f = mu e_hat xi_f``
    (projected onto |theta_f| <= bound), both by :class:`GLOperator` on a short memory;
    X_f = [xi_hat(t), xi_hat(t - tau), xi_hat(t - 2 tau), xi_hat(t - 3 tau)]. All values in
    channel units.

    Use: :meth:`correct` with the measurement at t (adapts theta_f, gives f at t), then
    :meth:`advance` with the control applied over [t, t + h) (gives xi_hat(t + h)).

    Parameters
    ----------
    fls : LevelFLS
    horizon : HorizonModel
        Supplies the input normalisation of the position inputs (its ``memberships``).
    order, window, delay, adaptation_rate, observer_gain, theta_bound
        q, GL window [samples], tau [samples], mu, k_o, projection bound.
    """

    def __init__(self, fls: LevelFLS, horizon: HorizonModel, order: float, window: int,
                 delay: int, adaptation_rate: float, observer_gain: float,
                 theta_bound: float):
        self.fls = fls
        self.horizon = horizon
        self.C = horizon.C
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
        self.hist_memb[:] = self.horizon.memberships(xi[:, None])
        self.xi_hat = xi.copy()
        self.started = True

    def correct(self, xi: np.ndarray | None, h: float) -> np.ndarray:
        """Take the measurement xi (C,) at t (None: missing) and adapt; returns e_hat (C,).

        Updates ``theta`` (C, P), ``xi_f`` (C, P) and ``f0`` = f[X_f(t), theta_f(t)] (C,).
        """
        e_hat = np.zeros(self.C) if xi is None else xi - self.xi_hat
        memb = self.hist_memb[:, self._delays]                     # (C, 4, 2, K)
        self.xi_f = regressor_from_memberships(self.fls, memb)
        theta = self._theta_op.solve(self.adaptation_rate * e_hat[:, None] * self.xi_f, h)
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
        self.hist_memb[:, 0] = self.horizon.memberships(nxt[:, None])[:, 0]
        self.xi_hat = nxt
        return nxt


class FuzzyPredictiveController:
    """Type-3 (or type-2) fuzzy fractional predictive controller of the offset point.

    Parameters
    ----------
    config : FPCConfig
    limits : Limits
        Velocity limits; the command is limited with :func:`limit_command`.
    fuzzy_type : {'t3', 't2'}
        The only difference between T3FPC and T2FPC.

    Attributes
    ----------
    name : str
        ``'t3fpc'`` or ``'t2fpc'``.
    estimate : ndarray, shape (2,)
        The estimator's xi_hat of the x and y channel at the last step, as positions of the
        offset point [m] (NaN before the first valid pose).
    measured : ndarray, shape (2,)
        The measured offset point used at the last step [m] (NaN when missing).
    population : ndarray, shape (2, N, n_params)
        The BBO population of theta_g per channel, best first.
    u_predictive, u_compensator : ndarray, shape (2,)
        u_p and u_c of the last step per channel [m/s] (before the saturation at U).
    """

    def __init__(self, config: FPCConfig | None = None, limits: Limits | None = None,
                 fuzzy_type: str = 't3'):
        self.config = config if config is not None else FPCConfig()
        self.limits = limits if limits is not None else Limits()
        if fuzzy_type not in ('t3', 't2'):
            raise ConfigError(f"fuzzy_type: expected 't3' or 't2', got {fuzzy_type!r}")
        cfg = self.config
        self.fuzzy_type = fuzzy_type
        self.name = fuzzy_type + 'fpc'
        self.fls = make_fls(fuzzy_type, cfg.alpha_slices, cfg.t2_alpha, cfg.mf_half_width)
        self.u_bound = cfg.u_bound_mps if cfg.u_bound_mps > 0.0 else self.limits.v_max_mps
        if not self.u_bound > 0.0:
            raise ConfigError('u_bound_mps: the channel bound U must be > 0 (set it or a '
                              'positive v_max_mps)')
        self.length_unit = self.u_bound * 1.0
        ell = self.length_unit
        q = cfg.fractional_order
        centre = np.asarray(cfg.position_center_m) / ell
        pos_scale = cfg.position_halfspan_m / ell
        self._g_center = np.zeros((2, N_INPUTS))
        self._g_center[:, 0] = centre
        self._g_inv_scale = 1.0 / np.array([pos_scale, cfg.error_scale_m / ell,
                                            cfg.error_rate_scale / ell,
                                            cfg.error_integral_scale / ell])
        self._eps = cfg.eps_m / ell
        self._z_g = np.zeros((2, N_INPUTS))
        self._comp_gain = cfg.ref_rate_bound + cfg.theta_f_bound + cfg.theta_g_bound
        self.horizon = HorizonModel(self.fls, q, cfg.horizon_steps, cfg.delay_samples)
        self.horizon.set_inputs(centre, pos_scale)
        self.estimator = FractionalEstimator(
            self.fls, self.horizon, q, cfg.memory_window, cfg.delay_samples,
            cfg.adaptation_rate, cfg.observer_gain, cfg.theta_f_bound)
        self.reset()

    def reset(self) -> None:
        """Forget all internal state (start of a run); reseeds the optimiser."""
        cfg = self.config
        q = cfg.fractional_order
        P = self.fls.n_params
        rng = np.random.default_rng(cfg.seed)
        self.bbo = BBO(cfg.population, -cfg.theta_g_bound, cfg.theta_g_bound,
                       cfg.migration_eta, cfg.mutation_rate, cfg.mutation_scale, rng)
        spread = cfg.init_spread * cfg.theta_g_bound
        self.population = rng.uniform(-spread, spread, (2, cfg.population, P))
        self.estimator.reset()
        self._de_op = GLOperator(q, cfg.memory_window, (2,))
        self._ie_op = GLOperator(-q, cfg.memory_window, (2,))
        self._dt = cfg.nominal_period_s
        self.horizon.set_step(self._dt)
        self._prev_cmd = np.zeros(2)
        self._phi = None
        self._preview = PreviewSanitizer(cfg.horizon_steps + 1)
        self.estimate = np.full(2, np.nan)
        self.measured = np.full(2, np.nan)
        self.u_predictive = np.zeros(2)
        self.u_compensator = np.zeros(2)

    def step(self, pose, ref, dt: float) -> np.ndarray:
        """Return the limited command [v, w] for the measured pose and the reference preview.

        Parameters
        ----------
        pose : array_like, shape (3,)
            [x, y, phi] [m, m, rad]; non-finite values mean "no measurement" (the estimator
            then runs on its model).
        ref : array_like, shape (H+1, 2)
            Reference points of the axle at t + k dt [m]; non-finite rows are held from the
            last finite one. P tracks them shifted by ``offset_m`` along the path
            (:func:`~chaos_patrol.control.base.lead_reference`), so the axle follows the path.
        dt : float
            Time since the previous step [s]; an invalid dt reuses the previous one.
        """
        cfg = self.config
        ell = self.length_unit
        est = self.estimator
        if isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0:
            if abs(dt - self._dt) > 1e-9 * self._dt:
                self._dt = float(dt)
                self.horizon.set_step(self._dt)
        h = self._dt
        values = np.asarray(pose, dtype=float).reshape(-1).tolist()
        pose_ok = len(values) == 3 and all(map(math.isfinite, values))
        if pose_ok:
            px, py, phi = values
            self._phi = phi
            point = np.array([px + cfg.offset_m * math.cos(phi),
                              py + cfg.offset_m * math.sin(phi)])
            xi = point / ell
            if not est.started:
                est.start(xi)
            self.measured = point
        else:
            self.measured = np.full(2, np.nan)
            if not est.started:
                return self._command(np.zeros(2), h)
            xi = None
        xi_hat = est.xi_hat
        self.estimate = xi_hat * ell
        ref_n = lead_reference(self._preview(ref, self.estimate), cfg.offset_m, self._phi) / ell

        e_hat = est.correct(xi, h)
        f0 = est.f0

        # tracking error, its fractional derivative and integral, the regressor of g
        e = ref_n[0] - xi_hat
        de = self._de_op.step(e, h)
        ie = self._ie_op.step(e, h)
        z_g = self._z_g
        z_g[:, 0] = xi_hat if xi is None else xi
        z_g[:, 1] = e
        z_g[:, 2] = de
        z_g[:, 3] = ie
        z_g -= self._g_center
        z_g *= self._g_inv_scale
        xi_g = self.fls.regressor(z_g)                            # (2, P)

        # compensator, sign(e) smoothed by e / (|e| + eps)
        ae = np.abs(e) + self._eps
        nu_c = (self._comp_gain + cfg.approx_error_bound * np.abs(e_hat) / ae) * e / ae

        # predictive tuning of g by BBO over the horizon
        self.horizon.prepare(est.theta, est.hist_memb)
        target = ref_n[1:]                                        # (pi, 2)
        f_bound = cfg.theta_f_bound

        def cost(g_values: np.ndarray) -> np.ndarray:
            nu = g_values + nu_c[:, None]
            np.minimum(nu, 1.0, out=nu)
            np.maximum(nu, -1.0, out=nu)
            Y = self.horizon.predict(xi_hat, f0, nu, f_bound)
            err = Y[1:]
            err -= target[:, :, None]
            err *= err
            return err.sum(axis=0)

        self.population, _ = bbo_step(self.bbo, self.population, xi_g, cost,
                                      cfg.generations)
        u_p = np.einsum('cp,cp->c', self.population[:, 0], xi_g)
        nu = np.clip(u_p + nu_c, -1.0, 1.0)
        self.u_predictive = u_p * self.u_bound
        self.u_compensator = nu_c * self.u_bound
        cmd = self._command(nu * self.u_bound, h)

        # model step with the control actually applied (after limiting): xi_hat(t + h)
        c, s = math.cos(self._phi), math.sin(self._phi)
        d = cfg.offset_m
        applied = np.array([c * cmd[0] - d * s * cmd[1], s * cmd[0] + d * c * cmd[1]])
        est.advance(applied / self.u_bound, e_hat, h)
        return cmd

    def _command(self, u: np.ndarray, h: float) -> np.ndarray:
        """Map channel velocities u (2,) [m/s] to [v, w] with M(phi)^-1 and limit."""
        if self._phi is None:
            raw = np.zeros(2)
        else:
            c, s = math.cos(self._phi), math.sin(self._phi)
            d = self.config.offset_m
            raw = np.array([c * u[0] + s * u[1], (-s * u[0] + c * u[1]) / d])
        cmd = limit_command(raw, self._prev_cmd, self.limits, h)
        self._prev_cmd = cmd
        return cmd


def regressor_from_memberships(fls: LevelFLS, memb: np.ndarray) -> np.ndarray:
    """Regressor xi (C, n_params) from flattened memberships (C, 4, 2, K) of the four inputs."""
    C, _, _, K = memb.shape
    m0, m1, m2, m3 = memb[:, 0], memb[:, 1], memb[:, 2], memb[:, 3]
    fire = (m0[:, :, None, None, None, :] * m1[:, None, :, None, None, :]
            * m2[:, None, None, :, None, :] * m3[:, None, None, None, :, :])
    fire = fire.reshape(C, 16, fls.n_levels, 2)
    scale = fls.weights / fire.sum(axis=(1, 3))
    return (fire * scale[:, None, :, None]).reshape(C, fls.n_params)


def bbo_step(bbo: BBO, population: np.ndarray, xi_g: np.ndarray, cost, generations: int
             ) -> tuple[np.ndarray, np.ndarray]:
    """Warm-started BBO of one control step (METHOD.md section 5).

    The stored population is sorted best first from the previous step, so the rates of the
    first generation come from that ranking; rows and migrants are scored in one batch.

    Parameters
    ----------
    population : ndarray, shape (C, N, P)
    xi_g : ndarray, shape (C, P)
        Regressor of g at X_g(t): a row's output is ``P_j @ xi_g``.
    cost : callable, g values (C, M) -> costs (C, M)
    generations : int

    Returns
    -------
    population (sorted best first) and its costs (C, N).
    """
    xi = xi_g[:, :, None]
    if generations == 0:
        return sort_population(population, _finite(cost((population @ xi)[..., 0])))
    cand, _ = bbo.candidates(population, bbo.draws(population.shape))
    n = population.shape[1]
    values = np.concatenate([(population @ xi)[..., 0], (cand @ xi)[..., 0]], axis=1)
    c = _finite(cost(values))
    pop, pcost = bbo.select(population, c[:, :n], cand, c[:, n:])
    for _ in range(generations - 1):
        cand, _ = bbo.candidates(pop, bbo.draws(pop.shape))
        pop, pcost = bbo.select(pop, pcost, cand, _finite(cost((cand @ xi)[..., 0])))
    return pop, pcost


def _finite(cost: np.ndarray) -> np.ndarray:
    """Non-finite costs count as +inf."""
    if np.isfinite(cost).all():
        return cost
    return np.where(np.isfinite(cost), cost, np.inf)


__all__ = ['FPCConfig', 'FractionalEstimator', 'FuzzyPredictiveController', 'HorizonModel',
           'bbo_step', 'regressor_from_memberships']
