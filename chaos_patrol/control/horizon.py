"""Prediction over the horizon and the predictive tuning of g by BBO (METHOD.md section 5).

* :class:`HorizonPredictor` predicts the estimator's channel model ``D^q xi_hat = f[X_f,
  theta_f(t)] + nu`` over the horizon by the fractional Adams-Bashforth-Moulton method
  restarted at t, for a whole population of held controls nu at once;
* :func:`tune_population` is the warm-started BBO of one control step: every row's control
  ``u_j = sat(g(X_g | P_j) + u_c)`` is held over the horizon and scored by
  ``J_j = sum_x (xi_d(t+x) - xi_hat(t+x))^2``; in a generation the migrants are drawn from the
  rates of the current ranking, so the rows and their migrants are scored in one batch
  (only the candidates that changed).

The horizon prediction is the hot path: along the horizon only the inputs of X_f that are
predicted values vary from row to row; the history inputs are contracted with theta_f once
per step, so each evaluation of f for the whole population is a few small array operations.
:mod:`chaos_patrol.control.reference_impl` holds loop versions (the tests' oracle).

With numba installed, :meth:`HorizonPredictor.prepare` and :meth:`HorizonPredictor.predict`
run as compiled kernels (:mod:`chaos_patrol.control.horizon_kernel`, the same numbers to
rounding); without it the numpy code here runs, and it stays the kernels' oracle. The
predictor says which in ``backend``.

Numpy (numba optional); no ROS.
"""

from __future__ import annotations

import math

import numpy as np

from chaos_patrol.control.bbo import BBO, _row_index, sort_population
from chaos_patrol.control.fractional import abm_tables
from chaos_patrol.control.fuzzy import _TINY, N_INPUTS, LevelFLS

#: Scratch plans kept per population size by :class:`HorizonPredictor` (a tuning step uses
#: at most nine batch sizes per generation, see :func:`tune_population`).
_MAX_PLANS = 32


class HorizonPredictor:
    """Fast prediction of the channel model over the horizon, for a population of controls.

    Predicts ``D^q xi_hat = f[X_f(t+i), theta_f(t)] + nu`` (nu held) by the ABM method
    restarted at t. For horizon step i the inputs k of X_f(t+i) with i - k tau <= 0 are
    history values common to all rows: :meth:`prepare` contracts theta_f with their
    memberships once per step into one matrix per step, G_i (the ``_level_matrices``, both
    channels block-diagonal: C 2 L rows, C 2^v K columns), v the number of varying
    inputs. Then the level outputs of f for all rows are ``G_i @ x`` (x the product of the
    varying inputs' memberships) followed by one division. The level outputs are kept
    unsummed because the ABM sums are linear in F: the level weights are folded into G_i,
    the sum over levels into the ABM tables, and the held nu and the start value y0 enter the
    ABM sums through extra rows of the state ``[level outputs; nu; 1; y0]``. Rows
    (population members) are the last axis everywhere, so every operation runs over
    contiguous rows, and each array operation of the hot loop covers both channels: the
    loop makes seven or eight numpy calls per horizon step and pass, on scratch arrays
    kept per population size. Its cost is mostly the exponentials of the memberships
    (2 C K per row and pass), so it scales with the number of rows scored.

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
    compiled : bool or None
        Run the compiled kernels: None (default) when numba is available, True requires
        them (RuntimeError if not), False always runs the numpy path. The kernels are
        compiled, or loaded from numba's cache, and run once here, so a control loop never
        waits for them.
    """

    def __init__(self, fls: LevelFLS, order: float, n_steps: int, delay: int,
                 n_channels: int = 2, compiled: bool | None = None):
        self.fls = fls
        kernel, self.backend_reason = load_kernels() if compiled is not False else (
            None, 'numpy (asked for)')
        if compiled and kernel is None:
            raise RuntimeError(f'compiled: the kernel is not available ({self.backend_reason})')
        self._kernel = kernel
        #: which implementation :meth:`predict` runs: 'numba' or 'numpy'
        self.backend = 'numpy' if kernel is None else 'numba'
        self.order = float(order)
        self.n_steps = int(n_steps)
        self.delay = int(delay)
        self.n_channels = int(n_channels)
        C, n = self.n_channels, self.n_steps
        # levels with equal alpha have equal memberships and denominators: the hot path
        # works on the distinct levels (L of them) and merges the consequents of equal ones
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
        exponents = np.stack([1.0 / levels, levels], axis=1).ravel()      # (K,)
        # log-distances (C 2, M) -> exponent times log-distance (C 2 K, M) in one product
        self._exponent_rows = np.kron(np.eye(2 * C), exponents[:, None])
        # number of varying inputs at step i (input 0 always varies for i >= 1)
        i = np.arange(1, n + 1)
        self.n_vary = 1 + np.minimum(N_INPUTS - 1, (i - 1) // self.delay)
        # per group of steps with v varying inputs: block-diagonal G_i (G, C 2L, C 2^v K)
        # and views of the diagonal blocks' non-zero entries, numerators and denominators
        # [g, c, level, a, bound] (a the varying inputs' MF combination)
        self._groups = []
        self._level_matrices = [None] * (n + 1)
        if kernel is not None:
            # the kernel's compact layout of the same entries: (n+1, C, L, 2^4, 2)
            self._kernel_num = np.zeros((n + 1, C, L, 2 ** N_INPUTS, 2))
            self._kernel_den = np.zeros((n + 1, C, L, 2 ** N_INPUTS, 2))
            self._kernel_vary = np.ascontiguousarray(self.n_vary, dtype=np.int64)
            self._kernel_exponents = np.ascontiguousarray(exponents)
            self._kernel_bounds = np.ascontiguousarray(self._representative, dtype=np.int64)
        for v in np.unique(self.n_vary):
            v = int(v)
            steps = np.nonzero(self.n_vary == v)[0] + 1
            if kernel is not None:               # steps of a group are consecutive
                num = self._kernel_num[steps[0]:steps[-1] + 1, :, :, :2 ** v]
                den = self._kernel_den[steps[0]:steps[-1] + 1, :, :, :2 ** v]
            else:
                buf = np.zeros((len(steps), C * 2 * L, C * 2 ** v * K))
                s0, s1, s2 = buf.strides
                shape = (len(steps), C, L, 2 ** v, 2)
                strides = (s0, 2 * L * s1 + 2 ** v * K * s2, s1 + 2 * s2, K * s2, s2)
                num = np.lib.stride_tricks.as_strided(buf, shape, strides)
                den = np.lib.stride_tricks.as_strided(buf[:, L:], shape, strides)
                for g, step in enumerate(steps):
                    self._level_matrices[step] = buf[g]
            # history index of each fixed input k >= v at these steps: j = k tau - i
            hist_index = np.array([k * self.delay - steps for k in range(v, N_INPUTS)],
                                  dtype=np.intp).reshape(N_INPUTS - v, len(steps))
            self._groups.append((v, hist_index, num, den))
        self._plans = {}
        self.set_step(1.0)
        self.set_inputs(np.zeros(C), 1.0)
        if kernel is not None:                   # compiled or loaded before the first step
            self.prepare(np.zeros((C, fls.n_params)),
                         np.zeros((C, (N_INPUTS - 1) * self.delay + 1, 2, K_full)))
            self.predict(np.zeros(C), np.zeros(C), np.zeros((C, 1)))
            self.tracking_cost(np.zeros(C), np.zeros(C), np.zeros((C, 1)),
                               np.zeros((n, C)), demand=np.zeros((C, 1)))

    def set_step(self, h: float) -> None:
        """Set the step h [s] of the ABM tables."""
        pred, corr, new = abm_tables(self.order, self.n_steps)
        s = float(h) ** self.order
        n = self.n_steps
        self.h = float(h)
        corr = corr.copy()
        corr[np.arange(1, n + 1), np.arange(1, n + 1)] = new   # slot x holds F^p_x
        self._pred = pred * s
        self._corr = corr * s
        self._reach = max(np.abs(pred).sum(axis=1).max(), np.abs(corr).sum(axis=1).max()) * s
        self._build_rows()

    def _build_rows(self) -> None:
        """Rows giving the MF distances d = gain y + offset (and y) of the ABM predictor and
        corrector at every step in one product with the state [level outputs; nu; 1; y0],
        block-diagonal over the channels.

        Predictor rows (C 2): channel-major distances to the N and P centres; corrector rows
        (C 3): the C 2 distances, then the C corrected values y.
        """
        if not hasattr(self, '_scale') or not hasattr(self, '_pred') \
                or self._kernel is not None:
            return                                # (the kernels need none of them)
        n, C, L = self.n_steps, self.n_channels, self.n_values
        S = (n + 1) * L
        width = S + 3
        gain = self.fls._d_gain / self._scale                        # (2,)

        def abm_rows(table):                                  # (n+1, width): y as a sum
            rows = np.zeros((n + 1, width))
            rows[:, :S] = np.repeat(table, L, axis=1)
            rows[:, S] = table.sum(axis=1)                   # the held nu
            rows[:, S + 2] = 1.0                             # y0
            return rows

        pred, corr = abm_rows(self._pred), abm_rows(self._corr)
        Wp = np.zeros((n + 1, 2 * C, C * width))
        Wc = np.zeros((n + 1, 3 * C, C * width))
        for c in range(C):
            cols = slice(c * width, (c + 1) * width)
            for j in range(2):
                for W, rows in ((Wp, pred), (Wc, corr)):
                    W[:, 2 * c + j, cols] = gain[j] * rows
                    W[:, 2 * c + j, c * width + S + 1] = self.offset[c, j]
            Wc[:, 2 * C + c, cols] = corr
        self._predictor_rows, self._corrector_rows = Wp, Wc
        self._plans.clear()

    def set_inputs(self, centre: np.ndarray, scale: float) -> None:
        """Normalisation z = (y - centre[c]) / scale of the position inputs of each channel."""
        fls = self.fls
        centre = np.asarray(centre, dtype=float).reshape(self.n_channels)
        self._centre = centre
        self._scale = float(scale)
        self.gain = np.broadcast_to(fls._d_gain / scale, (self.n_channels, 2)).copy()
        self.offset = fls._d_offset - fls._d_gain * centre[:, None] / scale
        self._kernel_gain = fls._d_gain / scale
        self._y_low, self._y_high = centre - scale, centre + scale
        self._ylo, self._yhi = self._y_low.tolist(), self._y_high.tolist()
        self._build_rows()

    def memberships(self, y: np.ndarray) -> np.ndarray:
        """Memberships of channel values y (C, M) -> (C, M, 2, K) (layout of LevelFLS)."""
        d = y[..., None] * self.gain[:, None, :]
        d += self.offset[:, None, :]
        np.maximum(d, _TINY, out=d)                 # = clipping z to [-1, 1] and the support
        np.minimum(d, self.fls._d_max, out=d)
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
        C, L, K = self.n_channels, self.n_values, self.n_bounds
        # consequents of equal levels merged (weighted) first: (C, 16, K)
        merged = theta.reshape(C, 2 ** N_INPUTS, -1) @ self._merge
        if self._kernel is not None:          # (it picks the representative bounds itself)
            self._kernel.contract_history(merged, np.ascontiguousarray(hist_memb, dtype=float),
                                          self._kernel_bounds, self._kernel_vary, self.delay,
                                          self._kernel_num, self._kernel_den)
            return
        memb = hist_memb[..., self._representative]                # (C, 3 tau + 1, 2, K)
        for v, hist_index, num, den in self._groups:
            G = hist_index.shape[1]
            th = merged.reshape(C, 2 ** v, 2 ** (N_INPUTS - v), K)
            if v == N_INPUTS:
                np.copyto(num, th.reshape(C, 1, 2 ** v, L, 2).transpose(1, 0, 3, 2, 4))
                den[...] = 1.0
                continue
            m = memb[:, hist_index]                                # (C, inputs, G, 2, K)
            w = m[:, 0]
            for k in range(1, N_INPUTS - v):
                w = (w[:, :, :, None, :] * m[:, k, :, None, :, :]).reshape(C, G, -1, K)
            tv = np.einsum('cabk,cgbk->gcak', th, w)               # (G, C, 2^v, K)
            np.copyto(num, tv.reshape(G, C, 2 ** v, L, 2).transpose(0, 1, 3, 2, 4))
            rest = w.sum(axis=2).reshape(C, G, L, 1, 2)            # sum over the fixed rules
            np.copyto(den, rest.transpose(1, 0, 2, 3, 4))

    def _plan(self, M: int) -> tuple:
        """Scratch arrays and per-pass views of the hot loop for M rows (kept per M)."""
        plan = self._plans.get(M)
        if plan is not None:
            return plan
        C, n, L, K = self.n_channels, self.n_steps, self.n_values, self.n_bounds
        S = (n + 1) * L
        ext = np.zeros((C, S + 3, M))        # [level outputs (n+1, L); nu; 1; y0] per channel
        ext[:, S + 1] = 1.0
        flat = ext.reshape(C * (S + 3), M)
        R = np.empty((n + 1, 3 * C, M))      # corrector rows: C 2 distances, C values
        dp = np.empty((2 * C, M))            # predictor distances
        cache = np.empty((n + 1, C, 2, K, M))                 # memberships of corrected y
        mp = np.empty((C, 2, K, M))                           # ... of the predictor
        lv = np.empty((C, 2 * L, M))                          # level numerators, denominators
        outer = [None, None] + [np.empty((C, 2 ** v, K, M)) for v in range(2, N_INPUTS + 1)]
        passes = []
        for x in range(1, n + 1):
            v = int(self.n_vary[x - 1])
            for corrected in (False, True):
                if corrected and x == n:           # F at the last corrected value is unused
                    break
                W = self._corrector_rows[x] if corrected else self._predictor_rows[x]
                out = R[x] if corrected else dp
                m = cache[x] if corrected else mp
                chain, prev = [], m
                for k in range(1, v):               # times the memberships of input k
                    buf = outer[k + 1]
                    chain.append((prev[:, :, None], cache[x - k * self.delay][:, None],
                                  buf.reshape(C, 2 ** k, 2, K, M)))
                    prev = buf
                # bound ``dot`` methods: np.dot goes through a Python dispatcher first
                passes.append((W.dot, out, out[:2 * C], m.reshape(2 * C * K, M), chain,
                               prev.reshape(C * 2 ** v * K, M), self._level_matrices[x].dot,
                               ext[:, x * L:(x + 1) * L]))
        plan = (ext, flat, R, passes, lv.reshape(C * 2 * L, M), lv[:, :L], lv[:, L:],
                self._corrector_rows[n].dot)
        if len(self._plans) >= _MAX_PLANS:
            del self._plans[next(iter(self._plans))]           # the oldest
        self._plans[M] = plan
        return plan

    def predict(self, y0: np.ndarray, f0: np.ndarray, nu: np.ndarray,
                f_bound: float = math.inf, used=None) -> np.ndarray:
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
        used : ndarray of int, shape (C,), optional
            Only the first ``used[c]`` rows of channel c are needed: the compiled kernel
            leaves the others at y0 (the numpy path predicts every row).

        Returns
        -------
        ndarray, shape (pi + 1, C, M); row 0 = y0.
        """
        C, M = nu.shape
        clip = self._clip(y0, nu, f_bound)
        if self._kernel is not None:
            out = np.empty((self.n_steps + 1, C, M))
            self._kernel.predict_rows(*self._kernel_args(clip, y0, f0, nu), out,
                                      self._used(used, C, M))
            return out
        return self._predict_numpy(y0, f0, nu, clip)

    def tracking_cost(self, y0: np.ndarray, f0: np.ndarray, nu: np.ndarray,
                      target: np.ndarray, f_bound: float = math.inf, demand=None,
                      tie: float = 0.0, used=None) -> np.ndarray:
        """The BBO cost of every held control: the squared error of the prediction against
        ``target`` summed over the horizon, plus ``tie (demand - nu)^2``.

        Parameters
        ----------
        y0, f0, nu, f_bound, used
            As :meth:`predict`; rows that ``used`` leaves out cost 0 (compiled kernel).
        target : ndarray, shape (pi, C)
            The reference of steps 1..pi.
        demand : ndarray, shape (C, M), optional
            The control each row asks for before it was saturated to ``nu`` (a tie-break
            between rows that apply the same control); None adds nothing.
        tie : float
            Weight of the squared demand beyond the saturation.

        Returns
        -------
        ndarray, shape (C, M)
        """
        C, M = nu.shape
        if self._kernel is not None:        # (it decides the clipping as _clip does)
            cost = np.empty((C, M))
            as_rows = np.ascontiguousarray
            self._kernel.score_rows(
                *self._kernel_args(self.fls.mf_half_width >= 2.0, y0, f0, nu),
                self._used(used, C, M), float(f_bound), self._reach, self._y_low,
                self._y_high, as_rows(target, dtype=float),
                as_rows(nu if demand is None else demand, dtype=float),
                float(tie) if demand is not None else 0.0, cost)
            return cost
        err = self._predict_numpy(y0, f0, nu, self._clip(y0, nu, f_bound))[1:]
        err -= target[:, :, None]
        err *= err
        total = err.sum(axis=0)
        if demand is not None:
            beyond = demand - nu
            beyond *= beyond
            beyond *= tie
            total += beyond
        return total

    def _clip(self, y0: np.ndarray, nu: np.ndarray, f_bound: float) -> bool:
        """Whether the inputs must be clipped: no clipping is needed when no predicted value
        can leave the inputs' range (a NaN reach fails every comparison, so it clips)."""
        reach = (f_bound + float(np.abs(nu).max())) * self._reach
        return not (self.fls.mf_half_width >= 2.0
                    and all(lo < y - reach and y + reach < hi
                            for y, lo, hi in zip(y0.tolist(), self._ylo, self._yhi)))

    def _kernel_args(self, clip: bool, y0, f0, nu) -> tuple:
        as_rows = np.ascontiguousarray
        return (self._pred, self._corr, self._kernel_gain, self.offset,
                self._kernel_exponents, _TINY, self.fls._d_max, clip, self._kernel_vary,
                self.delay, self._kernel_num, self._kernel_den, as_rows(y0, dtype=float),
                as_rows(f0, dtype=float), as_rows(nu, dtype=float))

    @staticmethod
    def _used(used, C: int, M: int) -> np.ndarray:
        if used is None:
            return np.full(C, M, dtype=np.int64)
        return np.ascontiguousarray(used, dtype=np.int64)

    def _predict_numpy(self, y0: np.ndarray, f0: np.ndarray, nu: np.ndarray,
                       clip: bool) -> np.ndarray:
        """The numpy path of :meth:`predict` (the kernels' oracle)."""
        C, M = nu.shape
        S = (self.n_steps + 1) * self.n_values
        ext, flat, R, passes, lv, lv_num, lv_den, last_rows = self._plan(M)
        ext[:, :S] = 0.0
        ext[:, 0] = f0[:, None]
        ext[:, S] = nu
        ext[:, S + 2] = y0[:, None]
        R[0, 2 * C:] = y0[:, None]
        # Hot loop, per step and pass (predictor, corrector): the distances (one product
        # with the state), their logs, times the exponents (one product), exp, 1 - d^e, the
        # product with the memberships of the other varying inputs, the level numerators and
        # denominators (one product with G_i), their ratio into the state.
        exponents, d_max = self._exponent_rows.dot, self.fls._d_max
        log, exp, subtract, multiply, divide = np.log, np.exp, np.subtract, np.multiply, np.divide
        for distances, out, d, m, chain, xv, levels, slot in passes:    # outputs positional
            distances(flat, out)
            if clip:
                np.maximum(d, _TINY, out=d)
                np.minimum(d, d_max, out=d)
            log(d, d)
            exponents(d, m)
            exp(m, m)
            subtract(1.0, m, m)
            for a, b, product in chain:
                multiply(a, b, product)
            levels(xv, lv)
            divide(lv_num, lv_den, slot)
        last_rows(flat, R[-1])                           # the corrected value at the end
        return R[:, 2 * C:].copy()


def load_kernels() -> tuple:
    """The module of the compiled kernels (or None) and a note of which runs, or why not.

    The first call imports numba and compiles the kernels or loads them from numba's cache;
    later calls return the same. A process that starts others (a test session, a launcher)
    can call it first, so that a cold cache is filled once and not in every child.
    """
    global _KERNEL
    if _KERNEL is None:
        try:
            from chaos_patrol.control import horizon_kernel
        except ImportError as exc:
            _KERNEL = (None, f'numpy (numba not available: {exc})')
        except Exception as exc:    # numba there but cannot compile: run numpy, say why
            _KERNEL = (None, f'numpy (the numba kernels failed: {type(exc).__name__}: '
                             f'{exc})')
        else:
            _KERNEL = (horizon_kernel, f'numba {horizon_kernel.numba.__version__} kernel')
    return _KERNEL


_KERNEL = None


def tune_population(bbo: BBO, population: np.ndarray, xi_g: np.ndarray, cost,
                    generations: int, partial_cost: bool = False
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Warm-started BBO of one control step (METHOD.md section 5).

    The stored population is sorted best first from the previous step, so the rates of the
    first generation come from that ranking; rows and migrants are scored in one batch.
    A candidate that neither migrated nor mutated is its row: it keeps the row's cost and is
    not scored again (as in the loop oracle), so a batch holds only the changed candidates
    of each channel (padded to a common count with unchanged ones, whose scores are not
    used).

    Parameters
    ----------
    population : ndarray, shape (C, N, P)
    xi_g : ndarray, shape (C, P)
        Regressor of g at X_g(t): a row's output is ``P_j @ xi_g``.
    cost : callable, g values (C, M) -> costs (C, M)
    generations : int
    partial_cost : bool
        The cost takes a second argument, ``used`` (C,) ints: only the first ``used[c]``
        columns of channel c are read (the padding after them may cost anything finite).
        The compiled path passes it; the numpy path calls ``cost(values)``.

    Returns
    -------
    population (sorted best first) and its costs (C, N).
    """
    if generations == 0:
        values = (population @ xi_g[:, :, None])[..., 0]            # (C, N)
        return sort_population(population, _finite(cost(values)))
    C, N = population.shape[:2]
    quantum = -(-N // 8)
    kernels = load_kernels()[0]
    if kernels is not None:
        return _tune_compiled(kernels, bbo, population, xi_g, cost, generations, quantum,
                              partial_cost)
    xi = xi_g[:, :, None]
    values = (population @ xi)[..., 0]                              # (C, N)
    channel = _row_index(C)
    pop, pcost = population, None
    for _ in range(generations):
        cand, changed = bbo.candidates(pop, bbo.draws(pop.shape))
        # each channel's changed rows first; k of them, the largest count rounded up to a
        # multiple of N/8 (so that the batches come in at most nine sizes)
        most = max(row.count(True) for row in changed.tolist())     # (a bool sum is slower)
        k = min(N, -(-most // quantum) * quantum)
        rows = (~changed).argsort(axis=1, kind='stable')[:, :k]     # (C, k)
        cand_values = (cand @ xi)[channel, rows, 0]                  # (C, k)
        if pcost is None:
            c = _finite(cost(np.concatenate([values, cand_values], axis=1)))
            pcost, scored = c[:, :N], c[:, N:]
        else:
            scored = _finite(cost(cand_values)) if k else cand_values
        # keep a changed candidate only if strictly better (BBO.select), then sort: the
        # kept rows are written over the candidates in place (cand is this loop's own)
        cand_cost = pcost.copy()
        cand_cost[channel, rows] = scored
        keep = cand_cost >= pcost                                    # not better
        keep |= ~changed
        np.copyto(cand_cost, pcost, where=keep)
        np.copyto(cand, pop, where=keep[..., None])
        order = cand_cost.argsort(axis=1, kind='stable')
        pop, pcost = cand[channel, order], cand_cost[channel, order]
    return pop, pcost


def _tune_compiled(kernels, bbo: BBO, population: np.ndarray, xi_g: np.ndarray, cost,
                   generations: int, quantum: int, partial_cost: bool
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The generations of :func:`tune_population` with the candidates, the choice of the
    rows to score and the selection compiled (the random draws and the cost stay here).

    The same numbers as the numpy path, except that the g values are summed in another
    order than numpy's matrix product (all of them, rows and candidates alike, so that a
    candidate equal to its row costs the same and is not kept).
    """
    pop = np.ascontiguousarray(population, dtype=float)
    C, N, D = pop.shape
    xi = np.ascontiguousarray(xi_g, dtype=float)
    values = np.empty((C, N))
    kernels.g_values(pop, xi, values)
    sigma = bbo.mutation_sigma
    if not (isinstance(sigma, np.ndarray) and sigma.shape == (D,) and sigma.dtype == float
            and sigma.flags.c_contiguous and sigma.flags.writeable):
        sigma = np.array(np.broadcast_to(sigma, (D,)), dtype=float)     # (writable)
    cand = np.empty_like(pop)
    changed = np.empty((C, N), dtype=bool)
    rows = np.empty((C, N), dtype=np.int64)
    cand_values = np.empty((C, N))
    counts = np.empty(C, dtype=np.int64)
    pcost = None
    for _ in range(generations):
        migrate, partner, mutate, noise, extra = bbo.draws_split(pop.shape)
        k = kernels.bbo_candidates(pop, migrate, partner, mutate, noise, extra,
                                   bbo.immigration, bbo.cdf, bbo.eta, bbo.mutation_rate,
                                   sigma, bbo.low, bbo.high, xi, quantum, cand, changed,
                                   rows, cand_values, counts)
        if pcost is None:
            both = np.concatenate([values, cand_values[:, :k]], axis=1)
            c = _finite(cost(both, counts + N) if partial_cost else cost(both))
            pcost, scored = c[:, :N], c[:, N:]
        elif k:
            batch = cand_values[:, :k].copy()
            scored = _finite(cost(batch, counts) if partial_cost else cost(batch))
        else:
            scored = cand_values[:, :0]
        new_pop, new_cost = np.empty_like(pop), np.empty((C, N))
        kernels.bbo_select(pop, np.ascontiguousarray(pcost), cand, changed,
                           np.ascontiguousarray(rows[:, :k]), np.ascontiguousarray(scored),
                           new_pop, new_cost)
        pop, pcost = new_pop, new_cost
    return pop, pcost


def _finite(cost: np.ndarray) -> np.ndarray:
    """Non-finite costs count as +inf."""
    if math.isfinite(cost.sum()):        # a finite sum has finite terms (one reduction)
        return cost
    return np.where(np.isfinite(cost), cost, np.inf)


__all__ = ['HorizonPredictor', 'load_kernels', 'tune_population']
