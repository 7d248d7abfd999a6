"""Prediction over the horizon and the predictive tuning of g by BBO (METHOD.md section 5).

* :class:`HorizonPredictor` predicts the estimator's channel model ``D^q xi_hat = f[X_f,
  theta_f(t)] + nu`` over the horizon by the fractional Adams-Bashforth-Moulton method
  restarted at t, for a whole population of held controls nu at once;
* :func:`tune_population` is the warm-started BBO of one control step: every row's control
  ``u_j = sat(g(X_g | P_j) + u_c)`` is held over the horizon and scored by
  ``J_j = sum_x (xi_d(t+x) - xi_hat(t+x))^2``; in a generation the migrants are drawn from the
  rates of the current ranking, so the rows and their migrants are scored in one batch.

The horizon prediction is the hot path: along the horizon only the inputs of X_f that are
predicted values vary from row to row; the history inputs are contracted with theta_f once
per step, so each evaluation of f for the whole population is a few small array operations.
:mod:`chaos_patrol.control.reference_impl` holds loop versions (the tests' oracle).

Pure numpy; no ROS.
"""

from __future__ import annotations

import math

import numpy as np

from chaos_patrol.control.bbo import BBO, sort_population
from chaos_patrol.control.fractional import abm_tables
from chaos_patrol.control.fuzzy import _TINY, N_INPUTS, LevelFLS


class HorizonPredictor:
    """Fast prediction of the channel model over the horizon, for a population of controls.

    Predicts ``D^q xi_hat = f[X_f(t+i), theta_f(t)] + nu`` (nu held) by the ABM method
    restarted at t. For horizon step i the inputs k of X_f(t+i) with i - k tau <= 0 are
    history values common to all rows: :meth:`prepare` contracts theta_f with their
    memberships once per step into one matrix per step, G_i (C, 2 n_levels, 2^v K) (the
    ``_level_matrices``), v the number of varying inputs. Then the level outputs of f for
    all rows are ``G_i @ x`` (x the product of the varying inputs' memberships) followed by
    one division. The level outputs are kept unsummed because the ABM sums are linear in F:
    the level weights are folded into G_i, the sum over levels into the ABM tables, and the
    held nu enters the ABM sums through the row sums of the tables. Rows (population members)
    are the last axis everywhere, so every operation runs over contiguous rows.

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
        self.n_channels = int(n_channels)
        # levels with equal alpha have equal memberships and denominators: the hot path
        # works on the distinct levels (L of them) and merges the numerators of equal ones
        levels, inverse = np.unique(fls.levels, return_inverse=True)
        L = levels.size
        K = 2 * L
        self.n_values, self.n_bounds = L, K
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
        self._level_matrices = [None] * (self.n_steps + 1)
        for v in np.unique(self.n_vary):
            steps = np.nonzero(self.n_vary == v)[0] + 1
            buf = np.zeros((len(steps), self.n_channels, 2 * L, 2 ** v, K))
            # history index of each fixed input k >= v at these steps: j = k tau - i
            hist_index = [k * self.delay - steps for k in range(int(v), N_INPUTS)]
            self._groups.append((int(v), hist_index, buf))
            flat = buf.reshape(len(steps), self.n_channels, 2 * L, 2 ** v * K)
            for g, step in enumerate(steps):
                self._level_matrices[step] = flat[g]
        self.set_step(1.0)
        self.set_inputs(np.zeros(self.n_channels), 1.0)

    def set_step(self, h: float) -> None:
        """Set the step h [s] of the ABM tables."""
        pred, corr, new = abm_tables(self.order, self.n_steps)
        s = float(h) ** self.order
        n = self.n_steps
        self.h = float(h)
        corr = corr.copy()
        corr[np.arange(1, n + 1), np.arange(1, n + 1)] = new   # slot x holds F^p_x
        # weights of the level outputs fh[c, i, level, m]: rows (n+1, 1, (n+1) L)
        self._pred_rep = np.repeat(pred * s, self.n_values, axis=1)
        self._corr_rep = np.repeat(corr * s, self.n_values, axis=1)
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
        n, C = self.n_steps, self.n_channels
        S = (n + 1) * self.n_values
        pred = np.concatenate([self._pred_rep, self._pred_sum[:, None], np.zeros((n + 1, 1))],
                              axis=1)                                # (n+1, S+2)
        corr = np.concatenate([self._corr_rep, self._corr_sum[:, None], np.zeros((n + 1, 1))],
                              axis=1)
        self._predictor_rows = np.empty((C, n + 1, 2, S + 2))
        self._predictor_rows[:] = pred[None, :, None, :] * g[None, None, :, None]
        self._corrector_rows = np.empty((C, n + 1, 3, S + 2))
        self._corrector_rows[:, :, 0] = corr[None]
        self._corrector_rows[:, :, 1:] = corr[None, :, None, :] * g[None, None, :, None]
        self._row_gain = g

    def set_inputs(self, centre: np.ndarray, scale: float) -> None:
        """Normalisation z = (y - centre[c]) / scale of the position inputs of each channel."""
        fls = self.fls
        centre = np.asarray(centre, dtype=float).reshape(self.n_channels)
        self._centre = centre
        self._scale = float(scale)
        self.gain = np.broadcast_to(fls._d_gain / scale, (self.n_channels, 2)).copy()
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
        C, L = self.n_channels, self.n_values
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
                rest = np.ones((C, G, self.n_bounds))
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
        n, L = self.n_steps, self.n_values
        S = (n + 1) * L
        # ext = [level outputs fh (C, n+1, L, M) flattened; nu; 1]: the ABM sums, the held
        # nu and the start value y0 all enter through one product per step
        ext = np.zeros((C, S + 2, M))
        fh = ext[:, :S].reshape(C, n + 1, L, M)
        fh[:, 0, 0, :] = f0[:, None]
        ext[:, S] = nu
        ext[:, S + 1] = 1.0
        Wp, Wc = self._predictor_rows, self._corrector_rows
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
        G, E_t = self._level_matrices, self._E_t
        n_vary, delay, K = self.n_vary, self.delay, self.n_bounds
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


def tune_population(bbo: BBO, population: np.ndarray, xi_g: np.ndarray, cost,
                    generations: int) -> tuple[np.ndarray, np.ndarray]:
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


__all__ = ['HorizonPredictor', 'tune_population']
